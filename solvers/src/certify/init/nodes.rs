//! The starts' linear least-squares problems assembled straight on the pose graph's nodes.
//!
//! The chordal start solves two linear problems on the pose graph: the rotation columns
//! `c_i ∈ ℝ²`, then the positions for those rotations. Each is a sum of terms
//! `‖A_i x_i + A_j x_j + r‖²` over the edges, one `D`-vector `x_n` per node, node 0 fixed (its
//! value is folded into `r`). The normal equations `H x = b`,
//!
//! ```text
//! H_ii += A_iᵀ A_i,   H_jj += A_jᵀ A_j,   H_ij += A_iᵀ A_j,   b_i −= A_iᵀ r,   b_j −= A_jᵀ r,
//! ```
//!
//! have the pose graph's block pattern whatever the problem, so [`NodePattern`] orders the nodes
//! once and lays out the lower triangle of `H` in that order; each problem then only writes
//! values and solves. Systems the direct solver takes ([`crate::LinearSolver::Auto`]'s rule)
//! are ordered to reduce fill, as [`crate::Ordering::Auto`] does, and factorised; larger ones
//! are ordered by Cuthill-McKee, for locality, and solved by multigrid-preconditioned conjugate
//! gradients to [`super::START_TOLERANCE`]. This is the same
//! algebra as linearising the terms as factors and solving the system they make, without the
//! factor graph, the keyed values and the generic assembly, which on graphs of a few thousand
//! poses cost more than the factorisation.

use crate::certify::relaxation::PlanarPoseGraph;
use crate::multigrid::{Full, Multigrid};
use crate::{MultigridParams, SolverError, SparseCholesky};
use flatsam_factors::nalgebra::{SMatrix, SVector};
use std::cell::RefCell;

/// One term `A_i x_i + A_j x_j + r` of a problem on nodes `i`, `j` (indices of the
/// [`PlanarPoseGraph`]); the block of node 0 is ignored, its value being in `r`.
pub(crate) struct Term<const D: usize> {
    pub(crate) i: usize,
    pub(crate) j: usize,
    pub(crate) ai: SMatrix<f64, D, D>,
    pub(crate) aj: SMatrix<f64, D, D>,
    pub(crate) r: SVector<f64, D>,
}

/// The nodes but node 0 in elimination order, and the lower block pattern of `H` in that order.
pub(crate) struct NodePattern {
    /// Node at each position.
    order: Vec<usize>,
    /// Position of each node (`usize::MAX` for node 0).
    slot: Vec<usize>,
    /// Block rows of each block column (its diagonal first, then ascending).
    block_ptr: Vec<usize>,
    block_rows: Vec<usize>,
    /// Solved by multigrid (else factorised).
    iterative: bool,
    /// The last direct system's symbolic analysis, for the next system of the same shape (the
    /// rotations' serves the coupled positions).
    analysis: RefCell<Option<Box<SparseCholesky>>>,
}

impl NodePattern {
    /// The pattern of `g`'s edges for `D`-vectors per node. Direct systems are eliminated in
    /// `order` (node indices but 0) when given, else in the fill-reducing order of
    /// [`crate::ordering::auto_order`]; iterative ones take Cuthill-McKee's order.
    pub(crate) fn new(
        g: &PlanarPoseGraph,
        d: usize,
        order: Option<&[u64]>,
    ) -> Result<Self, SolverError> {
        let iterative = crate::LinearSolver::Auto.is_iterative(d * (g.len() - 1));
        Self::with_solver(g, order, iterative)
    }

    /// [`NodePattern::new`] for the solver given: multigrid if `iterative`.
    pub(crate) fn with_solver(
        g: &PlanarPoseGraph,
        order: Option<&[u64]>,
        iterative: bool,
    ) -> Result<Self, SolverError> {
        let n = g.len();
        let links: Vec<(usize, usize)> = g
            .ends()
            .iter()
            .copied()
            .filter(|&(i, j)| i != 0 && j != 0 && i != j)
            .map(|(i, j)| (i - 1, j - 1))
            .collect();
        let order: Vec<usize> = match order {
            Some(o) if !iterative => o.iter().map(|&v| v as usize).collect(),
            _ => {
                let pairs = crate::hessian::lower_pairs(n - 1, links.iter().copied());
                let (ptr, idx) = crate::hessian::adjacency_from_lower_pairs(n - 1, &pairs);
                let order = if iterative {
                    crate::ordering::locality::cuthill_mckee(&ptr, &idx)
                } else {
                    crate::ordering::auto_order(&ptr, &idx)?
                };
                order.into_iter().map(|u| u + 1).collect()
            }
        };
        let slot = slots(n, &order)?;
        let positioned = links.iter().map(|&(i, j)| (slot[i + 1], slot[j + 1]));
        let pairs = crate::hessian::lower_pairs(n - 1, positioned);
        // column-major, each column's diagonal pair first
        let mut block_ptr = vec![0; n];
        for &p in &pairs {
            block_ptr[crate::hessian::unpack(p).0 + 1] += 1;
        }
        for c in 1..n {
            block_ptr[c] += block_ptr[c - 1];
        }
        let block_rows = pairs.iter().map(|&p| crate::hessian::unpack(p).1).collect();
        Ok(NodePattern {
            order,
            slot,
            block_ptr,
            block_rows,
            iterative,
            analysis: RefCell::new(None),
        })
    }

    /// Whether the systems are solved by multigrid (their order is then not a fill-reducing
    /// one).
    pub(crate) fn is_iterative(&self) -> bool {
        self.iterative
    }

    /// The block rows of block column `c`, its diagonal first.
    fn column(&self, c: usize) -> &[usize] {
        &self.block_rows[self.block_ptr[c]..self.block_ptr[c + 1]]
    }

    /// The elimination order: node indices but 0.
    pub(crate) fn order(&self) -> &[usize] {
        &self.order
    }
}

/// The position of each of `n` nodes in `order` (node 0 left out), which must hold every other
/// node once.
fn slots(n: usize, order: &[usize]) -> Result<Vec<usize>, SolverError> {
    let mut slot = vec![usize::MAX; n];
    for (p, &v) in order.iter().enumerate() {
        if v == 0 || v >= n || slot[v] != usize::MAX {
            return Err(SolverError::Ordering(format!(
                "node {v} is not a free node of the pose graph, or appears twice"
            )));
        }
        slot[v] = p;
    }
    if order.len() != n - 1 {
        return Err(SolverError::Ordering(format!(
            "{} of the {} free nodes ordered",
            order.len(),
            n - 1
        )));
    }
    Ok(slot)
}

/// `b −= A_uᵀ r` for each free end `u` of `term`.
fn gradient<const D: usize>(term: &Term<D>, b: &mut [f64]) {
    for (u, au) in [(term.i, &term.ai), (term.j, &term.aj)] {
        if u != 0 {
            let g = au.transpose() * term.r;
            for s in 0..D {
                b[u * D + s] -= g[s];
            }
        }
    }
}

/// How a [`NodeSystem`] is solved.
enum Solver {
    /// Handed back to the pattern when the system is dropped.
    Direct(Option<Box<SparseCholesky>>),
    Iterative(Box<Multigrid>),
}

/// The normal equations of a problem of `D`-vectors on a [`NodePattern`], ready to solve.
pub(crate) struct NodeSystem<'a, const D: usize> {
    pattern: &'a NodePattern,
    solver: Solver,
}

impl<'a, const D: usize> NodeSystem<'a, D> {
    /// Assemble `H` from `terms` and factorise it, or build its multigrid hierarchy on the
    /// near-null space `near_null` (`k` columns per unknown, by node, row-major); returns the
    /// system and `b` by node (node 0's entries zero).
    pub(crate) fn new(
        pattern: &'a NodePattern,
        terms: impl Iterator<Item = Term<D>>,
        near_null: impl FnOnce() -> (Vec<f64>, usize),
    ) -> Result<(Self, Vec<f64>), SolverError> {
        let nb = pattern.order.len();
        let mut lower = vec![0.0; pattern.block_rows.len() * D * D];
        let mut b = vec![0.0; (nb + 1) * D];
        for term in terms {
            gradient(&term, &mut b);
            for (u, au) in [(term.i, &term.ai), (term.j, &term.aj)] {
                for (v, av) in [(term.i, &term.ai), (term.j, &term.aj)] {
                    if u != 0 && v != 0 {
                        add_block(pattern, &mut lower, u, v, &(au.transpose() * av));
                    }
                }
            }
        }
        let solver = if pattern.iterative {
            let (null, k) = near_null();
            let mut by_position = vec![0.0; nb * D * k];
            for (p, &u) in pattern.order.iter().enumerate() {
                by_position[p * D * k..(p + 1) * D * k]
                    .copy_from_slice(&null[u * D * k..(u + 1) * D * k]);
            }
            let params = MultigridParams {
                tolerance: super::START_TOLERANCE,
                forcing: super::START_TOLERANCE,
                ..Default::default()
            };
            let offsets = (0..=nb).map(|p| p * D).collect();
            let full = full_matrix::<D>(pattern, &lower);
            let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
            let mg = Multigrid::of(full, offsets, &by_position, k, params, threads)?;
            Solver::Iterative(Box::new(mg))
        } else {
            let (col_ptr, row_idx, h) = scalar_lower::<D>(pattern, &lower);
            let cached = pattern.analysis.borrow_mut().take();
            let mut cholesky = match cached.filter(|c| c.has_pattern(&col_ptr, &row_idx)) {
                Some(c) => c,
                None => Box::new(SparseCholesky::analyze(&col_ptr, &row_idx, faer::Par::Seq)?),
            };
            let max_diag = (0..nb * D).map(|k| h[col_ptr[k]].abs()).fold(0.0, f64::max);
            cholesky.factorize(&h, max_diag)?;
            Solver::Direct(Some(cholesky))
        };
        Ok((NodeSystem { pattern, solver }, b))
    }

    /// `b` by node for other terms on the same `H` (another right-hand side).
    pub(crate) fn rhs(&self, terms: impl Iterator<Item = Term<D>>) -> Vec<f64> {
        let mut b = vec![0.0; (self.pattern.order.len() + 1) * D];
        for term in terms {
            gradient(&term, &mut b);
        }
        b
    }

    /// Solve `H x = b` for `b` by node (as [`NodeSystem::new`] returns it); the solution by
    /// node, node 0's entries zero.
    pub(crate) fn solve(&mut self, b: &[f64]) -> Vec<f64> {
        let order = &self.pattern.order;
        let mut rhs = vec![0.0; order.len() * D];
        for (p, &u) in order.iter().enumerate() {
            rhs[p * D..(p + 1) * D].copy_from_slice(&b[u * D..(u + 1) * D]);
        }
        match &mut self.solver {
            Solver::Direct(c) => c
                .as_mut()
                .expect("held until the system is dropped")
                .solve_in_place(&mut rhs),
            Solver::Iterative(mg) => {
                let mut x = vec![0.0; rhs.len()];
                mg.solve(&rhs, &mut x);
                rhs = x;
            }
        }
        let mut x = vec![0.0; b.len()];
        for (p, &u) in order.iter().enumerate() {
            x[u * D..(u + 1) * D].copy_from_slice(&rhs[p * D..(p + 1) * D]);
        }
        x
    }
}

impl<const D: usize> Drop for NodeSystem<'_, D> {
    fn drop(&mut self) {
        if let Solver::Direct(c) = &mut self.solver {
            *self.pattern.analysis.borrow_mut() = c.take();
        }
    }
}

/// `H[u][v] += m` in the lower blocks `lower` (`D × D` each, column-major, in the pattern's
/// order), where it lies in the lower triangle (`m`'s transpose lands there from the symmetric
/// call).
fn add_block<const D: usize>(
    pattern: &NodePattern,
    lower: &mut [f64],
    u: usize,
    v: usize,
    m: &SMatrix<f64, D, D>,
) {
    let (p, q) = (pattern.slot[u], pattern.slot[v]);
    if p < q {
        return;
    }
    let rows = pattern.column(q);
    let k = if p == q {
        0
    } else {
        match rows[1..].binary_search(&p) {
            Ok(k) => k + 1,
            Err(_) => return, // not in the pattern: cannot happen for a term's own nodes
        }
    };
    let at = (pattern.block_ptr[q] + k) * D * D;
    for (t, column) in lower[at..at + D * D].chunks_mut(D).enumerate() {
        for (s, h) in column.iter_mut().enumerate() {
            *h += m[(s, t)];
        }
    }
}

/// The lower triangle in scalar columns, as the sparse Cholesky factorisation reads it: column
/// `(c, t)` holds the diagonal block's rows `t..D`, then `D` rows per lower block.
fn scalar_lower<const D: usize>(
    pattern: &NodePattern,
    lower: &[f64],
) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    let nb = pattern.order.len();
    let mut col_ptr = Vec::with_capacity(nb * D + 1);
    let (mut row_idx, mut h) = (Vec::new(), Vec::new());
    col_ptr.push(0);
    for c in 0..nb {
        let first = pattern.block_ptr[c];
        for t in 0..D {
            for (k, &r) in pattern.column(c).iter().enumerate() {
                let block = &lower[(first + k) * D * D..(first + k + 1) * D * D];
                let from = if k == 0 { t } else { 0 };
                row_idx.extend(r * D + from..r * D + D);
                h.extend_from_slice(&block[t * D + from..(t + 1) * D]);
            }
            col_ptr.push(row_idx.len());
        }
    }
    (col_ptr, row_idx, h)
}

/// The whole symmetric matrix in `D × D` blocks: column `c` holds the transposes of the lower
/// blocks of row `c` (block rows below `c`'s diagonal, ascending), then its own column.
fn full_matrix<const D: usize>(pattern: &NodePattern, lower: &[f64]) -> Full {
    let nb = pattern.order.len();
    let mut upper: Vec<Vec<(usize, usize)>> = vec![Vec::new(); nb]; // (block column, lower block)
    for q in 0..nb {
        for (k, &p) in pattern.column(q).iter().enumerate().skip(1) {
            upper[p].push((q, pattern.block_ptr[q] + k));
        }
    }
    let mut col_ptr = Vec::with_capacity(nb + 1);
    let total = 2 * pattern.block_rows.len() - nb;
    let (mut rows, mut vals) = (Vec::with_capacity(total), Vec::with_capacity(total * D * D));
    col_ptr.push(0);
    for (c, above) in upper.iter().enumerate() {
        for &(q, blk) in above {
            rows.push(q as u32);
            let m = &lower[blk * D * D..(blk + 1) * D * D];
            // the transpose, column-major
            for t in 0..D {
                for s in 0..D {
                    vals.push(m[s * D + t]);
                }
            }
        }
        let first = pattern.block_ptr[c];
        for (k, &r) in pattern.column(c).iter().enumerate() {
            rows.push(r as u32);
            vals.extend_from_slice(&lower[(first + k) * D * D..(first + k + 1) * D * D]);
        }
        col_ptr.push(rows.len());
    }
    Full::from_blocks(D, col_ptr, rows, vals)
}
