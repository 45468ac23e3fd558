//! The local solve of the staircase at one rank: Riemannian Newton (damped) on the product of
//! spheres for the rotation blocks, with the translations, from a starting point.

use super::relaxation::{rank_graph, rank_values, read_rank_values, PlanarPoseGraph};
use super::relaxation::{x_key, y_key};
use super::sphere::SphereVec;
use super::staircase::{err, to_blocks, to_columns, Columns};
use crate::{LinearSystem, SolverError};
use flatsam_factors::nalgebra::{DVector, SVector};
use flatsam_factors::{Key, Values, VectorVar};

/// Normal components `λ_i = ⟨Y_i, ∇_{Y_i} f⟩` of the Euclidean gradient at columns `ys`, `xs`.
fn normal_components(g: &PlanarPoseGraph, ys: &Columns, xs: &Columns) -> Vec<f64> {
    let mut lambda = vec![0.0; g.len()];
    for (&(i, j), (kappa, tau, r, t)) in g.ends().iter().zip(g.weights()) {
        let (wr2, wt2) = (4.0 * kappa, 2.0 * tau);
        for (y, x) in ys.iter().zip(xs) {
            let ry = r * y[i];
            let rr = y[j] - ry;
            lambda[j] += wr2 * rr.dot(&y[j]);
            lambda[i] -= wr2 * rr.dot(&ry);
            let ty = t * y[i];
            let rt = x[j] - x[i] - ty;
            lambda[i] -= wt2 * rt.dot(&ty);
        }
    }
    lambda
}

/// Riemannian Newton on the rank-`N/2` problem: the Gauss-Newton matrix of the (ambient-linear)
/// residuals is the exact Euclidean Hessian projected on the tangent spaces, and the sphere's
/// curvature adds `−λ_i I` on each rotation block. Where that Hessian is positive definite the
/// step is Newton's (quadratic convergence, where Gauss-Newton on the sphere only converges
/// linearly since its matrix overestimates the Hessian by `λ_i`); elsewhere it is the damped
/// Gauss-Newton step, a descent direction that walks away from saddles.
///
/// The damping `μ · max|H|` acts as a trust region: it falls fast while the quadratic model
/// predicts the decrease well, and rises (geometrically faster on repeated failures, and at least
/// to the step's own curvature) when it does not.
///
/// The relaxed cost is invariant to a global rotation, a null direction of the Hessian at the
/// optimum. At rank 1 that is the whole residual gauge (`X_0` anchors the translations), so `Y_0`
/// is held fixed too and the damping may vanish: a floor on it (needed to keep the null pivot
/// positive) sits far above the smallest eigenvalues of large graphs' Hessians (soft deformation
/// modes: on manhattan `1e-11 · max|H|` is about their size) and turns Newton's quadratic
/// convergence into a slow linear one. Pinning `Y_0` alone is no better, though: the step then
/// turns the poses far from pose 0 a lot, where the model is poor, so the rotation about `X_0`
/// that makes it the minimum-norm step is added back ([`add_gauge_turn`]). At higher ranks the
/// gauge (`O(r)` acting on the right as well) cannot be pinned by fixing one block, and the floor
/// stays.
fn local_solve_n<const N: usize>(
    g: &PlanarPoseGraph,
    ys: &Columns,
    xs: &Columns,
    max_iterations: usize,
    tolerance: f64,
) -> Result<(Columns, Columns, f64, usize), SolverError> {
    let n = g.len();
    let mut local = Local::<N>::new(g, ys, xs, tolerance)?;
    let mut it = 0;
    let mut converged = false;
    while it < max_iterations && !converged {
        it += 1;
        match local.iterate()? {
            Some(c) => converged = c,
            None => break,
        }
    }
    let (yb, xb) = read_rank_values::<N>(&local.values, n)?;
    Ok((to_columns(&yb), to_columns(&xb), local.f, it))
}

/// The state of [`local_solve_n`]: the rank-`N/2` problem, its estimate and the damping.
struct Local<'g, const N: usize> {
    g: &'g PlanarPoseGraph,
    graph: flatsam_factors::FactorGraph,
    values: Values,
    sys: LinearSystem,
    /// each pose's rotation block: its index and offset in the layout
    layout_y: Vec<(usize, usize)>,
    /// `Y_0` held fixed (rank 1), the gauge turn added back to each step
    pinned: bool,
    mu: f64,
    mu_floor: f64,
    f: f64,
    tolerance: f64,
    newton_shift: Vec<f64>,
    gn_shift: Vec<f64>,
}

/// What the undamped model of the matrix just factorised says of a step.
struct Model {
    /// the decrease it predicts
    predicted: f64,
    /// the damping (relative to the scale) equal to the step's curvature, which roughly halves it
    halving: f64,
}

impl<'g, const N: usize> Local<'g, N> {
    fn new(
        g: &'g PlanarPoseGraph,
        ys: &Columns,
        xs: &Columns,
        tolerance: f64,
    ) -> Result<Self, SolverError> {
        let n = g.len();
        let graph = rank_graph::<N>(g);
        let values = rank_values::<N>(&to_blocks(ys, n), &to_blocks(xs, n));
        let pinned = N == 2 && n > 1;
        let mut fixed: std::collections::BTreeSet<Key> = [x_key(0)].into_iter().collect();
        if pinned {
            fixed.insert(y_key(0));
        }
        let mut sys = LinearSystem::new(&graph, &values, &fixed, &crate::Ordering::Auto, 1)?;
        let layout_y: Vec<(usize, usize)> = sys
            .layout()
            .key_offsets()
            .filter(|(k, _)| k.chr() == 'Y')
            .map(|(k, off)| (k.index() as usize, off))
            .collect();
        let dim = sys.layout().dim();
        let f = sys.evaluate(&graph, &values)?;
        Ok(Local {
            g,
            graph,
            values,
            sys,
            layout_y,
            pinned,
            mu: 1e-10,
            mu_floor: if pinned { 1e-16 } else { 1e-11 },
            f,
            tolerance,
            newton_shift: vec![0.0; dim],
            gn_shift: vec![0.0; dim],
        })
    }

    /// One iteration: damped steps until one is accepted. `Some(converged)`, or `None` when no
    /// damping gave an acceptable step.
    fn iterate(&mut self) -> Result<Option<bool>, SolverError> {
        let n = self.g.len();
        let (yc, xc) = read_rank_values::<N>(&self.values, n)?;
        let lambda = normal_components(self.g, &to_columns(&yc), &to_columns(&xc));
        self.sys.linearize(&self.graph, &self.values)?;
        let scale = self
            .sys
            .hessian_values()
            .iter()
            .fold(0.0f64, |a, b| a.max(b.abs()))
            .max(1e-300);
        let mut growth = 10.0;
        for _ in 0..40 {
            // Newton's matrix where it is positive definite (near a minimum); Gauss-Newton's,
            // always a descent direction, elsewhere (it leaves saddles, Newton would approach them)
            let damping = self.mu * scale;
            self.fill_shifts(damping, &lambda);
            let newton = self.sys.factorize_shifted(&self.newton_shift)?;
            if !newton && !self.sys.factorize_shifted(&self.gn_shift)? {
                self.mu = (self.mu * growth).max(self.mu_floor);
                growth *= 2.0;
                continue;
            }
            let mut delta = self.sys.solve();
            let model = self.model(&delta, newton, damping, scale);
            // Newton's decrement: with barely any damping, the model's decrease measures the
            // distance to a critical point, accurately where a difference of costs is noise
            let critical = newton && self.mu <= 1e-7 && model.predicted <= self.tolerance * self.f;
            let cand = self.candidate(&mut delta)?;
            let fc = self.sys.evaluate(&self.graph, &cand)?;
            if fc <= self.f {
                let decrease = self.f - fc;
                self.values = cand;
                self.f = fc;
                let converged = critical
                    || (decrease <= self.tolerance * self.f
                        && self.mu <= 1e-7
                        && (newton || decrease <= 1e-15 * self.f));
                let rho = if model.predicted > 0.0 {
                    decrease / model.predicted
                } else {
                    0.0
                };
                self.update_damping(rho, model.halving);
                return Ok(Some(converged));
            }
            if critical {
                // the step is below the cost's rounding: this is the critical point
                return Ok(Some(true));
            }
            self.mu = (self.mu * growth).max(self.mu_floor).max(model.halving);
            growth *= 2.0;
        }
        Ok(None)
    }

    /// The diagonal shifts: the damping, less `λ_i` on the rotation blocks for Newton's matrix.
    fn fill_shifts(&mut self, damping: f64, lambda: &[f64]) {
        self.newton_shift.iter_mut().for_each(|s| *s = damping);
        self.gn_shift.iter_mut().for_each(|s| *s = damping);
        for &(i, off) in &self.layout_y {
            for s in &mut self.newton_shift[off..off + N - 1] {
                *s -= lambda[i];
            }
        }
    }

    /// The model of step `delta` under the matrix just factorised (Newton's or Gauss-Newton's),
    /// without its damping.
    fn model(&self, delta: &[f64], newton: bool, damping: f64, scale: f64) -> Model {
        let shift = if newton {
            &self.newton_shift
        } else {
            &self.gn_shift
        };
        let hd = self.sys.multiply(delta);
        let (mut predicted, mut curvature, mut length2) = (0.0, 0.0, 0.0);
        for (k, d) in delta.iter().enumerate() {
            let hk = hd[k] + (shift[k] - damping) * d;
            predicted -= d * (self.sys.gradient()[k] + 0.5 * hk);
            curvature += d * hk;
            length2 += d * d;
        }
        let halving = if length2 > 0.0 {
            (curvature / length2).max(0.0) / scale
        } else {
            0.0
        };
        Model { predicted, halving }
    }

    /// The estimate moved by `delta`, with the gauge turn added back when `Y_0` is pinned.
    fn candidate(&self, delta: &mut [f64]) -> Result<Values, SolverError> {
        let turn = if self.pinned {
            add_gauge_turn::<N>(&self.values, self.sys.layout(), delta)?
        } else {
            0.0
        };
        let mut cand = retract_exp::<N>(&self.values, self.sys.layout(), delta)?;
        if turn != 0.0 {
            let y0 = cand.get_mut::<SphereVec<N>>(y_key(0)).map_err(err)?;
            y0.0 = (y0.0 * turn.cos() + left_turn(&y0.0) * turn.sin()).normalize();
        }
        Ok(cand)
    }

    /// The damping after an accepted step of gain ratio `rho`.
    fn update_damping(&mut self, rho: f64, halving: f64) {
        if rho > 0.9 {
            self.mu = (self.mu * 1e-3).max(self.mu_floor);
        } else if rho > 0.75 {
            self.mu = (self.mu * 0.1).max(self.mu_floor);
        } else if rho < 0.25 {
            self.mu = (self.mu * 4.0).max(0.25 * halving);
        }
    }
}

/// `values` moved by the tangent step `delta` (layout coordinates), each sphere block along its
/// geodesic: `Y ← cos t · Y + sin t · v / t` with `v = B δ`, `t = ‖δ‖`. The normalising retraction
/// `(Y + v) / ‖Y + v‖` agrees to second order (so Newton's model is the same) but turns a tangent
/// step `t` into an angle `atan t`, short of it on the large rotation steps of the first
/// iterations; along the geodesic a rank-1 block turns by exactly `t`, as an angle would (and a
/// rotation added to every block by [`add_gauge_turn`] stays a rotation).
fn retract_exp<const N: usize>(
    values: &Values,
    layout: &crate::Layout,
    delta: &[f64],
) -> Result<Values, SolverError> {
    let mut cand = values.clone();
    let mut scaled = delta.to_vec();
    let mut geodesic = Vec::new();
    for (k, off) in layout.key_offsets() {
        if k.chr() != 'Y' {
            continue;
        }
        let d = &mut scaled[off..off + N - 1];
        let t = d.iter().map(|v| v * v).sum::<f64>().sqrt();
        if t < 1e-8 {
            continue;
        }
        if t < 1.4 {
            // the normalising retraction of `tan t / t · δ` is the geodesic step
            let c = t.tan() / t;
            d.iter_mut().for_each(|v| *v *= c);
        } else {
            let y = values.get::<SphereVec<N>>(k).map_err(err)?;
            let v = y.tangent_basis() * DVector::from_column_slice(d);
            let moved =
                y.0 * t.cos() + SVector::<f64, N>::from_column_slice(v.as_slice()) * (t.sin() / t);
            geodesic.push((k, moved.normalize()));
            d.iter_mut().for_each(|v| *v = 0.0);
        }
    }
    cand.retract_slices(layout.key_offsets(), &scaled)
        .map_err(err)?;
    for (k, y) in geodesic {
        cand.get_mut::<SphereVec<N>>(k).map_err(err)?.0 = y;
    }
    Ok(cand)
}

/// The generator of a global rotation applied to a stacked block: each column pair turned by 90°.
fn left_turn<const N: usize>(v: &SVector<f64, N>) -> SVector<f64, N> {
    let mut out = SVector::<f64, N>::zeros();
    for k in 0..N / 2 {
        out[2 * k] = -v[2 * k + 1];
        out[2 * k + 1] = v[2 * k];
    }
    out
}

/// With `Y_0` and `X_0` held fixed, `delta` is the step that leaves pose 0 where it is. The
/// relaxed cost is invariant to a global rotation about `X_0`, whose generator `ξ` (in tangent
/// coordinates: `Bᵢᵀ J Yᵢ` on each rotation, `J (Xᵢ − X₀)` on each translation, and a unit turn of
/// `Y_0`) the gradient is orthogonal to; adding `c ξ` with `c = −⟨δ, ξ⟩ / ⟨ξ, ξ⟩` gives the
/// minimum-norm step, the one Levenberg-Marquardt damping would pick on the unpinned problem.
/// It moves every pose a little rather than the far ones a lot, which keeps the large steps of the
/// first iterations where the quadratic model holds. Adds `c ξ` to `delta` and returns `c`, the
/// angle `Y_0` must turn by.
fn add_gauge_turn<const N: usize>(
    values: &Values,
    layout: &crate::Layout,
    delta: &mut [f64],
) -> Result<f64, SolverError> {
    let x0 = values.get::<VectorVar<N>>(x_key(0)).map_err(err)?.0;
    let mut xi = vec![0.0; delta.len()];
    for (k, off) in layout.key_offsets() {
        match k.chr() {
            'Y' => {
                let y = values.get::<SphereVec<N>>(k).map_err(err)?;
                let t = y.tangent_basis().transpose()
                    * DVector::from_column_slice(left_turn(&y.0).as_slice());
                xi[off..off + N - 1].copy_from_slice(t.as_slice());
            }
            _ => {
                let x = values.get::<VectorVar<N>>(k).map_err(err)?.0;
                xi[off..off + N].copy_from_slice(left_turn(&(x - x0)).as_slice());
            }
        }
    }
    // Y_0's own turn has unit norm (J Y_0 is a unit tangent vector)
    let xx = 1.0 + xi.iter().map(|v| v * v).sum::<f64>();
    let c = -xi.iter().zip(delta.iter()).map(|(a, b)| a * b).sum::<f64>() / xx;
    delta.iter_mut().zip(&xi).for_each(|(d, x)| *d += c * x);
    Ok(c)
}

pub(super) fn local_solve(
    g: &PlanarPoseGraph,
    ys: &Columns,
    xs: &Columns,
    max_iterations: usize,
    tolerance: f64,
) -> Result<(Columns, Columns, f64, usize), SolverError> {
    match ys.len() {
        1 => local_solve_n::<2>(g, ys, xs, max_iterations, tolerance),
        2 => local_solve_n::<4>(g, ys, xs, max_iterations, tolerance),
        3 => local_solve_n::<6>(g, ys, xs, max_iterations, tolerance),
        4 => local_solve_n::<8>(g, ys, xs, max_iterations, tolerance),
        r => Err(SolverError::Certification(format!(
            "rank {r} is not supported (1 to 4)"
        ))),
    }
}
