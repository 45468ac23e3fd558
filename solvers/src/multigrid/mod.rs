//! Conjugate gradients preconditioned by smoothed-aggregation algebraic multigrid: the linear
//! solver of graphs too large to factorise.
//!
//! # Why
//!
//! A direct factorisation of a planar graph's `H` costs `O(n^1.5)` flops and `O(n log n)` memory
//! even under nested dissection: from 100k to 1M poses the factor grows 14× and one factorisation
//! 28×. An iterative solver needs only products with `H`, which cost `O(nnz(H))`, and converges in
//! a number of iterations set by the preconditioner's quality. Multigrid makes that number nearly
//! independent of the graph's size.
//!
//! # Conjugate gradients
//!
//! For `A x = b` with `A` symmetric positive definite and a symmetric positive definite
//! preconditioner `M ≈ A⁻¹`, start from `x₀ = 0`, `r₀ = b`, `p₀ = z₀ = M r₀`; then
//!
//! ```text
//! α = rᵀz / pᵀAp,   x ← x + α p,   r ← r − α A p,   z = M r,   β = rᵀz_new / rᵀz,   p ← z + β p
//! ```
//!
//! until `‖r‖ ≤ tol · ‖b‖`. The error in the `A`-norm falls at least as
//! `2 ((√κ − 1)/(√κ + 1))^k` with `κ = κ(M A)`.
//!
//! # Smoothed aggregation (Vaněk, Mandel, Brezina 1996)
//!
//! The preconditioner `M` is one V-cycle of a hierarchy `A₀ = A, A₁, …, A_L`:
//!
//! 1. **Aggregates.** The variables (the *nodes*, each with its block of `d` unknowns) are grouped
//!    by their coupling graph: a node whose neighbours are all free seeds an aggregate of itself and
//!    its neighbours; each node left joins an aggregate of a neighbour; an isolated node is an
//!    aggregate of its own. Aggregates of a pose graph hold about five poses.
//! 2. **Tentative prolongator `P̂`.** The error a smoother cannot reduce is the smooth one, and on
//!    a pose graph the smoothest is a rigid motion of the whole graph (the gauge): its *near-null
//!    space* `B`, `k = 3` columns in SE(2). A global motion `ξ = (v, ω)` moves a pose `X = (R, t)`
//!    by `Ad(X⁻¹) ξ` in its tangent space (`X ⊕ δ = X Exp(δ)`) and a point `p` by `v + ω J p`.
//!    Restricted to an aggregate, `B` is orthonormalised (`B_a = Q_a R_a`): `Q_a` is `P̂`'s block
//!    and `R_a` the coarse level's near-null space, so a coarse node holds an aggregate's rigid
//!    motion.
//! 3. **Smoothing.** `P = (I − ω D⁻¹ A) P̂` with `D` the block diagonal of `A` and
//!    `ω = 4 / (3 ρ(D⁻¹ A))` (`ρ` by power iteration): it lowers the energy of the coarse basis
//!    functions, which is what makes the hierarchy converge in few cycles.
//! 4. **Galerkin coarse operator** `A_{l+1} = Pᵀ A_l P`, until a level has few nodes or stops
//!    shrinking; that level is factorised by sparse Cholesky.
//!
//! A V-cycle on level `l` runs `ν` sweeps of damped block Jacobi (`x ← x + ω D⁻¹(b − A x)`),
//! restricts the residual (`Pᵀ r`), cycles on level `l + 1`, prolongs its correction (`P x_c`)
//! and runs `ν` more sweeps. Pre- and post-smoothing are the same symmetric relaxation, so the
//! cycle is a symmetric positive definite `M`, as conjugate gradients need.
//!
//! # Storage
//!
//! When every node has the same dimension (a pose graph's `3`), the whole hierarchy lives in
//! dense blocks with one index per block (`galerkin.rs` builds it): the finest operator is
//! read straight from `H`'s lower triangle into blocks, and `A P̂`, `P` and `Pᵀ A P` are block
//! sparse products. Mixed nodes (poses and points) fall back to scalar columns. The cycle's
//! copies are in single precision; conjugate gradients multiply by the finest operator in double.
//! At the next factorisation the finest operator is rewritten in place on its pattern, and its
//! single-precision copy and smoother from it (`Multigrid::refresh_finest`): no second
//! operator is ever allocated. The build, the solve's peak of memory, frees each intermediate
//! (the tentative prolongator's scalar and block forms, `A P̂`) as soon as the next is made.
//!
//! # Inexact steps
//!
//! A nonlinear solver's system at a point of gradient `g` is solved to the relative residual
//! `max(tolerance, min(forcing, ‖g‖ / ‖g₀‖))` ([`MultigridParams::forcing`]): an inexact Newton
//! method (Dembo, Eisenstat and Steihaug 1982), whose steps tighten as the gradient falls. A
//! conjugate-gradient iterate from zero minimises the quadratic model over its Krylov space, so a
//! truncated step is still a descent step, and the predicted decrease `½(λ‖δ‖² − gᵀδ)` that
//! Levenberg-Marquardt reads off it still holds (`δᵀ(H + λI)δ = −gᵀδ` on a Krylov iterate).
//!
//! Every product is split by columns (rows of the symmetric matrix) over threads, and every sum
//! runs in a fixed order: the result is the same bit for bit whatever the thread count.

mod blocks;
mod cycle;
mod galerkin;
mod jacobi;
mod nullspace;
mod setup;
mod symmetric;

use jacobi::Jacobi;
pub(crate) use symmetric::{Full, Symmetric};

pub use nullspace::near_null_space;

use faer::sparse::SparseColMat;

/// Parameters of [`Multigrid`] and of its conjugate-gradient solve.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct MultigridParams {
    /// Stop when `‖b − A x‖ ≤ tolerance · ‖b‖`.
    pub tolerance: f64,
    /// Conjugate-gradient iterations at most.
    pub max_iterations: usize,
    /// A level with at most this many nodes is factorised directly.
    pub coarse_nodes: usize,
    /// Damped block-Jacobi sweeps before and after the coarse correction.
    pub sweeps: usize,
    /// Smooth the tentative prolongator (smoothed aggregation); `false` gives plain aggregation.
    pub smooth: bool,
    /// Store the cycle's operators and transfers in single precision: half the memory the
    /// cycle streams. Conjugate gradients keep the operator in double precision and, since the
    /// rounded cycle is not exactly symmetric, use the flexible (Polak-Ribière) update
    /// `β = r_newᵀ (z_new − z) / rᵀz`.
    pub single_precision: bool,
    /// The largest relative residual of a step of a nonlinear solver (the forcing term of an
    /// inexact Newton method, Dembo, Eisenstat and Steihaug 1982): the system at a point of
    /// gradient `g` is solved to `max(tolerance, min(forcing, ‖g‖ / ‖g₀‖))`, `g₀` the first
    /// gradient. Far from the minimum a step need not be exact to make progress; near it the
    /// bound falls with the gradient and the steps become exact. `forcing ≤ tolerance` makes
    /// every solve exact to `tolerance`.
    pub forcing: f64,
}

impl Default for MultigridParams {
    fn default() -> Self {
        MultigridParams {
            tolerance: 1e-6,
            max_iterations: 500,
            coarse_nodes: 1000,
            sweeps: 1,
            smooth: true,
            single_precision: true,
            forcing: 1e-3,
        }
    }
}

/// The outcome of one conjugate-gradient solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PcgOutcome {
    /// Iterations taken.
    pub iterations: usize,
    /// `‖b − A x‖ / ‖b‖` at the end.
    pub relative_residual: f64,
    /// Whether the tolerance was reached.
    pub converged: bool,
}

/// A level's operator or transfer: dense blocks when its pattern is made of them (pose graphs),
/// in double precision for the exact products of conjugate gradients and in single precision
/// for the cycle's; else scalar columns.
enum Operator {
    Blocks(blocks::BlockCols<f64>),
    Single(blocks::BlockCols<f32>),
    Scalar(SparseColMat<usize, f64>),
}

impl Operator {
    /// `m` as blocks of `rb × cb`, in single precision if `single`, if its pattern allows.
    fn blocks(m: &SparseColMat<usize, f64>, rb: usize, cb: usize, single: bool) -> Option<Self> {
        if single {
            blocks::BlockCols::from_csc(m, rb, cb).map(Operator::Single)
        } else {
            blocks::BlockCols::from_csc(m, rb, cb).map(Operator::Blocks)
        }
    }
    /// `m` as blocks of `rb × cb` if it can be, in single precision if `single`.
    fn new(
        m: SparseColMat<usize, f64>,
        rb: Option<usize>,
        cb: Option<usize>,
        single: bool,
    ) -> Self {
        match (rb, cb) {
            (Some(rb), Some(cb)) => Self::blocks(&m, rb, cb, single).unwrap_or(Operator::Scalar(m)),
            _ => Operator::Scalar(m),
        }
    }
    /// The cycle's operator of `m` (in single precision if `single`) and, if `exact` and the
    /// cycle's is rounded, its double-precision copy; scalar if `m` is not made of `d × d`
    /// blocks.
    fn pair(
        m: SparseColMat<usize, f64>,
        d: Option<usize>,
        exact: bool,
        single: bool,
    ) -> (Operator, Option<Operator>) {
        match d.and_then(|d| blocks::BlockCols::from_csc(&m, d, d)) {
            Some(b) => Self::pair_blocks(b, exact, single),
            None => (Operator::Scalar(m), None),
        }
    }
    /// [`Operator::pair`] of a matrix already in blocks.
    fn pair_blocks(
        b: blocks::BlockCols<f64>,
        exact: bool,
        single: bool,
    ) -> (Operator, Option<Operator>) {
        if single {
            let cycle = Operator::Single(b.convert());
            (cycle, exact.then_some(Operator::Blocks(b)))
        } else {
            (Operator::Blocks(b), None)
        }
    }
    /// A transfer in blocks, in single precision if `single`.
    fn from_blocks(b: blocks::BlockCols<f64>, single: bool) -> Self {
        if single {
            Operator::Single(b.convert())
        } else {
            Operator::Blocks(b)
        }
    }
    /// `y = Mᵀ x`.
    fn gather(&self, x: &[f64], y: &mut [f64], threads: usize) {
        match self {
            Operator::Blocks(b) => b.gather(x, y, threads),
            Operator::Single(b) => b.gather(x, y, threads),
            Operator::Scalar(m) => cycle::gather(m, x, y, threads),
        }
    }
    fn nnz(&self) -> usize {
        match self {
            Operator::Blocks(b) => b.nnz(),
            Operator::Single(b) => b.nnz(),
            Operator::Scalar(m) => m.compute_nnz(),
        }
    }
}

/// One level of the hierarchy: its operator, smoother and prolongator from the next coarser
/// level.
struct Level {
    /// The symmetric operator, for the cycle.
    a: Operator,
    /// On the finest level, the operator in double precision, for conjugate gradients' products.
    exact: Option<Operator>,
    jacobi: Jacobi,
    /// Prolongator from the next level (`n × n_c`), and its transpose (`n_c × n`).
    p: Operator,
    r: Operator,
    /// Cycle buffers: right-hand side, iterate, residual.
    b: Vec<f64>,
    x: Vec<f64>,
    res: Vec<f64>,
}

impl Level {
    /// A level of dimension `n` with zeroed cycle buffers.
    fn new(
        (a, exact): (Operator, Option<Operator>),
        jacobi: Jacobi,
        (p, r): (Operator, Operator),
        n: usize,
    ) -> Self {
        Level {
            a,
            exact,
            jacobi,
            p,
            r,
            b: vec![0.0; n],
            x: vec![0.0; n],
            res: vec![0.0; n],
        }
    }
}

/// The common dimension of the nodes at `offsets`, if they have one.
pub(crate) fn uniform(offsets: &[usize]) -> Option<usize> {
    let d = offsets.get(1)? - offsets[0];
    offsets.windows(2).all(|w| w[1] - w[0] == d).then_some(d)
}

/// A smoothed-aggregation hierarchy of a symmetric positive definite matrix, applied as the
/// preconditioner of conjugate gradients (see the module docs).
pub struct Multigrid {
    levels: Vec<Level>,
    coarse: cycle::CoarseSolver,
    params: MultigridParams,
    threads: usize,
    /// PCG buffers.
    work: [Vec<f64>; 5],
    /// The cycle's scratch vector.
    scratch: Vec<f64>,
}

impl std::fmt::Debug for Multigrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Multigrid(levels = {:?})", self.level_sizes())
    }
}

impl Multigrid {
    /// The hierarchy of `a` (symmetric positive definite, both triangles stored, rows sorted),
    /// whose unknowns are grouped into nodes at `offsets` (`offsets[u]..offsets[u + 1]`), with
    /// near-null space `near_null` (`n × k`, row-major; see [`near_null_space`]).
    pub fn new(
        a: SparseColMat<usize, f64>,
        offsets: Vec<usize>,
        near_null: &[f64],
        k: usize,
        params: MultigridParams,
        threads: usize,
    ) -> Result<Self, crate::SolverError> {
        Self::of(Full::Scalar(a), offsets, near_null, k, params, threads)
    }
    /// [`Multigrid::new`] of a full matrix in blocks or scalar columns.
    pub(crate) fn of(
        a: Full,
        offsets: Vec<usize>,
        near_null: &[f64],
        k: usize,
        params: MultigridParams,
        threads: usize,
    ) -> Result<Self, crate::SolverError> {
        setup::build(a, offsets, near_null, k, params, threads.max(1))
    }
    /// Dimension of each level, finest first, the directly factorised one last.
    pub fn level_sizes(&self) -> Vec<usize> {
        let mut s: Vec<usize> = self.levels.iter().map(|l| l.x.len()).collect();
        s.push(self.coarse.dim());
        s
    }
    /// Non-zeros of every level's operator, summed (the coarsest's factor included).
    pub fn nnz(&self) -> usize {
        self.levels
            .iter()
            .map(|l| {
                l.a.nnz()
                    + l.exact.as_ref().map_or(0, Operator::nnz)
                    + l.p.nnz()
                    + l.r.nnz()
                    + l.jacobi.inv.len()
            })
            .sum::<usize>()
            + self.coarse.nnz()
    }
    /// Replace the finest operator by `a`, of the same pattern, keeping the coarse levels: the
    /// cycle stays a symmetric positive definite preconditioner (of an operator it was not built
    /// from), and conjugate gradients stay exact to their tolerance, in a few more iterations
    /// when `a` differs little (the next linearisation, another damping). `a` must have the
    /// pattern of the operator the hierarchy was built from; it is handed back, and nothing
    /// changed, when the hierarchy is a single level or its size differs.
    pub fn update_finest(
        &mut self,
        a: SparseColMat<usize, f64>,
    ) -> Result<(), SparseColMat<usize, f64>> {
        self.update_finest_of(Full::Scalar(a))
            .map_err(|back| match back {
                Full::Scalar(a) => a,
                Full::Blocks(b) => b.to_csc(),
            })
    }
    /// [`Multigrid::update_finest`] with a full matrix in blocks or scalar columns.
    pub(crate) fn update_finest_of(&mut self, a: Full) -> Result<(), Full> {
        let Some(l0) = self.levels.first_mut() else {
            return Err(a);
        };
        let (rows, nnz) = match &a {
            Full::Scalar(m) => (m.nrows(), m.compute_nnz()),
            Full::Blocks(b) => (b.block_dims().0 * b.block_size().0, b.nnz()),
        };
        if rows != l0.x.len() || nnz != l0.a.nnz() {
            return Err(a);
        }
        let single = self.params.single_precision;
        // the old operators freed before their replacements are converted
        l0.exact = None;
        let empty = faer::sparse::SymbolicSparseColMat::new_checked(0, 0, vec![0], None, vec![]);
        l0.a = Operator::Scalar(SparseColMat::new(empty, Vec::new()));
        let offsets = std::mem::take(&mut l0.jacobi.offsets);
        let omega = l0.jacobi.omega;
        let blocks = a.into_blocks(l0.jacobi.dim);
        match blocks {
            Ok(b) => {
                l0.jacobi = galerkin::block_jacobi(&b, offsets);
                (l0.a, l0.exact) = Operator::pair_blocks(b, single, single);
            }
            Err(m) => {
                let (inv, start) = setup::block_inverses(&m, &offsets);
                l0.jacobi = Jacobi::new(offsets, inv, start);
                (l0.a, l0.exact) = Operator::pair(m, None, single, single);
            }
        }
        l0.jacobi.omega = omega;
        Ok(())
    }
    /// [`Multigrid::update_finest`] in place: `fill` writes the new finest operator into the
    /// block matrix the hierarchy holds (same pattern) and says whether it could; the cycle's
    /// single-precision copy and the smoother's inverses are then refreshed from it. No operator
    /// is allocated, so the old and the new one never live together. `false`, and nothing
    /// changed, when the finest level is not in blocks or `fill` refuses.
    pub(crate) fn refresh_finest(
        &mut self,
        fill: impl FnOnce(&mut blocks::BlockCols<f64>) -> bool,
    ) -> bool {
        let Some(l0) = self.levels.first_mut() else {
            return false;
        };
        let exact = match (&mut l0.exact, &mut l0.a) {
            (Some(Operator::Blocks(b)), Operator::Single(_)) | (None, Operator::Blocks(b)) => b,
            _ => return false,
        };
        if !fill(exact) {
            return false;
        }
        let b = match (&l0.exact, &mut l0.a) {
            (Some(Operator::Blocks(b)), Operator::Single(cycle)) => {
                if !cycle.copy_values(b) {
                    // a pattern the copy does not share: the caller replaces both
                    // (update_finest_of)
                    return false;
                }
                b
            }
            (None, Operator::Blocks(b)) => &*b,
            _ => return false,
        };
        let omega = l0.jacobi.omega;
        let offsets = std::mem::take(&mut l0.jacobi.offsets);
        l0.jacobi = galerkin::block_jacobi(b, offsets);
        l0.jacobi.omega = omega;
        true
    }
    /// Solve `A x = b` by preconditioned conjugate gradients from `x = 0` to the parameters'
    /// tolerance; `x` is overwritten.
    pub fn solve(&mut self, b: &[f64], x: &mut [f64]) -> PcgOutcome {
        cycle::pcg(self, b, x, self.params.tolerance)
    }
    /// [`Multigrid::solve`] to the relative residual `tolerance`.
    pub fn solve_to(&mut self, b: &[f64], x: &mut [f64], tolerance: f64) -> PcgOutcome {
        cycle::pcg(self, b, x, tolerance)
    }
}

#[cfg(test)]
mod tests;
