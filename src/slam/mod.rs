//! `slam`: from a raw laser log to one consistent map, in one pass.
//!
//! 1. **Front end** ([`crate::scan_odometry`]): the odometry at each scan, preintegrated between
//!    keyframes; each keyframe's scan matched against the previous keyframe's (behind a global
//!    search, [`crate::scan_odometry::match_with_search`]) and a few before it. Every result for keyframe `k` depends on the log up to `k` only, so these run ahead of
//!    the back end, in parallel, and the back end sees what an online run would.
//! 2. **Back end**, keyframe by keyframe:
//!    - the keyframe's pose and its odometry and scan-match factors enter the fixed-lag
//!      [`Window`](flatsam_solvers::Window) (a scan match under a robust kernel), which updates;
//!    - a loop-closure query ([`loops`]): candidates from geometry (the covariance projected
//!      through the graph so far, [`flatsam_solvers::projection`]) and from appearance (when a
//!      vocabulary is given), verified in parallel, judged for mutual consistency along the
//!      sequential chain ([`chain`]); the accepted closures enter the window — to poses that
//!      left it, through the global graph — as robust factors;
//!    - every `global_every` keyframes with closures pending, the global graph is solved on a
//!      background thread and its solution applied `global_delay` keyframes later (waiting for
//!      it if need be: when a solution lands depends on the keyframes, never on timing, so the
//!      same log gives the same map bit for bit).
//! 3. **Final solve**: every factor, from the window's estimate, by Levenberg-Marquardt; the
//!    scan-match and closure edges it rejects (weight under its kernel below
//!    [`SlamParams::prune_weight`]) leave the graph, which is solved again ([`Pruned`]). Then the
//!    revisit matches ([`SlamParams::revisit_matches`]): each keyframe matched, from that
//!    estimate, with the keyframes of other passes whose scans overlap its own most where no
//!    edge joins them yet (the places seen again that the closures missed), and one more solve.
//! 4. **Outputs** ([`Slam`]): the keyframe graph with its stamps, the closures, an occupancy grid
//!    ([`crate::map`]) and a report ([`SlamReport`]).

mod backend;
pub mod chain;
mod doubt;
pub mod lines;
pub mod loops;
pub mod multiscan;
mod prune;
mod records;
mod report;
mod revisits;

use crate::io::LaserLog;
use crate::keyframes::{KeyframeGraph, PoseEdge};
use crate::keys::pose_key;
use crate::map::{MapParams, OccupancyGrid};
use crate::robust::Robustness;
use crate::scan_odometry::{
    scan_odometry_with, CountedMatcher, ScanOdometry, ScanOdometryError, ScanOdometryParams,
};
use backend::Backend;
use flatsam_factors::loop_closure::{LoopClosureError, Vocabulary};
use flatsam_factors::{Dcs, FactorError, LaserScan, Pose2, RobustKernel};
use flatsam_solvers::{SolveReport, SolverError, WindowError};
use loops::{LoopDetector, LoopParams};
pub use prune::Pruned;
use report::Parts;
pub use report::{Chi2Stats, SlamReport, StageSeconds};
pub use revisits::RevisitCounts;
use std::sync::Arc;
use std::time::Instant;

/// The vocabulary flatsam ships, as text (trained on logs other than the bundled ones; see
/// `data/vocabulary/README.md`).
pub const BUILTIN_VOCABULARY: &str = include_str!("../../data/vocabulary/flatsam-laser-v1.voc");

/// The vocabulary flatsam ships, parsed on first use (a fixed text the tests parse, so this
/// cannot fail at run time).
pub fn builtin_vocabulary() -> Arc<Vocabulary> {
    static PARSED: std::sync::OnceLock<Arc<Vocabulary>> = std::sync::OnceLock::new();
    PARSED
        .get_or_init(|| {
            Arc::new(
                Vocabulary::from_text(BUILTIN_VOCABULARY, "built-in vocabulary")
                    .expect("the shipped vocabulary parses"),
            )
        })
        .clone()
}

/// Parameters of [`run`]: one default for every log.
#[derive(Clone, Debug)]
pub struct SlamParams {
    /// The front end (keyframes, odometry, sequential matching).
    pub front: ScanOdometryParams,
    /// Loop closure.
    pub loops: LoopParams,
    /// The window's lag, in keyframes.
    pub window: usize,
    /// Iterations per window update.
    pub window_iterations: usize,
    /// Solve the global graph every this many keyframes when closures are pending ...
    pub global_every: usize,
    /// ... on a background thread, its solution applied this many keyframes later.
    pub global_delay: usize,
    /// The kernel on scan-match factors: `Φ` of dynamic covariance scaling (0: none).
    pub scan_match_kernel: f64,
    /// The kernel on loop-closure factors in the final solve (0: none). Online, an accepted
    /// closure enters plain: a redescending kernel would ignore a true closure whose residual is
    /// large only because the drift it corrects is (the estimate is far from the closure's basin);
    /// the final solve starts from the online estimate, where the closures the rest of the graph
    /// agrees with have small residuals and a wrong one stands out.
    pub closure_kernel: f64,
    /// Iterations of the final solve.
    pub final_iterations: usize,
    /// After the final solve, a scan-match or closure edge its kernel weighs below this is
    /// dropped from the graph, and the graph solved again (0: every edge stays; see
    /// [`Pruned`]).
    pub prune_weight: f64,
    /// The occupancy grid.
    pub map: MapParams,
    /// Before the final solve, judge the doubted edges by this method over the whole graph and
    /// drop the scan-match and closure edges it finds wrong (None: the final solve's kernels
    /// and `prune_weight` alone decide).
    pub robust: Option<Robustness>,
    /// Line landmarks beside the pose edges (None: none; see [`lines`]). Their observations
    /// enter under the scan-match kernel. On by default: on the ACES, Intel and MIT-CSAIL logs
    /// they lower the revisit error against the corrected logs (0.067 → 0.058, 0.047 → 0.044,
    /// 0.082 → 0.047 m) and the long-span errors, at the cost of a tenth of a second.
    pub lines: Option<lines::LineParams>,
    /// After the final solve, match each keyframe against the keyframes of other passes whose
    /// scans overlap its own most at that estimate, where no edge joins them, and solve again
    /// (None: not; see the `revisits` module).
    pub revisit_matches: Option<crate::refine::Overlap>,
    /// After the final solve, refine the keyframes' readings and poses jointly (None: not; see
    /// [`crate::refine`]).
    pub refine: Option<crate::refine::RefineParams>,
    /// Multi-scan odometry in the window: each new keyframe's scan aligned jointly with those
    /// before it, its readings refined online (None: pairwise matches; see [`multiscan`]).
    pub multi_scan: Option<multiscan::MultiScanParams>,
}

impl Default for SlamParams {
    fn default() -> Self {
        SlamParams {
            front: ScanOdometryParams {
                extra_neighbors: 3,
                max_extra_disagreement: 16.27,
                max_chain_disagreement: 16.27,
                calibrate_odometry: true,
                search: Some(Default::default()),
                ..ScanOdometryParams::default()
            },
            loops: LoopParams::default(),
            window: 30,
            window_iterations: 3,
            global_every: 20,
            global_delay: 5,
            scan_match_kernel: 11.34,
            closure_kernel: 11.34,
            final_iterations: 50,
            prune_weight: 0.05,
            map: MapParams::default(),
            robust: None,
            lines: Some(lines::LineParams::default()),
            revisit_matches: Some(crate::refine::Overlap {
                min_gap: 5,
                per_keyframe: 4,
                min_overlap: 0.3,
                radius: 0.15,
            }),
            refine: None,
            multi_scan: None,
        }
    }
}

/// What can stop `slam`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SlamError {
    /// The front end.
    #[error(transparent)]
    ScanOdometry(#[from] ScanOdometryError),
    /// Loop-closure parameters or vocabulary.
    #[error(transparent)]
    LoopClosure(#[from] LoopClosureError),
    /// The window.
    #[error(transparent)]
    Window(#[from] WindowError),
    /// A solve.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// A factor.
    #[error(transparent)]
    Factor(#[from] FactorError),
    /// The background solve's thread panicked.
    #[error("the global solve's thread panicked")]
    GlobalThread,
    /// The keyframe graph could not be judged by the robust method; the payload says why.
    #[error("judging the closures: {0}")]
    Robust(String),
    /// Line-landmark parameters.
    #[error(transparent)]
    Lines(#[from] flatsam_factors::lines::LinesError),
    /// Refining the readings.
    #[error(transparent)]
    Refine(#[from] crate::refine::RefineError),
    /// The readings of the window's multi-scan odometry.
    #[error(transparent)]
    Readings(#[from] flatsam_factors::readings::ReadingsError),
    /// A parameter out of range; the payload says which.
    #[error("invalid slam parameter: {0}")]
    Invalid(String),
}

/// The result of a run.
pub struct Slam {
    /// Keyframes with their final poses, stamps and every edge.
    pub graph: KeyframeGraph,
    /// The front end's result (keyframes' scans and sequential matches).
    pub front: ScanOdometry,
    /// Every verified closure, and whether it entered the graph.
    pub closures: Vec<loops::ClosureRecord>,
    /// Every candidate the verification refused, and why.
    pub rejections: Vec<loops::RejectionRecord>,
    /// A pose for every scan from the first keyframe on, by a match against its keyframe (see
    /// [`ScanOdometry::dense_trajectory`]).
    pub trajectory: Vec<(f64, Pose2)>,
    /// The map.
    pub map: OccupancyGrid,
    /// The final solve.
    pub final_solve: SolveReport,
    /// The keyframes' scans with their refined ranges (with refinement on).
    pub refined_scans: Option<Vec<flatsam_factors::LaserScan>>,
    /// The online estimate: each keyframe's stamp and its pose in the window when it was the
    /// newest keyframe (after its update and its loop closures), before any later correction.
    pub online: Vec<(f64, Pose2)>,
    /// The account.
    pub report: SlamReport,
}

/// What the pipeline tells the caller as it goes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Progress {
    /// The front end has made this many scan matches (told from its threads, in no order).
    Matched(usize),
    /// The front end is done: this many keyframes.
    FrontEnd(usize),
    /// Keyframe `done` of `total` went through the back end.
    Keyframe {
        /// Keyframes done.
        done: usize,
        /// Keyframes in all.
        total: usize,
        /// Closures accepted so far.
        closures: usize,
    },
    /// The final solve and the map are being made.
    Finishing,
}

fn kernel(phi: f64) -> Option<Arc<dyn RobustKernel>> {
    (phi > 0.0).then(|| Arc::new(Dcs(phi)) as Arc<dyn RobustKernel>)
}

/// Run the pipeline on `log`; `vocabulary` enables candidates from appearance.
pub fn run(
    log: &LaserLog,
    params: &SlamParams,
    vocabulary: Option<Arc<Vocabulary>>,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Slam, SlamError> {
    let t_start = Instant::now();
    let mut seconds = StageSeconds::default();
    let matcher = params.front.matcher.build();
    let on_match = |n| progress(Progress::Matched(n));
    let counted = CountedMatcher::new(matcher.as_ref(), &on_match);
    let front = scan_odometry_with(log, &params.front, &counted, params.front.matcher.name())?;
    seconds.front_end = t_start.elapsed().as_secs_f64();
    let n = front.keyframes.len();
    progress(Progress::FrontEnd(n));
    let (mut detector, mut line_mapper) = prepare(log, params, &front, vocabulary, &mut seconds)?;

    let mut back = Backend::new(log, params, &front)?;
    back.run(
        &front,
        params,
        &mut detector,
        &mut line_mapper,
        &mut seconds,
        progress,
    )?;
    let Backend {
        w,
        mut graph,
        scan_kernel,
        global_solves,
        multi,
        online,
        ..
    } = back;
    progress(Progress::Finishing);

    // the final solve over every factor, from the online estimate
    let t = Instant::now();
    graph.set_values(&w.estimate());
    let revisits = |g: &KeyframeGraph, v: &flatsam_factors::Values| match &params.revisit_matches {
        Some(o) => revisits::revisit_matches(log, &front, g, v, o, matcher.as_ref(), &params.front),
        None => (Vec::new(), RevisitCounts::default()),
    };
    let (values, final_solve, pruned, revisit_counts) = final_solve(
        &mut graph,
        &line_mapper,
        &mut detector,
        scan_kernel,
        params,
        revisits,
    )?;
    seconds.final_solve = t.elapsed().as_secs_f64();

    let (values, refined_scans, refine_report) =
        refine_step(log, &front, &mut graph, values, params, &mut seconds)?;
    let t = Instant::now();
    let map = draw_map(log, &front, &values, refined_scans.as_deref(), &params.map);
    seconds.map = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let trajectory = scan_trajectory(log, &front, &graph, params, matcher.as_ref());
    seconds.trajectory = t.elapsed().as_secs_f64();
    seconds.total = t_start.elapsed().as_secs_f64();

    let report = SlamReport::of(Parts {
        log,
        front: &front,
        detector: &detector,
        graph: &graph,
        lines: line_mapper.as_ref(),
        pruned,
        global_solves,
        final_solve: &final_solve,
        refine: refine_report,
        multi_scan: multi.map(|m| m.report),
        revisits: revisit_counts,
        seconds,
    });
    let closures = std::mem::take(&mut detector.closures);
    let rejections = std::mem::take(&mut detector.rejections);
    Ok(Slam {
        graph,
        front,
        closures,
        rejections,
        trajectory,
        map,
        final_solve,
        refined_scans,
        online,
        report,
    })
}

/// Every scan's pose: the keyframes' from `graph` (the front end's where it has none), the scans
/// between them matched to their keyframe.
fn scan_trajectory(
    log: &LaserLog,
    front: &ScanOdometry,
    graph: &KeyframeGraph,
    params: &SlamParams,
    matcher: &dyn flatsam_factors::scan_match::ScanMatcher,
) -> Vec<(f64, Pose2)> {
    front.dense_trajectory(log, &params.front, matcher, |k| {
        graph
            .values()
            .get::<Pose2>(pose_key(k as u64))
            .copied()
            .unwrap_or(front.keyframes[k].pose)
    })
}

/// What [`refine_step`] gives: the values, the refined scans and the refinement's account.
type RefineStep = (
    flatsam_factors::Values,
    Option<Vec<LaserScan>>,
    Option<crate::refine::RefinementReport>,
);

/// The refined readings' stage when it is asked for: the refined keyframe poses, the keyframes'
/// refined scans and the account; else the final solve's values alone.
fn refine_step(
    log: &LaserLog,
    front: &ScanOdometry,
    graph: &mut KeyframeGraph,
    values: flatsam_factors::Values,
    params: &SlamParams,
    seconds: &mut StageSeconds,
) -> Result<RefineStep, SlamError> {
    let Some(p) = &params.refine else {
        return Ok((values, None, None));
    };
    let t = Instant::now();
    let r = crate::refine::refine_slam(log, front, graph, values, &params.map, p)?;
    seconds.refine = t.elapsed().as_secs_f64();
    Ok((r.0, Some(r.1), Some(r.2)))
}

/// The loop detector with every keyframe described, and the line mapper.
fn prepare(
    log: &LaserLog,
    params: &SlamParams,
    front: &ScanOdometry,
    vocabulary: Option<Arc<Vocabulary>>,
    seconds: &mut StageSeconds,
) -> Result<(LoopDetector, Option<lines::LineMapper>), SlamError> {
    let offset = log.scans[front.keyframes[0].scan].laser_offset;
    let t = Instant::now();
    let mut detector = LoopDetector::try_new(
        params.loops.clone(),
        params.front.matcher.build(),
        front
            .prepared
            .iter()
            .map(|p| p.as_ref().ok().cloned())
            .collect(),
        offset,
        vocabulary,
    )?;
    let scans: Vec<&flatsam_factors::LaserScan> = front
        .keyframes
        .iter()
        .map(|k| &log.scans[k.scan].scan)
        .collect();
    detector.describe(&scans);
    seconds.describe = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let line_mapper = match &params.lines {
        Some(p) => Some(lines::LineMapper::try_new(p, log, front)?),
        None => None,
    };
    seconds.lines = t.elapsed().as_secs_f64();

    Ok((detector, line_mapper))
}

/// The final solve over the whole graph: the doubted edges judged first when asked
/// ([`SlamParams::robust`]), then solved under the kernels and pruned; with the `revisits` matches
/// at that solution, once more; the closures marked.
fn final_solve(
    graph: &mut KeyframeGraph,
    line_mapper: &Option<lines::LineMapper>,
    detector: &mut LoopDetector,
    scan_kernel: Option<Arc<dyn RobustKernel>>,
    params: &SlamParams,
    revisits: impl FnOnce(&KeyframeGraph, &flatsam_factors::Values) -> (Vec<PoseEdge>, RevisitCounts),
) -> Result<(flatsam_factors::Values, SolveReport, Pruned, RevisitCounts), SlamError> {
    if let Some(m) = line_mapper {
        m.apply_merges(graph);
    }
    let kernels = prune::Kernels {
        scan_match: scan_kernel.clone(),
        loop_closure: kernel(params.closure_kernel),
        line: scan_kernel,
    };
    let judged = match &params.robust {
        Some(r) => prune::drop_outliers(graph, r, params.final_iterations)?,
        None => Pruned::default(),
    };
    let (mut values, mut report, mut pruned) = prune::solve_and_prune(
        graph,
        &kernels,
        params.final_iterations,
        params.prune_weight,
    )?;
    pruned.add(judged);
    let (edges, counts) = revisits(graph, &values);
    if !edges.is_empty() {
        graph.edges.extend(edges);
        let again;
        (values, report, again) = prune::solve_and_prune(
            graph,
            &kernels,
            params.final_iterations,
            params.prune_weight,
        )?;
        pruned.add(again);
    }
    for c in &mut detector.closures {
        let pair = (c.closure.reference, c.closure.current);
        c.pruned = c.added && pruned.closures.contains(&pair);
    }
    Ok((values, report, pruned, counts))
}

/// The occupancy grid of the keyframes at `values`, from their refined scans when there are.
fn draw_map(
    log: &LaserLog,
    front: &ScanOdometry,
    values: &flatsam_factors::Values,
    refined_scans: Option<&[flatsam_factors::LaserScan]>,
    map: &MapParams,
) -> OccupancyGrid {
    let scan_of = |k: usize| match refined_scans {
        Some(r) => &r[k],
        None => &log.scans[front.keyframes[k].scan].scan,
    };
    OccupancyGrid::build(
        front.keyframes.iter().enumerate().map(|(k, kf)| {
            let x = values
                .get::<Pose2>(pose_key(k as u64))
                .copied()
                .unwrap_or(kf.pose);
            (x.compose(&log.scans[kf.scan].laser_offset), scan_of(k))
        }),
        map,
    )
}
