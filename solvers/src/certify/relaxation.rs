//! The planar pose graph in SE-Sync's form and its rank-`r` Burer-Monteiro factor graph.
//!
//! Each edge's information `Λ` (over `x, y, θ`) is reduced to a rotational weight `κ = Λ_θθ / 4`
//! and a translational weight `τ = tr(Λ_tt) / 4`, and the cost becomes
//!
//! ```text
//! f(R, t) = Σ_e κ_e ‖R_j − R_i R̃_e‖²_F + τ_e ‖t_j − t_i − R_i t̃_e‖²
//! ```
//!
//! These weights make `f` agree with the GTSAM error `½ Σ rᵀ Λ r` to second order at a consistent
//! graph when translation information is isotropic (`‖R(a) − R(b)‖²_F ≈ 2 (a − b)²`); cross terms
//! `Λ_xθ` are dropped. `f` is the cost that is relaxed and certified.
//!
//! Writing each rotation by its first column `c_i = (cos θ_i, sin θ_i)` (so `R_i t̃ = T(t̃) c_i`
//! with `T(t̃) = [[t̃_x, −t̃_y], [t̃_y, t̃_x]]`, and `‖R_j − R_i R̃‖²_F = 2 ‖c_j − R̃ c_i‖²`), `f` is
//! a quadratic form `f = ½ vᵀ M v` in `v = (t, c)` under the constraints `‖c_i‖ = 1`.
//! The rank-`r` relaxation replaces each `c_i` by a `2 × r` block `Y_i` with `‖Y_i‖_F = 1` (and
//! each `t_i` by a `2 × r` block `X_i`), the columns sharing the same quadratic form: at `r = 1` it
//! is the original problem, and for `r` large enough its minimum is the SDP relaxation's.

use super::sphere::SphereVec;
use crate::SolverError;
use flatsam_factors::nalgebra::{DMatrix, DVector, Matrix2, Matrix3, SVector};
use flatsam_factors::{
    Factor, FactorError, FactorGraph, Key, LinearizedFactor, Pose2, Values, VectorVar,
};

/// A relative-pose measurement between two poses, with its information over `(x, y, θ)`.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarEdge {
    /// The pose the measurement is taken from.
    pub i: Key,
    /// The pose measured.
    pub j: Key,
    /// The measured relative pose `x_i⁻¹ · x_j`.
    pub measured: Pose2,
    /// Information matrix over `(x, y, θ)`, in g2o order.
    pub information: Matrix3<f64>,
}

/// A connected planar pose graph with SE-Sync weights.
#[derive(Clone, Debug)]
pub struct PlanarPoseGraph {
    keys: Vec<Key>,
    edges: Vec<PlanarEdge>,
    /// Per edge: the node indices of its two poses (looked up once, not per use).
    ends: Vec<(usize, usize)>,
    /// Per edge: `(κ, τ, rotation R̃, T(t̃))`.
    weights: Vec<(f64, f64, Matrix2<f64>, Matrix2<f64>)>,
}

impl PlanarPoseGraph {
    /// From edges; the poses are the keys the edges touch. Errors if the graph is empty, not
    /// connected, or an information matrix has a non-positive rotational or translational part.
    pub fn new(edges: Vec<PlanarEdge>) -> Result<Self, SolverError> {
        if edges.is_empty() {
            return Err(SolverError::Certification(
                "the pose graph has no edges".into(),
            ));
        }
        // the keys sorted at once; each edge's ends found among them by bisection
        let mut keys: Vec<Key> = edges.iter().flat_map(|e| [e.i, e.j]).collect();
        keys.sort_unstable();
        keys.dedup();
        let node = |k: &Key| keys.binary_search(k).expect("every end is among the keys");
        let mut weights = Vec::with_capacity(edges.len());
        for (n, e) in edges.iter().enumerate() {
            let kappa = e.information[(2, 2)] / 4.0;
            let tau = (e.information[(0, 0)] + e.information[(1, 1)]) / 4.0;
            if !(kappa > 0.0 && tau > 0.0 && kappa.is_finite() && tau.is_finite()) {
                return Err(SolverError::Certification(format!(
                    "edge {n} ({} -> {}): information must have positive rotational and translational parts",
                    e.i, e.j
                )));
            }
            let r = e.measured.r.matrix();
            let t = e.measured.t;
            weights.push((kappa, tau, r, Matrix2::new(t.x, -t.y, t.y, t.x)));
        }
        // connectivity
        let mut parent: Vec<usize> = (0..keys.len()).collect();
        fn find(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let ends: Vec<(usize, usize)> = edges.iter().map(|e| (node(&e.i), node(&e.j))).collect();
        for &(i, j) in &ends {
            let (a, b) = (find(&mut parent, i), find(&mut parent, j));
            parent[a.max(b)] = a.min(b);
        }
        let roots = (0..keys.len())
            .filter(|&i| find(&mut parent, i) == i)
            .count();
        if roots > 1 {
            return Err(SolverError::Certification(format!(
                "the pose graph has {roots} disconnected components; certify each on its own"
            )));
        }
        Ok(PlanarPoseGraph {
            keys,
            edges,
            ends,
            weights,
        })
    }
    /// The poses, sorted; the first is the anchor of the gauge.
    pub fn keys(&self) -> &[Key] {
        &self.keys
    }
    /// The edges, in the order given.
    pub fn edges(&self) -> &[PlanarEdge] {
        &self.edges
    }
    /// Number of poses.
    pub fn len(&self) -> usize {
        self.keys.len()
    }
    /// Whether there are no poses.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }
    /// The node indices ([`PlanarPoseGraph::keys`]) of each edge's two poses, in edge order.
    pub(crate) fn ends(&self) -> &[(usize, usize)] {
        &self.ends
    }
    /// `(κ, τ)` of edge `e`.
    pub fn edge_weights(&self, e: usize) -> (f64, f64) {
        (self.weights[e].0, self.weights[e].1)
    }
    pub(crate) fn weights(&self) -> &[(f64, f64, Matrix2<f64>, Matrix2<f64>)] {
        &self.weights
    }
    /// The relaxed cost `f` at `poses` (a `Pose2` for every key).
    pub fn relaxed_cost(&self, poses: &Values) -> Result<f64, SolverError> {
        let mut f = 0.0;
        for (e, (kappa, tau, r, t)) in self.edges.iter().zip(&self.weights) {
            let pi = poses.get::<Pose2>(e.i).map_err(|s| fe(e.i, s))?;
            let pj = poses.get::<Pose2>(e.j).map_err(|s| fe(e.j, s))?;
            let ci = col(pi);
            let cj = col(pj);
            f += 2.0 * kappa * (cj - r * ci).norm_squared()
                + tau * (pj.t - pi.t - t * ci).norm_squared();
        }
        Ok(f)
    }
}

fn fe(k: Key, source: FactorError) -> SolverError {
    let _ = k;
    SolverError::Factor {
        index: usize::MAX,
        source,
    }
}

fn col(p: &Pose2) -> flatsam_factors::nalgebra::Vector2<f64> {
    flatsam_factors::nalgebra::Vector2::new(p.r.cos(), p.r.sin())
}

/// One stacked `2 × r` block per pose.
pub(crate) type Blocks = Vec<DVector<f64>>;

/// Internal keys of the relaxed problem: `Y_i` and `X_i` of pose `n`.
pub(crate) fn y_key(n: usize) -> Key {
    Key::symbol('Y', n as u64)
}
pub(crate) fn x_key(n: usize) -> Key {
    Key::symbol('X', n as u64)
}

/// Apply the 2 × 2 block `m` to each of the `N / 2` column pairs of a stacked `2 × r` block.
fn apply_pairs<const N: usize>(m: &Matrix2<f64>, y: &SVector<f64, N>) -> SVector<f64, N> {
    let mut out = SVector::<f64, N>::zeros();
    for k in 0..N / 2 {
        let (a, b) = (y[2 * k], y[2 * k + 1]);
        out[2 * k] = m[(0, 0)] * a + m[(0, 1)] * b;
        out[2 * k + 1] = m[(1, 0)] * a + m[(1, 1)] * b;
    }
    out
}

fn apply_pairs_matrix(m: &Matrix2<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
    let mut out = DMatrix::zeros(b.nrows(), b.ncols());
    for c in 0..b.ncols() {
        for k in 0..b.nrows() / 2 {
            let (x, y) = (b[(2 * k, c)], b[(2 * k + 1, c)]);
            out[(2 * k, c)] = m[(0, 0)] * x + m[(0, 1)] * y;
            out[(2 * k + 1, c)] = m[(1, 0)] * x + m[(1, 1)] * y;
        }
    }
    out
}

/// `2√κ (Y_j − R̃ Y_i)`.
pub(crate) struct RotationTerm<const N: usize> {
    keys: [Key; 2],
    w: f64,
    r: Matrix2<f64>,
}

/// `√(2τ) (X_j − X_i − T(t̃) Y_i)`.
pub(crate) struct TranslationTerm<const N: usize> {
    keys: [Key; 3],
    w: f64,
    t: Matrix2<f64>,
}

impl<const N: usize> Factor for RotationTerm<N> {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        N
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let yi = values.get::<SphereVec<N>>(self.keys[0])?;
        let yj = values.get::<SphereVec<N>>(self.keys[1])?;
        out.reset(&self.keys, N, &[N - 1, N - 1]);
        let r = (yj.0 - apply_pairs(&self.r, &yi.0)) * self.w;
        out.residual.copy_from_slice(r.as_slice());
        out.jacobians[0] = apply_pairs_matrix(&self.r, &yi.tangent_basis()) * (-self.w);
        out.jacobians[1] = yj.tangent_basis() * self.w;
        out.error = 0.5 * r.norm_squared();
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let yi = values.get::<SphereVec<N>>(self.keys[0])?;
        let yj = values.get::<SphereVec<N>>(self.keys[1])?;
        Ok(0.5 * ((yj.0 - apply_pairs(&self.r, &yi.0)) * self.w).norm_squared())
    }
}

impl<const N: usize> Factor for TranslationTerm<N> {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        N
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let xi = values.get::<VectorVar<N>>(self.keys[0])?;
        let xj = values.get::<VectorVar<N>>(self.keys[1])?;
        let yi = values.get::<SphereVec<N>>(self.keys[2])?;
        out.reset(&self.keys, N, &[N, N, N - 1]);
        let r = (xj.0 - xi.0 - apply_pairs(&self.t, &yi.0)) * self.w;
        out.residual.copy_from_slice(r.as_slice());
        out.jacobians[0] = DMatrix::identity(N, N) * (-self.w);
        out.jacobians[1] = DMatrix::identity(N, N) * self.w;
        out.jacobians[2] = apply_pairs_matrix(&self.t, &yi.tangent_basis()) * (-self.w);
        out.error = 0.5 * r.norm_squared();
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let xi = values.get::<VectorVar<N>>(self.keys[0])?;
        let xj = values.get::<VectorVar<N>>(self.keys[1])?;
        let yi = values.get::<SphereVec<N>>(self.keys[2])?;
        Ok(0.5 * ((xj.0 - xi.0 - apply_pairs(&self.t, &yi.0)) * self.w).norm_squared())
    }
}

/// The rank-`N/2` factor graph whose error is the relaxed cost `f` (each term `½‖r‖²`).
pub(crate) fn rank_graph<const N: usize>(g: &PlanarPoseGraph) -> FactorGraph {
    let mut fg = FactorGraph::new();
    for (&(i, j), (kappa, tau, r, t)) in g.ends.iter().zip(&g.weights) {
        fg.add(RotationTerm::<N> {
            keys: [y_key(i), y_key(j)],
            w: 2.0 * kappa.sqrt(),
            r: *r,
        });
        fg.add(TranslationTerm::<N> {
            keys: [x_key(i), x_key(j), y_key(i)],
            w: (2.0 * tau).sqrt(),
            t: *t,
        });
    }
    fg
}

/// Rank-`N/2` values from stacked blocks: `y[n]`, `x[n]` of length `N` each.
pub(crate) fn rank_values<const N: usize>(y: &[DVector<f64>], x: &[DVector<f64>]) -> Values {
    let mut v = Values::new();
    for (n, (yn, xn)) in y.iter().zip(x).enumerate() {
        let ys = SVector::<f64, N>::from_column_slice(yn.as_slice());
        let ys = SphereVec::new(ys).unwrap_or(SphereVec(SVector::<f64, N>::from_fn(|i, _| {
            if i == 0 {
                1.0
            } else {
                0.0
            }
        })));
        v.set(y_key(n), ys);
        v.set(
            x_key(n),
            VectorVar(SVector::<f64, N>::from_column_slice(xn.as_slice())),
        );
    }
    v
}

/// Read back the stacked blocks of a rank-`N/2` solution.
pub(crate) fn read_rank_values<const N: usize>(
    v: &Values,
    n: usize,
) -> Result<(Blocks, Blocks), SolverError> {
    let mut ys = Vec::with_capacity(n);
    let mut xs = Vec::with_capacity(n);
    for i in 0..n {
        let y = v
            .get::<SphereVec<N>>(y_key(i))
            .map_err(|s| fe(y_key(i), s))?;
        let x = v
            .get::<VectorVar<N>>(x_key(i))
            .map_err(|s| fe(x_key(i), s))?;
        ys.push(DVector::from_column_slice(y.0.as_slice()));
        xs.push(DVector::from_column_slice(x.0.as_slice()));
    }
    Ok((ys, xs))
}
