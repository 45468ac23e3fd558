//! The dual certificate of a candidate solution.
//!
//! For rotation columns `Y_i` (unit `2 × r` blocks) with optimal translations, the first-order
//! conditions of the relaxed problem give the Lagrange multipliers
//! `λ_i = ⟨Y_i, (Q Y)_i⟩_F`, and the certificate matrix is `S = Q − Λ ⊗ I₂`. In the ambient form,
//! `S ⪰ 0` iff `M − diag(0, Λ ⊗ I₂) ⪰ 0` (Schur complement over the translations), a sparse matrix
//! that faer's Cholesky can test directly. Weak duality holds for any `Λ`: with `μ = −λ_min(S)`,
//!
//! ```text
//! f* ≥ ½ (Σ λ_i − n · max(0, μ))
//! ```
//!
//! so the gap `f(Y) − that bound` is a rigorous bound on the suboptimality of the candidate for the
//! relaxed cost. `S` is singular at a critical point (the candidate and its 90° rotation are null
//! directions), so no Cholesky of `S + σI` with a tiny `σ` can be trusted; instead a strict Cholesky
//! of `S + σI` with a safe `σ` drives shift-invert Lanczos on the complement of those directions,
//! which gives the smallest eigenvalue there (accurately, since it is `1/θ − σ`) and, when it is
//! negative, its eigenvector: the direction that shows why the candidate is not optimal.

use super::ambient::{ambient_graph, ambient_values, gradient_parts};
use super::relaxation::{x_key, PlanarPoseGraph};
use crate::{LinearSystem, Ordering, SolverError};
use flatsam_factors::nalgebra::{DMatrix, Vector2};
use flatsam_factors::{FactorGraph, Key};
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

/// Parameters of the verification.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct CertifyParams {
    /// Certified when the duality gap is at most this fraction of the relaxed cost.
    pub relative_gap_tolerance: f64,
    /// Most Lanczos steps for the minimum eigenvalue (it stops earlier once converged).
    pub lanczos_steps: usize,
}

impl Default for CertifyParams {
    fn default() -> Self {
        CertifyParams {
            relative_gap_tolerance: 1e-6,
            lanczos_steps: 80,
        }
    }
}

/// The outcome of a verification.
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Certificate {
    /// Whether the duality gap is within [`CertifyParams::relative_gap_tolerance`] of the relaxed
    /// cost: the candidate is then globally optimal for the relaxed cost, to that tolerance.
    pub certified: bool,
    /// Relaxed cost `f` at the candidate (translations optimal for its rotations).
    pub relaxed_cost: f64,
    /// The dual value `½ Σ λ_i`.
    pub dual_value: f64,
    /// A rigorous lower bound on the relaxed problem's optimum.
    pub lower_bound: f64,
    /// `relaxed_cost − lower_bound`.
    pub duality_gap: f64,
    /// `duality_gap / |relaxed_cost|`.
    pub relative_gap: f64,
    /// The estimate of `λ_min(S)` the bound uses: the smaller of the block on the null
    /// directions and the (Lanczos) minimum on their complement, less their coupling.
    pub min_eigenvalue: f64,
    /// Per pose (in key order), the rotation part of the eigenvector of the most negative
    /// eigenvalue, when `S` is not positive semidefinite.
    #[cfg_attr(feature = "serde", serde(skip))]
    pub eigenvector: Option<Vec<Vector2<f64>>>,
    /// Rank of the candidate (columns of its blocks).
    pub rank: usize,
    /// Time the verification took (serialised as seconds).
    #[cfg_attr(
        feature = "serde",
        serde(rename = "seconds", serialize_with = "crate::serialize_seconds")
    )]
    pub time: Duration,
}

/// The ambient system of a graph, kept for repeated verifications.
pub(crate) struct Verifier {
    graph: FactorGraph,
    system: LinearSystem,
    n: usize,
}

impl Verifier {
    pub fn new(g: &PlanarPoseGraph) -> Result<Self, SolverError> {
        let graph = ambient_graph(g, false);
        let n = g.len();
        let zeros = vec![Vector2::zeros(); n];
        let values = ambient_values(&zeros, &zeros);
        let fixed: BTreeSet<Key> = [x_key(0)].into_iter().collect();
        let system = LinearSystem::new(&graph, &values, &fixed, &Ordering::Auto, 1)?;
        Ok(Verifier { graph, system, n })
    }

    /// Verify the rank-`r` candidate given by columns: `ys[k][n]`, `xs[k][n]` are the `k`-th
    /// column's rotation and translation 2-vectors of pose `n` (translations optimal).
    pub fn verify(
        &mut self,
        ys: &[Vec<Vector2<f64>>],
        xs: &[Vec<Vector2<f64>>],
        params: &CertifyParams,
    ) -> Result<Certificate, SolverError> {
        let t0 = Instant::now();
        let n = self.n;
        let (lambda, f) = self.multipliers(ys, xs)?;
        let dual = 0.5 * lambda.iter().sum::<f64>();
        let base = self.rotation_shift(&lambda);
        let scale = self.diagonal_scale();
        let tol = params.relative_gap_tolerance * f.abs().max(f64::MIN_POSITIVE);
        // At a critical point S has exact null directions: each column of the candidate and its
        // 90° rotation (the relaxed cost is invariant to a global rotation). Bound λ_min(S) by
        // the block on those directions, the rest (deflated shift-invert Lanczos) and their
        // coupling: λ_min(S) ≥ min(λ_min(S_NN), λ_min(S_⊥)) − ‖S_N⊥‖ (Weyl).
        let null = self.null_directions(ys, xs);
        let (l_nn, coupling) = self.null_block(&base, &null);
        let sigma = self.shift_to_definite(&base, scale)?;
        let dim = self.system.layout().dim();
        let system = &mut self.system;
        let (theta, vec) = lanczos_largest(dim, params.lanczos_steps, &null, |v| {
            let mut w = v.to_vec();
            system.solve_in_place(&mut w);
            w
        });
        let l_perp = 1.0 / theta - sigma;
        let min_eig = l_nn.min(l_perp) - coupling;
        let eigvec = (l_perp < 0.0).then(|| self.rotation_blocks(&vec));
        let mu = (-min_eig).max(0.0);
        let lower = dual - 0.5 * n as f64 * mu;
        let gap = f - lower;
        let certified = gap <= tol.max(0.0) + 1e-12 * f.abs();
        Ok(Certificate {
            certified,
            relaxed_cost: f,
            dual_value: dual,
            lower_bound: lower,
            duality_gap: gap,
            relative_gap: gap / f.abs().max(f64::MIN_POSITIVE),
            min_eigenvalue: min_eig,
            eigenvector: if certified { None } else { eigvec },
            rank: ys.len(),
            time: t0.elapsed(),
        })
    }

    /// The multipliers `λ_i = ⟨Y_i, ∇_{Y_i} f⟩` of the rotation blocks and the relaxed cost `f`
    /// at columns `ys`, `xs`.
    fn multipliers(
        &mut self,
        ys: &[Vec<Vector2<f64>>],
        xs: &[Vec<Vector2<f64>>],
    ) -> Result<(Vec<f64>, f64), SolverError> {
        let n = self.n;
        let mut lambda = vec![0.0; n];
        let mut f = 0.0;
        for (y, x) in ys.iter().zip(xs) {
            let (gx, gc) = gradient_parts(&mut self.system, &self.graph, y, x)?;
            for i in 0..n {
                lambda[i] += y[i].dot(&gc[i]);
                f += 0.5 * (x[i].dot(&gx[i]) + y[i].dot(&gc[i]));
            }
        }
        Ok((lambda, f))
    }

    /// The shift vector in layout coordinates: `−λ_i` on the rotation coordinates of pose `i`.
    fn rotation_shift(&self, lambda: &[f64]) -> Vec<f64> {
        let layout = self.system.layout();
        let mut base = vec![0.0; layout.dim()];
        for (k, off) in layout.key_offsets() {
            if k.chr() == 'C' {
                let l = lambda[k.index() as usize];
                base[off] = -l;
                base[off + 1] = -l;
            }
        }
        base
    }

    /// `S = H + diag(base)` on the `null` directions: its smallest eigenvalue there and the
    /// norm of its coupling to the rest, `‖S_N⊥‖` (Frobenius, an upper bound of the spectral).
    fn null_block(&self, base: &[f64], null: &[Vec<f64>]) -> (f64, f64) {
        let apply_s = |w: &[f64]| -> Vec<f64> {
            let mut y = self.system.multiply(w);
            y.iter_mut()
                .zip(w)
                .zip(base)
                .for_each(|((yi, wi), bi)| *yi += bi * wi);
            y
        };
        let sw: Vec<Vec<f64>> = null.iter().map(|w| apply_s(w)).collect();
        let k = null.len();
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let snn = DMatrix::from_fn(k, k, |i, j| {
            0.5 * (dot(&null[i], &sw[j]) + dot(&null[j], &sw[i]))
        });
        let l_nn = if k > 0 {
            snn.symmetric_eigenvalues().min()
        } else {
            f64::INFINITY
        };
        let coupling = sw
            .iter()
            .map(|v| {
                let mut r = v.clone();
                for w in null {
                    let c = dot(w, &r);
                    r.iter_mut().zip(w).for_each(|(a, b)| *a -= c * b);
                }
                dot(&r, &r)
            })
            .sum::<f64>()
            .sqrt();
        (l_nn, coupling)
    }

    /// The smallest shift `σ` of the sequence `1e-10 · scale · 4^k` that makes `S + σ I`
    /// positive definite; the system holds its factorisation.
    fn shift_to_definite(&mut self, base: &[f64], scale: f64) -> Result<f64, SolverError> {
        let mut sigma = 1e-10 * scale;
        for _ in 0..60 {
            let shifted: Vec<f64> = base.iter().map(|b| b + sigma).collect();
            if self.system.factorize_shifted(&shifted)? {
                return Ok(sigma);
            }
            sigma *= 4.0;
        }
        Err(SolverError::Certification(
            "could not find a shift making the certificate matrix positive definite".into(),
        ))
    }

    /// The rotation blocks of a vector in layout coordinates, one per pose.
    fn rotation_blocks(&self, v: &[f64]) -> Vec<Vector2<f64>> {
        let mut ev = vec![Vector2::zeros(); self.n];
        for (k, off) in self.system.layout().key_offsets() {
            if k.chr() == 'C' {
                ev[k.index() as usize] = Vector2::new(v[off], v[off + 1]);
            }
        }
        ev
    }

    /// Orthonormal null directions of `S` at a critical point, in layout coordinates.
    fn null_directions(&self, ys: &[Vec<Vector2<f64>>], xs: &[Vec<Vector2<f64>>]) -> Vec<Vec<f64>> {
        let layout = self.system.layout();
        let dim = layout.dim();
        let mut out: Vec<Vec<f64>> = Vec::new();
        for (y, x) in ys.iter().zip(xs) {
            for rot in [false, true] {
                let mut w = vec![0.0; dim];
                for (k, off) in layout.key_offsets() {
                    let i = k.index() as usize;
                    let v = if k.chr() == 'C' { y[i] } else { x[i] };
                    let v = if rot { Vector2::new(-v.y, v.x) } else { v };
                    w[off] = v.x;
                    w[off + 1] = v.y;
                }
                for q in &out {
                    let c: f64 = q.iter().zip(&w).map(|(a, b)| a * b).sum();
                    w.iter_mut().zip(q).for_each(|(a, b)| *a -= c * b);
                }
                let nrm = w.iter().map(|a| a * a).sum::<f64>().sqrt();
                if nrm > 1e-12 {
                    w.iter_mut().for_each(|a| *a /= nrm);
                    out.push(w);
                }
            }
        }
        out
    }

    fn diagonal_scale(&self) -> f64 {
        let dim = self.system.layout().dim();
        let h = self.system.hessian_values();
        let cp = self.system.pattern().col_ptr();
        (0..dim)
            .map(|c| h[cp[c]].abs())
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE)
    }
}

/// Lanczos with full reorthogonalisation: the largest eigenvalue of a symmetric operator on the
/// orthogonal complement of the orthonormal vectors `deflate`, and its Ritz vector. Stops when the
/// Ritz pair's residual `β_k |s_k|` falls below `1e-10 θ` (or after `max_steps`).
pub(crate) fn lanczos_largest(
    dim: usize,
    max_steps: usize,
    deflate: &[Vec<f64>],
    mut op: impl FnMut(&[f64]) -> Vec<f64>,
) -> (f64, Vec<f64>) {
    let m = max_steps.min(dim).max(1);
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let orthogonalize = |w: &mut [f64], basis: &[Vec<f64>]| {
        for d in basis {
            let c = dot(d, w);
            w.iter_mut().zip(d).for_each(|(x, y)| *x -= c * y);
        }
    };
    let mut start: Vec<f64> = (0..dim)
        .map(|i| ((i as f64 + 1.0) * 0.754_877_666_246_692_7).fract() - 0.5)
        .collect();
    orthogonalize(&mut start, deflate);
    let nrm = dot(&start, &start).sqrt();
    let mut q: Vec<Vec<f64>> = vec![start.iter().map(|v| v / nrm).collect()];
    let mut alpha: Vec<f64> = Vec::with_capacity(m);
    let mut beta: Vec<f64> = Vec::with_capacity(m);
    let ritz = |alpha: &[f64], beta: &[f64]| {
        let k = alpha.len();
        let t = DMatrix::from_fn(k, k, |i, j| {
            if i == j {
                alpha[i]
            } else if i + 1 == j {
                beta[i]
            } else if j + 1 == i {
                beta[j]
            } else {
                0.0
            }
        });
        let eig = t.symmetric_eigen();
        let (imax, theta) = eig
            .eigenvalues
            .iter()
            .copied()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .expect("at least one Lanczos step");
        (theta, eig.eigenvectors.column(imax).into_owned())
    };
    let (theta, s) = loop {
        let j = alpha.len();
        let mut w = op(&q[j]);
        let a = dot(&q[j], &w);
        alpha.push(a);
        // two passes of Gram-Schmidt against the deflated space and the Krylov basis
        for _ in 0..2 {
            orthogonalize(&mut w, deflate);
            orthogonalize(&mut w, &q);
        }
        let b = dot(&w, &w).sqrt();
        let (theta, s) = ritz(&alpha, &beta);
        let residual = b * s[s.len() - 1].abs();
        if j + 1 >= m || residual <= 1e-10 * theta.abs() || b <= 1e-300 {
            break (theta, s);
        }
        beta.push(b);
        q.push(w.iter().map(|v| v / b).collect());
    };
    let mut v = vec![0.0; dim];
    for (qi, si) in q.iter().zip(s.iter()) {
        v.iter_mut().zip(qi).for_each(|(x, y)| *x += si * y);
    }
    (theta, v)
}

/// A symmetric operator as a closure, for [`faer_largest`].
#[cfg(test)]
type Operator<'a> = &'a mut (dyn FnMut(&[f64]) -> Vec<f64> + Send);

/// The same as [`lanczos_largest`] through faer's Krylov-Schur partial eigensolver
/// (`faer::operator::eigen::partial_self_adjoint_eigen`, the largest-magnitude eigenpair; the
/// operators here are positive definite, so it is the largest), the deflated vectors projected
/// out of the operator. Kept beside the hand-written Lanczos to compare them (see the tests).
///
/// Measured on the bundled graphs' certificates (`solve --global`, release): the same
/// certificates to every printed digit (minimum eigenvalue, gap), but verification took 0.18 s /
/// 0.081 s / 0.125 s on intel / MIT / CSAIL against 0.011 s / 0.0023 s / 0.0037 s with the
/// hand-written Lanczos (17–35×): Krylov-Schur fills a subspace of at least 32 vectors before
/// it restarts, and each vector is a sparse triangular solve, where the Lanczos recurrence
/// stops as soon as its Ritz residual does (14 products against faer's 64 on the test's
/// spectrum); and with it, `solvers/tests/certify.rs`'s relaxation that is not tight
/// (`random_rotations_make_a_relaxation_that_is_not_tight`) failed. So the certificate keeps the
/// hand-written solver.
#[cfg(test)]
pub(crate) fn faer_largest(dim: usize, deflate: &[Vec<f64>], op: Operator<'_>) -> (f64, Vec<f64>) {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::matrix_free::LinOp;
    use faer::{Col, Mat, MatMut, MatRef, Par};
    use std::sync::Mutex;

    struct Projected<'a> {
        dim: usize,
        deflate: &'a [Vec<f64>],
        op: Mutex<Operator<'a>>,
    }
    impl std::fmt::Debug for Projected<'_> {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "Projected({})", self.dim)
        }
    }
    impl Projected<'_> {
        fn project(&self, v: &mut [f64]) {
            for d in self.deflate {
                let c: f64 = d.iter().zip(v.iter()).map(|(a, b)| a * b).sum();
                v.iter_mut().zip(d).for_each(|(x, y)| *x -= c * y);
            }
        }
    }
    impl LinOp<f64> for Projected<'_> {
        fn apply_scratch(&self, _: usize, _: Par) -> faer::dyn_stack::StackReq {
            faer::dyn_stack::StackReq::EMPTY
        }
        fn nrows(&self) -> usize {
            self.dim
        }
        fn ncols(&self) -> usize {
            self.dim
        }
        fn apply(&self, mut out: MatMut<'_, f64>, rhs: MatRef<'_, f64>, _: Par, _: &mut MemStack) {
            for j in 0..rhs.ncols() {
                let mut v: Vec<f64> = (0..self.dim).map(|i| rhs[(i, j)]).collect();
                self.project(&mut v);
                let mut w = (self.op.lock().expect("not poisoned"))(&v);
                self.project(&mut w);
                for (i, x) in w.into_iter().enumerate() {
                    out[(i, j)] = x;
                }
            }
        }
        fn conj_apply(&self, out: MatMut<'_, f64>, rhs: MatRef<'_, f64>, p: Par, s: &mut MemStack) {
            self.apply(out, rhs, p, s)
        }
    }
    let a = Projected {
        dim,
        deflate,
        op: Mutex::new(op),
    };
    let mut start: Vec<f64> = (0..dim)
        .map(|i| ((i as f64 + 1.0) * 0.754_877_666_246_692_7).fract() - 0.5)
        .collect();
    a.project(&mut start);
    let nrm = start.iter().map(|x| x * x).sum::<f64>().sqrt();
    let v0 = Col::<f64>::from_fn(dim, |i| start[i] / nrm);
    let params = faer::matrix_free::eigen::PartialEigenParams::default();
    let mut vecs = Mat::<f64>::zeros(dim, 1);
    let mut vals = [0.0f64];
    let mut mem = MemBuffer::new(
        faer::matrix_free::eigen::partial_self_adjoint_eigen_scratch(&a, 1, Par::Seq, params),
    );
    faer::matrix_free::eigen::partial_self_adjoint_eigen(
        vecs.as_mut(),
        &mut vals,
        &a,
        v0.as_ref(),
        1e-10,
        Par::Seq,
        MemStack::new(&mut mem),
        params,
    );
    (vals[0], (0..dim).map(|i| vecs[(i, 0)]).collect())
}

#[cfg(test)]
mod eigensolver_comparison {
    use super::{faer_largest, lanczos_largest};
    use nalgebra::{DMatrix, DVector};

    /// `A = Q diag(λ) Qᵀ` with a known spectrum: a cluster near the top (the hard case of the
    /// shift-invert operator: eigenvalues of `S + σI` near its smallest), one deflated direction
    /// holding the largest eigenvalue.
    #[test]
    fn faer_and_the_hand_written_lanczos_agree_on_a_known_spectrum() {
        let n = 400;
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let q = DMatrix::from_fn(n, n, |_, _| next()).qr().q();
        let lambda = DVector::from_fn(n, |i, _| match i {
            0 => 100.0,
            1 => 10.0,
            2 => 9.99,
            3 => 9.9,
            _ => 1.0 + (i as f64) / n as f64,
        });
        let a = &q * DMatrix::from_diagonal(&lambda) * q.transpose();
        let deflate = vec![q.column(0).iter().copied().collect::<Vec<f64>>()];
        let applies = std::sync::atomic::AtomicUsize::new(0);
        let mut op = |v: &[f64]| {
            applies.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            (&a * DVector::from_column_slice(v))
                .iter()
                .copied()
                .collect()
        };
        let (l_hand, _) = lanczos_largest(n, 300, &deflate, &mut op);
        let hand = applies.swap(0, std::sync::atomic::Ordering::Relaxed);
        let (l_faer, _) = faer_largest(n, &deflate, &mut op);
        let faer = applies.load(std::sync::atomic::Ordering::Relaxed);
        eprintln!(
            "largest after deflation: exact 10, hand-written {l_hand:.12} ({hand} products), faer {l_faer:.12} ({faer} products)"
        );
        assert!((l_hand - 10.0).abs() < 1e-8, "{l_hand}");
        assert!((l_faer - 10.0).abs() < 1e-8, "{l_faer}");
    }
}
