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
//! have the pose graph's block pattern whatever the problem, so [`NodeSystem`] orders the nodes
//! once (fill-reducing, as [`crate::Ordering::Auto`] does) and lays out the lower triangle of
//! `H` in that order; each problem then only writes values and factorises. This is the same
//! algebra as linearising the terms as factors and solving the system they make, without the
//! factor graph, the keyed values and the generic assembly, which on graphs of a few thousand
//! poses cost more than the factorisation.

use crate::certify::relaxation::PlanarPoseGraph;
use crate::{SolverError, SparseCholesky};
use flatsam_factors::nalgebra::{SMatrix, SVector};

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
}

impl NodePattern {
    /// The pattern of `g`'s edges, eliminated in `order` (node indices but 0) when given, else
    /// in the fill-reducing order of [`crate::ordering::auto_order`].
    pub(crate) fn new(g: &PlanarPoseGraph, order: Option<&[u64]>) -> Result<Self, SolverError> {
        let n = g.len();
        let links: Vec<(usize, usize)> = g
            .edges()
            .iter()
            .map(|e| (g.index(e.i), g.index(e.j)))
            .filter(|&(i, j)| i != 0 && j != 0 && i != j)
            .map(|(i, j)| (i - 1, j - 1))
            .collect();
        let order: Vec<usize> = match order {
            Some(o) => o.iter().map(|&v| v as usize).collect(),
            None => {
                let pairs = lower_pairs(n - 1, links.iter().copied());
                let (ptr, idx) = crate::hessian::adjacency_from_lower_pairs(n - 1, &pairs);
                crate::ordering::auto_order(&ptr, &idx)?
                    .into_iter()
                    .map(|u| u + 1)
                    .collect()
            }
        };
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
        let positioned = links.iter().map(|&(i, j)| (slot[i + 1], slot[j + 1]));
        let pairs = lower_pairs(n - 1, positioned);
        // column-major, each column's diagonal pair first
        let mut block_ptr = vec![0; n];
        for &p in &pairs {
            block_ptr[(p >> 32) as usize + 1] += 1;
        }
        for c in 1..n {
            block_ptr[c] += block_ptr[c - 1];
        }
        let block_rows = pairs.iter().map(|&p| (p & 0xffff_ffff) as usize).collect();
        Ok(NodePattern {
            order,
            slot,
            block_ptr,
            block_rows,
        })
    }

    /// The elimination order: node indices but 0.
    pub(crate) fn order(&self) -> &[usize] {
        &self.order
    }
}

/// The distinct lower pairs `(col, row)` of `links` on `nb` nodes, diagonal included, packed and
/// sorted column-major (as [`crate::hessian::adjacency_from_lower_pairs`] reads them).
fn lower_pairs(nb: usize, links: impl Iterator<Item = (usize, usize)>) -> Vec<u64> {
    let pack = |c: usize, r: usize| ((c as u64) << 32) | r as u64;
    let mut pairs: Vec<u64> = (0..nb).map(|b| pack(b, b)).collect();
    pairs.extend(links.map(|(a, b)| pack(a.min(b), a.max(b))));
    pairs.sort_unstable();
    pairs.dedup();
    pairs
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

/// The normal equations of a problem of `D`-vectors on a [`NodePattern`], factorised.
pub(crate) struct NodeSystem<'a, const D: usize> {
    pattern: &'a NodePattern,
    col_ptr: Vec<usize>,
    h: Vec<f64>,
    cholesky: SparseCholesky,
}

impl<'a, const D: usize> NodeSystem<'a, D> {
    /// Assemble `H` from `terms` and factorise it; returns the system and `b` by node (node 0's
    /// entries zero).
    pub(crate) fn new(
        pattern: &'a NodePattern,
        terms: impl Iterator<Item = Term<D>>,
    ) -> Result<(Self, Vec<f64>), SolverError> {
        let nb = pattern.order.len();
        // scalar column (c, t): the diagonal block's rows t.., then D rows per lower block
        let mut col_ptr = Vec::with_capacity(nb * D + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for c in 0..nb {
            let rows = &pattern.block_rows[pattern.block_ptr[c]..pattern.block_ptr[c + 1]];
            for t in 0..D {
                row_idx.extend(c * D + t..c * D + D);
                for &r in &rows[1..] {
                    row_idx.extend(r * D..r * D + D);
                }
                col_ptr.push(row_idx.len());
            }
        }
        let mut system = NodeSystem {
            pattern,
            h: vec![0.0; row_idx.len()],
            cholesky: SparseCholesky::analyze(&col_ptr, &row_idx, faer::Par::Seq)?,
            col_ptr,
        };
        let mut b = vec![0.0; (nb + 1) * D];
        for term in terms {
            system.add(&term, &mut b);
        }
        let max_diag = (0..nb * D)
            .map(|k| system.h[system.col_ptr[k]].abs())
            .fold(0.0, f64::max);
        system.cholesky.factorize(&system.h, max_diag)?;
        Ok((system, b))
    }

    /// `b` by node for other terms on the same `H` (another right-hand side).
    pub(crate) fn rhs(&self, terms: impl Iterator<Item = Term<D>>) -> Vec<f64> {
        let mut b = vec![0.0; (self.pattern.order.len() + 1) * D];
        for term in terms {
            gradient(&term, &mut b);
        }
        b
    }

    /// Add a term's blocks to `H` and its gradient to `b`.
    fn add(&mut self, term: &Term<D>, b: &mut [f64]) {
        gradient(term, b);
        let ends = [(term.i, &term.ai), (term.j, &term.aj)];
        for (u, au) in ends {
            if u == 0 {
                continue;
            }
            for (v, av) in ends {
                if v != 0 {
                    self.add_block(u, v, &(au.transpose() * av));
                }
            }
        }
    }

    /// `H[u][v] += m` where it lies in the lower triangle (`m`'s transpose lands there from the
    /// symmetric call).
    fn add_block(&mut self, u: usize, v: usize, m: &SMatrix<f64, D, D>) {
        let (p, q) = (self.pattern.slot[u], self.pattern.slot[v]);
        if p < q {
            return;
        }
        let pat = self.pattern;
        let rows = &pat.block_rows[pat.block_ptr[q]..pat.block_ptr[q + 1]];
        let k = if p == q {
            0
        } else {
            match rows[1..].binary_search(&p) {
                Ok(k) => k + 1,
                Err(_) => return, // not in the pattern: cannot happen for a term's own nodes
            }
        };
        for t in 0..D {
            let start = self.col_ptr[q * D + t];
            if k == 0 {
                for s in t..D {
                    self.h[start + s - t] += m[(s, t)];
                }
            } else {
                let at = start + (D - t) + (k - 1) * D;
                for s in 0..D {
                    self.h[at + s] += m[(s, t)];
                }
            }
        }
    }

    /// Solve `H x = b` for `b` by node (as [`NodeSystem::new`] returns it); the solution by
    /// node, node 0's entries zero.
    pub(crate) fn solve(&mut self, b: &[f64]) -> Vec<f64> {
        let order = &self.pattern.order;
        let mut rhs = vec![0.0; order.len() * D];
        for (p, &u) in order.iter().enumerate() {
            rhs[p * D..(p + 1) * D].copy_from_slice(&b[u * D..(u + 1) * D]);
        }
        self.cholesky.solve_in_place(&mut rhs);
        let mut x = vec![0.0; b.len()];
        for (p, &u) in order.iter().enumerate() {
            x[u * D..(u + 1) * D].copy_from_slice(&rhs[p * D..(p + 1) * D]);
        }
        x
    }
}
