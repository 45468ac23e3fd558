//! Powell's dogleg: a trust-region blend of the Gauss-Newton and steepest-descent steps.
//!
//! With the Gauss-Newton step `δ_gn = −H⁻¹ g` and the Cauchy point `δ_sd = −α g`,
//! `α = gᵀg / gᵀHg`, the step inside the radius `Δ` is `δ_gn` if it fits, the scaled `δ_sd` if
//! even that leaves the region, and otherwise the point where the segment `δ_sd → δ_gn` crosses the
//! boundary. The gain ratio against the model decrease `−gᵀδ − ½ δᵀHδ` grows (`ϱ > ¾`) or shrinks
//! (`ϱ < ¼`) the radius; a rejected step shrinks it and reuses the factorisation.
//!
//! By default ([`DoglegParams::scaled`]) the region is a scaled one, `‖D δ‖ ≤ Δ` with
//! `D² = diag(H)` (Moré's scaling, as MINPACK's dogleg has it): the method runs in the
//! variables `y = D δ`, where the Cauchy point is `δ_sd = −α D⁻² g`, `α = gᵀD⁻²g / (D⁻²g)ᵀ H
//! (D⁻²g)`, a Jacobi-preconditioned steepest descent. In a pose graph the diagonal spans orders
//! of magnitude (headings against positions, a well-closed loop against a dangling chain), and
//! the plain Cauchy point follows the stiffest directions: from a dead-reckoned start of a
//! 3,000-pose grid graph the unscaled method crept along the region's boundary at a fixed
//! radius (3.2e6 after 100 iterations, as GTSAM's dogleg does under a loose gauge prior),
//! where the scaled one, like Levenberg-Marquardt, reaches a minimum (about 5.2e3).
//!
//! The first region is as wide as the first Gauss-Newton step ([`DoglegParams::radius_initial`]
//! infinite): from a good start the full steps go through and the method converges as
//! Gauss-Newton does (kitti_00 in 4 iterations where a unit first radius took 11, growing it
//! threefold per step); from a poor one the first rejections shrink the region to what the
//! model supports.

use crate::optimizer::{dot, impl_optimizer_accessors, stopped_record, Engine};
use crate::{IterationRecord, LinearSystem, NonlinearParams, Optimizer, SolverError, StopReason};
use flatsam_factors::{FactorGraph, Values};

/// Parameters of [`Dogleg`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct DoglegParams {
    /// Iteration limits, stopping rule, ordering and fixed variables, shared by the optimizers.
    pub common: NonlinearParams,
    /// Initial trust-region radius, in the region's norm; infinite (the default) for the
    /// length of the first Gauss-Newton step, so that the first step tried is that step.
    pub radius_initial: f64,
    /// Give up when the radius falls below this.
    pub radius_min: f64,
    /// Measure the region in the scaled norm `‖D δ‖`, `D² = diag(H)` (see the module docs);
    /// `false` is the plain norm `‖δ‖`, GTSAM's.
    pub scaled: bool,
}

impl Default for DoglegParams {
    fn default() -> Self {
        DoglegParams {
            common: NonlinearParams::default(),
            radius_initial: f64::INFINITY,
            radius_min: 1e-10,
            scaled: true,
        }
    }
}

/// Powell's dogleg optimizer over a factor graph (see the module docs).
pub struct Dogleg<'g> {
    engine: Engine<'g>,
    radius: f64,
    radius_min: f64,
    scaled: bool,
}

impl<'g> Dogleg<'g> {
    /// An optimizer of `graph` starting at `initial`.
    pub fn new(
        graph: &'g FactorGraph,
        initial: Values,
        params: DoglegParams,
    ) -> Result<Self, SolverError> {
        Self::with_system(graph, initial, params, None)
    }
    /// As [`Dogleg::new`], reusing `previous`'s buffers and, when `graph` has the same shape, its
    /// analysis ([`LinearSystem::reanalyze`]); see [`Dogleg::into_parts`].
    pub fn with_system(
        graph: &'g FactorGraph,
        initial: Values,
        params: DoglegParams,
        previous: Option<LinearSystem>,
    ) -> Result<Self, SolverError> {
        Ok(Dogleg {
            engine: Engine::new(graph, initial, params.common, previous)?,
            radius: params.radius_initial,
            radius_min: params.radius_min,
            scaled: params.scaled,
        })
    }
    /// Current trust-region radius (in the region's norm: scaled or plain).
    pub fn radius(&self) -> f64 {
        self.radius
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

/// The dogleg point of radius `r` between `sd` and `gn`.
fn blend(sd: &[f64], gn: &[f64], r: f64) -> Vec<f64> {
    let n_gn = dot(gn, gn).sqrt();
    if n_gn <= r {
        return gn.to_vec();
    }
    let n_sd = dot(sd, sd).sqrt();
    if n_sd >= r {
        return sd.iter().map(|v| v * r / n_sd).collect();
    }
    // ‖sd + β (gn − sd)‖ = r
    let d: Vec<f64> = gn.iter().zip(sd).map(|(g, s)| g - s).collect();
    let a = dot(&d, &d);
    let b = 2.0 * dot(sd, &d);
    let c = n_sd * n_sd - r * r;
    let beta = (-b + (b * b - 4.0 * a * c).max(0.0).sqrt()) / (2.0 * a);
    sd.iter().zip(&d).map(|(s, dd)| s + beta * dd).collect()
}

impl Optimizer for Dogleg<'_> {
    fn iterate(&mut self) -> Result<IterationRecord, SolverError> {
        if let Some(r) = stopped_record(&self.engine, self.radius) {
            return Ok(r);
        }
        let e = &mut self.engine;
        let old = e.linearize()?;
        e.system.factorize(0.0)?;
        let gn = e.system.solve();
        e.note_step(&gn);
        let g = e.system.gradient().to_vec();
        // the region's scale `D` (ones when plain); everything below in `y = D δ`
        let scale: Vec<f64> = if self.scaled {
            e.system.damping_diagonal().map(f64::sqrt).collect()
        } else {
            vec![1.0; g.len()]
        };
        // the Cauchy point along −D⁻²g, the steepest descent in `y`
        let p: Vec<f64> = g.iter().zip(&scale).map(|(v, d)| v / (d * d)).collect();
        let hp = e.system.multiply(&p);
        let php = dot(&p, &hp);
        let alpha = if php > 0.0 { dot(&g, &p) / php } else { 0.0 };
        let sd: Vec<f64> = p.iter().zip(&scale).map(|(v, d)| -alpha * v * d).collect();
        let gn_y: Vec<f64> = gn.iter().zip(&scale).map(|(v, d)| v * d).collect();
        let n_gn = dot(&gn_y, &gn_y).sqrt();
        if !self.radius.is_finite() {
            // the first region: the Gauss-Newton step's own length (a unit one if that step
            // is empty or not finite, which the halving below then ends)
            self.radius = if n_gn.is_finite() && n_gn > 0.0 {
                n_gn
            } else {
                1.0
            };
        }
        let mut inner = 0;
        let mut limited = false;
        let mut model = None;
        let stop = loop {
            inner += 1;
            let y = blend(&sd, &gn_y, self.radius);
            let norm = dot(&y, &y).sqrt();
            let step: Vec<f64> = y.iter().zip(&scale).map(|(v, d)| v / d).collect();
            let hs = e.system.multiply(&step);
            let predicted = -dot(&g, &step) - 0.5 * dot(&step, &hs);
            let new = e.evaluate_step(&step)?;
            let rho = if predicted > 0.0 {
                (old - new) / predicted
            } else {
                -1.0
            };
            if rho > 0.75 {
                self.radius = self.radius.max(3.0 * norm);
            } else if rho < 0.25 {
                self.radius *= 0.5;
            }
            if new.is_finite() && new <= old && (rho > 0.0 || new < old) {
                limited = norm < n_gn * (1.0 - 1e-12);
                model = Some((predicted, 0.0));
                e.accept(new);
                break None;
            }
            if self.radius < self.radius_min {
                e.error = old;
                break Some(StopReason::TrustRegionCollapsed);
            }
        };
        // a step cut short by the radius says nothing about convergence
        let stop = e.finish_iteration_if(old, stop, !limited, model);
        Ok(IterationRecord {
            iteration: e.iterations,
            error: e.error,
            parameter: self.radius,
            inner_steps: inner,
            stop,
        })
    }
    impl_optimizer_accessors!();
}
