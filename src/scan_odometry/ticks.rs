//! Odometry for logs that record only the wheels' encoder counts (tinySLAM): integrated by a
//! differential-drive model.

use super::{ScanOdometryError, ScanOdometryParams};
use crate::io::{LaserLog, StampedOdometry};
use flatsam_factors::odometry::{DiffDrive, DiffDriveParams};
use flatsam_factors::Pose2;

/// Odometry poses integrated from wheel encoder counts by a differential-drive model.
fn odometry_from_ticks(
    log: &LaserLog,
    wheels: &DiffDriveParams,
) -> Result<Vec<StampedOdometry>, ScanOdometryError> {
    let model = DiffDrive::try_new(*wheels)?;
    let mut out = Vec::with_capacity(log.wheel_ticks.len());
    let mut pose = Pose2::identity();
    for (k, t) in log.wheel_ticks.iter().enumerate() {
        if k > 0 {
            let prev = &log.wheel_ticks[k - 1];
            let inc = model.increment_from_ticks(t.left - prev.left, t.right - prev.right)?;
            pose = pose.compose(&inc.delta);
        }
        out.push(StampedOdometry {
            stamp: t.stamp,
            pose,
            velocity: None,
            source_index: t.source_index,
        });
    }
    Ok(out)
}

/// The odometry integrated from the wheels' encoder counts, for a log that records nothing else
/// (`None` when it has an odometry stream or poses at its scans).
pub(super) fn ticks_odometry(
    log: &LaserLog,
    params: &ScanOdometryParams,
) -> Result<Option<Vec<StampedOdometry>>, ScanOdometryError> {
    if !(log.odometry.is_empty()
        && log.scans.iter().all(|s| s.odom.is_none())
        && !log.wheel_ticks.is_empty())
    {
        return Ok(None);
    }
    let wheels = params
        .wheels
        .as_ref()
        .ok_or_else(|| ScanOdometryError::NoWheelGeometry(log.source.clone()))?;
    odometry_from_ticks(log, wheels).map(Some)
}
