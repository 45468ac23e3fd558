//! Online replay of a graph file through the fixed-lag [`Window`] and its global pose graph.
//!
//! The poses arrive in id order. Each new pose comes with every edge whose two ends then exist
//! (its odometry, loop closures to earlier poses, observations of points; a point enters at its
//! first observation). The new pose starts at the current estimate of the pose an arriving edge
//! connects it to (the previous one when it can), composed with that edge's measurement; a pose
//! without such an edge keeps its offset in the file from the previous pose.
//!
//! One *update* (what the latency counts) is: add the pose and its edges, [`Window::update`], read
//! the pose's estimate. Every `global_every` poses, when some loop closure went to the global graph
//! since its last solve, the global graph is re-solved and fed back ([`Window::solve_global`]),
//! outside the timed update; once more at the end. With [`OnlineOptions::global_thread`] the solve
//! runs on another thread ([`Window::global_job`]) while the updates go on, and its solution is
//! applied ([`Window::apply_global`]) between the updates once it is ready. The final error is over every edge of the file
//! (GTSAM's `½ Σ ‖whitened residual‖²`), on [`Window::estimate`].

use crate::io::GraphFile;
use crate::keys::pose_key;
use crate::problem::Problem;
use flatsam_factors::{Chart, Factor, FactorError, Pose2, Values};
use flatsam_solvers::{
    Lag, PriorStats, SolverError, Timings, Window, WindowError, WindowOptimizer, WindowParams,
};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

mod steps;
use steps::{add_edge, arrivals, edge_factor, fill_report, initial_guess, Globals};

/// Options of [`replay`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct OnlineOptions {
    /// The lag, in poses.
    pub window: usize,
    /// Re-solve the global graph at most every this many poses (when a loop closure is pending).
    pub global_every: usize,
    /// Solve the global graph on a background thread while the updates go on, and apply each
    /// solution at the first update after it is ready (instead of solving between two updates).
    pub global_thread: bool,
    /// Iterations per update.
    pub iterations: usize,
    /// The optimizer each update runs.
    pub optimizer: WindowOptimizer,
    /// Also give late factors to the window, anchored at the global estimate
    /// ([`WindowParams::anchor_late_factors`]).
    pub anchor_late_factors: bool,
    /// The chart of the between residuals.
    pub chart: Chart,
}

impl Default for OnlineOptions {
    fn default() -> Self {
        OnlineOptions {
            window: 100,
            global_every: 100,
            global_thread: false,
            iterations: 3,
            optimizer: WindowOptimizer::default(),
            anchor_late_factors: true,
            chart: Chart::Log,
        }
    }
}

/// Mean and order statistics of durations, in seconds.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Latency {
    /// Number of durations.
    pub count: usize,
    /// Mean.
    pub mean: f64,
    /// Median (nearest rank).
    pub p50: f64,
    /// 99th percentile (nearest rank).
    pub p99: f64,
    /// Largest.
    pub max: f64,
    /// Sum.
    pub total: f64,
}

impl Latency {
    /// The statistics of `d`; all zero when it is empty.
    pub fn from_durations(d: &[Duration]) -> Self {
        let mut s: Vec<f64> = d.iter().map(|x| x.as_secs_f64()).collect();
        if s.is_empty() {
            return Latency::default();
        }
        s.sort_by(f64::total_cmp);
        // nearest rank
        let rank = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        let total: f64 = s.iter().sum();
        Latency {
            count: s.len(),
            mean: total / s.len() as f64,
            p50: rank(0.5),
            p99: rank(0.99),
            max: s[s.len() - 1],
            total,
        }
    }
}

/// The account of a replay. (Serialized with the durations in seconds, the latencies as
/// `latency_seconds`, `latency_cpu_seconds`, the global solves as `global_solve_seconds` and
/// `global_apply_seconds`, the stage totals as `stage_seconds`; the per-update samples are left
/// out.)
#[derive(Clone, Debug, Default, serde::Serialize)]
#[non_exhaustive]
pub struct OnlineReport {
    /// Poses replayed.
    pub poses: usize,
    /// Edges in the file.
    pub edges: usize,
    /// The lag, in poses.
    pub window: usize,
    /// Per-update latency (add, update, read the new pose).
    #[serde(rename = "latency_seconds")]
    pub latency: Latency,
    /// The same updates in CPU time of the updating thread: what the work costs, without the time
    /// the thread waited for a core (on a shared or virtual machine, wall-clock maxima are often
    /// the host's, not the algorithm's).
    #[serde(rename = "latency_cpu_seconds")]
    pub latency_cpu: Latency,
    /// Position (0-based, in replay order) of the slowest update by wall-clock time.
    pub slowest_update: usize,
    /// Pose-pose edges between poses that are not consecutive, by where they went.
    pub loop_closures_window: usize,
    /// Loop closures that went to the global graph (an end had left the window).
    pub loop_closures_global: usize,
    /// Point observations that went to the global graph (their point had left the window).
    pub late_point_edges: usize,
    /// Global solves and their times (outside the updates).
    #[serde(rename = "global_solve_seconds")]
    pub global: Latency,
    /// The global solves ran on a background thread.
    pub global_thread: bool,
    /// With a background thread: the time the updating thread spent applying each solution
    /// (between updates).
    #[serde(rename = "global_apply_seconds")]
    pub global_apply: Latency,
    /// Error over every edge of the file at the final estimate (`½ Σ ‖whitened residual‖²`).
    pub final_error: f64,
    /// The largest marginal prior of the replay.
    pub max_prior: PriorStats,
    /// Updates after which the prior was dense.
    pub dense_updates: usize,
    /// Variables marginalised.
    pub marginalized: usize,
    /// Wall time of the whole replay (s).
    pub total_seconds: f64,
    /// Updates that ran the optimizer (the others found the estimate still optimal).
    pub optimized_updates: usize,
    /// Optimizer iterations, summed over the updates.
    pub iterations: usize,
    /// Optimized updates that reused the previous one's ordering and symbolic factorisation.
    pub reused_analyses: usize,
    /// The optimizer's stages, summed over the updates.
    #[serde(rename = "stage_seconds")]
    pub timings: Timings,
    /// Time spent marginalising, summed over the updates.
    pub marginalize_seconds: f64,
    /// Every update, in replay order.
    #[serde(skip)]
    pub updates: Vec<UpdateSample>,
}

/// One timed update of a replay.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateSample {
    /// The file's id of the pose the update added.
    pub pose: u64,
    /// Wall-clock time of the update.
    pub wall: Duration,
    /// The updating thread's CPU time.
    pub cpu: Duration,
    /// Optimizer iterations (0: the estimate was still optimal).
    pub iterations: usize,
}

/// What a replay ends with.
pub struct OnlineRun {
    /// The window after the last update and the final global solve.
    pub window: Window,
    /// The whole trajectory (and points), one value per vertex of the file.
    pub estimate: Values,
    /// The account of the replay.
    pub report: OnlineReport,
}

/// Errors of a replay.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OnlineError {
    /// An edge whose factor cannot be built.
    #[error("{file}:{line}: {source}")]
    Edge {
        /// The file's name.
        file: String,
        /// The edge's line.
        line: usize,
        /// Why the factor cannot be built.
        #[source]
        source: FactorError,
    },
    /// The window failed.
    #[error(transparent)]
    Window(#[from] WindowError),
    /// A global solve failed.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// A factor or a value failed.
    #[error(transparent)]
    Factor(#[from] FactorError),
    /// A lag of zero poses.
    #[error("--window must be at least 1")]
    EmptyWindow,
    /// The background thread of a global solve panicked.
    #[error("the global solve's thread panicked")]
    GlobalThread,
}

/// Replay `doc` (with `problem` built from it: initial values, gauge, the batch graph for the
/// final error) through a window.
pub fn replay(
    doc: &GraphFile,
    problem: &Problem,
    opts: &OnlineOptions,
) -> Result<OnlineRun, OnlineError> {
    replay_with(doc, problem, opts, &mut |_| {})
}

/// One pose of a replay done: what [`replay_with`] tells its caller after each update.
pub struct ReplayStep<'a> {
    /// Poses added so far.
    pub done: usize,
    /// Poses in all.
    pub total: usize,
    /// The id of the pose just added.
    pub pose: u64,
    /// The window after the update (its poses, landmarks and estimates).
    pub window: &'a Window,
}

/// [`replay`], telling `step` after each pose's update.
pub fn replay_with(
    doc: &GraphFile,
    problem: &Problem,
    opts: &OnlineOptions,
    step: &mut dyn FnMut(ReplayStep<'_>),
) -> Result<OnlineRun, OnlineError> {
    if opts.window == 0 {
        return Err(OnlineError::EmptyWindow);
    }
    let t_start = Instant::now();
    let mut params = WindowParams::with_lag(Lag::Poses(opts.window));
    params.optimizer = opts.optimizer;
    params.common.max_iterations = opts.iterations;
    params.common.fixed = problem.fixed.clone();
    params.anchor_late_factors = opts.anchor_late_factors;
    let mut w = Window::new(params)?;

    let ids: Vec<u64> = doc.pose_ids().into_iter().collect();
    let pos: BTreeMap<u64, usize> = ids.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let arriving = arrivals(doc, &ids, &pos);
    let mut report = OnlineReport {
        poses: ids.len(),
        edges: doc.edges.len(),
        window: opts.window,
        ..Default::default()
    };
    let mut updates = Vec::with_capacity(ids.len());
    let mut globals = Globals::default();
    for (i, &id) in ids.iter().enumerate() {
        let factors: Vec<(usize, Box<dyn Factor>)> = arriving[i]
            .iter()
            .map(|&ei| Ok((ei, edge_factor(doc, ei, opts.chart, problem)?)))
            .collect::<Result<_, OnlineError>>()?;
        let t0 = Instant::now();
        let c0 = thread_cpu_time();
        let guess = initial_guess(doc, problem, &w, &ids, &pos, i, &arriving[i])?;
        w.add_pose(pose_key(id), guess, None)?;
        for (ei, f) in factors {
            add_edge(&mut w, &doc.edges[ei], f, &pos, &mut report)?;
        }
        let u = w.update()?;
        let _ = w.value::<Pose2>(pose_key(id))?;
        updates.push(UpdateSample {
            pose: id,
            wall: t0.elapsed(),
            cpu: thread_cpu_time().saturating_sub(c0),
            iterations: u.iterations,
        });
        step(ReplayStep {
            done: i + 1,
            total: ids.len(),
            pose: id,
            window: &w,
        });
        globals.after_update(&mut w, opts)?;
    }
    globals.finish(&mut w)?;
    let mut estimate = w.estimate();
    // vertices no edge reached keep their initial value
    for (k, v) in problem.values.iter() {
        if !estimate.contains(k) {
            estimate.set_boxed(k, v.clone_box());
        }
    }
    report.final_error = problem.graph.error(&estimate)?;
    report.global_thread = opts.global_thread;
    fill_report(&mut report, &w, updates, &globals);
    report.total_seconds = t_start.elapsed().as_secs_f64();
    Ok(OnlineRun {
        window: w,
        estimate,
        report,
    })
}

impl OnlineReport {
    /// The report as text lines.
    pub fn lines(&self) -> Vec<String> {
        let ms = |s: f64| s * 1e3;
        let mut v = vec![
            format!("online      window {} poses; {} poses, {} edges", self.window, self.poses, self.edges),
            format!(
                "latency     per update: mean {:.3} ms, p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms ({} updates)",
                ms(self.latency.mean), ms(self.latency.p50), ms(self.latency.p99), ms(self.latency.max), self.latency.count
            ) + &match self.updates.get(self.slowest_update) {
                Some(u) => format!(", slowest: update {} (pose {})", self.slowest_update, u.pose),
                None => String::new(),
            },
            format!(
                "cpu         per update: mean {:.3} ms, p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms (the updating thread's CPU time)",
                ms(self.latency_cpu.mean), ms(self.latency_cpu.p50), ms(self.latency_cpu.p99), ms(self.latency_cpu.max)
            ),
            format!(
                "optimizer   {} of {} updates iterated ({} iterations, {} reused the analysis): setup {:.1} ms, linearize {:.1}, assemble {:.1}, factorize {:.1}, solve {:.1}, evaluate {:.1}; marginalize {:.1} ms (totals)",
                self.optimized_updates, self.latency.count, self.iterations, self.reused_analyses,
                ms(self.timings.setup.as_secs_f64()), ms(self.timings.linearize.as_secs_f64()),
                ms(self.timings.assemble.as_secs_f64()), ms(self.timings.factorize.as_secs_f64()),
                ms(self.timings.solve.as_secs_f64()), ms(self.timings.evaluate.as_secs_f64()),
                ms(self.marginalize_seconds)
            ),
            format!(
                "loops       {} loop closures handled in the window, {} by the global graph (+{} late point edges)",
                self.loop_closures_window, self.loop_closures_global, self.late_point_edges
            ),
            if self.global_thread {
                format!(
                    "global      {} solves on a background thread: mean {:.1} ms, max {:.1} ms, total {:.1} ms; applied between updates in {:.2} ms (mean), {:.2} ms (max)",
                    self.global.count, ms(self.global.mean), ms(self.global.max), ms(self.global.total), ms(self.global_apply.mean), ms(self.global_apply.max)
                )
            } else {
                format!(
                    "global      {} solves: mean {:.1} ms, max {:.1} ms, total {:.1} ms (outside the updates)",
                    self.global.count, ms(self.global.mean), ms(self.global.max), ms(self.global.total)
                )
            },
            format!(
                "prior       largest: {} variables, dimension {}, {} non-zeros (fill {:.2}); dense after {} updates",
                self.max_prior.variables, self.max_prior.dimension, self.max_prior.nonzeros, self.max_prior.fill, self.dense_updates
            ),
            format!("final       error {:.10e} over all edges (whole trajectory)", self.final_error),
            format!("time        total {:.1} ms", ms(self.total_seconds)),
        ];
        if self.dense_updates > 0 {
            v.push(format!(
                "warning     the marginal prior grew dense ({} variables at most); it was not sparsified",
                self.max_prior.variables
            ));
        }
        v
    }
}

/// CPU time consumed by the calling thread (wall time where the platform has no such clock).
pub fn thread_cpu_time() -> Duration {
    match cpu_time::ThreadTime::try_now() {
        Ok(t) => t.as_duration(),
        Err(_) => {
            static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
            START.get_or_init(Instant::now).elapsed()
        }
    }
}
