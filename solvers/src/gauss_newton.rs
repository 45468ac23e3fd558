//! Gauss-Newton: `δ = −H⁻¹ g` at every linearisation.
//!
//! Fast near the solution, unprotected far from it. Far from it, a full step can raise the error
//! and still lead somewhere better (the linearisation at the new point is a better model than the
//! one the step came from), so the iteration walks on through up to
//! [`GaussNewtonParams::max_uphill`] steps in a row that raise the error, keeping the best
//! estimate seen. If none of them gets below it (or a step's error is not finite), the best
//! estimate is restored and the optimizer stops with [`StopReason::ErrorIncreased`]; whatever
//! stops it, it returns the best estimate it saw. `max_uphill = 0` is the monotone method.
//! Levenberg-Marquardt never sees a singular system (its damping keeps `H + λI` positive
//! definite); Gauss-Newton and dogleg probe the first factorisation and report a singular `H` in
//! [`crate::SolveReport::rank_deficient`].

use crate::optimizer::{dot, impl_optimizer_accessors, stopped_record, Engine};
use crate::{IterationRecord, LinearSystem, NonlinearParams, Optimizer, SolverError, StopReason};
use flatsam_factors::{FactorGraph, Values};

/// Parameters of [`GaussNewton`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct GaussNewtonParams {
    /// Iteration limits, stopping rule, ordering and fixed variables, shared by the optimizers.
    pub common: NonlinearParams,
    /// Steps in a row that may raise the error before the best estimate is restored (see the
    /// module docs).
    pub max_uphill: usize,
}

impl Default for GaussNewtonParams {
    fn default() -> Self {
        GaussNewtonParams {
            common: NonlinearParams::default(),
            max_uphill: 3,
        }
    }
}

/// The Gauss-Newton optimizer over a factor graph (see the module docs).
pub struct GaussNewton<'g> {
    engine: Engine<'g>,
    walk: Walk,
}

/// Gauss-Newton's iteration and its walk uphill (the module docs), apart from the engine it
/// moves: [`crate::Hybrid`] runs it before Levenberg-Marquardt.
pub(crate) struct Walk {
    max_uphill: usize,
    /// Check the first step for a singular `H` ([`crate::SolveReport::rank_deficient`]): one
    /// product with `H`, which the hybrid, reporting as Levenberg-Marquardt does, leaves out.
    probe: bool,
    /// The best estimate and its error while the iteration walks uphill, and the steps taken.
    best: Option<(Values, f64)>,
    uphill: usize,
}

impl Walk {
    /// A walk that may take `max_uphill` steps in a row up, probing the first step for a
    /// singular `H` if `probe`.
    pub(crate) fn new(max_uphill: usize, probe: bool) -> Self {
        Walk {
            max_uphill,
            probe,
            best: None,
            uphill: 0,
        }
    }

    /// One Gauss-Newton iteration on `e`; returns the stop, if any. On
    /// [`StopReason::ErrorIncreased`] the engine holds the best estimate seen, at its error.
    pub(crate) fn iterate(
        &mut self,
        e: &mut Engine<'_>,
    ) -> Result<Option<StopReason>, SolverError> {
        let old = e.linearize()?;
        e.system.factorize(0.0)?;
        let delta = e.system.solve();
        if self.probe {
            e.note_step(&delta);
        }
        let new = e.evaluate_step(&delta)?;
        // the model's decrease for the Gauss-Newton step: −gᵀδ − ½ δᵀHδ = −½ gᵀδ
        let predicted = -0.5 * dot(e.system.gradient(), &delta);
        let mut model = None;
        let best_error = self.best.as_ref().map_or(old, |b| b.1);
        let stop = if !new.is_finite() {
            e.error = old;
            Some(StopReason::ErrorIncreased)
        } else if new > old * (1.0 + 1e-10) {
            if self.uphill < self.max_uphill {
                // walk on, remembering where the walk started
                if self.best.is_none() {
                    self.best = Some((e.values.clone(), old));
                }
                self.uphill += 1;
                e.accept(new);
                None
            } else {
                e.error = old;
                Some(StopReason::ErrorIncreased)
            }
        } else if new > old {
            // no progress within round-off: keep the estimate; the convergence test stops
            e.error = old;
            None
        } else {
            e.accept(new);
            model = Some((predicted, 0.0));
            None
        };
        if new < best_error {
            // below the best: the walk paid off
            self.best = None;
            self.uphill = 0;
        }
        let walking = self.best.is_some();
        // while walking uphill the decrease says nothing about convergence
        let stop = e.finish_iteration_if(old, stop, !walking, model);
        if stop.is_some() {
            if let Some(error) = self.restore_best(e) {
                // this iteration ends where the walk started
                if let Some(last) = e.errors.last_mut() {
                    *last = error;
                }
            }
        }
        Ok(stop)
    }

    /// Put the best estimate the walk kept while going uphill, if it is walking, back in `e`;
    /// returns its error.
    pub(crate) fn restore_best(&mut self, e: &mut Engine<'_>) -> Option<f64> {
        let (values, error) = self.best.take()?;
        self.uphill = 0;
        e.values = values;
        e.error = error;
        Some(error)
    }
}

impl<'g> GaussNewton<'g> {
    /// An optimizer of `graph` starting at `initial`.
    pub fn new(
        graph: &'g FactorGraph,
        initial: Values,
        params: GaussNewtonParams,
    ) -> Result<Self, SolverError> {
        Self::with_system(graph, initial, params, None)
    }
    /// As [`GaussNewton::new`], reusing `previous`'s buffers and, when `graph` has the same shape, its
    /// analysis ([`LinearSystem::reanalyze`]); see [`GaussNewton::into_parts`].
    pub fn with_system(
        graph: &'g FactorGraph,
        initial: Values,
        params: GaussNewtonParams,
        previous: Option<LinearSystem>,
    ) -> Result<Self, SolverError> {
        Ok(GaussNewton {
            engine: Engine::new(graph, initial, params.common, previous)?,
            walk: Walk::new(params.max_uphill, true),
        })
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

impl Optimizer for GaussNewton<'_> {
    fn iterate(&mut self) -> Result<IterationRecord, SolverError> {
        if let Some(r) = stopped_record(&self.engine, 0.0) {
            return Ok(r);
        }
        let stop = self.walk.iterate(&mut self.engine)?;
        Ok(IterationRecord {
            iteration: self.engine.iterations,
            error: self.engine.error,
            parameter: 0.0,
            inner_steps: 1,
            stop,
        })
    }
    impl_optimizer_accessors!();
}
