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
use flatsam_factors::{FactorGraph, LinearizedFactor};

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

    /// Add factor `fi`'s contribution to `h` (lower-triangle values) and `g`.
    #[inline]
    pub fn scatter(&self, fi: usize, lin: &LinearizedFactor, h: &mut [f64], g: &mut [f64]) {
        self.scatter_part(fi, lin, &mut Part::whole(h, g, self.dims.len()));
    }

    /// [`HessianPattern::scatter`] of the entries in `part`'s block columns alone (each entry's
    /// sum is then made in the same order whatever the split).
    #[inline]
    fn scatter_part(&self, fi: usize, lin: &LinearizedFactor, part: &mut Part) {
        let blocks = &self.factor_blocks[self.block_start[fi]..self.block_start[fi + 1]];
        let entries = &self.factor_entries[self.entry_start[fi]..self.entry_start[fi + 1]];
        let b = lin.residual.as_slice();
        let m = b.len();
        let dot = |x: &[f64], y: &[f64]| -> f64 { x.iter().zip(y).map(|(p, q)| p * q).sum() };
        let mine = |blk: usize| blk != FIXED && part.blocks.contains(&blk);
        let mut e = 0;
        for (a, &ba) in blocks.iter().enumerate() {
            if ba == FIXED {
                continue;
            }
            let ja = lin.jacobians[a].as_slice();
            if mine(ba) {
                let oa = self.offsets[ba] - part.g_base;
                for (r, gr) in part.g[oa..oa + self.dims[ba]].iter_mut().enumerate() {
                    *gr += dot(&ja[r * m..(r + 1) * m], b);
                }
            }
            for (boff, &bb) in blocks[a..].iter().enumerate() {
                if bb == FIXED {
                    continue;
                }
                let entry = entries[e];
                e += 1;
                // lower triangle: row block ≥ column block
                let (rb, cb) = (ba.max(bb), ba.min(bb));
                if !mine(cb) {
                    continue;
                }
                let jb = lin.jacobians[a + boff].as_slice();
                let (jr, jc) = if ba >= bb { (ja, jb) } else { (jb, ja) };
                let (dr, dc, oc) = (self.dims[rb], self.dims[cb], self.offsets[cb]);
                let h = &mut *part.h;
                if rb == cb {
                    for t in 0..dc {
                        let start = self.col_ptr[oc + t] - t - part.h_base;
                        let ct = &jc[t * m..(t + 1) * m];
                        for r in t..dr {
                            h[start + r] += dot(&jr[r * m..(r + 1) * m], ct);
                        }
                    }
                } else {
                    let below = self.block_below_off[entry];
                    for t in 0..dc {
                        let start = self.col_ptr[oc + t] + (dc - t) + below - part.h_base;
                        let ct = &jc[t * m..(t + 1) * m];
                        for (r, hv) in h[start..start + dr].iter_mut().enumerate() {
                            *hv += dot(&jr[r * m..(r + 1) * m], ct);
                        }
                    }
                }
            }
        }
    }

    /// Add the linearisations `lins` of factors `first..` to `h` and `g`, the block columns
    /// split in two between two threads when `threads > 1` (each entry summed in factor order
    /// either way: the same values bit for bit).
    pub fn scatter_batch(
        &self,
        first: usize,
        lins: &[LinearizedFactor],
        h: &mut [f64],
        g: &mut [f64],
        threads: usize,
    ) {
        let nb = self.dims.len();
        let run = |part: &mut Part| {
            for (i, lin) in lins.iter().enumerate() {
                self.scatter_part(first + i, lin, part);
            }
        };
        if threads < 2 || lins.len() < 1024 || nb < 2 {
            return run(&mut Part::whole(h, g, nb));
        }
        // the block column where half the values lie before
        let half = self.col_ptr[self.dim()] / 2;
        let split = (1..nb)
            .find(|&b| self.col_ptr[self.offsets[b]] >= half)
            .unwrap_or(nb - 1);
        let (hs, gs) = (self.col_ptr[self.offsets[split]], self.offsets[split]);
        let (h0, h1) = h.split_at_mut(hs);
        let (g0, g1) = g.split_at_mut(gs);
        let mut left = Part {
            h: h0,
            g: g0,
            h_base: 0,
            g_base: 0,
            blocks: 0..split,
        };
        let mut right = Part {
            h: h1,
            g: g1,
            h_base: hs,
            g_base: gs,
            blocks: split..nb,
        };
        rayon::join(|| run(&mut left), || run(&mut right));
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
fn unpack(p: u64) -> (usize, usize) {
    ((p >> 32) as usize, (p & 0xffff_ffff) as usize)
}

/// The block pattern of the lower triangle of `H` for `graph` under `layout`: the distinct pairs
/// of estimated blocks that share a factor, diagonal included, packed `col << 32 | row` with
/// `col ≤ row`, sorted (column-major order).
pub(crate) fn lower_block_pairs(graph: &FactorGraph, layout: &Layout) -> Vec<u64> {
    let nb = layout.len();
    let mut pairs: Vec<u64> = (0..nb).map(|b| pack(b, b)).collect();
    let mut blocks = Vec::new();
    for f in graph.iter() {
        blocks.clear();
        blocks.extend(f.keys().iter().filter_map(|k| layout.block(*k)));
        for (a, &ba) in blocks.iter().enumerate() {
            for &bb in &blocks[a + 1..] {
                pairs.push(pack(ba.min(bb), ba.max(bb)));
            }
        }
    }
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

/// The values of `H` and `g` of a range of block columns, with where they start.
struct Part<'a> {
    h: &'a mut [f64],
    g: &'a mut [f64],
    h_base: usize,
    g_base: usize,
    blocks: std::ops::Range<usize>,
}

impl<'a> Part<'a> {
    fn whole(h: &'a mut [f64], g: &'a mut [f64], nb: usize) -> Self {
        Part {
            h,
            g,
            h_base: 0,
            g_base: 0,
            blocks: 0..nb,
        }
    }
}

/// Factors linearised per batch by [`linearize_all`]: enough for both threads to share each batch,
/// few enough that the buffers stay a few megabytes whatever the graph's size.
pub const LINEARIZE_BATCH: usize = 16_384;

/// Linearise every factor of `graph` at `values` and hand the linearisations to `sink` batch by
/// batch (with the index of the batch's first factor), in factor order. Factors are linearised in batches of [`LINEARIZE_BATCH`] into
/// `lins` (buffers reused across batches and calls), each batch in parallel over `threads` scoped
/// threads when it is large; `sink` then runs on the calling thread. So memory does not grow with
/// the graph, and the results do not depend on the thread count.
///
/// Returns the total error, summed in factor order, and the time spent in `sink`.
pub fn linearize_all(
    graph: &FactorGraph,
    values: &flatsam_factors::Values,
    lins: &mut Vec<LinearizedFactor>,
    threads: usize,
    mut sink: impl FnMut(usize, &[LinearizedFactor]),
) -> Result<(f64, std::time::Duration), crate::SolverError> {
    let factors = graph.factors();
    lins.resize_with(
        factors.len().min(LINEARIZE_BATCH),
        LinearizedFactor::default,
    );
    let (mut total, mut in_sink) = (0.0, std::time::Duration::ZERO);
    for first in (0..factors.len()).step_by(LINEARIZE_BATCH) {
        let batch = &mut lins[..(factors.len() - first).min(LINEARIZE_BATCH)];
        let run = |start: usize, chunk: &mut [LinearizedFactor]| {
            for (i, lin) in chunk.iter_mut().enumerate() {
                let index = first + start + i;
                factors[index]
                    .linearize(values, lin)
                    .map_err(|source| crate::SolverError::Factor { index, source })?;
            }
            Ok(())
        };
        parallel_chunks(batch, threads, run)?;
        for lin in batch.iter() {
            total += lin.error;
        }
        let t0 = std::time::Instant::now();
        sink(first, batch);
        in_sink += t0.elapsed();
    }
    Ok((total, in_sink))
}

/// Run `f(start, chunk)` over `threads` contiguous chunks of `items` on rayon's pool (inline when
/// small or single-threaded). Each chunk writes only its own items, so the result does not depend
/// on how the chunks are scheduled.
pub(crate) fn parallel_chunks<T: Send, E: Send>(
    items: &mut [T],
    threads: usize,
    f: impl Fn(usize, &mut [T]) -> Result<(), E> + Sync,
) -> Result<(), E> {
    use rayon::prelude::*;
    if threads <= 1 || items.len() < 4096 {
        return f(0, items);
    }
    let chunk = items.len().div_ceil(threads);
    items
        .par_chunks_mut(chunk)
        .enumerate()
        .try_for_each(|(c, part)| f(c * chunk, part))
}

#[cfg(test)]
mod tests {
    use super::*;
    use flatsam_factors::nalgebra::SVector;
    use flatsam_factors::testing::Rng;
    use flatsam_factors::{Key, NoiseModel, Point2, Pose2, PriorFactor, Values, VectorVar};

    #[test]
    fn the_cholesky_test_of_a_diagonal_block_agrees_with_its_eigenvalues() {
        // blocks of 3 (a pose), 2 (a point), 1 and 4 (vectors)
        let mut g = FactorGraph::new();
        let mut v = Values::new();
        v.set(Key::pose(0), Pose2::identity());
        v.set(Key::landmark(0), Point2::zeros());
        v.set(Key::symbol('a', 0), VectorVar(SVector::<f64, 1>::zeros()));
        v.set(Key::symbol('b', 0), VectorVar(SVector::<f64, 4>::zeros()));
        let p = |d| NoiseModel::unit(d);
        g.add(PriorFactor::new(Key::pose(0), Pose2::identity(), p(3)).unwrap());
        g.add(PriorFactor::new(Key::landmark(0), Point2::zeros(), p(2)).unwrap());
        g.add(
            PriorFactor::new(
                Key::symbol('a', 0),
                VectorVar(SVector::<f64, 1>::zeros()),
                p(1),
            )
            .unwrap(),
        );
        g.add(
            PriorFactor::new(
                Key::symbol('b', 0),
                VectorVar(SVector::<f64, 4>::zeros()),
                p(4),
            )
            .unwrap(),
        );
        let layout = Layout::new(&g, &v, &Default::default()).unwrap();
        let pattern = HessianPattern::new(&g, &layout);
        let mut rng = Rng::new(11);
        let (mut above, mut below) = (0, 0);
        for _ in 0..400 {
            // a random symmetric matrix's lower triangle: some blocks definite, some not
            let h: Vec<f64> = (0..pattern.nnz()).map(|_| rng.symmetric(1.0)).collect();
            let mut h = h;
            for &at in &pattern.diagonal_positions() {
                h[at] += 1.5 * rng.uniform();
            }
            for b in 0..layout.len() {
                let tau = rng.symmetric(0.5);
                let want = pattern.diagonal_block_min_eigenvalue(&h, b) > tau;
                assert_eq!(pattern.diagonal_block_exceeds(&h, b, tau), want);
                if want {
                    above += 1;
                } else {
                    below += 1;
                }
            }
        }
        assert!(above > 100 && below > 100, "{above} above, {below} below");
    }
}
