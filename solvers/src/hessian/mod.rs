//! The normal equations `H δ = −g` of a linearised graph, assembled in place on a fixed pattern.
//!
//! With whitened Jacobian blocks `A_{f,i}` and residuals `b_f`, the Gauss-Newton model
//! `½ Σ_f ‖b_f + Σ_i A_{f,i} δ_i‖²` has Hessian blocks `H_ij = Σ_f A_{f,i}ᵀ A_{f,j}` and gradient
//! `g_i = Σ_f A_{f,i}ᵀ b_f`. The block pattern of `H` depends only on which variables share a
//! factor, so it is computed once ([`HessianPattern::new`]): the lower triangle as a compressed
//! sparse column (CSC) matrix, plus, for every factor and every pair of its variables, the block
//! entry its product lands in. Each iteration then only overwrites the numeric values.
//!
//! Factors are linearised in batches ([`linearize_all`], in parallel within a batch) and each
//! batch is added to `H` and `g` in factor order before the next: the buffers are a batch's, not
//! the graph's, which on a million-pose graph is 0.8 GB of whitened Jacobians not kept.

use crate::Layout;
use flatsam_factors::FactorGraph;

mod batch;
#[cfg(test)]
mod tests;

pub(crate) use batch::parallel_chunks;
pub use batch::{linearize_all, LINEARIZE_BATCH, PARALLEL_SCATTER_MIN};

/// The fixed sparsity structure of the lower triangle of `H`.
#[derive(Clone, Debug)]
pub struct HessianPattern {
    /// For every block entry (block CSC of the lower triangle, diagonal block first in each
    /// block column), the offset of its rows below the diagonal block within its columns.
    block_below_off: Vec<usize>,
    /// Scalar CSC of the lower triangle.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Per factor `f`: block index of each key (`usize::MAX` for a fixed variable), at
    /// `factor_blocks[block_start[f]..block_start[f + 1]]`.
    factor_blocks: Vec<usize>,
    block_start: Vec<usize>,
    /// Per factor: the block entry of each estimated pair `(a ≤ b)` in key-pair order, at
    /// `factor_entries[entry_start[f]..entry_start[f + 1]]`.
    factor_entries: Vec<usize>,
    entry_start: Vec<usize>,
    /// Block offsets and dims (copied from the layout).
    offsets: Vec<usize>,
    dims: Vec<usize>,
}

const FIXED: usize = usize::MAX;

impl HessianPattern {
    /// The pattern of `graph`'s Hessian on `layout`, with every factor's scatter positions.
    pub fn new(graph: &FactorGraph, layout: &Layout) -> Self {
        Self::from_lower_pairs(graph, layout, &lower_block_pairs(graph, layout))
    }
    /// The pattern from its block pattern `pairs` ([`lower_block_pairs`] of `graph` on `layout`).
    pub(crate) fn from_lower_pairs(graph: &FactorGraph, layout: &Layout, pairs: &[u64]) -> Self {
        let nb = layout.len();
        let mut factor_blocks = Vec::with_capacity(2 * graph.len());
        let mut block_start = Vec::with_capacity(graph.len() + 1);
        block_start.push(0);
        for f in graph.iter() {
            factor_blocks.extend(f.keys().iter().map(|k| layout.block(*k).unwrap_or(FIXED)));
            block_start.push(factor_blocks.len());
        }
        let mut block_col_ptr = vec![0; nb + 1];
        let mut block_rows = Vec::with_capacity(pairs.len());
        for &p in pairs {
            let (c, r) = unpack(p);
            block_col_ptr[c + 1] += 1;
            block_rows.push(r);
        }
        for j in 0..nb {
            block_col_ptr[j + 1] += block_col_ptr[j];
        }
        let dims = layout.dims().to_vec();
        let offsets = layout.offsets().to_vec();
        let mut block_below_off = vec![0; block_rows.len()];
        let mut col_ptr = Vec::with_capacity(layout.dim() + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for j in 0..nb {
            let (s, e) = (block_col_ptr[j], block_col_ptr[j + 1]);
            let mut below = 0;
            for (k, off) in block_below_off.iter_mut().enumerate().take(e).skip(s + 1) {
                *off = below;
                below += dims[block_rows[k]];
            }
            for t in 0..dims[j] {
                for r in t..dims[j] {
                    row_idx.push(offsets[j] + r);
                }
                for &br in &block_rows[s + 1..e] {
                    row_idx.extend(offsets[br]..offsets[br] + dims[br]);
                }
                col_ptr.push(row_idx.len());
            }
        }
        let find = |r: usize, c: usize| -> usize {
            let (s, e) = (block_col_ptr[c], block_col_ptr[c + 1]);
            s + block_rows[s..e]
                .binary_search(&r)
                .expect("pair inserted above")
        };
        let mut factor_entries = Vec::with_capacity(3 * graph.len());
        let mut entry_start = Vec::with_capacity(graph.len() + 1);
        entry_start.push(0);
        for w in block_start.windows(2) {
            let blocks = &factor_blocks[w[0]..w[1]];
            for (a, &ba) in blocks.iter().enumerate() {
                if ba == FIXED {
                    continue;
                }
                for &bb in &blocks[a..] {
                    if bb != FIXED {
                        factor_entries.push(find(ba.max(bb), ba.min(bb)));
                    }
                }
            }
            entry_start.push(factor_entries.len());
        }
        HessianPattern {
            block_below_off,
            col_ptr,
            row_idx,
            factor_blocks,
            block_start,
            factor_entries,
            entry_start,
            offsets,
            dims,
        }
    }
    /// Scalar dimension.
    pub fn dim(&self) -> usize {
        self.col_ptr.len() - 1
    }
    /// Non-zeros stored (lower triangle).
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }
    /// Column pointers of the scalar CSC lower triangle (length `dim + 1`).
    pub fn col_ptr(&self) -> &[usize] {
        &self.col_ptr
    }
    /// Row indices of the scalar CSC lower triangle, sorted within each column.
    pub fn row_idx(&self) -> &[usize] {
        &self.row_idx
    }
    /// Number of variable blocks.
    pub fn num_blocks(&self) -> usize {
        self.dims.len()
    }
    /// Position of each scalar diagonal entry in the value array.
    pub fn diagonal_positions(&self) -> Vec<usize> {
        self.col_ptr[..self.dim()].to_vec()
    }

    /// `y = H x` using the stored lower triangle.
    pub fn multiply(&self, h: &[f64], x: &[f64], y: &mut [f64]) {
        y.iter_mut().for_each(|v| *v = 0.0);
        for c in 0..self.dim() {
            let range = self.col_ptr[c]..self.col_ptr[c + 1];
            for (&r, &v) in self.row_idx[range.clone()].iter().zip(&h[range]) {
                y[r] += v * x[c];
                if r != c {
                    y[c] += v * x[r];
                }
            }
        }
    }

    /// The smallest eigenvalue of the diagonal block of variable `b` (without allocating for the
    /// usual dimensions 1 to 3).
    pub fn diagonal_block_min_eigenvalue(&self, h: &[f64], b: usize) -> f64 {
        let (d, o) = (self.dims[b], self.offsets[b]);
        // lower-triangle entry (r, t), r ≥ t, of the block
        let at = |r: usize, t: usize| h[self.col_ptr[o + t] + r - t];
        let entry = |r: usize, c: usize| at(r.max(c), r.min(c));
        let min = |ev: &[f64]| ev.iter().cloned().fold(f64::INFINITY, f64::min);
        match d {
            1 => at(0, 0),
            2 => min(nalgebra::Matrix2::from_fn(entry)
                .symmetric_eigenvalues()
                .as_slice()),
            3 => min(nalgebra::Matrix3::from_fn(entry)
                .symmetric_eigenvalues()
                .as_slice()),
            _ => min(self.diagonal_block(h, b).symmetric_eigenvalues().as_slice()),
        }
    }

    /// Whether every eigenvalue of the diagonal block of variable `b` exceeds `tau`: whether
    /// `B − τ I` has a Cholesky factorisation (a tenth of the eigenvalues' cost).
    pub fn diagonal_block_exceeds(&self, h: &[f64], b: usize, tau: f64) -> bool {
        let (d, o) = (self.dims[b], self.offsets[b]);
        let at = |r: usize, t: usize| h[self.col_ptr[o + t] + r - t];
        let shifted = |r: usize, c: usize| at(r.max(c), r.min(c)) - if r == c { tau } else { 0.0 };
        match d {
            1 => at(0, 0) > tau,
            2 => nalgebra::Matrix2::from_fn(shifted).cholesky().is_some(),
            3 => nalgebra::Matrix3::from_fn(shifted).cholesky().is_some(),
            _ => {
                let mut m = self.diagonal_block(h, b);
                for i in 0..d {
                    m[(i, i)] -= tau;
                }
                m.cholesky().is_some()
            }
        }
    }

    /// The dense diagonal block of variable `b` from the values `h`.
    pub fn diagonal_block(&self, h: &[f64], b: usize) -> nalgebra::DMatrix<f64> {
        let d = self.dims[b];
        let o = self.offsets[b];
        let mut m = nalgebra::DMatrix::zeros(d, d);
        for t in 0..d {
            let start = self.col_ptr[o + t];
            for r in t..d {
                m[(r, t)] = h[start + r - t];
                m[(t, r)] = h[start + r - t];
            }
        }
        m
    }
}

#[inline]
fn pack(col: usize, row: usize) -> u64 {
    ((col as u64) << 32) | row as u64
}

#[inline]
pub(crate) fn unpack(p: u64) -> (usize, usize) {
    ((p >> 32) as usize, (p & 0xffff_ffff) as usize)
}

/// The block pattern of the lower triangle of `H` for `graph` under `layout`: the distinct pairs
/// of estimated blocks that share a factor, diagonal included, packed `col << 32 | row` with
/// `col ≤ row`, sorted (column-major order).
pub(crate) fn lower_block_pairs(graph: &FactorGraph, layout: &Layout) -> Vec<u64> {
    let mut links = Vec::new();
    let mut blocks = Vec::new();
    for f in graph.iter() {
        blocks.clear();
        blocks.extend(f.keys().iter().filter_map(|k| layout.block(*k)));
        for (a, &ba) in blocks.iter().enumerate() {
            links.extend(blocks[a + 1..].iter().map(|&bb| (ba, bb)));
        }
    }
    lower_pairs(layout.len(), links.into_iter())
}

/// The distinct lower pairs of `nb` blocks and the `links` between them (either way round),
/// every diagonal included, packed `col << 32 | row` with `col ≤ row` and sorted (column-major
/// order): the form [`adjacency_from_lower_pairs`] reads.
pub(crate) fn lower_pairs(nb: usize, links: impl Iterator<Item = (usize, usize)>) -> Vec<u64> {
    let mut pairs: Vec<u64> = (0..nb).map(|b| pack(b, b)).collect();
    pairs.extend(links.map(|(a, b)| pack(a.min(b), a.max(b))));
    pairs.sort_unstable();
    pairs.dedup();
    pairs
}

/// [`lower_block_pairs`] after renumbering the blocks: block `b` becomes `position[b]`.
pub(crate) fn renumbered_pairs(pairs: &[u64], position: &[usize]) -> Vec<u64> {
    let mut out: Vec<u64> = pairs
        .iter()
        .map(|&p| {
            let (c, r) = unpack(p);
            let (c, r) = (position[c], position[r]);
            pack(c.min(r), c.max(r))
        })
        .collect();
    out.sort_unstable();
    out
}

/// The variable adjacency (both triangles, no diagonal, sorted rows, CSC) for fill-reducing
/// orderings, from [`lower_block_pairs`] without sorting: walking the pairs in
/// column-major order, column `j` receives first its rows `c < j` (from pairs `(c, j)`, by
/// increasing `c`), then its rows `r > j` (from pairs `(j, r)`, by increasing `r`).
pub(crate) fn adjacency_from_lower_pairs(nb: usize, pairs: &[u64]) -> (Vec<usize>, Vec<usize>) {
    let mut ptr = vec![0; nb + 1];
    for &p in pairs {
        let (c, r) = unpack(p);
        if c != r {
            ptr[c + 1] += 1;
            ptr[r + 1] += 1;
        }
    }
    for j in 0..nb {
        ptr[j + 1] += ptr[j];
    }
    let mut next = ptr.clone();
    let mut idx = vec![0; ptr[nb]];
    for &p in pairs {
        let (c, r) = unpack(p);
        if c != r {
            idx[next[r]] = c;
            next[r] += 1;
            idx[next[c]] = r;
            next[c] += 1;
        }
    }
    (ptr, idx)
}
