//! Graduated non-convexity (Yang, Antonante, Tzoumas & Carlone 2020): robust estimation that
//! needs no initial guess of which measurements are right.
//!
//! The robust cost `Σ ρ(r_f)` of the factors that may be outliers (truncated least squares or
//! Geman-McClure, [`GncKernel`]) is not convex; started from a wrong estimate, an M-estimator
//! settles in the basin the outliers dug. GNC starts from the plain least-squares solution and
//! follows a family of surrogates `ρ_μ` from a convex one to `ρ` itself:
//!
//! 1. solve with every weight 1 (the kernels [quadratic](GncKernel::set_quadratic));
//! 2. `μ₀` from the largest squared residual `r²_max` of each group (the surrogate then gives
//!    every factor some weight);
//! 3. solve the surrogate at `μ` from the previous solution (Levenberg-Marquardt on the kernel,
//!    i.e. the paper's weighted solve and weight update iterated to their fixed point);
//! 4. move `μ` one step (`× 1.4` for TLS, `÷ 1.4` for GM) and repeat 3, until every weight is 0 or
//!    1 within [`GncParams::weight_tolerance`] (TLS) or `μ` reached 1 (GM), or the step limit.
//!
//! Factors outside the groups are *known inliers* (odometry, by default in the callers) and keep
//! their own noise throughout. Each group has its own kernel, so factors of different dimension
//! get their own threshold `c̄²` (a χ² quantile of their dimension, [`chi2_quantile`]).

use crate::{
    LevenbergMarquardt, LevenbergMarquardtParams, LinearSystem, Optimizer, SolveReport, SolverError,
};
use flatsam_factors::{FactorGraph, GncKernel, GncLoss, Values};
use std::sync::Arc;

/// Factors that may be outliers, sharing one GNC kernel (which their noise models hold).
#[derive(Clone, Debug)]
pub struct GncGroup {
    /// The kernel in the factors' noise models.
    pub kernel: Arc<GncKernel>,
    /// The factors' indices in the graph.
    pub factors: Vec<usize>,
}

/// Parameters of [`graduated_non_convexity`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct GncParams {
    /// The solve at each `μ` (its `common.fixed` holds the gauge).
    pub inner: LevenbergMarquardtParams,
    /// The factor `μ` moves by at each step (> 1).
    pub mu_step: f64,
    /// Steps of `μ` at most.
    pub max_steps: usize,
    /// TLS stops when every weight is within this of 0 or 1.
    pub weight_tolerance: f64,
    /// Where the continuation starts.
    pub start: GncStart,
}

/// Where GNC's continuation starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GncStart {
    /// From the initial estimate: `μ₀` from its residuals, no least-squares solve first. For a
    /// graph whose initial estimate is its odometry (or a file's vertices), the outliers then
    /// start with the large residuals the odometry gives them, instead of the ones a
    /// least-squares solve, bent by them, leaves.
    #[default]
    Initial,
    /// From the plain least-squares solution (Yang et al.: no initial guess needed).
    LeastSquares,
}

impl Default for GncParams {
    fn default() -> Self {
        GncParams {
            inner: LevenbergMarquardtParams::default(),
            mu_step: 1.4,
            max_steps: 100,
            weight_tolerance: 1e-4,
            start: GncStart::Initial,
        }
    }
}

/// Why GNC stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize),
    serde(rename_all = "snake_case")
)]
pub enum GncStop {
    /// Every weight is 0 or 1 (TLS), or `μ` reached 1 (GM).
    Converged,
    /// [`GncParams::max_steps`] steps of `μ`.
    MaxSteps,
    /// No group has a factor: one plain solve.
    NoCandidates,
}

impl GncStop {
    /// A short name for reports.
    pub fn as_str(&self) -> &'static str {
        match self {
            GncStop::Converged => "converged",
            GncStop::MaxSteps => "step limit",
            GncStop::NoCandidates => "nothing doubted",
        }
    }
}

/// The result of [`graduated_non_convexity`].
#[derive(Clone, Debug)]
pub struct GncResult {
    /// The estimate.
    pub values: Values,
    /// The last solve (at the final `μ`), with the first solve's initial error (plain least
    /// squares at the initial estimate) and the timings of all solves.
    pub report: SolveReport,
    /// Per group, the final weight of each factor, in the group's order.
    pub weights: Vec<Vec<f64>>,
    /// Solves run (the least-squares one included).
    pub steps: usize,
    /// Levenberg-Marquardt iterations over all solves.
    pub inner_iterations: usize,
    /// Why it stopped.
    pub stop: GncStop,
}

/// The χ² quantile at probability `p` (in (0, 1)) for `dof ≥ 1` degrees of freedom: the inlier
/// threshold `c̄²` of a factor of that dimension.
pub fn chi2_quantile(dof: usize, p: f64) -> f64 {
    use statrs::distribution::{ChiSquared, ContinuousCDF};
    ChiSquared::new(dof.max(1) as f64)
        .map(|d| d.inverse_cdf(p.clamp(1e-12, 1.0 - 1e-12)))
        .unwrap_or(f64::NAN)
}

/// Squared whitened residuals of a group's factors at `values` (the kernel set quadratic for the
/// evaluation, then restored).
fn squared_residuals(
    graph: &FactorGraph,
    values: &Values,
    group: &GncGroup,
) -> Result<Vec<f64>, SolverError> {
    let mu = group.kernel.mu();
    group.kernel.set_quadratic();
    let r2 = group
        .factors
        .iter()
        .map(|&i| {
            let f = graph.get(i).ok_or(SolverError::Ordering(format!(
                "GNC group names factor {i}, the graph has {}",
                graph.len()
            )))?;
            f.error(values)
                .map(|e| 2.0 * e)
                .map_err(|source| SolverError::Factor { index: i, source })
        })
        .collect();
    if let Some(mu) = mu {
        group.kernel.set_mu(mu);
    }
    r2
}

/// One Levenberg-Marquardt solve from `values`, reusing `system`'s analysis.
fn solve(
    graph: &FactorGraph,
    values: Values,
    params: &LevenbergMarquardtParams,
    system: Option<LinearSystem>,
) -> Result<(Values, SolveReport, LinearSystem), SolverError> {
    let mut lm = LevenbergMarquardt::with_system(graph, values, params.clone(), system)?;
    let report = lm.optimize()?;
    let (values, system) = lm.into_parts();
    Ok((values, report, system))
}

/// Graduated non-convexity on `graph` from `initial` (see the module docs); the kernels of
/// `groups` are left at their final `μ`.
pub fn graduated_non_convexity(
    graph: &FactorGraph,
    initial: Values,
    groups: &[GncGroup],
    params: &GncParams,
) -> Result<GncResult, SolverError> {
    for g in groups {
        g.kernel.set_quadratic();
    }
    let (mut values, mut report, mut system) = match params.start {
        GncStart::LeastSquares => solve(graph, initial, &params.inner, None)?,
        GncStart::Initial => {
            let mut p = params.inner.clone();
            p.common.max_iterations = 0;
            solve(graph, initial, &p, None)?
        }
    };
    let (mut steps, mut inner) = (1, report.iterations);
    let (initial_error, mut timings) = (report.initial_error, report.timings);
    let weights_at = |values: &Values| -> Result<Vec<Vec<f64>>, SolverError> {
        groups
            .iter()
            .map(|g| {
                let mu = g.kernel.mu();
                Ok(squared_residuals(graph, values, g)?
                    .into_iter()
                    .map(|r2| mu.map_or(1.0, |mu| g.kernel.weight_at(mu, r2)))
                    .collect())
            })
            .collect()
    };
    if groups.iter().all(|g| g.factors.is_empty()) {
        let weights = weights_at(&values)?;
        return Ok(GncResult {
            values,
            report,
            weights,
            steps,
            inner_iterations: inner,
            stop: GncStop::NoCandidates,
        });
    }
    let mut mus = Vec::with_capacity(groups.len());
    for g in groups {
        let r2 = squared_residuals(graph, &values, g)?;
        let r2_max = r2.iter().copied().fold(0.0, f64::max);
        mus.push(g.kernel.initial_mu(r2_max));
    }
    let mut stop = GncStop::MaxSteps;
    // the weights at the current estimate and μ (the kernels keep the last solve's μ)
    let mut weights = Vec::new();
    while steps <= params.max_steps {
        for (g, &mu) in groups.iter().zip(&mus) {
            g.kernel.set_mu(mu);
        }
        let (v, r, s) = solve(graph, values, &params.inner, Some(system))?;
        (values, report, system) = (v, r, s);
        steps += 1;
        inner += report.iterations;
        timings += report.timings;
        report.initial_error = initial_error;
        report.timings = timings;
        weights = weights_at(&values)?;
        let done =
            groups
                .iter()
                .zip(&mus)
                .zip(&weights)
                .all(|((g, &mu), w)| match g.kernel.loss_kind() {
                    GncLoss::Tls => w.iter().all(|&w| w.min(1.0 - w) <= params.weight_tolerance),
                    GncLoss::GemanMcClure => g.kernel.at_end(mu),
                });
        if done {
            stop = GncStop::Converged;
            break;
        }
        for (g, mu) in groups.iter().zip(mus.iter_mut()) {
            *mu = g.kernel.next_mu(*mu, params.mu_step);
        }
    }
    if weights.is_empty() {
        // no step ran (max_steps = 0): the weights of the start
        weights = weights_at(&values)?;
    }
    Ok(GncResult {
        values,
        report,
        weights,
        steps,
        inner_iterations: inner,
        stop,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quantiles against tabulated values (χ²₀.₉₉: 6.635, 9.210, 11.345; χ²₀.₉₅(3) = 7.815).
    #[test]
    fn chi2_quantiles_match_the_tables() {
        for (dof, p, want) in [
            (1, 0.99, 6.635),
            (2, 0.99, 9.210),
            (3, 0.99, 11.345),
            (3, 0.95, 7.815),
            (6, 0.99, 16.812),
        ] {
            let got = chi2_quantile(dof, p);
            assert!((got - want).abs() < 1e-3, "{dof} {p}: {got}");
        }
    }
}
