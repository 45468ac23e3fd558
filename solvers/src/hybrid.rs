//! Gauss-Newton's full steps while they lead somewhere, Levenberg-Marquardt when they do not.
//!
//! Where the cost is nearly quadratic, the Gauss-Newton step `δ = −H⁻¹ g` is what every
//! trust-region method converges to, and taking it from the start saves the iterations a
//! damped method spends shrinking its damping: on MIT from the chordal start Levenberg-Marquardt
//! takes 13 iterations (its first steps rejected three times, then `λ` falling by at most a
//! factor of 10 per iteration) where Gauss-Newton takes 4. Far from the minimum a full step may
//! raise the error and still lead to a better linearisation (MIT's first step goes from 43.4 to
//! 272.9, the next to 20.62), so the steps are accepted on a nonmonotone rule, the one of
//! [`crate::GaussNewton`]: up to [`HybridParams::max_uphill`] steps in a row may raise the error
//! as long as one of them then gets below the best error seen.
//!
//! When the walk fails (that many steps up without getting below the best, a step whose error
//! is not finite, or an `H` that will not factorise), the best estimate is restored and the
//! iteration goes on from there as Levenberg-Marquardt ([`crate::LevenbergMarquardt`], from
//! [`HybridParams::lambda_initial`]), whose damping finds a decrease wherever there is one. So
//! the method is never worse off than Levenberg-Marquardt started from the best point the
//! walk reached, and on a graph where Gauss-Newton converges it is Gauss-Newton.
//!
//! The iterations' records carry `λ` once Levenberg-Marquardt has taken over, 0 before.

use crate::gauss_newton::Walk;
use crate::levenberg_marquardt::Damper;
use crate::optimizer::{impl_optimizer_accessors, stopped_record, Engine};
use crate::{
    Damping, IterationRecord, LevenbergMarquardtParams, LinearSystem, NonlinearParams, Optimizer,
    SolverError, StopReason,
};
use flatsam_factors::{FactorGraph, Values};

/// Parameters of [`Hybrid`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct HybridParams {
    /// Iteration limits, stopping rule, ordering and fixed variables, shared by the optimizers.
    pub common: NonlinearParams,
    /// Gauss-Newton steps in a row that may raise the error before Levenberg-Marquardt takes
    /// over from the best estimate (as [`crate::GaussNewtonParams::max_uphill`]).
    pub max_uphill: usize,
    /// Levenberg-Marquardt's damping matrix once it has taken over.
    pub damping: Damping,
    /// `λ` when Levenberg-Marquardt takes over.
    pub lambda_initial: f64,
    /// Give up ([`StopReason::DampingLimit`]) when `λ` grows past this.
    pub lambda_max: f64,
    /// `λ` never shrinks below this.
    pub lambda_min: f64,
}

impl Default for HybridParams {
    fn default() -> Self {
        let lm = LevenbergMarquardtParams::default();
        HybridParams {
            common: NonlinearParams::default(),
            max_uphill: crate::GaussNewtonParams::default().max_uphill,
            damping: lm.damping,
            lambda_initial: lm.lambda_initial,
            lambda_max: lm.lambda_max,
            lambda_min: lm.lambda_min,
        }
    }
}

/// Gauss-Newton, then Levenberg-Marquardt if Gauss-Newton's walk fails (see the module docs).
pub struct Hybrid<'g> {
    engine: Engine<'g>,
    walk: Walk,
    damper: Damper,
    /// Levenberg-Marquardt has taken over.
    damped: bool,
}

impl<'g> Hybrid<'g> {
    /// An optimizer of `graph` starting at `initial`.
    pub fn new(
        graph: &'g FactorGraph,
        initial: Values,
        params: HybridParams,
    ) -> Result<Self, SolverError> {
        Self::with_system(graph, initial, params, None)
    }

    /// As [`Hybrid::new`], reusing `previous`'s buffers and, when `graph` has the same shape,
    /// its analysis ([`LinearSystem::reanalyze`]); see [`Hybrid::into_parts`].
    pub fn with_system(
        graph: &'g FactorGraph,
        initial: Values,
        params: HybridParams,
        previous: Option<LinearSystem>,
    ) -> Result<Self, SolverError> {
        let lm = LevenbergMarquardtParams {
            damping: params.damping,
            lambda_initial: params.lambda_initial,
            lambda_max: params.lambda_max,
            lambda_min: params.lambda_min,
            ..Default::default()
        };
        Ok(Hybrid {
            engine: Engine::new(graph, initial, params.common, previous)?,
            walk: Walk::new(params.max_uphill, false),
            damper: Damper::new(&lm),
            damped: false,
        })
    }

    /// Whether Levenberg-Marquardt has taken over from Gauss-Newton.
    pub fn is_damped(&self) -> bool {
        self.damped
    }

    /// The current estimate, consuming the optimizer.
    pub fn into_values(self) -> Values {
        self.engine.values
    }

    /// The estimate and the linear system, to hand to the next solve of a similar graph.
    pub fn into_parts(self) -> (Values, LinearSystem) {
        (self.engine.values, self.engine.system)
    }

    fn parameter(&self) -> f64 {
        if self.damped {
            self.damper.lambda()
        } else {
            0.0
        }
    }
}

impl Optimizer for Hybrid<'_> {
    fn iterate(&mut self) -> Result<IterationRecord, SolverError> {
        if let Some(r) = stopped_record(&self.engine, self.parameter()) {
            return Ok(r);
        }
        let e = &mut self.engine;
        let (stop, inner) = if self.damped {
            self.damper.iterate(e)?
        } else {
            match self.walk.iterate(e) {
                // the walk failed: its best estimate is restored, from which the damped
                // iterations go on
                Ok(Some(StopReason::ErrorIncreased)) => {
                    self.damped = true;
                    let limit = e.iterations >= e.params.max_iterations;
                    e.stop = limit.then_some(StopReason::MaxIterations);
                    (e.stop, 1)
                }
                Ok(stop) => (stop, 1),
                // an `H` Gauss-Newton cannot factorise: damping regularises it, from the
                // best estimate if the walk was going uphill
                Err(SolverError::Factorization(_)) => {
                    self.walk.restore_best(e);
                    self.damped = true;
                    self.damper.iterate(e)?
                }
                Err(err) => return Err(err),
            }
        };
        Ok(IterationRecord {
            iteration: self.engine.iterations,
            error: self.engine.error,
            parameter: self.parameter(),
            inner_steps: inner,
            stop,
        })
    }
    impl_optimizer_accessors!();
}
