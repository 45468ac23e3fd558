//! The links between consecutive keyframes, from the matches and the odometry, and the
//! keyframe poses chained along them.

use super::matching::{robot_frame, step_with_covariance};
use super::{Dropped, Keyframe, Link, OdometryCalibration, ScanOdometryParams};
use crate::io::LaserLog;
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::odometry::OdometryIncrement;
use flatsam_factors::scan_match::{MatchResult, ScanMatchError, ScanMatchFactor};
use flatsam_factors::Pose2;

/// The odometry's calibration against the consecutive matches ([`OdometryCalibration`]).
fn calibrate(
    log: &LaserLog,
    chosen: &[usize],
    matched: &[Result<MatchResult, ScanMatchError>],
    increments: &[OdometryIncrement],
) -> OdometryCalibration {
    let pairs: Vec<(OdometryIncrement, Pose2, Matrix3<f64>)> = matched
        .iter()
        .enumerate()
        .filter_map(|(k, r)| {
            let r = r.as_ref().ok()?;
            let (z, cov) = ScanMatchFactor::robot_motion(r, &log.scans[chosen[k]].laser_offset);
            Some((increments[k], z, cov))
        })
        .collect();
    OdometryCalibration::estimate(&pairs)
}

/// The odometry's calibration ([`OdometryCalibration`], when `params` asks for it) and the links
/// between consecutive keyframes. The matches are tested against the odometry under its scales
/// alone ([`OdometryCalibration::scales_only`]); the links and `increments` then carry the whole
/// covariance.
pub(super) fn calibrated_links(
    log: &LaserLog,
    params: &ScanOdometryParams,
    chosen: &[usize],
    increments: &mut [OdometryIncrement],
    matched: Vec<Result<MatchResult, ScanMatchError>>,
    evidence: &[(Option<f64>, bool)],
) -> (OdometryCalibration, Vec<Link>) {
    let calibration = if params.calibrate_odometry {
        calibrate(log, chosen, &matched, increments)
    } else {
        OdometryCalibration::default()
    };
    let gate = calibration.scales_only();
    let tested: Vec<OdometryIncrement> = increments
        .iter()
        .map(|inc| OdometryIncrement {
            covariance: gate.apply(inc),
            ..*inc
        })
        .collect();
    let mut links = links_of(log, params, chosen, &tested, matched, evidence);
    for (link, inc) in links.iter_mut().zip(increments.iter_mut()) {
        inc.covariance = calibration.apply(inc);
        link.odometry.covariance = inc.covariance;
    }
    (calibration, links)
}

/// The links between consecutive keyframes: each match in the robot frame, dropped when it
/// disagrees with the odometry unless the scans' evidence says the odometry slipped (or the
/// step was lost and the wide search found it).
fn links_of(
    log: &LaserLog,
    params: &ScanOdometryParams,
    chosen: &[usize],
    increments: &[OdometryIncrement],
    matched: Vec<Result<MatchResult, ScanMatchError>>,
    evidence: &[(Option<f64>, bool)],
) -> Vec<Link> {
    matched
        .into_iter()
        .enumerate()
        .map(|(k, r)| {
            let inc = &increments[k];
            let l = log.scans[chosen[k]].laser_offset;
            let (evidence, recovered) = evidence[k];
            let mut slip = false;
            let scan_match = r.map_err(Dropped::Failed).and_then(|r| {
                match robot_frame(&r, &l, inc, params.max_disagreement) {
                    // the scans outweigh the odometry: it slipped, or missed the step
                    Err(Dropped::Disagrees(_))
                        if recovered || evidence.is_some_and(|e| e > params.slip_evidence) =>
                    {
                        let kept = robot_frame(&r, &l, inc, f64::INFINITY);
                        slip = kept.is_ok();
                        kept
                    }
                    other => other,
                }
                .map(|(z, cov, r)| (z, cov * params.match_weight(&r), r))
            });
            Link {
                odometry: *inc,
                recovered: recovered && scan_match.is_ok(),
                scan_match,
                slip,
            }
        })
        .collect()
}

/// The keyframe poses chained from the first odometry pose by the links' steps.
pub(super) fn chain_keyframes(
    log: &LaserLog,
    chosen: &[usize],
    odom: &[Pose2],
    links: &[Link],
) -> Vec<Keyframe> {
    let mut keyframes = Vec::with_capacity(chosen.len());
    let mut pose = odom[chosen[0]];
    for (k, &i) in chosen.iter().enumerate() {
        if k > 0 {
            pose = pose.compose(&step_with_covariance(links, k).0);
        }
        keyframes.push(Keyframe {
            stamp: log.scans[i].stamp,
            scan: i,
            odometry: odom[i],
            pose,
        });
    }
    keyframes
}
