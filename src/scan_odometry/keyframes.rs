//! Which scans become keyframes: the dense ones, each when the odometry since the last is due
//! (or its stamp is forced), or, with the lost-step search on, when the odometry has lost the
//! scan: where the odometry puts it, the last keyframe's scan explains less than
//! [`super::RecoveryParams::lost_guess_score`] of it, and somewhere in the lost step's wide window
//! it explains at least the closures' `min_score`.
//!
//! This is for the odometry that misses a motion. A robot that turns in place while its wheel
//! readings stand still (or stop coming) leaves the odometry's increment at zero. No threshold on
//! it is due, so the next keyframe falls after the missed turn *and* whatever motion follows it.
//! On the log rebuilt from Seattle's corrected log, an 80° turn with no odometry was followed a
//! scan later by half a metre of travel that the odometry did read. The next keyframe's scan was
//! turned 101° where the odometry said 21°, and explained too little of the reference for the
//! lost step's wide search to accept (0.34 of it against 0.45). Made a keyframe of its own, the
//! scan just after the turn still explains half of it at the right pose (0.49), and the wide
//! search recovers the step.
//!
//! Both conditions are needed. Inside a step the odometry sees, a scan at its guess explains most
//! of the keyframe's scan (the field's kernel is the matcher's scale). But a scan can also
//! explain little of it anywhere: a sparse scan down a long corridor, or one that looks where the
//! keyframe did not. Such a scan makes a poor keyframe. With the first condition alone, the raw
//! MIT-CSAIL log got 25 more keyframes (675 → 700). Its map was right at the default surface error
//! and wrong at 2% above or below it (revisits 2.4 m). The wide search keeps 24 of the 25, and the
//! map holds at all three (0.046–0.047 m). The wide search runs only on scans that fail the first
//! condition, and builds the keyframe's branch-and-bound stack on the first of them.

use super::{FrontSearchParams, RecoveryParams};
use super::{ScanOdometryError, ScanOdometryParams};
use crate::io::LaserLog;
use flatsam_factors::loop_closure::search::{
    branch_and_bound, mean_field_at, search_points, Window,
};
use flatsam_factors::loop_closure::{LikelihoodGrid, Verifier};
use flatsam_factors::odometry::{OdometryIncrement, OdometryPreintegrator, PoseOdometryModel};
use flatsam_factors::scan_match::PreparedScan;
use flatsam_factors::{Point2, Pose2};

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
        let mut lost_here = || match (&lost, &mut field) {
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

/// The scan-content trigger (module notes): the last keyframe's scan as a likelihood field, the
/// fit below which a scan at the odometry's guess is lost, and the wide search that tells a lost
/// guess from a scan that explains little anywhere.
struct LostStep<'a> {
    log: &'a LaserLog,
    params: &'a ScanOdometryParams,
    search: &'a FrontSearchParams,
    recovery: &'a RecoveryParams,
}

/// The last keyframe's scan: its field at the finest level, and the branch-and-bound stack built
/// when a scan first needs the wide search.
struct KeyframeField {
    polylines: Vec<Vec<Point2>>,
    fine: LikelihoodGrid,
    deep: Option<Option<LikelihoodGrid>>,
}

impl<'a> LostStep<'a> {
    /// `None` when the lost-step search is off.
    fn new(log: &'a LaserLog, params: &'a ScanOdometryParams) -> Option<Self> {
        let search = params.search.as_ref()?;
        let recovery = search.recovery.as_ref()?;
        Some(LostStep {
            log,
            params,
            search,
            recovery,
        })
    }

    /// Scan `i`'s surfaces as a field in its sensor frame (`None` when it has none).
    fn field(&self, i: usize) -> Option<KeyframeField> {
        let p = self.params;
        let scan = PreparedScan::try_new(
            &self.log.scans[i].scan,
            &p.sensor_noise,
            &p.surface,
            p.min_points,
        )
        .ok()?;
        let polylines = Verifier::polylines(&scan, &Pose2::identity());
        let s = self.search;
        let fine =
            LikelihoodGrid::from_polylines(&polylines, s.resolution, s.kernel_width, 1.0, 1)?;
        Some(KeyframeField {
            polylines,
            fine,
            deep: None,
        })
    }

    /// Scan `i`, where the odometry since keyframe `anchor` (`delta`, robot frame) puts it,
    /// explains less than `lost_guess_score` of the keyframe's field, and the wide search of a
    /// lost step finds a pose where it explains at least the closures' `min_score`.
    fn is_lost(&self, field: &mut KeyframeField, anchor: usize, i: usize, delta: &Pose2) -> bool {
        let (s, r) = (self.search, self.recovery);
        let l = self.log.scans[anchor].laser_offset;
        let guess = l.inverse().compose(delta).compose(&l);
        let scan = &self.log.scans[i].scan;
        let points = search_points(
            scan.valid_points().into_iter().map(|(_, p)| p),
            s.resolution,
            s.max_range,
        );
        if mean_field_at(&field.fine, &points, &guess) >= r.lost_guess_score {
            return false;
        }
        let deep = field.deep.get_or_insert_with(|| {
            let margin = r.window.0;
            LikelihoodGrid::from_polylines(
                &field.polylines,
                s.resolution,
                s.kernel_width,
                margin,
                s.depth.max(1),
            )
        });
        let window = Window {
            center: guess,
            linear: r.window.0,
            angular: r.window.1,
        };
        deep.as_ref().is_some_and(|g| {
            branch_and_bound(g, &points, &window, r.tests.min_score, None).is_some()
        })
    }
}
