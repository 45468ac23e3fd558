//! The steps of a replay: which edges arrive with each pose, each into the window, the new
//! pose's guess, and the global solves.

use super::{Latency, OnlineError, OnlineOptions, OnlineReport, UpdateSample};
use crate::io::{Edge, EdgeKind, GraphFile};
use crate::keys::{point_key, pose_key};
use crate::problem::Problem;
use flatsam_factors::{Chart, Factor, Pose2};
use flatsam_solvers::{GlobalSolution, Placement, SolverError, Window};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// The edges of `doc` by the position (in `ids`) of the pose at which both their ends exist.
pub(super) fn arrivals(
    doc: &GraphFile,
    ids: &[u64],
    pos: &BTreeMap<u64, usize>,
) -> Vec<Vec<usize>> {
    let mut arriving: Vec<Vec<usize>> = vec![Vec::new(); ids.len()];
    for (ei, e) in doc.edges.iter().enumerate() {
        let at = match e.kind {
            EdgeKind::Pose { .. } => pos[&e.from].max(pos[&e.to]),
            EdgeKind::Point { .. } | EdgeKind::Line { .. } => pos[&e.from],
        };
        arriving[at].push(ei);
    }
    arriving
}

/// Edge `e`'s factor `f` into the window, a landmark it observes first placed from its pose;
/// a loop closure or a late landmark observation counted where it went.
pub(super) fn add_edge(
    w: &mut Window,
    e: &Edge,
    f: Box<dyn Factor>,
    pos: &BTreeMap<u64, usize>,
    report: &mut OnlineReport,
) -> Result<(), OnlineError> {
    match &e.kind {
        EdgeKind::Point { measured, .. } => {
            let l = point_key(e.to);
            if !w.is_active(l) && w.value::<flatsam_factors::Point2>(l).is_err() {
                let x = *w.value::<Pose2>(pose_key(e.from))?;
                w.add_landmark(l, x.transform_from(measured))?;
            }
        }
        EdgeKind::Line { measured, .. } => {
            let l = crate::keys::line_key(e.to);
            if !w.is_active(l) && w.value::<flatsam_factors::Line2>(l).is_err() {
                let x = *w.value::<Pose2>(pose_key(e.from))?;
                w.add_landmark(l, measured.transform_from(&x))?;
            }
        }
        EdgeKind::Pose { .. } => {}
    }
    let placement = w.add_boxed_factor(f)?;
    match (&e.kind, placement) {
        (EdgeKind::Pose { .. }, _) if pos[&e.from].abs_diff(pos[&e.to]) == 1 => {}
        (EdgeKind::Pose { .. }, Placement::Window) => report.loop_closures_window += 1,
        (EdgeKind::Pose { .. }, Placement::Global { .. }) => report.loop_closures_global += 1,
        (EdgeKind::Point { .. } | EdgeKind::Line { .. }, Placement::Global { .. }) => {
            report.late_point_edges += 1
        }
        _ => {}
    }
    Ok(())
}

/// The global solves of a replay: when they run, on which thread, and how long they took.
#[derive(Default)]
pub(super) struct Globals {
    since: usize,
    running: Option<GlobalThread>,
    times: Vec<Duration>,
    apply_times: Vec<Duration>,
}

impl Globals {
    /// After a window update: apply a finished background solve, start one (or solve here)
    /// every `global_every` poses with late factors pending.
    pub(super) fn after_update(
        &mut self,
        w: &mut Window,
        opts: &OnlineOptions,
    ) -> Result<(), OnlineError> {
        self.since += 1;
        if opts.global_thread {
            if self.running.as_ref().is_some_and(|h| h.is_finished()) {
                apply(
                    w,
                    self.running.take(),
                    &mut self.times,
                    &mut self.apply_times,
                )?;
            }
            if self.running.is_none()
                && w.pending_late_factors() > 0
                && self.since >= opts.global_every
            {
                let job = w.global_job();
                self.running = Some(std::thread::spawn(move || job.solve()));
                self.since = 0;
            }
        } else if w.pending_late_factors() > 0 && self.since >= opts.global_every {
            let c = w.solve_global()?;
            self.times.push(c.elapsed);
            self.since = 0;
        }
        Ok(())
    }

    /// At the end: the running solve applied, and a last one for what is still pending.
    pub(super) fn finish(&mut self, w: &mut Window) -> Result<(), OnlineError> {
        if self.running.is_some() {
            apply(
                w,
                self.running.take(),
                &mut self.times,
                &mut self.apply_times,
            )?;
        }
        if w.pending_late_factors() > 0 {
            let c = w.solve_global()?;
            self.times.push(c.elapsed);
            w.update()?;
        }
        Ok(())
    }
}

/// The report's latencies and the window's statistics.
pub(super) fn fill_report(
    report: &mut OnlineReport,
    w: &Window,
    updates: Vec<UpdateSample>,
    globals: &Globals,
) {
    let wall: Vec<Duration> = updates.iter().map(|u| u.wall).collect();
    let cpu: Vec<Duration> = updates.iter().map(|u| u.cpu).collect();
    report.latency = Latency::from_durations(&wall);
    report.latency_cpu = Latency::from_durations(&cpu);
    report.slowest_update = wall
        .iter()
        .enumerate()
        .max_by_key(|x| *x.1)
        .map_or(0, |x| x.0);
    report.updates = updates;
    report.global = Latency::from_durations(&globals.times);
    report.global_apply = Latency::from_durations(&globals.apply_times);
    let stats = w.stats();
    report.max_prior = stats.max_prior.clone();
    report.dense_updates = stats.dense_updates;
    report.marginalized = stats.marginalized;
    report.optimized_updates = stats.optimized_updates;
    report.iterations = stats.iterations;
    report.reused_analyses = stats.reused_analyses;
    report.timings = stats.timings;
    report.marginalize_seconds = stats.marginalize_time.as_secs_f64();
}

type GlobalThread = std::thread::JoinHandle<Result<GlobalSolution, SolverError>>;

/// Apply the solution of a global solve that ran on its own thread; records its solve and apply
/// times.
pub(super) fn apply(
    w: &mut Window,
    h: Option<GlobalThread>,
    solve_times: &mut Vec<Duration>,
    apply_times: &mut Vec<Duration>,
) -> Result<(), OnlineError> {
    let h = h.ok_or(OnlineError::GlobalThread)?;
    let solution = h.join().map_err(|_| OnlineError::GlobalThread)??;
    let t = Instant::now();
    let c = w.apply_global(solution)?;
    apply_times.push(t.elapsed());
    solve_times.push(c.elapsed);
    Ok(())
}

/// Edge `ei`'s factor, under the problem's kernel when the problem doubts it (the window takes
/// the kernel methods; GNC and switchable constraints need the whole graph at once).
pub(super) fn edge_factor(
    doc: &GraphFile,
    ei: usize,
    chart: Chart,
    problem: &Problem,
) -> Result<Box<dyn Factor>, OnlineError> {
    let e = &doc.edges[ei];
    // The problem's doubted edges, in edge order.
    let doubted = problem
        .doubted
        .binary_search_by_key(&ei, |d| d.edge)
        .is_ok();
    let kernel = problem
        .robust
        .as_ref()
        .filter(|_| doubted)
        .and_then(|r| r.kernel(e.dim()));
    crate::problem::edge_factor(e, chart, kernel).map_err(|source| OnlineError::Edge {
        file: doc.name.clone(),
        line: e.line,
        source,
    })
}

/// The new pose through an arriving pose edge (from the previous pose if there is one), else its
/// offset in the initial values from the previous pose.
pub(super) fn initial_guess(
    doc: &GraphFile,
    problem: &Problem,
    w: &Window,
    ids: &[u64],
    pos: &BTreeMap<u64, usize>,
    i: usize,
    arriving: &[usize],
) -> Result<Pose2, OnlineError> {
    let id = ids[i];
    let initial = |id: u64| problem.values.get::<Pose2>(pose_key(id)).copied();
    if i == 0 {
        return Ok(initial(id)?);
    }
    let mut best: Option<(usize, Pose2)> = None;
    for &ei in arriving {
        let e = &doc.edges[ei];
        if let EdgeKind::Pose { measured, .. } = &e.kind {
            let (other, z) = if e.to == id && e.from != id {
                (e.from, *measured)
            } else if e.from == id && e.to != id {
                (e.to, measured.inverse())
            } else {
                continue;
            };
            let p = pos[&other];
            if best.is_none_or(|(bp, _)| p > bp) {
                best = Some((p, w.value::<Pose2>(pose_key(other))?.compose(&z)));
            }
        }
    }
    if let Some((_, x)) = best {
        return Ok(x);
    }
    let prev = ids[i - 1];
    let rel = initial(prev)?.between(&initial(id)?);
    Ok(w.value::<Pose2>(pose_key(prev))?.compose(&rel))
}
