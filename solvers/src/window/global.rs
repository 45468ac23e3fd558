//! The global pose graph beside the window.
//!
//! Every factor given to the window is also kept here, and every variable that leaves the window
//! keeps its estimate here, so no measurement is lost: a loop closure to a pose that has left the
//! window (a *late* factor) cannot enter the window's linear prior, but it enters this graph, whose
//! warm-started Levenberg-Marquardt solve is a separate step the caller schedules.
//!
//! The solve is split so that it can run off the update path: [`crate::Window::global_job`] takes
//! a snapshot (the factors so far, the estimates of the old variables and of the active ones) in
//! O(size of the graph), [`GlobalJob::solve`] needs nothing from the window (run it on another
//! thread if you like), and [`crate::Window::apply_global`] feeds the result back:
//!
//! - every variable that has left the window takes its solved value;
//! - the window is re-anchored: with `T` the correction of the newest pose that had left the window
//!   at snapshot time (`T · x_window = x_global`), every active variable and every linearisation
//!   point of the prior moves by `T`. Relative measurements are unchanged by a common rigid
//!   motion, and the prior's offsets `local(x̄, x)` are too (they are rotated for points), so the
//!   window's problem is the same problem, now expressed in the frame of the corrected map;
//! - the anchors of the late factors the window holds are refreshed from the solved map.

use super::rigid::correction;
use super::shared::SharedFactor;
use crate::{LevenbergMarquardt, LevenbergMarquardtParams, Optimizer, SolveReport, SolverError};
use flatsam_factors::nalgebra::DMatrix;
use flatsam_factors::{Factor, FactorGraph, Key, LinearPrior, Pose2, Values};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The global graph's state, owned by the window.
pub(crate) struct GlobalGraph {
    /// Every factor, in the order given.
    pub factors: Vec<Arc<dyn Factor>>,
    /// Estimates of the variables that have left the window (in the window's frame).
    pub values: Values,
    /// Late factors not yet seen by an applied solve.
    pub pending: usize,
    /// Late factors so far.
    pub late: usize,
    /// The newest pose that left the window, with its value in the window's frame.
    pub reference: Option<(Key, Pose2)>,
    /// Incremented by every applied solution: a job taken before an apply is stale.
    pub frame: u64,
    pub solves: usize,
    pub solve_time: Duration,
    pub max_solve_time: Duration,
    /// Factors included in the last applied solve.
    pub solved_factors: usize,
}

impl GlobalGraph {
    pub fn new() -> Self {
        GlobalGraph {
            factors: Vec::new(),
            values: Values::new(),
            pending: 0,
            late: 0,
            reference: None,
            frame: 0,
            solves: 0,
            solve_time: Duration::ZERO,
            max_solve_time: Duration::ZERO,
            solved_factors: 0,
        }
    }
}

/// A snapshot of the global problem, ready to solve anywhere (it is `Send`).
pub struct GlobalJob {
    pub(crate) graph: FactorGraph,
    pub(crate) values: Values,
    pub(crate) params: LevenbergMarquardtParams,
    pub(crate) reference: Option<(Key, Pose2)>,
    pub(crate) frame: u64,
    pub(crate) late_included: usize,
}

impl GlobalJob {
    pub(crate) fn new(
        factors: &[Arc<dyn Factor>],
        values: Values,
        params: LevenbergMarquardtParams,
        reference: Option<(Key, Pose2)>,
        frame: u64,
        late_included: usize,
    ) -> Self {
        let mut graph = FactorGraph::new();
        for f in factors {
            graph.add_boxed(Box::new(SharedFactor(f.clone())));
        }
        GlobalJob {
            graph,
            values,
            params,
            reference,
            frame,
            late_included,
        }
    }
    /// Factors in the snapshot.
    pub fn factors(&self) -> usize {
        self.graph.len()
    }
    /// Variables in the snapshot.
    pub fn variables(&self) -> usize {
        self.values.len()
    }
    /// Marginal covariances of the whole graph at the snapshot's values, the window's fixed
    /// variables held: the joint uncertainty of any poses, old or active, with every loop the
    /// graph holds (one sparse factorisation; see [`crate::Marginals`]).
    pub fn marginals(&self) -> Result<crate::Marginals, SolverError> {
        crate::Marginals::new(&self.graph, &self.values, &self.params.common.fixed)
    }
    /// Warm-started Levenberg-Marquardt on the whole graph.
    pub fn solve(self) -> Result<GlobalSolution, SolverError> {
        let t0 = Instant::now();
        let mut lm = LevenbergMarquardt::new(&self.graph, self.values, self.params)?;
        let report = lm.optimize()?;
        let values = lm.into_values();
        Ok(GlobalSolution {
            values,
            report,
            reference: self.reference,
            frame: self.frame,
            late_included: self.late_included,
            factors: self.graph.len(),
            elapsed: t0.elapsed(),
        })
    }
}

/// The solved global graph, to hand back to [`crate::Window::apply_global`].
pub struct GlobalSolution {
    pub(crate) values: Values,
    /// The solve's report.
    pub report: SolveReport,
    pub(crate) reference: Option<(Key, Pose2)>,
    pub(crate) frame: u64,
    pub(crate) late_included: usize,
    pub(crate) factors: usize,
    /// Wall time of [`GlobalJob::solve`].
    pub elapsed: Duration,
}

impl GlobalSolution {
    /// The solved estimate of every variable in the snapshot.
    pub fn values(&self) -> &Values {
        &self.values
    }
    /// The correction `T` of the reference pose (`T · x_window = x_global`), identity if no pose
    /// had left the window.
    pub fn correction(&self) -> Pose2 {
        self.reference
            .and_then(|(k, w)| self.values.get::<Pose2>(k).ok().map(|g| correction(&w, g)))
            .unwrap_or_else(Pose2::identity)
    }
}

/// What applying a global solution did.
#[derive(Clone, Debug)]
pub struct GlobalCorrection {
    /// The rigid correction applied to the window.
    pub correction: Pose2,
    /// The reference pose it was measured on.
    pub reference: Option<Key>,
    /// Factors and late factors the solve included.
    pub factors: usize,
    /// Late factors the solve included.
    pub late_factors: usize,
    /// The global error at the solution (every factor, the user's priors included).
    pub error: f64,
    /// Iterations of the global solve.
    pub iterations: usize,
    /// Wall time of the global solve.
    pub elapsed: Duration,
}

impl crate::Window {
    /// Snapshot the global problem: every factor so far, the old variables' global estimates and
    /// the active ones' window estimates as the warm start.
    pub fn global_job(&self) -> GlobalJob {
        let values = self.estimate();
        let mut params = self.params.global.clone();
        params
            .common
            .fixed
            .extend(self.params.common.fixed.iter().copied());
        GlobalJob::new(
            &self.global.factors,
            values,
            params,
            self.global.reference,
            self.global.frame,
            self.global.late,
        )
    }

    /// Solve the global graph now and feed the correction back ([`crate::Window::global_job`],
    /// [`GlobalJob::solve`], [`crate::Window::apply_global`] in one step).
    pub fn solve_global(&mut self) -> Result<GlobalCorrection, super::WindowError> {
        let solution = self.global_job().solve()?;
        self.apply_global(solution)
    }

    /// Take a solved snapshot: the old variables take their solved values, the window is
    /// re-anchored by the correction of the reference pose, and the anchors of the window's late
    /// factors are refreshed. A solution taken before another one was applied is refused.
    pub fn apply_global(
        &mut self,
        s: GlobalSolution,
    ) -> Result<GlobalCorrection, super::WindowError> {
        if s.frame != self.global.frame {
            return Err(super::WindowError::StaleSolution);
        }
        let t = s.correction();
        // variables that left before the snapshot or since: solved values; left after the
        // snapshot without being in it: moved with the window
        let (solved, since): (Vec<Key>, Vec<Key>) = self
            .global
            .values
            .keys()
            .partition(|&k| s.values.contains(k));
        self.global.values.assign_copies(&s.values, solved)?;
        for k in since {
            if let Some(x) = self.global.values.get_dyn(k) {
                if let Some((moved, _)) = super::rigid::transform(&t, x) {
                    self.global.values.set_boxed(k, moved);
                }
            }
        }
        self.reanchor(&t)?;
        if self.params.adopt_global {
            self.adopt(&s)?;
        }
        self.refresh_anchors()?;
        self.settled = false;
        self.global.pending = self.global.late - s.late_included.min(self.global.late);
        self.global.frame += 1;
        self.global.solves += 1;
        self.global.solve_time += s.elapsed;
        self.global.max_solve_time = self.global.max_solve_time.max(s.elapsed);
        self.global.solved_factors = s.factors;
        self.stats.global_solves = self.global.solves;
        self.stats.global_time = self.global.solve_time;
        self.stats.max_global_time = self.global.max_solve_time;
        Ok(GlobalCorrection {
            correction: t,
            reference: s.reference.map(|r| r.0),
            factors: s.factors,
            late_factors: s.late_included,
            error: s.report.final_error,
            iterations: s.report.iterations,
            elapsed: s.elapsed,
        })
    }

    /// Warm start from the map, and centre the prior on it (same information, same first-estimate
    /// Jacobians and linearisation points).
    fn adopt(&mut self, s: &GlobalSolution) -> Result<(), super::WindowError> {
        let fixed = &self.params.common.fixed;
        let solved: Vec<Key> = self
            .values
            .keys()
            .filter(|k| !fixed.contains(k) && s.values.contains(*k))
            .collect();
        self.values.assign_copies(&s.values, solved)?;
        if let Some(prior) = self.prior.take() {
            // with the late factors in the window, the map is then a stationary point of the
            // window's problem; without them, the prior's minimum is put on the map
            let g = if self.params.anchor_late_factors {
                self.boundary_gradient(&prior)?
            } else {
                flatsam_factors::nalgebra::DVector::zeros(prior.jacobian().ncols())
            };
            self.prior = Some(Arc::new(recentred_prior(&prior, &self.values, &g)?));
        }
        Ok(())
    }

    /// Move the active variables, the prior's linearisation points and the reference by `t`.
    fn reanchor(&mut self, t: &Pose2) -> Result<(), super::WindowError> {
        if *t == Pose2::identity() {
            return Ok(());
        }
        let fixed = &self.params.common.fixed;
        let keys: Vec<Key> = self.values.keys().filter(|k| !fixed.contains(k)).collect();
        for k in keys {
            if let Some(x) = self.values.get_dyn(k) {
                if let Some((moved, _)) = super::rigid::transform(t, x) {
                    self.values.set_boxed(k, moved);
                }
            }
        }
        if let Some((k, p)) = self.global.reference {
            self.global.reference = Some((k, t.compose(&p).normalized()));
        }
        if let Some(prior) = self.prior.take() {
            self.prior = Some(Arc::new(moved_prior(&prior, t)?));
        }
        Ok(())
    }

    /// The gradient, with respect to the prior's variables, of the factors folded into the prior
    /// that still touch an active variable, at the current estimate (the map's for the old
    /// variables): the prior's linear term once it is centred on the map.
    fn boundary_gradient(
        &self,
        prior: &LinearPrior,
    ) -> Result<flatsam_factors::nalgebra::DVector<f64>, super::WindowError> {
        let keys = prior.keys();
        let mut offsets = Vec::with_capacity(keys.len());
        let mut n = 0;
        for i in 0..keys.len() {
            offsets.push(n);
            n += prior.linearization_point(i).dim();
        }
        let mut g = flatsam_factors::nalgebra::DVector::zeros(n);
        let mut lin = flatsam_factors::LinearizedFactor::default();
        for f in &self.boundary {
            let mut at = Values::new();
            for &k in f.keys() {
                let x = self
                    .values
                    .get_dyn(k)
                    .or_else(|| self.global.values.get_dyn(k))
                    .or_else(|| self.local_left.get_dyn(k))
                    .ok_or(super::WindowError::UnknownVariable(k))?;
                at.set_boxed(k, x.clone_box());
            }
            f.linearize(&at, &mut lin)?;
            for (j, k) in lin.keys.iter().enumerate() {
                if let Ok(i) = keys.binary_search(k) {
                    let d = lin.jacobians[j].ncols();
                    let mut gi = g.rows_mut(offsets[i], d);
                    gi += lin.jacobians[j].transpose() * &lin.residual;
                }
            }
        }
        Ok(g)
    }

    /// Rebuild the window's late factors with their old variables at the current global estimate.
    fn refresh_anchors(&mut self) -> Result<(), super::WindowError> {
        let late: Vec<(u64, Arc<dyn Factor>)> = self
            .factors
            .iter()
            .filter_map(|(id, e)| e.late.clone().map(|f| (*id, f)))
            .collect();
        for (id, inner) in late {
            let anchored = self.anchor(&inner)?;
            if let Some(e) = self.factors.get_mut(&id) {
                e.factor = Arc::new(anchored);
            }
        }
        Ok(())
    }
}

/// The prior with its linearisation points moved by `t`, its Jacobian following the tangent maps
/// (identity for poses, the rotation for points).
fn moved_prior(prior: &LinearPrior, t: &Pose2) -> Result<LinearPrior, super::WindowError> {
    let mut a = prior.jacobian().clone();
    let mut points = Values::new();
    let mut off = 0;
    for (i, &k) in prior.keys().iter().enumerate() {
        let x = prior.linearization_point(i);
        let d = x.dim();
        match super::rigid::transform(t, x) {
            Some((moved, j)) => {
                if j != DMatrix::identity(d, d) {
                    let jinv = j.try_inverse().ok_or(super::WindowError::NonFinite)?;
                    let block = a.columns(off, d) * jinv;
                    a.columns_mut(off, d).copy_from(&block);
                }
                points.set_boxed(k, moved);
            }
            None => points.set_boxed(k, x.clone_box()),
        }
        off += d;
    }
    Ok(LinearPrior::from_jacobian(
        prior.keys().to_vec(),
        &points,
        a,
        prior.rhs().clone(),
    )?)
}

/// The prior re-centred on `target` with gradient `g` there: `½‖A (δ − δ_t) + b'‖²`,
/// `δ = local(x̄, x)`, `δ_t = local(x̄, target)`, `Aᵀ b' = g` (least squares when `g` is not in the
/// range of `Aᵀ`). Information, Jacobian and linearisation points are unchanged.
fn recentred_prior(
    prior: &LinearPrior,
    target: &Values,
    g: &flatsam_factors::nalgebra::DVector<f64>,
) -> Result<LinearPrior, super::WindowError> {
    let a = prior.jacobian();
    let mut delta = flatsam_factors::nalgebra::DVector::zeros(a.ncols());
    let mut points = Values::new();
    let mut off = 0;
    for (i, &k) in prior.keys().iter().enumerate() {
        let x = prior.linearization_point(i);
        let d = x.dim();
        let y = target.get_dyn(k).ok_or(super::WindowError::NotActive(k))?;
        let l = x.local_dyn(y).ok_or(super::WindowError::NonFinite)?;
        delta.rows_mut(off, d).copy_from(&l);
        points.set_boxed(k, x.clone_box());
        off += d;
    }
    // b' = (A Aᵀ)⁻¹ A g
    let aat = a * a.transpose();
    let bp = match aat.cholesky() {
        Some(c) => c.solve(&(a * g)),
        None => return Err(super::WindowError::NonFinite),
    };
    let b = bp - a * delta;
    Ok(LinearPrior::from_jacobian(
        prior.keys().to_vec(),
        &points,
        a.clone(),
        b,
    )?)
}
