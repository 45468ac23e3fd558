//! `slam`'s back end, keyframe by keyframe: the window with its global graph, the loop closures,
//! and the global solves in the background.

use super::chain::Chain;
use super::doubt::{doubt_across, link_doubt};
use super::lines::LineMapper;
use super::loops::LoopDetector;
use super::multiscan::MultiScan;
use super::{kernel, Progress, SlamError, SlamParams, StageSeconds};
use crate::io::LaserLog;
use crate::keyframes::{EdgeSource, KeyframeGraph, PoseEdge};
use crate::keys::pose_key;
use crate::scan_odometry::ScanOdometry;
use flatsam_factors::loop_closure::{LoopClosure, Uncertain};
use flatsam_factors::nalgebra::{Matrix3, Matrix6, Vector3};
use flatsam_factors::{Pose2, RobustKernel};
use flatsam_solvers::projection::{ProjectionEdge, ProjectionGraph};
use flatsam_solvers::{GlobalSolution, Lag, SolverError, Window, WindowParams};
use std::sync::Arc;
use std::time::Instant;

type Job = std::thread::JoinHandle<Result<GlobalSolution, SolverError>>;

/// The back end's state between keyframes.
pub(super) struct Backend {
    /// The fixed-lag window and its global graph.
    pub w: Window,
    /// Every keyframe and edge, for the final solve.
    pub graph: KeyframeGraph,
    /// The graph the closures' candidates are predicted on.
    projection: ProjectionGraph,
    /// The chain of sequential steps, for the closures' consistency.
    chain: Chain,
    /// For each keyframe, the front end's matches into it from earlier keyframes.
    extra_into: Vec<Vec<usize>>,
    /// The kernel on scan-match edges.
    pub scan_kernel: Option<Arc<dyn RobustKernel>>,
    /// The global solve running, and the keyframe at which it is applied.
    running: Option<(usize, Job)>,
    since_global: usize,
    /// Global solves applied.
    pub global_solves: usize,
    /// The window's multi-scan odometry, when on.
    pub multi: Option<MultiScan>,
    /// Each keyframe's stamp and pose when it was the newest (after its update and closures).
    pub online: Vec<(f64, Pose2)>,
    /// The keyframes whose links are in doubt ([`link_doubt`]), with the doubt.
    doubts: std::collections::BTreeMap<usize, Vector3<f64>>,
    /// The projection graph with the doubts added to the edges across them.
    doubted: ProjectionGraph,
    /// [`super::LoopParams::doubt_chi2`].
    doubt_chi2: f64,
}

impl Backend {
    pub fn new(
        log: &LaserLog,
        params: &SlamParams,
        front: &ScanOdometry,
    ) -> Result<Self, SlamError> {
        let mut wp = WindowParams::with_lag(Lag::Poses(params.window.max(2)));
        wp.common.max_iterations = params.window_iterations;
        wp.common.fixed.insert(pose_key(0));
        // the map does not hold the readings: the window keeps its own shape at a global solve
        wp.adopt_global = params.multi_scan.is_none();
        let mut extra_into = vec![Vec::new(); front.keyframes.len()];
        for (e, m) in front.extra.iter().enumerate() {
            extra_into[m.to].push(e);
        }
        let lag = params.window.max(2);
        let multi = match &params.multi_scan {
            Some(p) => Some(MultiScan::new(log, front, p, lag)?),
            None => None,
        };
        Ok(Backend {
            w: Window::new(wp)?,
            graph: KeyframeGraph::default(),
            projection: ProjectionGraph::new(),
            chain: Chain::new(),
            extra_into,
            scan_kernel: kernel(params.scan_match_kernel),
            running: None,
            since_global: 0,
            global_solves: 0,
            multi,
            online: Vec::with_capacity(front.keyframes.len()),
            doubts: Default::default(),
            doubted: ProjectionGraph::new(),
            doubt_chi2: params.loops.doubt_chi2,
        })
    }

    /// Every keyframe of `front` in order: into the window, the lines, the loop closures, the
    /// global solves.
    pub fn run(
        &mut self,
        front: &ScanOdometry,
        params: &SlamParams,
        detector: &mut LoopDetector,
        line_mapper: &mut Option<LineMapper>,
        seconds: &mut StageSeconds,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<(), SlamError> {
        let n = front.keyframes.len();
        for k in 0..n {
            let t = Instant::now();
            self.add_keyframe(front, k)?;
            seconds.window += t.elapsed().as_secs_f64();
            if let Some(m) = line_mapper {
                let t = Instant::now();
                m.keyframe(k, &mut self.w, &mut self.graph, &self.scan_kernel)?;
                seconds.lines += t.elapsed().as_secs_f64();
            }
            let t = Instant::now();
            self.close_loops(detector, k)?;
            seconds.loop_closure += t.elapsed().as_secs_f64();
            let t = Instant::now();
            self.global_solves_at(k, params)?;
            seconds.global_wait += t.elapsed().as_secs_f64();
            let pose = *self.w.value::<Pose2>(pose_key(k as u64))?;
            self.online.push((front.keyframes[k].stamp, pose));
            progress(Progress::Keyframe {
                done: k + 1,
                total: n,
                closures: detector.closures.iter().filter(|c| c.added).count(),
            });
        }
        self.finish_global()
    }

    /// Keyframe `k` into the window at its guess (the previous estimate and the step from it),
    /// with its odometry and scan-match edges; then a window update.
    fn add_keyframe(&mut self, front: &ScanOdometry, k: usize) -> Result<(), SlamError> {
        let kf = &front.keyframes[k];
        let mut edges: Vec<PoseEdge> = Vec::new();
        let guess = if k == 0 {
            kf.pose
        } else {
            let link = &front.links[k - 1];
            let (step, step_cov) = match &link.scan_match {
                Ok((z, c, _)) => (*z, *c),
                Err(_) => (link.odometry.delta, link.odometry.covariance),
            };
            self.chain.push(&step, &step_cov);
            let edge = |i: usize, measured, covariance, source| PoseEdge {
                i: pose_key(i as u64),
                j: pose_key(k as u64),
                measured,
                covariance,
                source,
            };
            if let Some(o) = link.odometry_edge() {
                edges.push(edge(k - 1, o.delta, o.covariance, EdgeSource::Odometry));
            }
            if let Some(d) = link_doubt(link, self.doubt_chi2) {
                self.doubts.insert(k, d);
            }
            if let Ok((z, c, _)) = &link.scan_match {
                edges.push(edge(k - 1, *z, *c, EdgeSource::ScanMatch));
            }
            for &e in &self.extra_into[k] {
                let m = &front.extra[e];
                edges.push(edge(
                    m.from,
                    m.measured,
                    m.covariance,
                    EdgeSource::ScanMatch,
                ));
            }
            self.w
                .value::<Pose2>(pose_key(k as u64 - 1))?
                .compose(&step)
        };
        self.w.add_pose(pose_key(k as u64), guess, Some(kf.stamp))?;
        self.graph.add_pose(pose_key(k as u64), guess, kf.stamp);
        if let Some(m) = &mut self.multi {
            m.keyframe(k, &mut self.w)?;
        }
        for e in edges {
            let replaced = self.multi.as_ref().is_some_and(|m| {
                e.source == EdgeSource::ScanMatch
                    && m.replaces(e.i.index() as usize, e.j.index() as usize)
            });
            let d = doubt_across(
                &self.doubts,
                |m| front.keyframes[m].pose,
                e.i.index() as usize,
                k,
            );
            self.add_edge(e, !replaced, d)?;
        }
        self.w.update()?;
        if let Some(m) = &mut self.multi {
            m.retire(k, &mut self.w)?;
        }
        Ok(())
    }

    /// Keyframe `k`'s loop-closure query; the accepted closures into the window.
    fn close_loops(&mut self, detector: &mut LoopDetector, k: usize) -> Result<(), SlamError> {
        let w = &self.w;
        let estimate = |i: usize| {
            w.value::<Pose2>(pose_key(i as u64))
                .copied()
                .unwrap_or_default()
        };
        let marginal = |pairs: &[(usize, usize)]| joint_relatives(w, pairs, &estimate);
        let doubted = (!self.doubts.is_empty()).then_some(&self.doubted);
        let found = detector.query(k, &estimate, (&self.projection, doubted), &marginal);
        let accepted = detector.judge(found, &self.chain);
        for c in &accepted {
            self.add_edge(closure_edge(c), true, None)?;
        }
        if !accepted.is_empty() {
            self.w.update()?;
        }
        detector.add_keyframe(k);
        Ok(())
    }

    /// At keyframe `k`: apply the global solve that is due, start one when closures are pending
    /// (started and applied at keyframes, never by the clock, so runs are reproducible).
    fn global_solves_at(&mut self, k: usize, params: &SlamParams) -> Result<(), SlamError> {
        self.since_global += 1;
        if self.running.as_ref().is_some_and(|(due, _)| k >= *due) {
            let (_, job) = self.running.take().expect("checked above");
            self.apply(job)?;
        }
        if self.running.is_none()
            && self.w.pending_late_factors() > 0
            && self.since_global >= params.global_every
        {
            let job = self.w.global_job();
            self.running = Some((
                k + params.global_delay,
                std::thread::spawn(move || job.solve()),
            ));
            self.since_global = 0;
        }
        Ok(())
    }

    /// Wait for the global solve still running, and apply it.
    fn finish_global(&mut self) -> Result<(), SlamError> {
        if let Some((_, job)) = self.running.take() {
            self.apply(job)?;
        }
        Ok(())
    }

    fn apply(&mut self, job: Job) -> Result<(), SlamError> {
        let solution = job.join().map_err(|_| SlamError::GlobalThread)??;
        self.w.apply_global(solution)?;
        self.global_solves += 1;
        Ok(())
    }

    /// Put `e` into the window (a scan match robust; the global graph alone unless `window`), the
    /// graph and the projection graph.
    fn add_edge(
        &mut self,
        e: PoseEdge,
        window: bool,
        doubt: Option<Matrix3<f64>>,
    ) -> Result<(), SlamError> {
        let Some(_) = e.information() else {
            return Ok(());
        };
        let robust = match e.source {
            EdgeSource::ScanMatch => self.scan_kernel.as_ref(),
            EdgeSource::Odometry | EdgeSource::LoopClosure => None,
        };
        if window {
            self.w.add_factor(e.factor(robust)?)?;
        } else {
            self.w.add_global_factor(e.factor(robust)?)?;
            if let Some(m) = &mut self.multi {
                m.report.global_only_matches += 1;
            }
        }
        let edge = ProjectionEdge {
            from: e.i.index() as usize,
            to: e.j.index() as usize,
            measured: e.measured,
            covariance: e.covariance,
        };
        self.projection.add(edge);
        if self.doubt_chi2.is_finite() {
            self.doubted.add(ProjectionEdge {
                covariance: edge.covariance + doubt.unwrap_or_else(Matrix3::zeros),
                ..edge
            });
        }
        self.graph.edges.push(e);
        Ok(())
    }
}

/// The relative poses of keyframe pairs `(a, b)` at `estimate` with their covariance from the
/// joint marginal of the whole graph (the window's and the global graph's factors), one sparse
/// factorisation for all; `None` for every pair when it fails (a variable the graph leaves free).
fn joint_relatives(
    w: &Window,
    pairs: &[(usize, usize)],
    estimate: &dyn Fn(usize) -> Pose2,
) -> Vec<Option<Uncertain>> {
    let mut marginals = w.global_job().marginals().ok();
    pairs
        .iter()
        .map(|&(a, b)| {
            let keys = [pose_key(a as u64), pose_key(b as u64)];
            let c = marginals.as_mut()?.joint_marginal_covariance(&keys).ok()?;
            let joint = Matrix6::from_fn(|r, q| c[(r, q)]);
            Some(Uncertain::relative(&estimate(a), &estimate(b), &joint))
        })
        .collect()
}

/// A closure as a graph edge.
fn closure_edge(c: &LoopClosure) -> PoseEdge {
    PoseEdge {
        i: pose_key(c.reference as u64),
        j: pose_key(c.current as u64),
        measured: c.measured,
        covariance: c.covariance,
        source: EdgeSource::LoopClosure,
    }
}
