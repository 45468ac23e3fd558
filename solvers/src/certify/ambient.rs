//! The relaxed cost as a quadratic form over the ambient coordinates `v = (t, c) ∈ ℝ⁴ⁿ`.
//!
//! The same two terms as the rank-`r` graph, but with each `c_i` a free vector of `ℝ²`: every
//! residual is linear, so linearising anywhere gives exactly `M` (the Hessian of `f = ½ vᵀ M v`)
//! and the gradient `M v`. The certificate, the chordal initialisation and the translation
//! subproblem all work on this form.

use super::relaxation::{x_key, PlanarPoseGraph};
use crate::{LinearSystem, Ordering, SolverError};
use flatsam_factors::nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use flatsam_factors::{Factor, FactorError, FactorGraph, Key, LinearizedFactor, Values, VectorVar};
use std::collections::BTreeSet;

/// One 2-vector per pose.
pub(crate) type PerPose = Vec<Vector2<f64>>;

pub(crate) fn c_key(n: usize) -> Key {
    Key::symbol('C', n as u64)
}

fn v2(values: &Values, k: Key) -> Result<Vector2<f64>, FactorError> {
    Ok(values.get::<VectorVar<2>>(k)?.0)
}

/// `w (c_j − R̃ c_i)`.
pub(crate) struct AmbientRotation {
    keys: [Key; 2],
    w: f64,
    r: Matrix2<f64>,
}

/// `w (x_j − x_i − T(t̃) c_i)`.
pub(crate) struct AmbientTranslation {
    keys: [Key; 3],
    w: f64,
    t: Matrix2<f64>,
}

fn m2(m: &Matrix2<f64>) -> DMatrix<f64> {
    DMatrix::from_column_slice(2, 2, m.as_slice())
}

impl Factor for AmbientRotation {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        2
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let r = (v2(values, self.keys[1])? - self.r * v2(values, self.keys[0])?) * self.w;
        out.reset(&self.keys, 2, &[2, 2]);
        out.residual.copy_from_slice(r.as_slice());
        out.jacobians[0] = m2(&(-self.r * self.w));
        out.jacobians[1] = DMatrix::identity(2, 2) * self.w;
        out.error = 0.5 * r.norm_squared();
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let r = (v2(values, self.keys[1])? - self.r * v2(values, self.keys[0])?) * self.w;
        Ok(0.5 * r.norm_squared())
    }
}

impl Factor for AmbientTranslation {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        2
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let (xi, xj, ci) = (
            v2(values, self.keys[0])?,
            v2(values, self.keys[1])?,
            v2(values, self.keys[2])?,
        );
        let r = (xj - xi - self.t * ci) * self.w;
        out.reset(&self.keys, 2, &[2, 2, 2]);
        out.residual.copy_from_slice(r.as_slice());
        out.jacobians[0] = DMatrix::identity(2, 2) * (-self.w);
        out.jacobians[1] = DMatrix::identity(2, 2) * self.w;
        out.jacobians[2] = m2(&(-self.t * self.w));
        out.error = 0.5 * r.norm_squared();
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let (xi, xj, ci) = (
            v2(values, self.keys[0])?,
            v2(values, self.keys[1])?,
            v2(values, self.keys[2])?,
        );
        Ok(0.5 * ((xj - xi - self.t * ci) * self.w).norm_squared())
    }
}

/// The ambient graph; with `rotations_only`, just the rotation terms (chordal initialisation).
pub(crate) fn ambient_graph(g: &PlanarPoseGraph, rotations_only: bool) -> FactorGraph {
    let mut fg = FactorGraph::new();
    for (&(i, j), (kappa, tau, r, t)) in g.ends().iter().zip(g.weights()) {
        fg.add(AmbientRotation {
            keys: [c_key(i), c_key(j)],
            w: 2.0 * kappa.sqrt(),
            r: *r,
        });
        if !rotations_only {
            fg.add(AmbientTranslation {
                keys: [x_key(i), x_key(j), c_key(i)],
                w: (2.0 * tau).sqrt(),
                t: *t,
            });
        }
    }
    fg
}

/// Ambient values from per-pose `c` and `x` 2-vectors.
pub(crate) fn ambient_values(c: &[Vector2<f64>], x: &[Vector2<f64>]) -> Values {
    let mut v = Values::new();
    for (n, (cn, xn)) in c.iter().zip(x).enumerate() {
        v.set(c_key(n), VectorVar(*cn));
        v.set(x_key(n), VectorVar(*xn));
    }
    v
}

/// The translations minimising `f` for fixed rotation columns `c` (with `x_0 = 0`): one exact
/// Gauss-Newton step of the linear least-squares problem.
pub(crate) struct TranslationSolver {
    graph: FactorGraph,
    system: LinearSystem,
}

impl TranslationSolver {
    pub fn new(g: &PlanarPoseGraph) -> Result<Self, SolverError> {
        let graph = ambient_graph(g, false);
        let n = g.len();
        let zeros = vec![Vector2::zeros(); n];
        let values = ambient_values(&zeros, &zeros);
        let mut fixed: BTreeSet<Key> = (0..n).map(c_key).collect();
        fixed.insert(x_key(0));
        let system = LinearSystem::new(&graph, &values, &fixed, &Ordering::Auto, 1)?;
        Ok(TranslationSolver { graph, system })
    }
    pub fn solve(&mut self, c: &[Vector2<f64>]) -> Result<Vec<Vector2<f64>>, SolverError> {
        let n = c.len();
        let zeros = vec![Vector2::zeros(); n];
        let values = ambient_values(c, &zeros);
        self.system.linearize(&self.graph, &values)?;
        self.system.factorize(0.0)?;
        let d = self.system.solve();
        let mut x = zeros;
        let layout = self.system.layout();
        for (k, off) in layout.key_offsets() {
            let idx = k.index() as usize;
            x[idx] = Vector2::new(d[off], d[off + 1]);
        }
        Ok(x)
    }
}

/// Evaluate `M v` for the ambient system, as per-pose `(x-part, c-part)` 2-vectors.
pub(crate) fn gradient_parts(
    system: &mut LinearSystem,
    graph: &FactorGraph,
    c: &[Vector2<f64>],
    x: &[Vector2<f64>],
) -> Result<(PerPose, PerPose), SolverError> {
    let values = ambient_values(c, x);
    system.linearize(graph, &values)?;
    let g = DVector::from_column_slice(system.gradient());
    let n = c.len();
    let mut gx = vec![Vector2::zeros(); n];
    let mut gc = vec![Vector2::zeros(); n];
    for (k, off) in system.layout().key_offsets() {
        let idx = k.index() as usize;
        let v = Vector2::new(g[off], g[off + 1]);
        if k.chr() == 'C' {
            gc[idx] = v;
        } else {
            gx[idx] = v;
        }
    }
    Ok((gx, gc))
}
