//! The account of a `slam` run: counts, χ² per class of edges, seconds per stage.

use super::lines::LineMapper;
use super::loops::{LoopCounts, LoopDetector};
use super::Pruned;
use crate::io::LaserLog;
use crate::keyframes::{EdgeSource, KeyframeGraph};
use crate::scan_odometry::ScanOdometry;
use flatsam_solvers::SolveReport;

/// Seconds per stage.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct StageSeconds {
    /// Front end: keyframes, preparing scans, sequential matching.
    pub front_end: f64,
    /// Interest points and words of the keyframes' scans.
    pub describe: f64,
    /// Window updates.
    pub window: f64,
    /// Loop-closure queries: candidates and verification.
    pub loop_closure: f64,
    /// Waiting for background global solves.
    pub global_wait: f64,
    /// The final solve.
    pub final_solve: f64,
    /// The occupancy grid.
    pub map: f64,
    /// Extracting line segments and mapping them (0 without line landmarks).
    pub lines: f64,
    /// Placing every scan by a match against its keyframe.
    pub trajectory: f64,
    /// Refining the readings and poses (0 without it).
    pub refine: f64,
    /// All of it.
    pub total: f64,
}

/// χ² of a class of edges after the final solve.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Chi2Stats {
    /// Edges in the class.
    pub edges: usize,
    /// Mean `rᵀ Σ⁻¹ r` (its dimension, 3, for consistent covariances before the solve; less
    /// after it, by each edge's share of the fitted parameters).
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Edges above χ²₃(0.999) = 16.27.
    pub above_999: usize,
}

impl Chi2Stats {
    fn of(mut v: Vec<f64>) -> Self {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        Chi2Stats {
            edges: n,
            mean: if n > 0 {
                v.iter().sum::<f64>() / n as f64
            } else {
                0.0
            },
            median: v.get(n / 2).copied().unwrap_or(0.0),
            above_999: v.iter().filter(|&&x| x > 16.27).count(),
        }
    }
}

/// The account of a run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SlamReport {
    /// Scans in the log.
    pub scans: usize,
    /// Seconds of data.
    pub duration_seconds: f64,
    /// Keyframes.
    pub keyframes: usize,
    /// Sequential matches used, and dropped.
    pub matches_used: usize,
    /// Sequential matches that failed or disagreed with the odometry.
    pub matches_dropped: usize,
    /// Consecutive matches kept against the odometry, the scans' evidence saying it slipped
    /// ([`crate::scan_odometry::Link::slip`]).
    pub odometry_slips: usize,
    /// Consecutive matches found by the wide search of a step the odometry lost
    /// ([`crate::scan_odometry::Link::recovered`]).
    pub lost_steps_recovered: usize,
    /// The odometry covariance's scales, estimated from the log.
    pub odometry_calibration: crate::scan_odometry::OdometryCalibration,
    /// The offset (seconds) at which the odometry stream was read against the scans' stamps
    /// ([`crate::scan_odometry::ScanOdometry::odometry_time_offset`]).
    pub odometry_time_offset: f64,
    /// Loop closures by source and what became of them.
    pub loops: LoopCounts,
    /// Closures in the final graph.
    pub closures: usize,
    /// Edges the final solve dropped.
    pub pruned: Pruned,
    /// Global solves during the run.
    pub global_solves: usize,
    /// The final solve.
    pub final_error: f64,
    /// Its iterations.
    pub final_iterations: usize,
    /// χ² per odometry edge after the final solve.
    pub chi2_odometry: Chi2Stats,
    /// χ² per scan-match edge after the final solve.
    pub chi2_scan_match: Chi2Stats,
    /// χ² per loop-closure edge after the final solve.
    pub chi2_loop_closure: Chi2Stats,
    /// Line landmarks (absent without them).
    pub lines: Option<super::lines::LineReport>,
    /// The revisit matches after the final solve.
    pub revisit_matches: super::RevisitCounts,
    /// The refinement of readings and poses (absent without it).
    pub refine: Option<crate::refine::RefinementReport>,
    /// The window's multi-scan odometry (absent without it).
    pub multi_scan: Option<super::multiscan::MultiScanReport>,
    /// Time per stage.
    pub seconds: StageSeconds,
    /// Seconds of data per second of processing (absent for logs without time).
    pub real_time_factor: Option<f64>,
}

/// What the account is made from.
pub(super) struct Parts<'a> {
    pub log: &'a LaserLog,
    pub front: &'a ScanOdometry,
    pub detector: &'a LoopDetector,
    pub graph: &'a KeyframeGraph,
    pub lines: Option<&'a LineMapper>,
    pub pruned: Pruned,
    pub global_solves: usize,
    pub final_solve: &'a SolveReport,
    pub refine: Option<crate::refine::RefinementReport>,
    pub multi_scan: Option<super::multiscan::MultiScanReport>,
    pub revisits: super::RevisitCounts,
    pub seconds: StageSeconds,
}

impl SlamReport {
    pub(super) fn of(p: Parts<'_>) -> Self {
        let (front, graph, seconds) = (p.front, p.graph, p.seconds);
        let chi2 = graph.edge_chi2();
        let of =
            |s: EdgeSource| Chi2Stats::of(chi2.iter().filter(|c| c.0 == s).map(|c| c.1).collect());
        let duration = p.log.duration();
        SlamReport {
            scans: p.log.scans.len(),
            duration_seconds: duration,
            keyframes: front.keyframes.len(),
            matches_used: front.used_matches() + front.extra.len(),
            matches_dropped: front.failed_matches()
                + front.rejected_matches()
                + front.extra_dropped,
            odometry_slips: front.slips(),
            lost_steps_recovered: front.recoveries(),
            odometry_calibration: front.odometry_calibration,
            odometry_time_offset: front.odometry_time_offset,
            loops: p.detector.counts.clone(),
            closures: graph
                .edges
                .iter()
                .filter(|e| e.source == EdgeSource::LoopClosure)
                .count(),
            pruned: p.pruned,
            global_solves: p.global_solves,
            final_error: p.final_solve.final_error,
            final_iterations: p.final_solve.iterations,
            chi2_odometry: of(EdgeSource::Odometry),
            chi2_scan_match: of(EdgeSource::ScanMatch),
            chi2_loop_closure: of(EdgeSource::LoopClosure),
            lines: p.lines.map(|m| m.report(graph)),
            refine: p.refine,
            multi_scan: p.multi_scan,
            revisit_matches: p.revisits,
            real_time_factor: (!p.log.synthetic_stamps && seconds.total > 0.0)
                .then(|| duration / seconds.total),
            seconds,
        }
    }
}
