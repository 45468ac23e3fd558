//! What the nonlinear optimizers share: parameters, stopping rule, reports.

use crate::{LinearSolver, LinearSystem, Ordering, SolverError, Timings};
use flatsam_factors::{FactorGraph, Key, Values};
use std::collections::BTreeSet;
use std::fmt;

/// Parameters common to every optimizer.
///
/// The stopping rule is GTSAM's: stop when the error falls to `error_tolerance`, or when one
/// iteration lowers it by less than `relative_tolerance · error` or by less than
/// `absolute_tolerance`, or after `max_iterations`.
///
/// `model_convergence` adds a heuristic test that saves the confirming iteration GTSAM's rule needs
/// after a step that already reached the optimum ([`StopReason::ModelAgreement`]). After an
/// accepted step with actual decrease `a`, model decrease `p` and damping term `λ δᵀDδ` (zero for
/// Gauss-Newton and dogleg), it stops when
///
/// ```text
/// |a − p| + λ δᵀDδ ≤ max(absolute_tolerance, relative_tolerance · error).
/// ```
///
/// The reasoning: where the cost is quadratic the Gauss-Newton step is exact and `a = p`; the
/// misfit `|a − p|` measures the nonlinearity the step met, and the model gradient a damped step
/// leaves, `−λDδ`, is bounded through `λ δᵀDδ`. It is a test of the model at one point, not a
/// bound on the next iteration's gain: a strongly curved cost could agree with its model along the
/// step and still leave a gradient. Levenberg-Marquardt applies it only to a step accepted at
/// once with `λ` at most its initial value, so that a step shortened by raised damping never
/// stops the solve; a dogleg step cut by the trust radius never does either. Measured on the
/// window's loop-closure updates (intel and city10000, lags 50 and 200, about 16 000 updates),
/// the second iteration it skipped would have lowered the error by at most 1.1e-4. Off by
/// default, so that batch solves follow GTSAM's rule exactly.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct NonlinearParams {
    /// Stop after this many iterations.
    pub max_iterations: usize,
    /// Stop when an iteration lowers the error by less than this fraction of it.
    pub relative_tolerance: f64,
    /// Stop when an iteration lowers the error by less than this.
    pub absolute_tolerance: f64,
    /// Stop when the error falls to this.
    pub error_tolerance: f64,
    /// Also stop when the quadratic model predicted the last decrease (see above).
    pub model_convergence: bool,
    /// Elimination ordering of the variables (direct solves).
    pub ordering: Ordering,
    /// How the normal equations are solved: sparse Cholesky, or multigrid-preconditioned
    /// conjugate gradients on very large graphs ([`LinearSolver::Auto`]).
    pub linear_solver: LinearSolver,
    /// Variables held at their initial value.
    pub fixed: BTreeSet<Key>,
    /// Threads used to linearise large graphs (results do not depend on it).
    pub threads: usize,
}

impl Default for NonlinearParams {
    fn default() -> Self {
        NonlinearParams {
            max_iterations: 100,
            relative_tolerance: 1e-5,
            absolute_tolerance: 1e-5,
            error_tolerance: 0.0,
            model_convergence: false,
            ordering: Ordering::Auto,
            linear_solver: LinearSolver::Auto,
            fixed: BTreeSet::new(),
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// Why an optimizer stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize),
    serde(rename_all = "snake_case")
)]
pub enum StopReason {
    /// The error fell to the error tolerance.
    ErrorTolerance,
    /// The last iteration's decrease was below the relative tolerance.
    RelativeDecrease,
    /// The last iteration's decrease was below the absolute tolerance.
    AbsoluteDecrease,
    /// The quadratic model predicted the last decrease to within the tolerances
    /// ([`NonlinearParams::model_convergence`], a heuristic).
    ModelAgreement,
    /// The iteration limit was reached.
    MaxIterations,
    /// A Gauss-Newton step raised the error; the previous estimate was kept.
    ErrorIncreased,
    /// Levenberg-Marquardt damping grew past its limit without finding a decrease.
    DampingLimit,
    /// The dogleg trust region shrank to nothing without finding a decrease.
    TrustRegionCollapsed,
    /// Nothing to estimate (every variable fixed, or no factors).
    NothingToEstimate,
}

impl StopReason {
    /// Did the optimizer stop because it converged (rather than by a limit or a failure)?
    pub fn converged(&self) -> bool {
        matches!(
            self,
            StopReason::ErrorTolerance
                | StopReason::RelativeDecrease
                | StopReason::AbsoluteDecrease
                | StopReason::ModelAgreement
                | StopReason::NothingToEstimate
        )
    }
    /// The reason in snake case (`relative_decrease`), as serialised.
    pub fn as_str(&self) -> &'static str {
        match self {
            StopReason::ErrorTolerance => "error_tolerance",
            StopReason::RelativeDecrease => "relative_decrease",
            StopReason::AbsoluteDecrease => "absolute_decrease",
            StopReason::ModelAgreement => "model_agreement",
            StopReason::MaxIterations => "max_iterations",
            StopReason::ErrorIncreased => "error_increased",
            StopReason::DampingLimit => "damping_limit",
            StopReason::TrustRegionCollapsed => "trust_region_collapsed",
            StopReason::NothingToEstimate => "nothing_to_estimate",
        }
    }
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// GTSAM's convergence test between two successive errors.
pub fn check_convergence(p: &NonlinearParams, old: f64, new: f64) -> Option<StopReason> {
    if new <= p.error_tolerance {
        return Some(StopReason::ErrorTolerance);
    }
    let abs = old - new;
    if old > 0.0 && abs / old <= p.relative_tolerance {
        return Some(StopReason::RelativeDecrease);
    }
    if abs <= p.absolute_tolerance {
        return Some(StopReason::AbsoluteDecrease);
    }
    None
}

/// The [`NonlinearParams::model_convergence`] test after an accepted step from error `old` to
/// `new`, which the model predicted to lower the error by `predicted`, `damping` of it being the
/// damping term `λ δᵀDδ` (zero for an undamped step).
pub fn check_model_convergence(
    p: &NonlinearParams,
    old: f64,
    new: f64,
    predicted: f64,
    damping: f64,
) -> Option<StopReason> {
    let tolerance = p.absolute_tolerance.max(p.relative_tolerance * old);
    let misfit = ((old - new) - predicted).abs() + damping.abs();
    (p.model_convergence && predicted.is_finite() && misfit <= tolerance)
        .then_some(StopReason::ModelAgreement)
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// One iteration's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IterationRecord {
    /// 1-based iteration number.
    pub iteration: usize,
    /// Error after the iteration.
    pub error: f64,
    /// Levenberg-Marquardt λ or dogleg radius after the iteration (0 for Gauss-Newton).
    pub parameter: f64,
    /// Candidate steps tried (rejected ones included).
    pub inner_steps: usize,
    /// Set when this was the last iteration.
    pub stop: Option<StopReason>,
}

/// The account of a solve.
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct SolveReport {
    /// Iterations run.
    pub iterations: usize,
    /// Error at the initial estimate (`½ Σ ‖whitened residual‖²`, or the robust loss).
    pub initial_error: f64,
    /// Error at the final estimate.
    pub final_error: f64,
    /// Error before the first and after every iteration.
    pub errors: Vec<f64>,
    /// Why the optimizer stopped.
    pub stop_reason: StopReason,
    /// Time spent in each stage.
    pub timings: Timings,
    /// Estimated variables and their total tangent dimension.
    pub variables: usize,
    /// Total tangent dimension of the estimated variables.
    pub dimension: usize,
    /// Non-zeros of `H` (lower triangle) and of its Cholesky factor.
    pub hessian_nnz: usize,
    /// Non-zeros of the Cholesky factor `L`.
    pub factor_nnz: usize,
    /// `H` was singular along some direction the gradient touched (the step left it unchanged).
    pub rank_deficient: bool,
    /// Variables with a direction no factor constrains.
    pub unconstrained: Vec<Key>,
    /// Conjugate gradients' account, when the system was solved iteratively
    /// ([`NonlinearParams::linear_solver`]).
    pub iterative: Option<crate::backend::IterativeReport>,
}

/// The state every optimizer carries.
pub(crate) struct Engine<'g> {
    pub graph: &'g FactorGraph,
    pub params: NonlinearParams,
    pub system: LinearSystem,
    pub values: Values,
    /// Scratch for candidate steps (same variables as `values`).
    candidate: Values,
    pub error: f64,
    pub errors: Vec<f64>,
    pub iterations: usize,
    pub stop: Option<StopReason>,
    pub rank_deficient: bool,
    /// Variables in the values that no factor touches (and are not fixed).
    untouched: Vec<Key>,
    /// The system holds the linearisation at `values` (made by [`Engine::new`]).
    linearized: bool,
}

impl<'g> Engine<'g> {
    /// The engine on `graph` from `values`; `previous` is a system to reuse (see
    /// [`LinearSystem::reanalyze`]).
    pub fn new(
        graph: &'g FactorGraph,
        values: Values,
        params: NonlinearParams,
        previous: Option<LinearSystem>,
    ) -> Result<Self, SolverError> {
        let (fixed, ordering, threads) = (&params.fixed, &params.ordering, params.threads);
        let mut system = match previous {
            Some(p) => p.reanalyze_with(
                graph,
                &values,
                fixed,
                ordering,
                &params.linear_solver,
                threads,
            )?,
            None => LinearSystem::with_solver(
                graph,
                &values,
                fixed,
                ordering,
                &params.linear_solver,
                threads,
            )?,
        };
        let stop = if system.layout().is_empty() {
            Some(StopReason::NothingToEstimate)
        } else if params.max_iterations == 0 {
            Some(StopReason::MaxIterations)
        } else {
            None
        };
        // the first iteration linearises here anyway: do it now, and take the error from it
        let error = match stop {
            None => system.linearize(graph, &values)?,
            Some(_) => system.evaluate(graph, &values)?,
        };
        // keys the layout does not estimate are either fixed or in no factor
        let layout = system.layout();
        let untouched = values
            .keys()
            .filter(|k| layout.block(*k).is_none() && !params.fixed.contains(k))
            .collect();
        Ok(Engine {
            graph,
            params,
            system,
            candidate: values.clone(),
            values,
            error,
            errors: vec![error],
            iterations: 0,
            linearized: stop.is_none(),
            stop,
            rank_deficient: false,
            untouched,
        })
    }
    /// Linearise at the current estimate (unless that was just done); returns its error.
    pub fn linearize(&mut self) -> Result<f64, SolverError> {
        if std::mem::take(&mut self.linearized) {
            return Ok(self.error);
        }
        self.system.linearize(self.graph, &self.values)
    }
    /// Record an accepted (or final) error and decide whether to stop. `model` is the accepted
    /// step's predicted decrease and damping term, for [`NonlinearParams::model_convergence`].
    pub fn finish_iteration(
        &mut self,
        old: f64,
        stop: Option<StopReason>,
        model: Option<(f64, f64)>,
    ) -> Option<StopReason> {
        self.finish_iteration_if(old, stop, true, model)
    }
    /// As [`Engine::finish_iteration`], testing the decrease only when `may_converge` (a
    /// trust-region step cut short by its radius says nothing about convergence).
    pub fn finish_iteration_if(
        &mut self,
        old: f64,
        stop: Option<StopReason>,
        may_converge: bool,
        model: Option<(f64, f64)>,
    ) -> Option<StopReason> {
        self.iterations += 1;
        self.errors.push(self.error);
        let stop = stop
            .or_else(|| {
                if !may_converge {
                    return None;
                }
                check_convergence(&self.params, old, self.error).or_else(|| {
                    model.and_then(|(predicted, damping)| {
                        check_model_convergence(&self.params, old, self.error, predicted, damping)
                    })
                })
            })
            .or_else(|| {
                (self.iterations >= self.params.max_iterations).then_some(StopReason::MaxIterations)
            });
        self.stop = stop;
        stop
    }
    /// On the first iteration, after an undamped factorisation, check whether `H` is singular
    /// (an iterative solve's step is exact only to its tolerance: there its convergence tells).
    pub fn note_step(&mut self, delta: &[f64]) {
        let exact = !self.system.is_iterative();
        if self.iterations == 0
            && ((exact && self.system.step_residual(delta) > 1e-6) || self.system.is_singular())
        {
            self.rank_deficient = true;
        }
    }
    /// The error at `values ⊕ δ`, kept as the candidate.
    pub fn evaluate_step(&mut self, delta: &[f64]) -> Result<f64, SolverError> {
        self.candidate
            .assign_retracted(&self.values, self.system.layout().key_offsets(), delta)
            .map_err(|source| SolverError::Factor {
                index: usize::MAX,
                source,
            })?;
        self.system.evaluate(self.graph, &self.candidate)
    }
    /// Take the last evaluated candidate as the estimate.
    pub fn accept(&mut self, error: f64) {
        std::mem::swap(&mut self.values, &mut self.candidate);
        self.error = error;
    }
    pub fn report(&self) -> SolveReport {
        SolveReport {
            iterations: self.iterations,
            initial_error: self.errors[0],
            final_error: self.error,
            errors: self.errors.clone(),
            stop_reason: self.stop.unwrap_or(StopReason::MaxIterations),
            timings: self.system.timings,
            variables: self.system.layout().len(),
            dimension: self.system.layout().dim(),
            hessian_nnz: self.system.pattern().nnz(),
            factor_nnz: self.system.factor_nnz(),
            rank_deficient: self.rank_deficient,
            unconstrained: {
                let mut u = self.untouched.clone();
                if self.iterations > 0 {
                    u.extend(self.system.unconstrained_variables());
                }
                u.sort();
                u
            },
            iterative: self.system.iterative_report(),
        }
    }
}

/// The interface of every nonlinear optimizer.
pub trait Optimizer {
    /// One iteration (one linearisation); `Ok(record)` with `record.stop` set on the last one.
    /// Calling it after the optimizer stopped returns the same stop again without work.
    fn iterate(&mut self) -> Result<IterationRecord, SolverError>;
    /// The current estimate.
    fn values(&self) -> &Values;
    /// The current error.
    fn error(&self) -> f64;
    /// The report so far.
    fn report(&self) -> SolveReport;
    /// Time spent in each stage so far (the built-in optimizers answer without building the whole
    /// [`Optimizer::report`]).
    fn timings(&self) -> crate::Timings {
        self.report().timings
    }
    /// Iterate until a stopping rule fires.
    fn optimize(&mut self) -> Result<SolveReport, SolverError> {
        loop {
            if self.iterate()?.stop.is_some() {
                return Ok(self.report());
            }
        }
    }
}

macro_rules! impl_optimizer_accessors {
    () => {
        fn values(&self) -> &flatsam_factors::Values {
            &self.engine.values
        }
        fn error(&self) -> f64 {
            self.engine.error
        }
        fn report(&self) -> crate::SolveReport {
            self.engine.report()
        }
        fn timings(&self) -> crate::Timings {
            self.engine.system.timings
        }
    };
}
pub(crate) use impl_optimizer_accessors;

/// The record returned when the optimizer has already stopped.
pub(crate) fn stopped_record(e: &Engine<'_>, parameter: f64) -> Option<IterationRecord> {
    e.stop.map(|stop| IterationRecord {
        iteration: e.iterations,
        error: e.error,
        parameter,
        inner_steps: 0,
        stop: Some(stop),
    })
}
