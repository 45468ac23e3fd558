//! Sparse Cholesky, with the symbolic / numeric split.
//!
//! [`SparseCholesky::analyze`] runs once per problem: it takes the pattern of `H`, already laid out
//! in a fill-reducing order, and computes the elimination tree and the pattern and size of the
//! factor. [`SparseCholesky::factorize`] then refactorises new numeric values on that pattern into
//! buffers allocated once.
//!
//! Three factorisations share the work, by the pattern and the flops per non-zero of the factor:
//! - sparse factors (pose graphs up to about 10,000 poses, chains, the chordal start's rotation
//!   systems) whose variables are all of one size `D` of 2 or 3 take the block simplicial
//!   factorisation of `blocked`, in `D × D` blocks;
//! - patterns that begin with many small independent variables (at least half the unknowns and
//!   a thousand of them: the refined readings' ranges, landmarks ordered first) before a rest of
//!   `D × D` blocks take the Schur path of `schur`: each small variable is eliminated by dense
//!   products of a few blocks, and what that leaves on the rest is factorised as above;
//! - denser factors take faer's supernodal factorisation, whose dense kernels pay once the
//!   supernodes are large, and other matrices of scalar columns (mixed variable sizes) faer's
//!   simplicial or supernodal one, as faer chooses.
//!
//! A rank-deficient `H` never aborts the factorisation: dynamic regularisation replaces
//! every pivot below `ε` (relative to the largest diagonal) by a large `δ`, which decouples the
//! offending direction so the solve leaves it unchanged while every constrained direction is
//! solved exactly. Callers detect that it happened from the residual of the solve.

mod blocked;
mod schur;
#[cfg(test)]
mod tests;

use crate::SolverError;
use blocked::{uniform_blocks, BlockCholesky, BlockPattern};
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par, Side};
use schur::SchurCholesky;

/// faer picks the supernodal factorisation when its flop-per-non-zero ratio exceeds this times its
/// built-in factor. Pose graphs of a few thousand poses sit just under faer's default (1.0) and
/// factorise 1.3 to 1.6 times faster supernodally (measured on manhattan and M3500), so the bar is
/// lowered; small and chain-like graphs stay simplicial.
const SUPERNODAL_THRESHOLD: SupernodalThreshold = SupernodalThreshold(0.25);

/// The block simplicial factorisation (`blocked`) takes patterns up to this many flops per
/// non-zero of `L` (faer's count); denser factors go to faer's supernodal factorisation, whose
/// dense kernels pay once supernodes are large. Measured on the LM systems of pose graphs
/// (block against supernodal factorisation time): M3500 at 18.8 flops per non-zero 0.53,
/// manhattan 0.54, the 10,000-pose city at 41.9 1.0, the 30,000-pose city at 191 3.1.
const BLOCKED_MAX_FLOP_RATIO: f64 = 30.0;

/// Pivots below this fraction of the largest diagonal entry count as zero.
pub const PIVOT_EPSILON: f64 = 1e-13;

/// A sparse `L Lᵀ` factorisation: one symbolic analysis of a pattern, then numeric refactorisations
/// on it (see the module docs).
pub struct SparseCholesky {
    pattern: SymbolicSparseColMat<usize>,
    engine: Engine,
    par: Par,
    factorized: bool,
}

/// Who factorises: the block simplicial factorisation, or faer's (supernodal where it pays).
enum Engine {
    Blocked(Box<BlockCholesky>),
    Schur(Box<SchurCholesky>),
    Faer(Box<FaerLlt>),
}

/// faer's symbolic analysis, its factor's values and its workspace.
struct FaerLlt {
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    mem: MemBuffer,
}

impl std::fmt::Debug for SparseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "SparseCholesky(n = {}, nnz(L) = {})",
            self.pattern.nrows(),
            self.factor_nnz()
        )
    }
}

impl SparseCholesky {
    /// Symbolic analysis of the lower-triangle pattern `(col_ptr, row_idx)` (sorted rows), already
    /// in elimination order (see [`crate::Ordering`]).
    pub fn analyze(col_ptr: &[usize], row_idx: &[usize], par: Par) -> Result<Self, SolverError> {
        let n = col_ptr.len() - 1;
        let pattern =
            SymbolicSparseColMat::new_checked(n, n, col_ptr.to_vec(), None, row_idx.to_vec());
        // scalar columns (mixed variable sizes, or scalar unknowns) stay with faer: there the
        // blocks bring nothing, and faer's simplicial factorisation measured faster (dlr)
        let blocks = match uniform_blocks(col_ptr, row_idx) {
            1 => None,
            d => Some(BlockPattern::new(d, col_ptr, row_idx))
                .filter(|b| b.flop_ratio() <= BLOCKED_MAX_FLOP_RATIO),
        };
        let engine = match blocks {
            Some(b) => Engine::Blocked(Box::new(BlockCholesky::new(b, col_ptr, row_idx))),
            None => match SchurCholesky::analyze(col_ptr, row_idx, par, schur::MIN_ELIMINATED)? {
                Some(s) => Engine::Schur(Box::new(s)),
                None => Engine::Faer(Box::new(FaerLlt::analyze(n, col_ptr, row_idx, par)?)),
            },
        };
        Ok(SparseCholesky {
            pattern,
            engine,
            par,
            factorized: false,
        })
    }
    /// Was this analysis made for the pattern `(col_ptr, row_idx)`?
    pub fn has_pattern(&self, col_ptr: &[usize], row_idx: &[usize]) -> bool {
        self.pattern.col_ptr() == col_ptr && self.pattern.row_idx() == row_idx
    }
    /// Forget the last numeric factorisation (the system it was for has changed).
    pub fn invalidate(&mut self) {
        self.factorized = false;
    }
    /// Non-zeros of the factor `L`.
    pub fn factor_nnz(&self) -> usize {
        match &self.engine {
            Engine::Blocked(b) => b.factor_nnz(),
            Engine::Schur(s) => s.factor_nnz(),
            Engine::Faer(f) => f.l_values.len(),
        }
    }
    /// Is the factorisation supernodal (rather than simplicial)?
    pub fn is_supernodal(&self) -> bool {
        match &self.engine {
            Engine::Blocked(_) => false,
            Engine::Schur(s) => s.is_supernodal(),
            Engine::Faer(f) => matches!(
                f.symbolic.raw(),
                faer::sparse::linalg::cholesky::SymbolicCholeskyRaw::Supernodal(_)
            ),
        }
    }
    /// Numeric `L Lᵀ = H` for the lower-triangle values `h` (on the analysed pattern). Pivots
    /// below `ε · max_diag` are regularised rather than failing.
    pub fn factorize(&mut self, h: &[f64], max_diag: f64) -> Result<(), SolverError> {
        if h.iter().any(|v| !v.is_finite()) {
            return Err(SolverError::NonFinite);
        }
        let scale = if max_diag > 0.0 { max_diag } else { 1.0 };
        if !self.numeric(h, scale * PIVOT_EPSILON, scale * 1e12) {
            return Err(SolverError::Factorization(
                "non-positive pivot despite regularisation".into(),
            ));
        }
        Ok(())
    }
    /// Numeric factorisation with no regularisation: `Ok(false)` when `h` is not numerically
    /// positive definite (a pivot was not positive), which is itself the answer a positive
    /// semidefiniteness test needs.
    pub fn try_factorize_strict(&mut self, h: &[f64]) -> Result<bool, SolverError> {
        if h.iter().any(|v| !v.is_finite()) {
            return Err(SolverError::NonFinite);
        }
        Ok(self.numeric(h, 0.0, 0.0))
    }
    /// The numeric step on the analysed pattern, pivots `≤ eps` becoming `delta` (none when
    /// `delta` is 0); `false` on a non-positive pivot.
    fn numeric(&mut self, h: &[f64], eps: f64, delta: f64) -> bool {
        self.factorized = match &mut self.engine {
            Engine::Blocked(b) => b.factorize(h, eps, delta),
            Engine::Schur(s) => s.factorize(self.pattern.col_ptr(), h, eps, delta),
            Engine::Faer(f) => f.factorize(&self.pattern, h, eps, delta, self.par),
        };
        self.factorized
    }
    /// Solve `H x = rhs` in place with the last factorisation.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        assert!(self.factorized, "solve before a successful factorize");
        match &mut self.engine {
            Engine::Blocked(b) => b.solve_in_place(rhs),
            Engine::Schur(s) => s.solve_in_place(rhs),
            Engine::Faer(f) => f.solve_in_place(rhs, self.par),
        }
    }
}

impl FaerLlt {
    fn analyze(
        n: usize,
        col_ptr: &[usize],
        row_idx: &[usize],
        par: Par,
    ) -> Result<Self, SolverError> {
        // Without a permutation faer's symbolic analysis reads the upper triangle; the numeric
        // step then takes the lower triangle as it is, with no copy.
        let upper = transpose_pattern(n, col_ptr, row_idx);
        let symbolic = factorize_symbolic_cholesky(
            upper.as_ref(),
            Side::Upper,
            SymmetricOrdering::Identity,
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SUPERNODAL_THRESHOLD,
                ..Default::default()
            },
        )
        .map_err(|e| SolverError::Factorization(format!("symbolic analysis: {e:?}")))?;
        let req = StackReq::any_of(&[
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(1, par),
        ]);
        Ok(FaerLlt {
            l_values: vec![0.0; symbolic.len_val()],
            symbolic,
            mem: MemBuffer::new(req),
        })
    }

    fn factorize(
        &mut self,
        pattern: &SymbolicSparseColMat<usize>,
        h: &[f64],
        eps: f64,
        delta: f64,
        par: Par,
    ) -> bool {
        let reg = LltRegularization {
            dynamic_regularization_delta: delta,
            dynamic_regularization_epsilon: eps,
        };
        let a = SparseColMatRef::new(pattern.as_ref(), h);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.l_values,
                a,
                Side::Lower,
                reg,
                par,
                MemStack::new(&mut self.mem),
                Default::default(),
            )
            .is_ok()
    }

    fn solve_in_place(&mut self, rhs: &mut [f64], par: Par) {
        let n = rhs.len();
        let llt = LltRef::new(&self.symbolic, &self.l_values);
        let mat = MatMut::from_column_major_slice_mut(rhs, n, 1);
        llt.solve_in_place_with_conj(Conj::No, mat, par, MemStack::new(&mut self.mem));
    }
}

/// The upper-triangle pattern of a symmetric matrix given by its lower triangle.
fn transpose_pattern(
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
) -> SymbolicSparseColMat<usize> {
    let (ptr, idx) = blocked::transpose(n, col_ptr, row_idx);
    SymbolicSparseColMat::new_checked(n, n, ptr, None, idx)
}
