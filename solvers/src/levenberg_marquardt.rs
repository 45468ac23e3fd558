//! Levenberg-Marquardt: Gauss-Newton with adaptive damping.
//!
//! Each iteration solves `(H + λ D) δ = −g`, `D = I` or `diag(H)` ([`Damping`]), and accepts the step
//! when the error drops. The gain ratio `ϱ = (F(x) − F(x ⊕ δ)) / (L(0) − L(δ))` against the model's
//! predicted decrease `L(0) − L(δ) = ½ (λ δᵀ D δ − gᵀ δ)` steers `λ` (Nielsen's rule): on
//! success `λ ← λ · max(1/10, 1 − (2ϱ − 1)³)`, on failure `λ ← λ ν`, `ν ← 2ν`. Rejected steps only
//! refactorise; the linearisation is reused.

use crate::optimizer::{dot, impl_optimizer_accessors, stopped_record, Engine};
use crate::{IterationRecord, LinearSystem, NonlinearParams, Optimizer, SolverError, StopReason};
use flatsam_factors::{FactorGraph, Values};

/// The damping matrix `D` of `(H + λ D) δ = −g`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Damping {
    /// `D = I` (GTSAM's default). Leaves the weak, long-wavelength modes of large pose graphs
    /// undamped, so LM converges as fast as Gauss-Newton when Gauss-Newton would.
    #[default]
    Identity,
    /// `D = diag(H)`, clamped below (Marquardt): invariant to the scale of each variable.
    Diagonal,
}

/// Parameters of [`LevenbergMarquardt`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct LevenbergMarquardtParams {
    /// Iteration limits, stopping rule, ordering and fixed variables, shared by the optimizers.
    pub common: NonlinearParams,
    /// The damping matrix `D`.
    pub damping: Damping,
    /// `λ` at the first iteration.
    pub lambda_initial: f64,
    /// Give up ([`StopReason::DampingLimit`]) when `λ` grows past this.
    pub lambda_max: f64,
    /// `λ` never shrinks below this.
    pub lambda_min: f64,
}

impl Default for LevenbergMarquardtParams {
    fn default() -> Self {
        LevenbergMarquardtParams {
            common: NonlinearParams::default(),
            damping: Damping::Identity,
            lambda_initial: 1e-5,
            lambda_max: 1e10,
            lambda_min: 1e-12,
        }
    }
}

/// The Levenberg-Marquardt optimizer over a factor graph (see the module docs).
pub struct LevenbergMarquardt<'g> {
    engine: Engine<'g>,
    damper: Damper,
}

/// The damping of Levenberg-Marquardt and its rule (the module docs), apart from the engine it
/// steers: [`crate::Hybrid`] takes it over from Gauss-Newton.
pub(crate) struct Damper {
    lambda: f64,
    nu: f64,
    lambda_initial: f64,
    lambda_max: f64,
    lambda_min: f64,
    damping: Damping,
}

impl Damper {
    /// The damping at `params.lambda_initial`.
    pub(crate) fn new(params: &LevenbergMarquardtParams) -> Self {
        Damper {
            lambda: params.lambda_initial,
            lambda_initial: params.lambda_initial,
            nu: 2.0,
            lambda_max: params.lambda_max,
            lambda_min: params.lambda_min,
            damping: params.damping,
        }
    }

    /// Current damping `λ`.
    pub(crate) fn lambda(&self) -> f64 {
        self.lambda
    }

    /// One iteration on `e`: linearise, then damped steps until one lowers the error (or `λ`
    /// passes its limit). Returns the stop, if any, and the steps tried.
    pub(crate) fn iterate(
        &mut self,
        e: &mut Engine<'_>,
    ) -> Result<(Option<StopReason>, usize), SolverError> {
        let old = e.linearize()?;
        let mut inner = 0;
        let mut model = None;
        let stop = loop {
            inner += 1;
            let diagonal = self.damping == Damping::Diagonal;
            // a damped system that will not factorise (a pivot lost to rounding in a badly
            // scaled graph) is a step refused: more damping makes it better conditioned
            let factorized = match e.system.factorize_damped(self.lambda, diagonal) {
                Err(SolverError::Factorization(_)) => false,
                r => r.map(|_| true)?,
            };
            if factorized {
                let delta = e.system.solve();
                let g_dot = dot(e.system.gradient(), &delta);
                let d_norm = if diagonal {
                    e.system.damping_norm(&delta)
                } else {
                    delta.iter().map(|v| v * v).sum()
                };
                let predicted = 0.5 * (self.lambda * d_norm - g_dot);
                let new = e.evaluate_step(&delta)?;
                if new.is_finite() && new <= old && (predicted > 0.0 || new < old) {
                    // the model test only for a step taken at once with the usual damping
                    if inner == 1 && self.lambda <= self.lambda_initial {
                        model = Some((predicted, self.lambda * d_norm));
                    }
                    let rho = if predicted > 0.0 {
                        (old - new) / predicted
                    } else {
                        1.0
                    };
                    self.lambda = (self.lambda * 0.1f64.max(1.0 - (2.0 * rho - 1.0).powi(3)))
                        .max(self.lambda_min);
                    self.nu = 2.0;
                    e.accept(new);
                    break None;
                }
            }
            self.lambda *= self.nu;
            self.nu *= 2.0;
            if self.lambda > self.lambda_max {
                e.error = old;
                break Some(StopReason::DampingLimit);
            }
        };
        Ok((e.finish_iteration(old, stop, model), inner))
    }
}

impl<'g> LevenbergMarquardt<'g> {
    /// An optimizer of `graph` starting at `initial`.
    pub fn new(
        graph: &'g FactorGraph,
        initial: Values,
        params: LevenbergMarquardtParams,
    ) -> Result<Self, SolverError> {
        Self::with_system(graph, initial, params, None)
    }
    /// As [`LevenbergMarquardt::new`], reusing `previous`'s buffers and, when `graph` has the same shape, its
    /// analysis ([`LinearSystem::reanalyze`]); see [`LevenbergMarquardt::into_parts`].
    pub fn with_system(
        graph: &'g FactorGraph,
        initial: Values,
        params: LevenbergMarquardtParams,
        previous: Option<LinearSystem>,
    ) -> Result<Self, SolverError> {
        Ok(LevenbergMarquardt {
            damper: Damper::new(&params),
            engine: Engine::new(graph, initial, params.common, previous)?,
        })
    }
    /// Current damping `λ`.
    pub fn lambda(&self) -> f64 {
        self.damper.lambda()
    }
    /// The current estimate, consuming the optimizer.
    pub fn into_values(self) -> Values {
        self.engine.values
    }
    /// The estimate and the linear system, to hand to the next solve of a similar graph.
    pub fn into_parts(self) -> (Values, LinearSystem) {
        (self.engine.values, self.engine.system)
    }
}

impl Optimizer for LevenbergMarquardt<'_> {
    fn iterate(&mut self) -> Result<IterationRecord, SolverError> {
        if let Some(r) = stopped_record(&self.engine, self.damper.lambda()) {
            return Ok(r);
        }
        let (stop, inner) = self.damper.iterate(&mut self.engine)?;
        Ok(IterationRecord {
            iteration: self.engine.iterations,
            error: self.engine.error,
            parameter: self.damper.lambda(),
            inner_steps: inner,
            stop,
        })
    }
    impl_optimizer_accessors!();
}
