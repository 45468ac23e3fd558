//! How a [`crate::LinearSystem`] solves its normal equations: by sparse Cholesky, or by conjugate
//! gradients preconditioned by multigrid ([`crate::multigrid`]).

use crate::multigrid::{near_null_space, Multigrid, MultigridParams, PcgOutcome, Symmetric};
use crate::{Layout, SolverError, SparseCholesky};
use flatsam_factors::Values;

/// Systems of at least this many unknowns are solved by multigrid under [`LinearSolver::Auto`].
///
/// Measured on the synthetic city (`cargo bench --bench scale`, both solvers in one run, whole
/// Levenberg-Marquardt solve from the chordal start): multigrid takes 0.68 of the direct
/// solver's time at 10k poses, 0.73 at 30k, 0.62 at 100k and 0.33 at 1M. From the odometry
/// chain (`--init vertices`) at 100k it takes 0.58 of it, but its inexact steps
/// ([`MultigridParams::forcing`]) lead Levenberg-Marquardt to another stopping point: 0.18%
/// above the exact steps' error there (on the 10k and 30k cities, the same error). Graphs of a
/// few thousand poses, the usual ones, keep the exact direct solve; the threshold stays where
/// the factorisation's time and memory (`n^1.5`, 8.4 GB at 1M poses) start to dominate.
pub const AUTO_MULTIGRID_DIM: usize = 600_000;

/// A hierarchy reused for later systems ([`Multigrid::update_finest`]) is rebuilt once the
/// iterations its solves took beyond its first solve's rate (iterations per decade of the
/// residual), summed, exceed this: what building one costs, in iterations. On the synthetic
/// city, 100k to 1M poses, a build took as long as 35 to 40 iterations; a stale hierarchy
/// took 1.8 to 2.5 times the iterations of a fresh one on the next Levenberg-Marquardt
/// systems. Rebuilding once the time lost has paid for a rebuild (rent or buy) pays at most
/// twice what the best choice in hindsight would, if a rebuild restores the first rate.
const REBUILD_ITERATIONS: f64 = 40.0;

/// The relative change of the near-null space past which a hierarchy is rebuilt (see
/// [`Iterative::linearized`]): about 3° of rotation.
const NULL_SPACE_MOVED: f64 = 0.05;

/// Whether some column of the near-null space `b` (`n × k`) moved from `built` by more than
/// [`NULL_SPACE_MOVED`] times one plus its largest entry.
fn moved(built: &[f64], b: &[f64], k: usize) -> bool {
    built.len() != b.len()
        || (0..k).any(|c| {
            let scale = 1.0
                + built
                    .iter()
                    .skip(c)
                    .step_by(k)
                    .fold(0.0f64, |m, v| m.max(v.abs()));
            let change = built
                .iter()
                .zip(b)
                .skip(c)
                .step_by(k)
                .fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
            change > NULL_SPACE_MOVED * scale
        })
}

/// The linear solver of the normal equations.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum LinearSolver {
    /// Sparse Cholesky below [`AUTO_MULTIGRID_DIM`] unknowns, multigrid-preconditioned conjugate
    /// gradients from there.
    #[default]
    Auto,
    /// Sparse Cholesky on a fill-reducing ordering: exact, and what marginals need.
    Cholesky,
    /// Conjugate gradients preconditioned by smoothed-aggregation multigrid: memory and time
    /// linear in the graph's size, steps exact to the tolerance.
    Multigrid(MultigridParams),
}

impl LinearSolver {
    /// Whether a system of `dim` unknowns is solved iteratively.
    pub fn is_iterative(&self, dim: usize) -> bool {
        match self {
            LinearSolver::Auto => dim >= AUTO_MULTIGRID_DIM,
            LinearSolver::Cholesky => false,
            LinearSolver::Multigrid(_) => true,
        }
    }
    /// The multigrid parameters a system of `dim` unknowns uses, if it is solved iteratively.
    pub(crate) fn multigrid(&self, dim: usize) -> Option<MultigridParams> {
        match self {
            LinearSolver::Multigrid(p) => Some(p.clone()),
            _ if self.is_iterative(dim) => Some(MultigridParams::default()),
            _ => None,
        }
    }
}

/// The solver state of a system.
pub(crate) enum Backend {
    Direct(Box<SparseCholesky>),
    Iterative(Box<Iterative>),
}

impl Backend {
    /// The solver of a system of lower-triangle pattern `pattern` on `layout`: the previous
    /// system's symbolic factorisation `chol` when it could be reused, else multigrid when
    /// `multigrid` has parameters, else a new symbolic factorisation.
    pub(crate) fn new(
        chol: Option<Box<SparseCholesky>>,
        multigrid: Option<MultigridParams>,
        pattern: &crate::HessianPattern,
        layout: &Layout,
        threads: usize,
    ) -> Result<Self, SolverError> {
        Ok(match (chol, multigrid) {
            (Some(mut c), _) => {
                debug_assert!(c.has_pattern(pattern.col_ptr(), pattern.row_idx()));
                c.invalidate();
                Backend::Direct(c)
            }
            (None, Some(params)) => Backend::Iterative(Box::new(Iterative::new(
                pattern.col_ptr(),
                pattern.row_idx(),
                layout,
                params,
                threads,
            )?)),
            (None, None) => Backend::Direct(Box::new(SparseCholesky::analyze(
                pattern.col_ptr(),
                pattern.row_idx(),
                faer::Par::Seq,
            )?)),
        })
    }
    /// Factorise (or build the hierarchy of) the lower-triangle values `h`.
    pub(crate) fn factorize(&mut self, h: &[f64], max_diag: f64) -> Result<(), SolverError> {
        match self {
            Backend::Direct(c) => c.factorize(h, max_diag),
            Backend::Iterative(it) => it.factorize(h),
        }
    }
    /// Solve with the last factorisation, `rhs` overwritten.
    pub(crate) fn solve_in_place(&mut self, rhs: &mut [f64]) {
        match self {
            Backend::Direct(c) => c.solve_in_place(rhs),
            Backend::Iterative(it) => it.solve_in_place(rhs),
        }
    }
    /// Non-zeros of the factor or of the hierarchy.
    pub(crate) fn nnz(&self) -> usize {
        match self {
            Backend::Direct(c) => c.factor_nnz(),
            Backend::Iterative(it) => it.nnz(),
        }
    }
}

/// Multigrid's state: the full symmetric pattern of `H` and where each entry comes from in the
/// lower triangle, the near-null space and the hierarchy of the last factorisation.
pub(crate) struct Iterative {
    params: MultigridParams,
    threads: usize,
    /// The full symmetric matrix's layout, and where its values are in the lower triangle.
    full: Symmetric,
    offsets: Vec<usize>,
    near_null: Vec<f64>,
    k: usize,
    /// The near-null space was given ([`Iterative::set_near_null`]).
    given: bool,
    /// The near-null space the hierarchy was built on.
    built_null: Vec<f64>,
    mg: Option<Multigrid>,
    /// Iterations per decade of the residual in the first solve on the current hierarchy, the
    /// iterations taken beyond that rate since, and whether to rebuild it.
    base_rate: f64,
    excess: f64,
    stale: bool,
    /// The norm of the first right-hand side (the gradient at the start).
    g0: f64,
    pub(crate) last: PcgOutcome,
    pub(crate) report: IterativeReport,
}

/// What the iterative solver did over a solve.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct IterativeReport {
    /// Linear systems solved.
    pub solves: usize,
    /// Conjugate-gradient iterations in all.
    pub iterations: usize,
    /// Conjugate-gradient iterations of the longest solve.
    pub max_iterations: usize,
    /// Solves that stopped at the iteration limit before the tolerance.
    pub unconverged: usize,
    /// Multigrid hierarchies built (the others reused one, [`Multigrid::update_finest`]).
    pub hierarchies: usize,
    /// Dimension of each level of the last hierarchy, finest first.
    pub levels: Vec<usize>,
}

impl Iterative {
    /// The state for the lower-triangle pattern `(col_ptr, row_idx)` (rows sorted) on `layout`.
    pub(crate) fn new(
        col_ptr: &[usize],
        row_idx: &[usize],
        layout: &Layout,
        params: MultigridParams,
        threads: usize,
    ) -> Result<Self, SolverError> {
        let n = col_ptr.len() - 1;
        if col_ptr[n] > u32::MAX as usize {
            return Err(SolverError::Factorization(format!(
                "a Hessian of {} lower-triangle non-zeros is beyond the iterative solver's 2³² \
                 (solve with LinearSolver::Cholesky)",
                col_ptr[n]
            )));
        }
        let mut offsets = layout.offsets().to_vec();
        offsets.push(layout.dim());
        let full = Symmetric::new(col_ptr, row_idx, &offsets);
        // until a linearisation gives the values: each unknown its own constant
        let (near_null, k) = near_null_space(layout, &Values::new());
        Ok(Iterative {
            params,
            threads,
            full,
            offsets,
            near_null,
            k,
            given: false,
            built_null: Vec::new(),
            mg: None,
            base_rate: 0.0,
            excess: 0.0,
            stale: true,
            g0: 0.0,
            last: PcgOutcome::default(),
            report: IterativeReport::default(),
        })
    }
    /// Record the near-null space at the linearisation point (unless one was given).
    ///
    /// A hierarchy is built on the rigid motions of the variables where they were; once they
    /// have turned (the change of some column of the near-null space exceeds
    /// [`NULL_SPACE_MOVED`] of its largest entry, plus one), it is stale and the next
    /// factorisation builds a new one rather than pay for a poor preconditioner.
    pub(crate) fn linearized(&mut self, layout: &Layout, values: &Values) {
        if !self.given {
            (self.near_null, self.k) = near_null_space(layout, values);
            if !self.built_null.is_empty() && moved(&self.built_null, &self.near_null, self.k) {
                self.stale = true;
            }
        }
    }
    /// Use `b` (`n × k`) as the near-null space from now on.
    pub(crate) fn set_near_null(&mut self, b: Vec<f64>, k: usize) {
        (self.near_null, self.k, self.given) = (b, k, true);
        self.stale = true;
    }
    /// Prepare to solve with the lower-triangle values `h`: the last hierarchy with `h` as its
    /// finest operator (see [`Multigrid::update_finest`]), or a new one once it is stale (the
    /// variables turned, [`Iterative::linearized`], or conjugate gradients slowed by
    /// [`REBUILD_ITERATIONS`]).
    pub(crate) fn factorize(&mut self, h: &[f64]) -> Result<(), SolverError> {
        if let (false, Some(mg)) = (self.stale, self.mg.as_mut()) {
            let full = &self.full;
            if mg.refresh_finest(|b| full.refill(h, b)) {
                return Ok(());
            }
        }
        let mut a = self.full.matrix(h);
        if let (false, Some(mg)) = (self.stale, self.mg.as_mut()) {
            match mg.update_finest_of(a) {
                Ok(()) => return Ok(()),
                Err(back) => a = back,
            }
        }
        self.mg = None;
        self.built_null.clone_from(&self.near_null);
        self.mg = Some(Multigrid::of(
            a,
            self.offsets.clone(),
            &self.near_null,
            self.k,
            self.params.clone(),
            self.threads,
        )?);
        self.stale = false;
        (self.base_rate, self.excess) = (0.0, 0.0);
        self.report.hierarchies += 1;
        self.report.levels = self
            .mg
            .as_ref()
            .map_or_else(Vec::new, Multigrid::level_sizes);
        Ok(())
    }
    /// Solve with the last hierarchy, `rhs` overwritten by the solution: to the forcing bound
    /// of [`MultigridParams::forcing`], the gradient being `rhs` (`H δ = −g`) and `g₀` the first
    /// solve's.
    pub(crate) fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let Some(mg) = self.mg.as_mut() else {
            return;
        };
        let b = rhs.to_vec();
        let g = crate::optimizer::dot(&b, &b).sqrt();
        if self.g0 == 0.0 {
            self.g0 = g;
        }
        let p = &self.params;
        let ratio = if self.g0 > 0.0 { g / self.g0 } else { 0.0 };
        let tolerance = p.tolerance.max(p.forcing.min(ratio));
        self.last = mg.solve_to(&b, rhs, tolerance);
        let r = &mut self.report;
        r.solves += 1;
        r.iterations += self.last.iterations;
        r.max_iterations = r.max_iterations.max(self.last.iterations);
        r.unconverged += usize::from(!self.last.converged);
        // iterations per decade of the residual: solves to different tolerances compare
        let decades = (-self.last.relative_residual.log10()).max(1.0);
        let rate = self.last.iterations as f64 / decades;
        if self.base_rate == 0.0 {
            self.base_rate = rate;
        } else {
            self.excess += (self.last.iterations as f64 - self.base_rate * decades).max(0.0);
        }
        if self.excess > REBUILD_ITERATIONS || !self.last.converged {
            self.stale = true;
        }
    }
    pub(crate) fn nnz(&self) -> usize {
        self.mg.as_ref().map_or(0, Multigrid::nnz)
    }
}
