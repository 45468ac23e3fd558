//! Matrices of uniform dense blocks, for the products of the cycle.
//!
//! A scalar compressed column stores one row index per value; a pose graph's operators are made
//! of dense `3 × 3` blocks, so storing one index per block cuts the memory a product streams
//! from 16 to about 8.4 bytes per value. The cycle is bound by that stream.

use faer::sparse::SparseColMat;

/// A stored value: `f64`, or `f32` where a preconditioner's values need no more (half the
/// memory to stream; every product still sums in `f64`).
pub(crate) trait Value: Copy + Default + Into<f64> + Send + Sync {
    fn of(v: f64) -> Self;
}

impl Value for f64 {
    fn of(v: f64) -> Self {
        v
    }
}

impl Value for f32 {
    fn of(v: f64) -> Self {
        v as f32
    }
}

/// A sparse matrix of `rb × cb` dense blocks, stored by block columns; each block column-major.
pub(crate) struct BlockCols<T> {
    /// Block rows (the matrix has `nrb · rb` rows).
    nrb: usize,
    rb: usize,
    cb: usize,
    col_ptr: Vec<usize>,
    rows: Vec<u32>,
    vals: Vec<T>,
}

impl<T: Value> BlockCols<T> {
    /// `m` as blocks of `rb × cb` on the grid of its rows and columns, if its pattern is made of
    /// full blocks (every block column's scalar columns alike, every block complete).
    pub(super) fn from_csc(m: &SparseColMat<usize, f64>, rb: usize, cb: usize) -> Option<Self> {
        let mr = m.as_ref();
        if rb == 0 || cb == 0 || !m.nrows().is_multiple_of(rb) || !m.ncols().is_multiple_of(cb) {
            return None;
        }
        if m.nrows() / rb > u32::MAX as usize {
            return None;
        }
        let nbc = m.ncols() / cb;
        let mut col_ptr = Vec::with_capacity(nbc + 1);
        col_ptr.push(0);
        let mut rows = Vec::new();
        let mut vals = Vec::with_capacity(mr.compute_nnz());
        for jb in 0..nbc {
            let first = mr.row_idx_of_col_raw(jb * cb);
            if first.len() % rb != 0 {
                return None;
            }
            for c in 1..cb {
                if mr.row_idx_of_col_raw(jb * cb + c) != first {
                    return None;
                }
            }
            for blk in first.chunks(rb) {
                let i0 = blk[0];
                if i0 % rb != 0 || blk.iter().enumerate().any(|(r, &i)| i != i0 + r) {
                    return None;
                }
                rows.push((i0 / rb) as u32);
            }
            let start = vals.len();
            vals.resize(start + first.len() * cb, T::default());
            for c in 0..cb {
                for (p, &v) in mr.val_of_col(jb * cb + c).iter().enumerate() {
                    let (b, r) = (p / rb, p % rb);
                    vals[start + b * rb * cb + c * rb + r] = T::of(v);
                }
            }
            col_ptr.push(rows.len());
        }
        Some(BlockCols {
            nrb: m.nrows() / rb,
            rb,
            cb,
            col_ptr,
            rows,
            vals,
        })
    }

    /// A matrix from its parts: `col_ptr` (one more entry than block columns, ending at
    /// `rows.len()`), each column's block rows ascending and below `nrb`, `rb · cb` values per
    /// block.
    pub(super) fn from_parts(
        nrb: usize,
        (rb, cb): (usize, usize),
        col_ptr: Vec<usize>,
        rows: Vec<u32>,
        vals: Vec<T>,
    ) -> Self {
        debug_assert_eq!(col_ptr.last(), Some(&rows.len()));
        debug_assert_eq!(vals.len(), rows.len() * rb * cb);
        BlockCols {
            nrb,
            rb,
            cb,
            col_ptr,
            rows,
            vals,
        }
    }

    /// Block rows and block columns.
    pub(super) fn block_dims(&self) -> (usize, usize) {
        (self.nrb, self.col_ptr.len() - 1)
    }

    /// Rows and columns of a block.
    pub(super) fn block_size(&self) -> (usize, usize) {
        (self.rb, self.cb)
    }

    /// Block rows of block column `jb`, ascending, and the index of its first block.
    pub(super) fn col(&self, jb: usize) -> (&[u32], usize) {
        let (s, e) = (self.col_ptr[jb], self.col_ptr[jb + 1]);
        (&self.rows[s..e], s)
    }

    /// The values of block `k` (column-major).
    pub(super) fn block(&self, k: usize) -> &[T] {
        let bs = self.rb * self.cb;
        &self.vals[k * bs..(k + 1) * bs]
    }

    /// The block at block row `ib` of block column `jb`, if stored.
    pub(super) fn find(&self, ib: usize, jb: usize) -> Option<&[T]> {
        let (rows, s) = self.col(jb);
        let k = rows.binary_search(&(ib as u32)).ok()?;
        Some(self.block(s + k))
    }

    /// Call `f(ib, jb, block)` on every stored block, block column by block column.
    pub(super) fn for_each_block_mut(&mut self, mut f: impl FnMut(usize, usize, &mut [T])) {
        let bs = self.rb * self.cb;
        for jb in 0..self.col_ptr.len() - 1 {
            for k in self.col_ptr[jb]..self.col_ptr[jb + 1] {
                f(
                    self.rows[k] as usize,
                    jb,
                    &mut self.vals[k * bs..(k + 1) * bs],
                );
            }
        }
    }

    /// The same matrix in another precision.
    pub(super) fn convert<U: Value>(&self) -> BlockCols<U> {
        BlockCols {
            nrb: self.nrb,
            rb: self.rb,
            cb: self.cb,
            col_ptr: self.col_ptr.clone(),
            rows: self.rows.clone(),
            vals: self.vals.iter().map(|&v| U::of(v.into())).collect(),
        }
    }

    /// Overwrite the values with `src`'s, of the same pattern, converted (`false`, and nothing
    /// changed, when the patterns differ).
    pub(super) fn copy_values<U: Value>(&mut self, src: &BlockCols<U>) -> bool {
        if (self.rb, self.cb) != (src.rb, src.cb) || !self.has_pattern(&src.col_ptr, &src.rows) {
            return false;
        }
        for (v, &s) in self.vals.iter_mut().zip(&src.vals) {
            *v = T::of(s.into());
        }
        true
    }

    /// Whether the block pattern is `col_ptr`, `rows`.
    pub(super) fn has_pattern(&self, col_ptr: &[usize], rows: &[u32]) -> bool {
        self.col_ptr == col_ptr && self.rows == rows
    }

    /// The values, block after block (each column-major), to overwrite in place.
    pub(super) fn values_mut(&mut self) -> &mut [T] {
        &mut self.vals
    }

    /// The transpose, stored by block columns (each block transposed).
    pub(super) fn transpose(&self) -> BlockCols<T> {
        let (rb, cb) = (self.rb, self.cb);
        let nbc = self.col_ptr.len() - 1;
        let mut col_ptr = vec![0usize; self.nrb + 1];
        self.rows.iter().for_each(|&i| col_ptr[i as usize + 1] += 1);
        for i in 0..self.nrb {
            col_ptr[i + 1] += col_ptr[i];
        }
        let mut fill = col_ptr.clone();
        let mut rows = vec![0u32; self.rows.len()];
        let mut vals = vec![T::default(); self.vals.len()];
        for jb in 0..nbc {
            let (ri, s) = self.col(jb);
            for (k, &ib) in ri.iter().enumerate() {
                let at = fill[ib as usize];
                fill[ib as usize] += 1;
                rows[at] = jb as u32;
                let (src, dst) = (
                    self.block(s + k),
                    &mut vals[at * rb * cb..(at + 1) * rb * cb],
                );
                for c in 0..cb {
                    for r in 0..rb {
                        dst[r * cb + c] = src[c * rb + r];
                    }
                }
            }
        }
        BlockCols {
            nrb: nbc,
            rb: cb,
            cb: rb,
            col_ptr,
            rows,
            vals,
        }
    }

    /// The scalar compressed-column matrix of the same entries (rows sorted).
    pub(super) fn to_csc(&self) -> SparseColMat<usize, f64> {
        let (rb, cb) = (self.rb, self.cb);
        let nbc = self.col_ptr.len() - 1;
        let mut col_ptr = Vec::with_capacity(nbc * cb + 1);
        col_ptr.push(0);
        let mut rows = Vec::with_capacity(self.vals.len());
        let mut vals = Vec::with_capacity(self.vals.len());
        for jb in 0..nbc {
            let (ri, s) = self.col(jb);
            for c in 0..cb {
                for (k, &ib) in ri.iter().enumerate() {
                    let blk = self.block(s + k);
                    for r in 0..rb {
                        rows.push(ib as usize * rb + r);
                        vals.push(blk[c * rb + r].into());
                    }
                }
                col_ptr.push(rows.len());
            }
        }
        SparseColMat::new(
            faer::sparse::SymbolicSparseColMat::new_checked(
                self.nrb * rb,
                nbc * cb,
                col_ptr,
                None,
                rows,
            ),
            vals,
        )
    }

    /// Stored values.
    pub(super) fn nnz(&self) -> usize {
        self.vals.len()
    }

    /// `y = Mᵀ x` (for a symmetric `M`, `M x`), block columns split over threads.
    pub(super) fn gather(&self, x: &[f64], y: &mut [f64], threads: usize) {
        match (self.rb, self.cb) {
            (3, 3) => self.gather_n::<3, 3>(x, y, threads),
            (2, 2) => self.gather_n::<2, 2>(x, y, threads),
            (1, 1) => self.gather_n::<1, 1>(x, y, threads),
            (3, 1) => self.gather_n::<3, 1>(x, y, threads),
            (1, 3) => self.gather_n::<1, 3>(x, y, threads),
            (2, 1) => self.gather_n::<2, 1>(x, y, threads),
            (1, 2) => self.gather_n::<1, 2>(x, y, threads),
            (3, 2) => self.gather_n::<3, 2>(x, y, threads),
            (2, 3) => self.gather_n::<2, 3>(x, y, threads),
            _ => self.gather_dyn(x, y),
        }
    }

    fn gather_n<const RB: usize, const CB: usize>(&self, x: &[f64], y: &mut [f64], threads: usize) {
        use rayon::prelude::*;
        let column = |jb: usize, out: &mut [f64]| {
            let mut acc = [0.0; CB];
            let (s, e) = (self.col_ptr[jb], self.col_ptr[jb + 1]);
            for (k, &ib) in self.rows[s..e].iter().enumerate() {
                let blk = &self.vals[(s + k) * RB * CB..(s + k + 1) * RB * CB];
                let xi = &x[ib as usize * RB..ib as usize * RB + RB];
                for (c, a) in acc.iter_mut().enumerate() {
                    for r in 0..RB {
                        *a += blk[c * RB + r].into() * xi[r];
                    }
                }
            }
            out.copy_from_slice(&acc);
        };
        let nbc = self.col_ptr.len() - 1;
        if threads <= 1 || nbc < 8192 {
            y.chunks_mut(CB)
                .enumerate()
                .for_each(|(jb, out)| column(jb, out));
        } else {
            let per = nbc.div_ceil(4 * threads);
            y.par_chunks_mut(per * CB)
                .enumerate()
                .for_each(|(t, part)| {
                    part.chunks_mut(CB)
                        .enumerate()
                        .for_each(|(j, out)| column(t * per + j, out));
                });
        }
    }

    fn gather_dyn(&self, x: &[f64], y: &mut [f64]) {
        let (rb, cb) = (self.rb, self.cb);
        for (jb, out) in y.chunks_mut(cb).enumerate() {
            out.iter_mut().for_each(|v| *v = 0.0);
            for k in self.col_ptr[jb]..self.col_ptr[jb + 1] {
                let ib = self.rows[k] as usize;
                let blk = &self.vals[k * rb * cb..(k + 1) * rb * cb];
                for (c, o) in out.iter_mut().enumerate() {
                    for r in 0..rb {
                        *o += blk[c * rb + r].into() * x[ib * rb + r];
                    }
                }
            }
        }
    }
}

/// `m` as a dense matrix, by rows (for tests).
#[cfg(test)]
pub(super) fn dense(m: &SparseColMat<usize, f64>) -> Vec<Vec<f64>> {
    let mut d = vec![vec![0.0; m.ncols()]; m.nrows()];
    let mr = m.as_ref();
    for (j, col) in (0..m.ncols()).map(|j| (j, mr.row_idx_of_col_raw(j))) {
        for (&i, &v) in col.iter().zip(mr.val_of_col(j)) {
            d[i][j] = v;
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::sparse::Triplet;

    fn gather_scalar(m: &SparseColMat<usize, f64>, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; m.ncols()];
        crate::multigrid::cycle::gather(m, x, &mut y, 1);
        y
    }

    /// A random pattern of full `3 × 2` blocks, 40 × 30 blocks.
    fn blocked() -> SparseColMat<usize, f64> {
        let mut rng = flatsam_factors::testing::Rng::new(3);
        let mut t = Vec::new();
        for jb in 0..30 {
            for ib in 0..40 {
                if rng.below(4) == 0 {
                    for c in 0..2 {
                        for r in 0..3 {
                            t.push(Triplet::new(3 * ib + r, 2 * jb + c, rng.symmetric(1.0)));
                        }
                    }
                }
            }
        }
        SparseColMat::try_new_from_triplets(120, 60, &t).unwrap()
    }

    #[test]
    fn block_products_equal_the_scalar_ones() {
        let m = blocked();
        let x: Vec<f64> = (0..120).map(|i| (i as f64 * 0.37).sin()).collect();
        let want = gather_scalar(&m, &x);
        let b = BlockCols::<f64>::from_csc(&m, 3, 2).expect("full blocks");
        for threads in [1, 2] {
            let mut y = vec![0.0; 60];
            b.gather(&x, &mut y, threads);
            assert_eq!(y, want);
        }
        let single = BlockCols::<f32>::from_csc(&m, 3, 2).unwrap();
        let mut y = vec![0.0; 60];
        single.gather(&x, &mut y, 1);
        for (p, q) in y.iter().zip(&want) {
            assert!((p - q).abs() < 1e-6, "{p} against {q}");
        }
    }

    #[test]
    fn a_pattern_not_made_of_blocks_is_refused() {
        let m = blocked();
        assert!(
            BlockCols::<f64>::from_csc(&m, 2, 2).is_none(),
            "rows of 3 cut in 2"
        );
        let mut t: Vec<Triplet<usize, usize, f64>> = Vec::new();
        for c in 0..2 {
            for r in 0..3 {
                t.push(Triplet::new(r, c, 1.0));
            }
        }
        t.pop(); // one entry of the block missing
        let partial = SparseColMat::try_new_from_triplets(3, 2, &t).unwrap();
        assert!(BlockCols::<f64>::from_csc(&partial, 3, 2).is_none());
    }
}
