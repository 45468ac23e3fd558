//! Which scans become keyframes: the dense ones, each when the odometry since the last is due
//! (or its stamp is forced).

use super::{ScanOdometryError, ScanOdometryParams};
use crate::io::LaserLog;
use flatsam_factors::odometry::{OdometryIncrement, OdometryPreintegrator, PoseOdometryModel};
use flatsam_factors::Pose2;

/// The keyframes (indices of scans dense enough to match) and the odometry increments between
/// consecutive ones, and how many scans were too sparse.
pub(super) fn select_keyframes(
    log: &LaserLog,
    params: &ScanOdometryParams,
    model: &PoseOdometryModel,
    odom: &[Pose2],
) -> Result<(Vec<usize>, Vec<OdometryIncrement>, usize), ScanOdometryError> {
    let mut forced = params.forced_stamps.clone();
    forced.sort_by(f64::total_cmp);
    let is_forced = |t: f64| {
        let i = forced.partition_point(|&f| f < t - 1e-6);
        i < forced.len() && (forced[i] - t).abs() <= 1e-6
    };
    let dense = |i: usize| log.scans[i].scan.valid_count() >= params.min_points;

    let mut sparse_scans = 0;
    let mut chosen: Vec<usize> = Vec::new();
    let mut increments: Vec<OdometryIncrement> = Vec::new();
    let mut pre = OdometryPreintegrator::new();
    let mut last_scan = None;
    for i in 0..log.scans.len() {
        if !dense(i) {
            sparse_scans += 1;
            continue;
        }
        let Some(prev) = last_scan else {
            chosen.push(i);
            last_scan = Some(i);
            continue;
        };
        pre.integrate_timed(
            &model.increment(&odom[prev], &odom[i])?,
            (log.scans[i].stamp - log.scans[prev].stamp).max(0.0),
        )?;
        last_scan = Some(i);
        if params.keyframes.is_due_for(&pre) || is_forced(log.scans[i].stamp) {
            chosen.push(i);
            increments.push(pre.take());
        }
    }

    if chosen.is_empty() {
        return Err(ScanOdometryError::TooSparse {
            log: log.source.clone(),
            required: params.min_points,
            most: log
                .scans
                .iter()
                .map(|s| s.scan.valid_count())
                .max()
                .unwrap_or(0),
        });
    }

    Ok((chosen, increments, sparse_scans))
}
