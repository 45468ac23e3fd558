//! Which scans become keyframes: the dense ones, each when the odometry since the last is due
//! (or its stamp is forced), or, with the lost-step search on
//! ([`super::RecoveryParams::lost_guess_score`]), when the last keyframe's scan no longer explains
//! the scan where the odometry puts it.
//!
//! The last trigger is for the odometry that misses a motion. A robot that turns in place while
//! its wheel readings stand still (or stop coming) leaves the odometry's increment at zero, so no
//! threshold on it is due, and the next keyframe falls after the missed turn *and* whatever motion
//! follows it: on the log rebuilt from Seattle's corrected log, an 80° turn with no odometry, then
//! a scan later half a metre of travel that the odometry read, left the next keyframe's scan
//! turned 101° where the odometry said 21°, and explaining too little of the reference for the
//! lost step's wide search to accept (0.34 of it against 0.45). The scan just after the turn, made a keyframe of its own, still explains half of it at
//! the right pose (0.49), and the wide search recovers the step. Inside a step the odometry sees,
//! a scan at its guess explains most of the keyframe's scan (the field's kernel is the matcher's
//! scale), so a scan that explains less than `lost_guess_score` of it there is one the odometry has
//! lost.

use super::{ScanOdometryError, ScanOdometryParams};
use crate::io::LaserLog;
use flatsam_factors::loop_closure::search::{mean_field_at, search_points};
use flatsam_factors::loop_closure::{LikelihoodGrid, Verifier};
use flatsam_factors::odometry::{OdometryIncrement, OdometryPreintegrator, PoseOdometryModel};
use flatsam_factors::scan_match::PreparedScan;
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
    let lost = LostStep::new(log, params);
    let mut field = None;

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
            field = lost.as_ref().and_then(|l| l.field(i));
            last_scan = Some(i);
            continue;
        };
        pre.integrate_timed(
            &model.increment(&odom[prev], &odom[i])?,
            (log.scans[i].stamp - log.scans[prev].stamp).max(0.0),
        )?;
        last_scan = Some(i);
        let due = params.keyframes.is_due_for(&pre) || is_forced(log.scans[i].stamp);
        let anchor = chosen[chosen.len() - 1];
        let lost_here = || match (&lost, &field) {
            (Some(l), Some(f)) => l.is_lost(f, anchor, i, pre.delta()),
            _ => false,
        };
        if due || lost_here() {
            chosen.push(i);
            increments.push(pre.take());
            field = lost.as_ref().and_then(|l| l.field(i));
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

/// The scan-content trigger (module notes): the last keyframe's scan as a likelihood field, and
/// the fit below which a scan at the odometry's guess is lost.
struct LostStep<'a> {
    log: &'a LaserLog,
    params: &'a ScanOdometryParams,
    resolution: f64,
    kernel_width: f64,
    max_range: f64,
    score: f64,
}

impl<'a> LostStep<'a> {
    /// `None` when the lost-step search is off.
    fn new(log: &'a LaserLog, params: &'a ScanOdometryParams) -> Option<Self> {
        let search = params.search.as_ref()?;
        let recovery = search.recovery.as_ref()?;
        Some(LostStep {
            log,
            params,
            resolution: search.resolution,
            kernel_width: search.kernel_width,
            max_range: search.max_range,
            score: recovery.lost_guess_score,
        })
    }

    /// Scan `i`'s surfaces as a field in its sensor frame (`None` when it has none).
    fn field(&self, i: usize) -> Option<LikelihoodGrid> {
        let p = self.params;
        let scan = PreparedScan::try_new(
            &self.log.scans[i].scan,
            &p.sensor_noise,
            &p.surface,
            p.min_points,
        )
        .ok()?;
        let polylines = Verifier::polylines(&scan, &Pose2::identity());
        LikelihoodGrid::from_polylines(&polylines, self.resolution, self.kernel_width, 1.0, 1)
    }

    /// Scan `i`, where the odometry since keyframe `anchor` (`delta`, robot frame) puts it,
    /// explains less than the score of the keyframe's field.
    fn is_lost(&self, field: &LikelihoodGrid, anchor: usize, i: usize, delta: &Pose2) -> bool {
        let l = self.log.scans[anchor].laser_offset;
        let guess = l.inverse().compose(delta).compose(&l);
        let scan = &self.log.scans[i].scan;
        let points = search_points(
            scan.valid_points().into_iter().map(|(_, p)| p),
            self.resolution,
            self.max_range,
        );
        mean_field_at(field, &points, &guess) < self.score
    }
}
