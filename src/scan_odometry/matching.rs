//! The matches of scan odometry: the keyframes' scans prepared, each matched against the
//! previous keyframe's (behind the global search when it is on) and against a few before that,
//! and how a match becomes a robot-frame measurement or is dropped.

use super::{match_with_search, Dropped, ExtraMatch, Link, ScanOdometryParams, SearchedMatch};
use crate::io::LaserLog;
use flatsam_factors::nalgebra::{Matrix3, Vector3};
use flatsam_factors::odometry::OdometryIncrement;
use flatsam_factors::scan_match::{
    MatchResult, PreparedScan, ScanMatchError, ScanMatchFactor, ScanMatcher,
};
use flatsam_factors::Pose2;
use rayon::prelude::*;
use std::sync::Arc;

/// The keyframes' scans prepared for matching, in parallel.
pub(super) fn prepare(
    log: &LaserLog,
    params: &ScanOdometryParams,
    chosen: &[usize],
) -> Vec<Result<Arc<PreparedScan>, ScanMatchError>> {
    chosen
        .par_iter()
        .map(|&i| {
            PreparedScan::try_new(
                &log.scans[i].scan,
                &params.sensor_noise,
                &params.surface,
                params.min_points,
            )
            .map(Arc::new)
        })
        .collect()
}

/// Each keyframe's scan matched against the previous one's from the odometry's guess, in
/// parallel (in order), with the match's evidence over the guess when a global search ran
/// ([`SearchedMatch`]).
pub(super) fn consecutive_matches(
    log: &LaserLog,
    params: &ScanOdometryParams,
    matcher: &dyn ScanMatcher,
    chosen: &[usize],
    increments: &[OdometryIncrement],
    prepared: &[Result<Arc<PreparedScan>, ScanMatchError>],
) -> Vec<Result<SearchedMatch, ScanMatchError>> {
    (1..chosen.len())
        .into_par_iter()
        .map(|k| {
            let inc = &increments[k - 1];
            // The reference scan's mounting: both scans come from one sensor.
            let l = log.scans[chosen[k - 1]].laser_offset;
            match (&prepared[k - 1], &prepared[k]) {
                (Ok(a), Ok(b)) => {
                    let guess = l.inverse().compose(&inc.delta).compose(&l);
                    match &params.search {
                        Some(search) => {
                            let to_sensor = l.inverse().adjoint();
                            let cov = to_sensor * inc.covariance * to_sensor.transpose();
                            match_with_search(matcher, search, a, b, &guess, &cov)
                        }
                        None => matcher
                            .match_scans(a, b, &guess)
                            .map(|result| SearchedMatch {
                                result,
                                evidence: None,
                                recovered: false,
                            }),
                    }
                }
                (Err(e), _) | (_, Err(e)) => Err(e.clone()),
            }
        })
        .collect()
}

/// The step from keyframe `k − 1` to `k` and its covariance: the scan match, or the odometry
/// where the match was dropped.
pub(super) fn step_with_covariance(links: &[Link], k: usize) -> (Pose2, Matrix3<f64>) {
    match &links[k - 1].scan_match {
        Ok((z, c, _)) => (*z, *c),
        Err(_) => (
            links[k - 1].odometry.delta,
            links[k - 1].odometry.covariance,
        ),
    }
}

/// Each keyframe matched against the `extra_neighbors` before the previous one, starting from the
/// chain of consecutive estimates; `None` for a match that failed or disagreed (in parallel, in
/// order).
pub(super) fn extra_matches(
    log: &LaserLog,
    params: &ScanOdometryParams,
    matcher: &dyn ScanMatcher,
    chosen: &[usize],
    increments: &[OdometryIncrement],
    links: &[Link],
    prepared: &[Result<Arc<PreparedScan>, ScanMatchError>],
) -> Vec<Option<ExtraMatch>> {
    let extra_pairs: Vec<(usize, usize)> = (1..chosen.len())
        .flat_map(|k| {
            (2..=1 + params.extra_neighbors)
                .filter(move |&m| m <= k)
                .map(move |m| (k - m, k))
        })
        .collect();
    extra_pairs
        .par_iter()
        .map(|&(a, b)| {
            let i = chosen[a];
            let l = log.scans[i].laser_offset;
            let mut inc = increments[a];
            let (mut guess, mut guess_cov) = step_with_covariance(links, a + 1);
            for k in a + 2..=b {
                inc = inc.compose(&increments[k - 1]);
                let (z, c) = step_with_covariance(links, k);
                let back = z.inverse().adjoint();
                guess_cov = back * guess_cov * back.transpose() + c;
                guess = guess.compose(&z);
            }
            let (Ok(pa), Ok(pb)) = (&prepared[a], &prepared[b]) else {
                return None;
            };
            let sensor_guess = l.inverse().compose(&guess).compose(&l);
            let r = matcher.match_scans(pa, pb, &sensor_guess).ok()?;
            // across a slip or a lost step the odometry is wrong: the chain of matches is the better
            // prior
            if links[a..b].iter().any(|link| link.slip || link.recovered) {
                inc = OdometryIncrement {
                    delta: guess,
                    covariance: guess_cov,
                };
            }
            let (measured, covariance, _) =
                robot_frame(&r, &l, &inc, params.max_extra_disagreement).ok()?;
            // and with the chain of consecutive estimates it started from: a match that jumped to
            // another basin disagrees with both, a chain with a failed link only with the match
            if params.max_chain_disagreement.is_finite()
                && disagreement(&guess, &guess_cov, &measured, &covariance)
                    > params.max_chain_disagreement
            {
                return None;
            }
            Some(ExtraMatch {
                from: a,
                to: b,
                measured,
                covariance: covariance * params.match_weight(&r),
            })
        })
        .collect()
}

/// The match as a robot-frame measurement, or why it is dropped.
pub(super) fn robot_frame(
    r: &MatchResult,
    l: &Pose2,
    odometry: &OdometryIncrement,
    max_disagreement: f64,
) -> Result<(Pose2, Matrix3<f64>, MatchResult), Dropped> {
    let (z, cov) = ScanMatchFactor::robot_motion(r, l);
    if cov.iter().any(|v| !v.is_finite()) {
        return Err(Dropped::Failed(ScanMatchError::Degenerate([f64::NAN; 3])));
    }
    let d2 = disagreement(&odometry.delta, &odometry.covariance, &z, &cov);
    if d2.is_nan() || d2 > max_disagreement {
        return Err(Dropped::Disagrees(d2));
    }
    Ok((z, cov, r.clone()))
}

/// The squared Mahalanobis distance of `Log(a⁻¹ b)` under the sum of both covariances
/// (infinite when the sum is singular).
pub(super) fn disagreement(
    a: &Pose2,
    a_cov: &Matrix3<f64>,
    b: &Pose2,
    b_cov: &Matrix3<f64>,
) -> f64 {
    let e: Vector3<f64> = a.inverse().compose(b).log();
    (a_cov + b_cov)
        .try_inverse()
        .map_or(f64::INFINITY, |w| e.dot(&(w * e)))
}

/// The fusion of two estimates of one pose with their covariances (right tangents).
pub(super) fn fuse(a: &(Pose2, Matrix3<f64>), b: &(Pose2, Matrix3<f64>)) -> Pose2 {
    let d = a.0.between(&b.0);
    // b's covariance moved into a's tangent
    let ad = d.adjoint();
    let sb = ad * b.1 * ad.transpose();
    match (a.1 + sb).try_inverse() {
        Some(w) => a.0.retract(&(a.1 * w * d.log())),
        None => a.0,
    }
}
