//! A pose for every scan, not only the keyframes'.
//!
//! Once the keyframes are placed (by the solved graph, or the chain of matches), each scan
//! between keyframe `k` and the next is matched against a local map: `k`'s scan joined with the
//! scans of the `local_map` keyframes on either side, placed in `k`'s sensor frame by the
//! keyframes' poses ([`PreparedScan::merged`]). More of the surfaces, and each seen more than
//! once, than `k`'s scan alone: a scan just before the next keyframe overlaps that one more than
//! `k`'s. The match starts from the odometry since `k` and is fused with it by their covariances
//! (`x = A ⊕ Σ_A (Σ_A + Σ_B)⁻¹ (B ⊖ A)`: the odometry fills in what the scans leave unobserved,
//! along a corridor); where the match fails or disagrees with the odometry, the odometry alone
//! places the scan. (Placing the scan by a match against each of `k` and `k + 1` alone and fusing
//! the two was measured worse on ACES: 6.3 against 4.7 cm mean error on the relations under 2 s;
//! the local map of one keyframe on either side takes the whole relations error from 0.0434 to
//! 0.0422 m, two on either side to 0.0429 m.)

use super::{fuse, robot_frame, ScanOdometry, ScanOdometryParams};
use crate::io::LaserLog;
use flatsam_factors::odometry::PoseOdometryModel;
use flatsam_factors::scan_match::{PreparedScan, ScanMatcher};
use flatsam_factors::Pose2;
use rayon::prelude::*;

impl ScanOdometry {
    /// A pose for every scan of `log` from the first keyframe on, from the keyframes' poses
    /// `keyframe_pose(k)` (see the module notes; `params.dense_local_map` keyframes on either
    /// side join the local map). In parallel; the order of the result is the log's.
    pub fn dense_trajectory(
        &self,
        log: &LaserLog,
        params: &ScanOdometryParams,
        matcher: &dyn ScanMatcher,
        keyframe_pose: impl Fn(usize) -> Pose2 + Sync,
    ) -> Vec<(f64, Pose2)> {
        let model = PoseOdometryModel::try_new(params.odometry).ok();
        let spans: Vec<(usize, usize, usize)> = self
            .keyframes
            .iter()
            .enumerate()
            .map(|(k, kf)| {
                let end = self
                    .keyframes
                    .get(k + 1)
                    .map_or(log.scans.len(), |n| n.scan);
                (k, kf.scan, end)
            })
            .collect();
        let per_keyframe: Vec<Vec<(f64, Pose2)>> = spans
            .par_iter()
            .map(|&(k, first, end)| {
                let xk = keyframe_pose(k);
                let l = log.scans[first].laser_offset;
                let map = self.local_map(log, k, params.dense_local_map, &keyframe_pose);
                let reference = map
                    .as_ref()
                    .or_else(|| self.prepared[k].as_ref().ok().map(|p| p.as_ref()));
                (first..end)
                    .map(|i| {
                        let s = &log.scans[i];
                        let odo = self.odometry[first].between(&self.odometry[i]);
                        let matched = (i != first)
                            .then(|| {
                                let reference = reference?;
                                let current = PreparedScan::try_new(
                                    &s.scan,
                                    &params.sensor_noise,
                                    &params.surface,
                                    params.min_points,
                                )
                                .ok()?;
                                let guess = l.inverse().compose(&odo).compose(&l);
                                let r = matcher.match_scans(reference, &current, &guess).ok()?;
                                let mut inc = model.as_ref()?.increment_from_delta(&odo).ok()?;
                                inc.covariance = self.odometry_calibration.apply(&inc);
                                let (z, cov, _) =
                                    robot_frame(&r, &l, &inc, params.max_disagreement).ok()?;
                                Some(fuse(&(z, cov), &(odo, inc.covariance)))
                            })
                            .flatten();
                        (s.stamp, xk.compose(&matched.unwrap_or(odo)))
                    })
                    .collect()
            })
            .collect();
        per_keyframe.into_iter().flatten().collect()
    }

    /// Keyframe `k`'s scan joined with those of the `side` keyframes before and after it, in
    /// `k`'s sensor frame; `None` when `side` is 0 or `k`'s scan could not be prepared.
    fn local_map(
        &self,
        log: &LaserLog,
        k: usize,
        side: usize,
        keyframe_pose: &(impl Fn(usize) -> Pose2 + Sync),
    ) -> Option<PreparedScan> {
        if side == 0 {
            return None;
        }
        let sensor =
            |j: usize| keyframe_pose(j).compose(&log.scans[self.keyframes[j].scan].laser_offset);
        let origin = sensor(k).inverse();
        let last = (k + side).min(self.keyframes.len() - 1);
        // `k` first: the local map takes its surface variance and angular step
        let order = std::iter::once(k).chain((k.saturating_sub(side)..=last).filter(|&j| j != k));
        let mut parts: Vec<(&PreparedScan, Pose2)> = Vec::new();
        for j in order {
            match &self.prepared[j] {
                Ok(p) => parts.push((p.as_ref(), origin.compose(&sensor(j)))),
                Err(_) if j == k => return None,
                Err(_) => {}
            }
        }
        PreparedScan::merged(&parts)
    }
}
