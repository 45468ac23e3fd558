//! The normal equations `H δ = −g` of a linearised graph, assembled in place on a fixed pattern.
//!
//! With whitened Jacobian blocks `A_{f,i}` and residuals `b_f`, the Gauss-Newton model
//! `½ Σ_f ‖b_f + Σ_i A_{f,i} δ_i‖²` has Hessian blocks `H_ij = Σ_f A_{f,i}ᵀ A_{f,j}` and gradient
//! `g_i = Σ_f A_{f,i}ᵀ b_f`. The block pattern of `H` depends only on which variables share a
//! factor, so it is computed once ([`HessianPattern::new`]): the lower triangle as a compressed
//! sparse column (CSC) matrix, plus, for every factor and every pair of its variables, the block
//! entry its product lands in. Each iteration then only overwrites the numeric values.

use crate::Layout;
use flatsam_factors::{FactorGraph, LinearizedFactor};

/// The fixed sparsity structure of the lower triangle of `H`.
#[derive(Clone, Debug)]
pub struct HessianPattern {
    /// Block CSC: for block column `j`, rows `block_rows[block_col_ptr[j]..block_col_ptr[j+1]]`,
    /// the first being `j` itself.
    block_col_ptr: Vec<usize>,
    block_rows: Vec<usize>,
    /// For every block entry, the offset of its rows below the diagonal block within its columns.
    block_below_off: Vec<usize>,
    /// Scalar CSC of the lower triangle.
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Per factor: block index of each key (`usize::MAX` for a fixed variable).
    factor_blocks: Vec<Vec<usize>>,
    /// Per factor: the block entry of each estimated pair `(a ≤ b)` in key-pair order.
    factor_entries: Vec<Vec<usize>>,
    /// Block offsets and dims (copied from the layout).
    offsets: Vec<usize>,
    dims: Vec<usize>,
}

const FIXED: usize = usize::MAX;

impl HessianPattern {
    pub fn new(graph: &FactorGraph, layout: &Layout) -> Self {
        let nb = layout.len();
        let mut factor_blocks = Vec::with_capacity(graph.len());
        let mut pairs: Vec<(usize, usize)> = (0..nb).map(|j| (j, j)).collect();
        for f in graph.iter() {
            let blocks: Vec<usize> = f
                .keys()
                .iter()
                .map(|k| layout.block(*k).unwrap_or(FIXED))
                .collect();
            for (a, &ba) in blocks.iter().enumerate() {
                if ba == FIXED {
                    continue;
                }
                for &bb in &blocks[a..] {
                    if bb != FIXED {
                        pairs.push((ba.min(bb), ba.max(bb)));
                    }
                }
            }
            factor_blocks.push(blocks);
        }
        // (col, row) sorted: column-major order of the lower triangle.
        pairs.sort_unstable();
        pairs.dedup();
        let mut block_col_ptr = vec![0; nb + 1];
        let mut block_rows = Vec::with_capacity(pairs.len());
        for &(c, r) in &pairs {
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
            s + block_rows[s..e].binary_search(&r).expect("pair inserted above")
        };
        let factor_entries = factor_blocks
            .iter()
            .map(|blocks| {
                let mut v = Vec::new();
                for (a, &ba) in blocks.iter().enumerate() {
                    if ba == FIXED {
                        continue;
                    }
                    for &bb in &blocks[a..] {
                        if bb != FIXED {
                            v.push(find(ba.max(bb), ba.min(bb)));
                        }
                    }
                }
                v
            })
            .collect();
        HessianPattern {
            block_col_ptr,
            block_rows,
            block_below_off,
            col_ptr,
            row_idx,
            factor_blocks,
            factor_entries,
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
    pub fn col_ptr(&self) -> &[usize] {
        &self.col_ptr
    }
    pub fn row_idx(&self) -> &[usize] {
        &self.row_idx
    }
    /// Number of variable blocks.
    pub fn num_blocks(&self) -> usize {
        self.dims.len()
    }
    /// Block adjacency (both triangles, no diagonal) in CSC form, for fill-reducing orderings.
    pub fn block_adjacency(&self) -> (Vec<usize>, Vec<usize>) {
        let nb = self.num_blocks();
        let mut deg = vec![0usize; nb];
        for j in 0..nb {
            for &r in &self.block_rows[self.block_col_ptr[j] + 1..self.block_col_ptr[j + 1]] {
                deg[j] += 1;
                deg[r] += 1;
            }
        }
        let mut ptr = vec![0; nb + 1];
        for j in 0..nb {
            ptr[j + 1] = ptr[j] + deg[j];
        }
        let mut fill = ptr[..nb].to_vec();
        let mut idx = vec![0; ptr[nb]];
        for j in 0..nb {
            for &r in &self.block_rows[self.block_col_ptr[j] + 1..self.block_col_ptr[j + 1]] {
                idx[fill[j]] = r;
                fill[j] += 1;
                idx[fill[r]] = j;
                fill[r] += 1;
            }
        }
        for j in 0..nb {
            idx[ptr[j]..ptr[j + 1]].sort_unstable();
        }
        (ptr, idx)
    }
    /// Position of each scalar diagonal entry in the value array.
    pub fn diagonal_positions(&self) -> Vec<usize> {
        self.col_ptr[..self.dim()].to_vec()
    }

    /// Add factor `fi`'s contribution to `h` (lower-triangle values) and `g`.
    #[inline]
    pub fn scatter(&self, fi: usize, lin: &LinearizedFactor, h: &mut [f64], g: &mut [f64]) {
        let blocks = &self.factor_blocks[fi];
        let entries = &self.factor_entries[fi];
        let mut e = 0;
        let m = lin.residual.len();
        for (a, &ba) in blocks.iter().enumerate() {
            if ba == FIXED {
                continue;
            }
            let ja = &lin.jacobians[a];
            // gradient
            let oa = self.offsets[ba];
            for r in 0..self.dims[ba] {
                let col = ja.column(r);
                let mut acc = 0.0;
                for i in 0..m {
                    acc += col[i] * lin.residual[i];
                }
                g[oa + r] += acc;
            }
            for (boff, &bb) in blocks[a..].iter().enumerate() {
                if bb == FIXED {
                    continue;
                }
                let jb = &lin.jacobians[a + boff];
                let entry = entries[e];
                e += 1;
                // lower: row block ≥ column block
                let (rb, cb, jr, jc) = if ba >= bb {
                    (ba, bb, ja, jb)
                } else {
                    (bb, ba, jb, ja)
                };
                let dc = self.dims[cb];
                let dr = self.dims[rb];
                let oc = self.offsets[cb];
                if rb == cb {
                    for t in 0..dc {
                        let start = self.col_ptr[oc + t];
                        let ct = jc.column(t);
                        for r in t..dr {
                            let cr = jr.column(r);
                            let mut acc = 0.0;
                            for i in 0..m {
                                acc += cr[i] * ct[i];
                            }
                            h[start + r - t] += acc;
                        }
                    }
                } else {
                    let below = self.block_below_off[entry];
                    for t in 0..dc {
                        let start = self.col_ptr[oc + t] + (dc - t) + below;
                        let ct = jc.column(t);
                        for r in 0..dr {
                            let cr = jr.column(r);
                            let mut acc = 0.0;
                            for i in 0..m {
                                acc += cr[i] * ct[i];
                            }
                            h[start + r] += acc;
                        }
                    }
                }
            }
        }
    }

    /// `y = H x` using the stored lower triangle.
    pub fn multiply(&self, h: &[f64], x: &[f64], y: &mut [f64]) {
        y.iter_mut().for_each(|v| *v = 0.0);
        for c in 0..self.dim() {
            for p in self.col_ptr[c]..self.col_ptr[c + 1] {
                let r = self.row_idx[p];
                y[r] += h[p] * x[c];
                if r != c {
                    y[c] += h[p] * x[r];
                }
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

/// Linearise every factor of `graph` at `values` into `lins` (buffers reused), in parallel over
/// `threads` scoped threads when the graph is large. Returns the total error.
pub fn linearize_all(
    graph: &FactorGraph,
    values: &flatsam_factors::Values,
    lins: &mut Vec<LinearizedFactor>,
    threads: usize,
) -> Result<f64, crate::SolverError> {
    lins.resize_with(graph.len(), LinearizedFactor::default);
    let factors = graph.factors();
    let run = |start: usize, chunk: &mut [LinearizedFactor]| -> Result<f64, crate::SolverError> {
        let mut err = 0.0;
        for (i, lin) in chunk.iter_mut().enumerate() {
            factors[start + i]
                .linearize(values, lin)
                .map_err(|source| crate::SolverError::Factor {
                    index: start + i,
                    source,
                })?;
            err += lin.error;
        }
        Ok(err)
    };
    if threads <= 1 || graph.len() < 4096 {
        return run(0, lins);
    }
    let chunk = graph.len().div_ceil(threads);
    std::thread::scope(|s| {
        let handles: Vec<_> = lins
            .chunks_mut(chunk)
            .enumerate()
            .map(|(c, part)| {
                let run = &run;
                s.spawn(move || run(c * chunk, part))
            })
            .collect();
        let mut total = 0.0;
        for h in handles {
            total += h.join().expect("linearisation thread panicked")?;
        }
        Ok(total)
    })
}
