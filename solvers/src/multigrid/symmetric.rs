//! The full symmetric matrix of `H` from the values of its lower triangle, rebuilt at every
//! factorisation: in dense blocks when every node has the same dimension and the pattern is
//! made of full blocks (pose graphs), else in scalar columns.
//!
//! The blocks' pattern and, per block, where its columns start in the lower triangle, take
//! about 15 bytes a block; a scalar full pattern with a source per entry takes 12 bytes a
//! value (100 bytes a `3 × 3` block), and a copy of it at each factorisation.

use super::blocks::BlockCols;
use faer::sparse::{SparseColMat, SymbolicSparseColMat};

/// The full matrix's layout and sources.
pub(crate) enum Symmetric {
    /// Blocks of `d × d`: per stored block, its kind and the start in the lower-triangle values
    /// of each of the `d` columns of the lower block it is read from.
    Blocks {
        d: usize,
        col_ptr: Vec<usize>,
        rows: Vec<u32>,
        kind: Vec<Kind>,
        starts: Vec<u32>,
    },
    /// Scalar columns: per full entry, its index in the lower-triangle values.
    Scalar {
        full: SymbolicSparseColMat<usize>,
        source: Vec<u32>,
    },
}

/// How a block of the full matrix is read from the lower triangle.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum Kind {
    /// A block of the lower triangle: entry `(r, c)` at `start_c + r`.
    Lower,
    /// A diagonal block: entry `(r, c)`, `r ≥ c`, at `start_c + r − c`, the others mirrored.
    Diagonal,
    /// The transpose of a lower block: entry `(r, c)` at `start_r + c`.
    Upper,
}

/// The matrix built from the lower-triangle values.
pub(crate) enum Full {
    Blocks(BlockCols<f64>),
    Scalar(SparseColMat<usize, f64>),
}

impl Full {
    /// A symmetric matrix of `d × d` blocks given whole (both triangles): `col_ptr` over the
    /// block columns, each column's block rows ascending, each block's values column-major.
    pub(crate) fn from_blocks(
        d: usize,
        col_ptr: Vec<usize>,
        rows: Vec<u32>,
        vals: Vec<f64>,
    ) -> Full {
        let nb = col_ptr.len() - 1;
        Full::Blocks(BlockCols::from_parts(nb, (d, d), col_ptr, rows, vals))
    }
    /// The matrix in blocks of `d × d` if it is (or can be turned into) them, else its scalar
    /// columns back.
    pub(crate) fn into_blocks(
        self,
        d: Option<usize>,
    ) -> Result<BlockCols<f64>, SparseColMat<usize, f64>> {
        match self {
            Full::Blocks(b) => Ok(b),
            Full::Scalar(m) => d.and_then(|d| BlockCols::from_csc(&m, d, d)).ok_or(m),
        }
    }
}

impl Symmetric {
    /// The layout of the full matrix of the lower-triangle pattern `(col_ptr, row_idx)` (rows
    /// sorted, at most 2³² values), whose nodes start at `offsets`.
    pub(crate) fn new(col_ptr: &[usize], row_idx: &[usize], offsets: &[usize]) -> Self {
        super::uniform(offsets)
            .filter(|&d| d > 0)
            .and_then(|d| blocks(col_ptr, row_idx, d))
            .unwrap_or_else(|| scalar(col_ptr, row_idx))
    }

    /// The full matrix of the lower-triangle values `h`.
    pub(crate) fn matrix(&self, h: &[f64]) -> Full {
        match self {
            Symmetric::Scalar { full, source } => {
                let vals = source.iter().map(|&e| h[e as usize]).collect();
                Full::Scalar(SparseColMat::new(full.clone(), vals))
            }
            Symmetric::Blocks {
                d, col_ptr, rows, ..
            } => {
                let mut vals = vec![0.0; rows.len() * d * d];
                self.fill(h, &mut vals);
                let nb = col_ptr.len() - 1;
                Full::Blocks(BlockCols::from_parts(
                    nb,
                    (*d, *d),
                    col_ptr.clone(),
                    rows.clone(),
                    vals,
                ))
            }
        }
    }

    /// Write the full matrix of `h` into `m`, a matrix of this layout's block pattern (as
    /// [`Symmetric::matrix`] made it), without allocating: `false`, and `m` untouched, when the
    /// layout is scalar or `m`'s pattern is another.
    pub(crate) fn refill(&self, h: &[f64], m: &mut BlockCols<f64>) -> bool {
        let Symmetric::Blocks {
            d, col_ptr, rows, ..
        } = self
        else {
            return false;
        };
        if m.block_size() != (*d, *d) || !m.has_pattern(col_ptr, rows) {
            return false;
        }
        self.fill(h, m.values_mut());
        true
    }

    /// The blocks' values read from `h` (blocks layout only).
    fn fill(&self, h: &[f64], vals: &mut [f64]) {
        let Symmetric::Blocks {
            d, kind, starts, ..
        } = self
        else {
            return;
        };
        let d = *d;
        for (k, blk) in vals.chunks_mut(d * d).enumerate() {
            let s = &starts[k * d..(k + 1) * d];
            for c in 0..d {
                for r in 0..d {
                    let at = match kind[k] {
                        Kind::Lower => s[c] as usize + r,
                        Kind::Diagonal if r >= c => s[c] as usize + r - c,
                        Kind::Diagonal => s[r] as usize + c - r,
                        Kind::Upper => s[r] as usize + c,
                    };
                    blk[c * d + r] = h[at];
                }
            }
        }
    }
}

/// What [`lower_blocks`] finds.
type LowerBlocks = (Vec<Vec<(u32, usize)>>, Vec<u32>, Vec<usize>);

/// The lower triangle's blocks of each block column (block row, index of the block), the
/// start of each block's columns in the values, and the count of full blocks per block column
/// (shifted by one), if the pattern is made of full blocks.
fn lower_blocks(col_ptr: &[usize], row_idx: &[usize], d: usize) -> Option<LowerBlocks> {
    let n = col_ptr.len() - 1;
    if !n.is_multiple_of(d) {
        return None;
    }
    let nb = n / d;
    // the lower blocks of each block column, with their columns' starts
    let mut lower: Vec<Vec<(u32, usize)>> = Vec::with_capacity(nb); // (block row, index)
    let mut lstarts: Vec<u32> = Vec::new();
    let mut count = vec![0usize; nb + 1];
    for jb in 0..nb {
        let first = &row_idx[col_ptr[jb * d]..col_ptr[jb * d + 1]];
        // the diagonal block's d rows, then full blocks
        if first.len() < d || !(first.len() - d).is_multiple_of(d) {
            return None;
        }
        if (0..d).any(|r| first[r] != jb * d + r) {
            return None;
        }
        let mut col = Vec::with_capacity((first.len() - d) / d + 1);
        for blk in std::iter::once(&first[..d]).chain(first[d..].chunks(d)) {
            let ib = blk[0] / d;
            if blk[0] % d != 0 || blk.iter().enumerate().any(|(r, &i)| i != ib * d + r) {
                return None;
            }
            col.push((ib as u32, lstarts.len() / d));
            count[jb + 1] += 1;
            if ib != jb {
                count[ib + 1] += 1;
            }
            lstarts.extend(std::iter::repeat_n(0, d));
        }
        // every column of the block column: the same blocks, each from its own start
        for c in 0..d {
            let j = jb * d + c;
            let rows = &row_idx[col_ptr[j]..col_ptr[j + 1]];
            if rows.len() != first.len() - c
                || rows[..d - c] != first[c..d]
                || rows[d - c..] != first[d..]
            {
                return None;
            }
            for (b, &(_, li)) in col.iter().enumerate() {
                let at = if b == 0 {
                    col_ptr[j]
                } else {
                    col_ptr[j] + (d - c) + (b - 1) * d
                };
                lstarts[li * d + c] = u32::try_from(at).ok()?;
            }
        }
        lower.push(col);
    }
    Some((lower, lstarts, count))
}

/// The block layout, if every node has `d` unknowns and the lower pattern is made of full
/// blocks (lower-complete on the diagonal).
fn blocks(col_ptr: &[usize], row_idx: &[usize], d: usize) -> Option<Symmetric> {
    let (lower, lstarts, mut count) = lower_blocks(col_ptr, row_idx, d)?;
    let nb = lower.len();
    for jb in 0..nb {
        count[jb + 1] += count[jb];
    }
    let total = count[nb];
    let (mut rows, mut kind, mut starts) = (
        vec![0u32; total],
        vec![Kind::Lower; total],
        vec![0u32; total * d],
    );
    let mut fill = count.clone();
    // block column jb: its upper blocks (from the lower blocks (jb, j'), j' < jb, in column
    // order, so sorted), its diagonal, its lower blocks
    for (jb, col) in lower.iter().enumerate() {
        for &(ib, li) in col {
            let ib = ib as usize;
            let src = &lstarts[li * d..(li + 1) * d];
            if ib != jb {
                let at = fill[ib];
                fill[ib] += 1;
                rows[at] = jb as u32;
                kind[at] = Kind::Upper;
                starts[at * d..(at + 1) * d].copy_from_slice(src);
            }
        }
        for &(ib, li) in col {
            let at = fill[jb];
            fill[jb] += 1;
            rows[at] = ib;
            kind[at] = if ib as usize == jb {
                Kind::Diagonal
            } else {
                Kind::Lower
            };
            starts[at * d..(at + 1) * d].copy_from_slice(&lstarts[li * d..(li + 1) * d]);
        }
    }
    Some(Symmetric::Blocks {
        d,
        col_ptr: count,
        rows,
        kind,
        starts,
    })
}

/// The scalar layout: column `j` of the full matrix is row `j` of the lower triangle (entries
/// of the columns before `j`, in column order, so sorted), then column `j` of it.
fn scalar(col_ptr: &[usize], row_idx: &[usize]) -> Symmetric {
    let n = col_ptr.len() - 1;
    let mut count = vec![0usize; n + 1];
    for j in 0..n {
        for &i in &row_idx[col_ptr[j]..col_ptr[j + 1]] {
            count[j + 1] += 1;
            if i != j {
                count[i + 1] += 1;
            }
        }
    }
    for j in 0..n {
        count[j + 1] += count[j];
    }
    let full_ptr = count.clone();
    let mut fill = count;
    let nnz = full_ptr[n];
    let mut rows = vec![0usize; nnz];
    let mut source = vec![0u32; nnz];
    for j in 0..n {
        let column = col_ptr[j]..col_ptr[j + 1];
        for (e, &i) in column.clone().zip(&row_idx[column.clone()]) {
            if i != j {
                rows[fill[i]] = j;
                source[fill[i]] = e as u32;
                fill[i] += 1;
            }
        }
        // every upper entry of column j, (r, j) with r < j, came from an earlier column
        for (e, &i) in column.clone().zip(&row_idx[column]) {
            rows[fill[j]] = i;
            source[fill[j]] = e as u32;
            fill[j] += 1;
        }
    }
    Symmetric::Scalar {
        full: SymbolicSparseColMat::new_checked(n, n, full_ptr, None, rows),
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::multigrid::blocks::dense;

    /// The lower triangle of a symmetric matrix of `3 × 3` blocks on a path of `nb` nodes with
    /// one chord, as (col_ptr, row_idx, values), and the dense matrix.
    fn lower(nb: usize) -> (Vec<usize>, Vec<usize>, Vec<f64>, Vec<Vec<f64>>) {
        let n = 3 * nb;
        let mut dense = vec![vec![0.0; n]; n];
        let mut rng = flatsam_factors::testing::Rng::new(9);
        let coupled = |a: usize, b: usize| {
            a == b || a.abs_diff(b) == 1 || (a.min(b) == 0 && a.max(b) == nb - 1)
        };
        for jb in 0..nb {
            for ib in jb..nb {
                if coupled(ib, jb) {
                    for c in 0..3 {
                        for r in 0..3 {
                            let (i, j) = (3 * ib + r, 3 * jb + c);
                            if i >= j {
                                let v = rng.symmetric(1.0);
                                dense[i][j] = v;
                                dense[j][i] = v;
                            }
                        }
                    }
                }
            }
        }
        let (mut ptr, mut rows, mut vals) = (vec![0], Vec::new(), Vec::new());
        for j in 0..n {
            for (i, row) in dense.iter().enumerate().skip(j) {
                if coupled(i / 3, j / 3) {
                    rows.push(i);
                    vals.push(row[j]);
                }
            }
            ptr.push(rows.len());
        }
        (ptr, rows, vals, dense)
    }

    /// The offsets of `n` nodes of dimension `d`.
    fn nodes(n: usize, d: usize) -> Vec<usize> {
        (0..=n).map(|u| u * d).collect()
    }

    #[test]
    fn blocks_and_scalar_columns_rebuild_the_same_symmetric_matrix() {
        let (ptr, rows, vals, want) = lower(7);
        let blocks = Symmetric::new(&ptr, &rows, &nodes(7, 3));
        assert!(matches!(blocks, Symmetric::Blocks { .. }));
        let scalar = Symmetric::new(&ptr, &rows, &[0, 1, 21]);
        for s in [blocks, scalar] {
            let m = match s.matrix(&vals) {
                Full::Blocks(b) => b.to_csc(),
                Full::Scalar(m) => m,
            };
            assert_eq!(dense(&m), want);
        }
    }

    #[test]
    fn a_pattern_not_made_of_blocks_falls_back_to_scalar_columns() {
        let (mut ptr, mut rows, mut vals, _) = lower(5);
        // the last entry of column 0 dropped: its last block is no longer full
        rows.remove(ptr[1] - 1);
        vals.remove(ptr[1] - 1);
        ptr.iter_mut().skip(1).for_each(|p| *p -= 1);
        let s = Symmetric::new(&ptr, &rows, &nodes(5, 3));
        assert!(matches!(s, Symmetric::Scalar { .. }));
        assert!(matches!(s.matrix(&vals), Full::Scalar(_)));
        let (ptr, rows, _, _) = lower(5);
        assert!(matches!(
            Symmetric::new(&ptr, &rows, &[0, 3, 5, 15]), // no common dimension
            Symmetric::Scalar { .. }
        ));
    }
}
