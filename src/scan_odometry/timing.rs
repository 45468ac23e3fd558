//! The odometry at each scan, and the offset between the odometry's clock and the laser's.
//!
//! A scan needs the robot's odometry pose at the instant it was taken. Logs give it in two ways:
//! inside the scan record (CARMEN's `FLASER` and `ROBOTLASER1`), or as a separate stream of
//! time-stamped odometry records (`ODOM`, ROS 2 `nav_msgs/Odometry`). The record's own pose is
//! the last odometry the logger had received when it wrote the scan, not the pose at the scan's
//! stamp: in the ACES log each `FLASER` repeats the `ODOM` record before it, 0.1 to 0.3 s older,
//! which at 0.7 m/s leaves the odometry 7 to 20 cm behind the robot, along the path, where scan
//! matching in a corridor needs it most. So where the log's stamps can be trusted (no scan and no
//! odometry record earlier than the one before it in the file) the stream is interpolated at the
//! scan's stamp; elsewhere (the Intel log's `ODOM` stamps jump back and forth by up to half a
//! second) the records' own poses serve.
//!
//! Even then the two clocks may disagree: stamps are taken when a message is received, after
//! different latencies for the laser and the wheels. The offset `δ` (the odometry is read at
//! `t + δ` for a scan stamped `t`) is estimated from the log itself, as the value that best
//! explains the consecutive keyframe matches: with `o_k(δ)` the odometry's motion between
//! keyframes `k` and `k + 1` read at the shifted stamps and `z_k` the scan match's, with
//! covariances `Σ_z` and `Σ_o`,
//!
//! ```text
//! δ* = argmin_δ Σ_k min(e_kᵀ (Σ_z + Σ_o)⁻¹ e_k, c),   e_k = Log(o_k(δ)⁻¹ z_k),
//! ```
//!
//! over a grid of `δ` within ±[`ScanOdometryParams::max_time_offset`], capped at `c = 16.27`
//! (χ²₃ at 99.9 %) so that failed matches do not pull it. A wrong offset shows in every turn (the
//! odometry's heading change lags or leads the scans') and in every change of speed. The cost is
//! a sum of squared Mahalanobis distances, twice a negative log-likelihood, so `δ*` is kept only
//! if it lowers the cost at `δ = 0` by more than the χ²₁ quantile at `1 − 0.001 / N` over the `N`
//! offsets tried (a likelihood-ratio test that no grid point passes by chance): on ACES the gain
//! is 417 (699 matches, `δ* = −0.085 s`); on a simulated log with synchronous clocks the best
//! grid point gains 12.7, under the bar of 20.8.
//!
//! [`ScanOdometryParams::max_time_offset`]: super::ScanOdometryParams::max_time_offset

use super::stale::bridge_stale;
use super::{ScanOdometryError, ScanOdometryParams};
use crate::io::{LaserLog, StampedOdometry};
use crate::trajectory::Trajectory;
use flatsam_factors::odometry::{OdometryIncrement, OdometryPreintegrator, PoseOdometryModel};
use flatsam_factors::scan_match::{MatchResult, ScanMatchError, ScanMatchFactor};
use flatsam_factors::Pose2;

/// The grid step of the offset search (seconds).
const OFFSET_STEP: f64 = 0.005;

/// The false-alarm rate of the offset test, over the whole grid.
const SIGNIFICANCE: f64 = 0.001;

/// The cap on each match's squared Mahalanobis disagreement in the offset's cost (χ²₃ at 99.9 %).
const DISAGREEMENT_CAP: f64 = 16.27;

/// Whether `log`'s own odometry stream may be read at the scans' stamps (see the module docs).
/// A stream integrated from wheel ticks never is: ticks come only in logs without odometry.
pub(super) fn stream_usable(log: &LaserLog) -> bool {
    let a = &log.anomalies;
    !log.odometry.is_empty() && a.odometry_out_of_order == 0 && a.scans_out_of_order == 0
}

/// The odometry stream as a trajectory to read poses from, its stale records bridged when
/// `bridge` (see `stale`).
pub(super) fn stream_trajectory(stream: &[StampedOdometry], bridge: bool) -> Trajectory {
    let mut readings: Vec<(f64, Option<Pose2>)> =
        stream.iter().map(|o| (o.stamp, Some(o.pose))).collect();
    if bridge {
        bridge_stale(&mut readings);
    }
    Trajectory::new(
        readings
            .into_iter()
            .filter_map(|(t, p)| Some((t, p?)))
            .collect(),
    )
}

/// The scan records' own odometry poses, in log order, their stale readings bridged when
/// `bridge` (see `stale`).
pub(super) fn record_odometry(log: &LaserLog, bridge: bool) -> Vec<Option<Pose2>> {
    let mut readings: Vec<(f64, Option<Pose2>)> =
        log.scans.iter().map(|s| (s.stamp, s.odom)).collect();
    if bridge {
        bridge_stale(&mut readings);
    }
    readings.into_iter().map(|r| r.1).collect()
}

/// Odometry pose at every scan: the stream (as [`stream_trajectory`]) read at the scan's stamp
/// plus `offset` when `usable`, else the scan record's own pose (`records`, as
/// [`record_odometry`]), else the stream interpolated (held at the stream's ends outside its
/// span).
pub(super) fn odometry_at_scans(
    log: &LaserLog,
    trajectory: &Trajectory,
    records: &[Option<Pose2>],
    usable: bool,
    offset: f64,
) -> Result<Vec<Pose2>, ScanOdometryError> {
    log.scans
        .iter()
        .zip(records)
        .map(|(s, record)| {
            usable
                .then(|| trajectory.pose_at(s.stamp + offset).pose())
                .flatten()
                .or(*record)
                .or_else(|| trajectory.pose_at_clamped(s.stamp))
                .ok_or_else(|| ScanOdometryError::NoOdometry(log.source.clone()))
        })
        .collect()
}

/// The offset `δ*` of the module docs, from the consecutive matches `matched[k]` between
/// keyframes `chosen[k]` and `chosen[k + 1]` and the odometry increments between them (for their
/// covariances); 0 when no match can be compared.
pub(super) fn estimate_offset(
    log: &LaserLog,
    trajectory: &Trajectory,
    params: &ScanOdometryParams,
    chosen: &[usize],
    matched: &[Result<MatchResult, ScanMatchError>],
    increments: &[OdometryIncrement],
) -> f64 {
    // (stamps of the two keyframes, the match's motion, the information of the difference)
    let pairs: Vec<_> = matched
        .iter()
        .enumerate()
        .filter_map(|(k, r)| {
            let r = r.as_ref().ok()?;
            let (a, b) = (chosen[k], chosen[k + 1]);
            let (z, cov) = ScanMatchFactor::robot_motion(r, &log.scans[a].laser_offset);
            let w = (cov + increments[k].covariance).try_inverse()?;
            Some((log.scans[a].stamp, log.scans[b].stamp, z, w))
        })
        .collect();
    if pairs.is_empty() {
        return 0.0;
    }
    let cost = |offset: f64| -> f64 {
        pairs
            .iter()
            .map(|(ta, tb, z, w)| {
                let (Some(pa), Some(pb)) = (
                    trajectory.pose_at(ta + offset).pose(),
                    trajectory.pose_at(tb + offset).pose(),
                ) else {
                    return DISAGREEMENT_CAP;
                };
                let e = pa.between(&pb).inverse().compose(z).log();
                e.dot(&(w * e)).min(DISAGREEMENT_CAP)
            })
            .sum()
    };
    let steps = (params.max_time_offset / OFFSET_STEP).floor() as i64;
    // from 0 outwards, so that of equal costs the smaller offset wins
    let mut best = (cost(0.0), 0.0);
    for i in 1..=steps {
        for offset in [-(i as f64) * OFFSET_STEP, i as f64 * OFFSET_STEP] {
            let c = cost(offset);
            if c < best.0 {
                best = (c, offset);
            }
        }
    }
    // the gain must be one no grid point reaches by chance: a likelihood-ratio test of one
    // parameter, at 0.1 % over all the offsets tried
    let tried = 2 * steps + 1;
    let needed = flatsam_solvers::chi2_quantile(1, 1.0 - SIGNIFICANCE / tried as f64);
    if cost(0.0) - best.0 > needed {
        best.1
    } else {
        0.0
    }
}

/// The odometry increments between consecutive keyframes `chosen` under the odometry `odom`,
/// preintegrated over the scans between them with at least `params.min_points` valid readings
/// (as keyframe selection integrates them).
pub(super) fn increments_between(
    log: &LaserLog,
    params: &ScanOdometryParams,
    model: &PoseOdometryModel,
    odom: &[Pose2],
    chosen: &[usize],
) -> Result<Vec<OdometryIncrement>, ScanOdometryError> {
    chosen
        .windows(2)
        .map(|w| {
            let mut pre = OdometryPreintegrator::new();
            let mut prev = w[0];
            for i in (w[0] + 1..=w[1])
                .filter(|&i| i == w[1] || log.scans[i].scan.valid_count() >= params.min_points)
            {
                pre.integrate_timed(
                    &model.increment(&odom[prev], &odom[i])?,
                    (log.scans[i].stamp - log.scans[prev].stamp).max(0.0),
                )?;
                prev = i;
            }
            Ok(pre.take())
        })
        .collect()
}
