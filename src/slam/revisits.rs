//! Revisit matches: after the final solve, each keyframe matched against the keyframes of other
//! passes whose scans overlap its own most, where no edge joins them yet.
//!
//! The loop closures join the passes where a candidate was found and verified online, from a
//! drifted estimate. The final solve's estimate is good enough to start a scan match from, so
//! the places seen again that the closures missed can be matched directly: the pairs are those
//! [`crate::refine::overlapping`] chooses on the keyframes' points at the estimate, and each
//! match is kept when it converged and moves the matched scan's points, on average, by no more
//! than the overlap radius (a match that leaves for another basin moves them further, and the
//! overlap it was chosen on no longer holds). The kept matches are scan-match edges under the
//! scan-match kernel, and the graph is solved again.

use crate::io::LaserLog;
use crate::keyframes::{EdgeSource, KeyframeGraph, PoseEdge};
use crate::keys::pose_key;
use crate::refine::pairs::SAMPLE;
use crate::refine::{overlapping, Overlap};
use crate::scan_odometry::{ScanOdometry, ScanOdometryParams};
use flatsam_factors::scan_match::{PreparedScan, ScanMatchFactor, ScanMatcher};
use flatsam_factors::{Point2, Pose2, Values};
use rayon::prelude::*;
use std::collections::BTreeSet;

/// What the revisit matches found (see [`SlamParams::revisit_matches`](super::SlamParams::revisit_matches)).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct RevisitCounts {
    /// Overlapping pairs of keyframes no edge joined.
    pub pairs: usize,
    /// ... of which matched and kept.
    pub kept: usize,
}

/// The revisit matches of the keyframes of `front` at `values` (see the module docs), each
/// weighted as scan odometry under `params` weighs its matches
/// ([`ScanOdometryParams::match_weight`]).
pub(super) fn revisit_matches(
    log: &LaserLog,
    front: &ScanOdometry,
    graph: &KeyframeGraph,
    values: &Values,
    overlap: &Overlap,
    matcher: &dyn ScanMatcher,
    params: &ScanOdometryParams,
) -> (Vec<PoseEdge>, RevisitCounts) {
    let kf = &front.keyframes;
    let pose = |k: usize| {
        values
            .get::<Pose2>(pose_key(k as u64))
            .copied()
            .unwrap_or(kf[k].pose)
    };
    let laser = |k: usize| log.scans[kf[k].scan].laser_offset;
    let prepared = |k: usize| front.prepared[k].as_ref().ok();
    let points: Vec<Vec<Point2>> = (0..kf.len())
        .map(|k| {
            let s = pose(k).compose(&laser(k));
            prepared(k).map_or(Vec::new(), |p| {
                p.points()
                    .iter()
                    .step_by(SAMPLE)
                    .map(|q| s.transform_from(q))
                    .collect()
            })
        })
        .collect();
    let joined: BTreeSet<(usize, usize)> = graph
        .edges
        .iter()
        .map(|e| {
            let (i, j) = (e.i.index() as usize, e.j.index() as usize);
            (i.min(j), i.max(j))
        })
        .collect();
    let pairs: Vec<(usize, usize)> = overlapping(&points, overlap)
        .into_iter()
        .filter(|p| !joined.contains(p))
        .collect();
    let edges: Vec<PoseEdge> = pairs
        .par_iter()
        .filter_map(|&(a, b)| {
            let (pa, pb) = (prepared(a)?, prepared(b)?);
            let l = laser(a);
            if laser(b).local(&l).norm() > 1e-9 {
                return None;
            }
            let estimate = pose(a).between(&pose(b));
            let guess = l.inverse().compose(&estimate).compose(&l);
            let r = matcher.match_scans(pa, pb, &guess).ok()?;
            if !r.converged || moved(pb, &guess, &r.delta) > overlap.radius {
                return None;
            }
            let (measured, covariance) = ScanMatchFactor::robot_motion(&r, &l);
            let covariance = covariance * params.match_weight(&r);
            covariance
                .iter()
                .all(|v| v.is_finite())
                .then_some(PoseEdge {
                    i: pose_key(a as u64),
                    j: pose_key(b as u64),
                    measured,
                    covariance,
                    source: EdgeSource::ScanMatch,
                })
        })
        .collect();
    let counts = RevisitCounts {
        pairs: pairs.len(),
        kept: edges.len(),
    };
    (edges, counts)
}

/// RMS distance between `scan`'s points placed by `a` and by `b`.
fn moved(scan: &PreparedScan, a: &Pose2, b: &Pose2) -> f64 {
    let pts = scan.points();
    if pts.is_empty() {
        return 0.0;
    }
    let s: f64 = pts
        .iter()
        .map(|p| (a.transform_from(p) - b.transform_from(p)).norm_squared())
        .sum();
    (s / pts.len() as f64).sqrt()
}
