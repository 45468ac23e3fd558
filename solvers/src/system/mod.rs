//! The linear core every optimizer shares: layout, pattern, assembly, factorisation, solve.

use crate::backend::Backend;
use crate::hessian::{linearize_all, lower_block_pairs, renumbered_pairs};
pub use crate::timings::Timings;
use crate::{HessianPattern, Layout, LinearSolver, Ordering, SolverError, SparseCholesky};
use flatsam_factors::{FactorGraph, Key, LinearizedFactor, Values};
use std::collections::BTreeSet;
use std::time::Instant;

mod diagnose;

/// Lower bound of the Levenberg-Marquardt scaling `D = diag(H)`.
const MIN_DIAGONAL: f64 = 1e-6;

/// The normal equations of a graph on a fixed pattern, refilled at each linearisation point.
pub struct LinearSystem {
    layout: Layout,
    /// The graph's shape: the blocks' dims and the block pattern of `H` in key order (see
    /// [`LinearSystem::reanalyze`]).
    shape: Shape,
    ordering: Ordering,
    /// Block elimination order (blocks of the key-ordered layout).
    order: Vec<usize>,
    pattern: HessianPattern,
    solver: LinearSolver,
    backend: Backend,
    lins: Vec<LinearizedFactor>,
    h: Vec<f64>,
    g: Vec<f64>,
    diag_pos: Vec<usize>,
    diag: Vec<f64>,
    errors: Vec<f64>,
    threads: usize,
    reused: bool,
    /// Time spent in each stage since the system was built.
    pub timings: Timings,
}

/// The shape of a graph on a layout: the blocks' dims and the block pattern of `H`
/// ([`lower_block_pairs`]). The ordering and the symbolic factorisation depend on nothing else.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
struct Shape {
    dims: Vec<usize>,
    pairs: Vec<u64>,
}

impl Shape {
    fn new(graph: &FactorGraph, layout: &Layout) -> Self {
        Shape {
            dims: layout.dims().to_vec(),
            pairs: lower_block_pairs(graph, layout),
        }
    }
}

/// The allocations a system hands to the next one.
#[derive(Default)]
struct Buffers {
    lins: Vec<LinearizedFactor>,
    errors: Vec<f64>,
    h: Vec<f64>,
    g: Vec<f64>,
    diag: Vec<f64>,
}

impl Buffers {
    /// `previous`'s buffers, and its order and symbolic factorisation when the new system has
    /// the same `shape` and `ordering` and is factorised too.
    #[allow(clippy::type_complexity)]
    fn take(
        previous: Option<LinearSystem>,
        shape: &Shape,
        ordering: &Ordering,
        iterative: bool,
    ) -> (Option<(Vec<usize>, Box<SparseCholesky>)>, Buffers) {
        let Some(p) = previous else {
            return (None, Buffers::default());
        };
        let buffers = Buffers {
            lins: p.lins,
            errors: p.errors,
            h: p.h,
            g: p.g,
            diag: p.diag,
        };
        let reusable = p.shape == *shape
            && p.ordering == *ordering
            && !iterative
            && !matches!(ordering, Ordering::Custom(_) | Ordering::EliminateFirst(_));
        match p.backend {
            Backend::Direct(c) if reusable => (Some((p.order, c)), buffers),
            _ => (None, buffers),
        }
    }
}

/// The block order of a new analysis: `ordering`'s, or for conjugate gradients, which need no
/// fill-reducing order but neighbours close in memory, Cuthill-McKee's.
fn block_order(
    ordering: &Ordering,
    iterative: bool,
    natural: &Layout,
    shape: &Shape,
) -> Result<Vec<usize>, SolverError> {
    if iterative {
        let (ptr, idx) = crate::hessian::adjacency_from_lower_pairs(natural.len(), &shape.pairs);
        Ok(crate::ordering::locality::cuthill_mckee(&ptr, &idx))
    } else {
        ordering.block_order_from_pairs(natural, || &shape.pairs)
    }
}

impl std::fmt::Debug for LinearSystem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "LinearSystem(dim = {}, nnz(H) = {})",
            self.layout.dim(),
            self.pattern.nnz()
        )
    }
}

impl LinearSystem {
    /// Analyse `graph` once: which variables are estimated, the pattern of `H`, the elimination
    /// ordering and the symbolic factorisation.
    pub fn new(
        graph: &FactorGraph,
        values: &Values,
        fixed: &BTreeSet<Key>,
        ordering: &Ordering,
        threads: usize,
    ) -> Result<Self, SolverError> {
        Self::build(
            graph,
            values,
            fixed,
            ordering,
            &LinearSolver::Cholesky,
            threads,
            None,
        )
    }

    /// As [`LinearSystem::new`], solved by `solver` (the optimizers' choice,
    /// [`crate::NonlinearParams::linear_solver`]).
    pub fn with_solver(
        graph: &FactorGraph,
        values: &Values,
        fixed: &BTreeSet<Key>,
        ordering: &Ordering,
        solver: &LinearSolver,
        threads: usize,
    ) -> Result<Self, SolverError> {
        Self::build(graph, values, fixed, ordering, solver, threads, None)
    }

    /// The system of another graph, reusing what it can of `self`: its buffers always, and its
    /// ordering and symbolic factorisation when the new graph has the same shape — variables of
    /// the same dimensions at the same places in key order, coupled in the same pairs, whatever
    /// their names and however the factors are listed. A window that slid by one pose without
    /// changing shape is the typical case. A [`Ordering::Custom`] or [`Ordering::EliminateFirst`]
    /// ordering names keys, so it is recomputed.
    pub fn reanalyze(
        self,
        graph: &FactorGraph,
        values: &Values,
        fixed: &BTreeSet<Key>,
        ordering: &Ordering,
        threads: usize,
    ) -> Result<Self, SolverError> {
        let solver = self.solver.clone();
        self.reanalyze_with(graph, values, fixed, ordering, &solver, threads)
    }

    /// [`LinearSystem::reanalyze`], solved by `solver`.
    pub(crate) fn reanalyze_with(
        self,
        graph: &FactorGraph,
        values: &Values,
        fixed: &BTreeSet<Key>,
        ordering: &Ordering,
        solver: &LinearSolver,
        threads: usize,
    ) -> Result<Self, SolverError> {
        Self::build(graph, values, fixed, ordering, solver, threads, Some(self))
    }

    /// Whether the last [`LinearSystem::reanalyze`] (or `new`) found the previous analysis reusable.
    pub fn reused_analysis(&self) -> bool {
        self.reused
    }

    fn build(
        graph: &FactorGraph,
        values: &Values,
        fixed: &BTreeSet<Key>,
        ordering: &Ordering,
        solver: &LinearSolver,
        threads: usize,
        previous: Option<LinearSystem>,
    ) -> Result<Self, SolverError> {
        let t0 = Instant::now();
        let natural = Layout::new(graph, values, fixed)?;
        let shape = Shape::new(graph, &natural);
        let multigrid = solver.multigrid(natural.dim());
        let (previous, mut buffers) =
            Buffers::take(previous, &shape, ordering, multigrid.is_some());
        let reused = previous.is_some();
        let (order, chol) = match previous {
            Some((order, chol)) => (order, Some(chol)),
            None => (
                block_order(ordering, multigrid.is_some(), &natural, &shape)?,
                None,
            ),
        };
        // lay the tangent vector out in elimination order: no permutation at factorisation time
        let layout = natural.permuted(&order);
        let mut position = vec![0; order.len()];
        for (i, &b) in order.iter().enumerate() {
            position[b] = i;
        }
        let pattern = HessianPattern::from_lower_pairs(
            graph,
            &layout,
            &renumbered_pairs(&shape.pairs, &position),
        );
        let backend = Backend::new(chol, multigrid, &pattern, &layout, threads.max(1))?;
        let n = layout.dim();
        let diag_pos = pattern.diagonal_positions();
        let nnz = pattern.nnz();
        for (v, len) in [
            (&mut buffers.h, nnz),
            (&mut buffers.g, n),
            (&mut buffers.diag, n),
        ] {
            v.clear();
            v.resize(len, 0.0);
        }
        Ok(LinearSystem {
            layout,
            shape,
            ordering: ordering.clone(),
            order,
            pattern,
            solver: solver.clone(),
            backend,
            lins: buffers.lins,
            h: buffers.h,
            g: buffers.g,
            diag_pos,
            diag: buffers.diag,
            errors: buffers.errors,
            threads: threads.max(1),
            reused,
            timings: Timings {
                setup: t0.elapsed(),
                ..Default::default()
            },
        })
    }
    /// The estimated variables, laid out in elimination order.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }
    /// The sparsity pattern of `H`.
    pub fn pattern(&self) -> &HessianPattern {
        &self.pattern
    }
    /// Non-zeros of the Cholesky factor, or of the multigrid hierarchy (every level's operator
    /// and prolongators) when the system is solved iteratively.
    pub fn factor_nnz(&self) -> usize {
        self.backend.nnz()
    }
    /// Whether the system is solved by multigrid-preconditioned conjugate gradients.
    pub fn is_iterative(&self) -> bool {
        matches!(self.backend, Backend::Iterative(_))
    }
    /// Give an iterative system its near-null space (`layout().dim() × k`, row-major, see
    /// [`crate::multigrid::near_null_space`]) instead of the one read off the values at each
    /// linearisation; a direct system ignores it.
    pub fn set_near_null_space(&mut self, b: Vec<f64>, k: usize) {
        if let Backend::Iterative(it) = &mut self.backend {
            it.set_near_null(b, k);
        }
    }
    /// What conjugate gradients did since the system was built (iterative systems only).
    pub fn iterative_report(&self) -> Option<crate::backend::IterativeReport> {
        match &self.backend {
            Backend::Direct(_) => None,
            Backend::Iterative(it) => Some(it.report.clone()),
        }
    }
    /// The last conjugate-gradient solve's outcome (iterative systems only).
    pub fn last_pcg(&self) -> Option<crate::PcgOutcome> {
        match &self.backend {
            Backend::Direct(_) => None,
            Backend::Iterative(it) => Some(it.last),
        }
    }
    /// The gradient `g = Σ_f A_fᵀ b_f` at the last linearisation.
    pub fn gradient(&self) -> &[f64] {
        &self.g
    }
    /// Lower-triangle values of `H` (undamped after [`LinearSystem::linearize`]).
    pub fn hessian_values(&self) -> &[f64] {
        &self.h
    }

    /// Linearise every factor at `values` and assemble `H`, `g`. Returns the error at `values`.
    pub fn linearize(&mut self, graph: &FactorGraph, values: &Values) -> Result<f64, SolverError> {
        let t0 = Instant::now();
        self.h.iter_mut().for_each(|v| *v = 0.0);
        self.g.iter_mut().for_each(|v| *v = 0.0);
        let (pattern, h, g, threads) = (&self.pattern, &mut self.h, &mut self.g, self.threads);
        let (err, scattering) =
            linearize_all(graph, values, &mut self.lins, threads, |first, lins| {
                pattern.scatter_batch(first, lins, h, g, threads)
            })?;
        let t1 = Instant::now() - scattering;
        for (d, &p) in self.diag.iter_mut().zip(&self.diag_pos) {
            *d = self.h[p];
        }
        if let Backend::Iterative(it) = &mut self.backend {
            it.linearized(&self.layout, values);
        }
        let t2 = Instant::now();
        self.timings.linearize += t1 - t0;
        self.timings.assemble += t2 - t1;
        if !err.is_finite() {
            return Err(SolverError::NonFinite);
        }
        Ok(err)
    }

    /// Factorise `H` (Gauss-Newton).
    pub fn factorize(&mut self, lambda: f64) -> Result<(), SolverError> {
        self.factorize_damped(lambda, false)
    }

    /// Factorise `H + λ D` with `D = I`, or `D = diag(H)` clamped below when `diagonal`.
    pub fn factorize_damped(&mut self, lambda: f64, diagonal: bool) -> Result<(), SolverError> {
        let t0 = Instant::now();
        let mut max_diag = 0.0f64;
        for (&p, &d) in self.diag_pos.iter().zip(&self.diag) {
            let damped = if diagonal {
                d + lambda * d.max(MIN_DIAGONAL)
            } else {
                d + lambda
            };
            self.h[p] = damped;
            max_diag = max_diag.max(damped.abs());
        }
        let r = self.backend.factorize(&self.h, max_diag);
        // keep `h` undamped for products and diagnostics
        for (&p, &d) in self.diag_pos.iter().zip(&self.diag) {
            self.h[p] = d;
        }
        self.timings.factorize += t0.elapsed();
        r
    }

    /// Factorise `H + diag(shift)` (`shift` in layout coordinates) without regularisation:
    /// `Ok(false)` if it is not positive definite.
    pub fn factorize_shifted(&mut self, shift: &[f64]) -> Result<bool, SolverError> {
        if shift.len() != self.diag.len() {
            return Err(SolverError::Factorization(format!(
                "shift has {} entries for a system of dimension {}",
                shift.len(),
                self.diag.len()
            )));
        }
        let t0 = Instant::now();
        for ((&p, &d), s) in self.diag_pos.iter().zip(&self.diag).zip(shift) {
            self.h[p] = d + s;
        }
        let r = match &mut self.backend {
            Backend::Direct(c) => c.try_factorize_strict(&self.h),
            Backend::Iterative(_) => Err(SolverError::Factorization(
                "a definiteness test needs the direct solver (LinearSolver::Cholesky)".into(),
            )),
        };
        for (&p, &d) in self.diag_pos.iter().zip(&self.diag) {
            self.h[p] = d;
        }
        self.timings.factorize += t0.elapsed();
        r
    }

    /// The damping term `D` of [`LinearSystem::factorize`] applied to `x`: `Σ D_i x_i²`.
    pub fn damping_norm(&self, x: &[f64]) -> f64 {
        self.damping_diagonal().zip(x).map(|(d, v)| d * v * v).sum()
    }

    /// The diagonal of `H` as the damping and the dogleg's scaling use it: each entry at least
    /// `10⁻⁶`, so that a variable nothing constrains is scaled, not divided by zero.
    pub fn damping_diagonal(&self) -> impl Iterator<Item = f64> + '_ {
        self.diag.iter().map(|d| d.max(MIN_DIAGONAL))
    }

    /// Solve `(H + λD) δ = −g` with the last factorisation.
    pub fn solve(&mut self) -> Vec<f64> {
        let t0 = Instant::now();
        let mut d: Vec<f64> = self.g.iter().map(|v| -v).collect();
        self.backend_solve(&mut d);
        self.timings.solve += t0.elapsed();
        d
    }

    /// Solve `(H + λD) x = rhs` in place.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let t0 = Instant::now();
        self.backend_solve(rhs);
        self.timings.solve += t0.elapsed();
    }

    fn backend_solve(&mut self, rhs: &mut [f64]) {
        self.backend.solve_in_place(rhs);
    }

    /// `H x` (undamped).
    pub fn multiply(&self, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; x.len()];
        self.pattern.multiply(&self.h, x, &mut y);
        y
    }

    /// The relative residual `‖H δ + g‖ / ‖g‖` of a Gauss-Newton step: near zero unless `H` is
    /// singular along a direction the gradient has weight on.
    pub fn step_residual(&self, delta: &[f64]) -> f64 {
        let hd = self.multiply(delta);
        let num: f64 = hd.iter().zip(&self.g).map(|(a, b)| (a + b) * (a + b)).sum();
        let den: f64 = self.g.iter().map(|b| b * b).sum();
        if den == 0.0 {
            0.0
        } else {
            (num / den).sqrt()
        }
    }

    /// Error of `graph` at `values`, timed as evaluation.
    pub fn evaluate(&mut self, graph: &FactorGraph, values: &Values) -> Result<f64, SolverError> {
        let t0 = Instant::now();
        let factors = graph.factors();
        self.errors.resize(factors.len(), 0.0);
        crate::hessian::parallel_chunks(&mut self.errors, self.threads, |start, out| {
            for (i, e) in out.iter_mut().enumerate() {
                *e = factors[start + i]
                    .error(values)
                    .map_err(|source| SolverError::Factor {
                        index: start + i,
                        source,
                    })?;
            }
            Ok(())
        })?;
        // summed in factor order: the same result whatever the thread count
        let e = self.errors.iter().sum();
        self.timings.evaluate += t0.elapsed();
        Ok(e)
    }
}
