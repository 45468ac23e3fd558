//! A simplicial Cholesky factorisation in uniform `D × D` blocks.
//!
//! The Hessian of a pose graph is made of `D × D` blocks, one per pair of variables that share a
//! factor: `D = 3` for SE(2) poses, `2` for the chordal start's rotation columns, `1` for its
//! positions. A scalar simplicial factorisation spends most of its time on index work, once per
//! number; in blocks the arithmetic is the same, with one index per `D²` numbers and products of
//! fixed size.
//!
//! The factorisation goes up-looking, one block row `k` of `L` at a time, as the scalar
//! algorithm does (Davis, *Direct Methods for Sparse Linear Systems*, §4.7) with blocks for
//! scalars:
//!
//! ```text
//! L_ki = (H_ki − Σ_{j<i} L_kj L_ijᵀ) L_ii⁻ᵀ      for i in the pattern of row k,
//! L_kk L_kkᵀ = H_kk − Σ_{i<k} L_ki L_kiᵀ          (a dense D × D Cholesky factorisation).
//! ```
//!
//! The pattern of row `k` is the reach of `H`'s row `k` in the elimination tree, taken in
//! topological order (each column after its descendants, whose terms it needs). The analysis
//! computes it for every row once, and with it where each block of `L` lives. So each
//! refactorisation does arithmetic only: it places `H`'s values, then for each row updates a
//! dense accumulator of blocks along the columns of its pattern. The diagonal blocks' inverses
//! are kept, so the triangular solves multiply instead of dividing.
//!
//! Pivots follow the scalar rule exactly: a scalar pivot at or below `ε` becomes `δ` (dynamic
//! regularisation, when `δ > 0`), and a pivot that is then not positive fails.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::simplicial;
use faer::sparse::SymbolicSparseColMatRef;
use flatsam_factors::nalgebra::{SMatrix, SVector};

/// The analysis and the numeric factor of a matrix of uniform `d × d` blocks.
pub(super) struct BlockCholesky {
    /// The block size.
    d: usize,
    /// `L`'s block columns: the diagonal block first, then the block rows ascending.
    col_ptr: Vec<usize>,
    rows: Vec<usize>,
    /// The strict pattern of each block row `k` of `L`: `(column i, slot of L_ki)`, in
    /// topological order of the elimination tree (each column before its ancestors).
    row_ptr: Vec<usize>,
    row_entries: Vec<(usize, usize)>,
    /// Where each value of `H`'s scalar lower triangle lands in `values`.
    dest: Vec<usize>,
    /// `d²` numbers per slot, each block column-major.
    values: Vec<f64>,
    /// The inverse of each diagonal block of `L`.
    inv_diag: Vec<f64>,
    /// The dense accumulator of one block row.
    work: Vec<f64>,
}

/// The block structure of `L`: the elimination tree and each block column's size, enough to
/// count the factorisation's cost before choosing who factorises.
pub(super) struct BlockPattern {
    d: usize,
    /// `H`'s strict upper blocks by column (each block row's strict lower columns, ascending).
    up_ptr: Vec<usize>,
    up_cols: Vec<usize>,
    /// Each block column's parent in the elimination tree (`usize::MAX` for a root).
    parent: Vec<usize>,
    /// `L`'s block columns' starts (the diagonal block counted).
    col_ptr: Vec<usize>,
}

impl BlockPattern {
    /// The structure of the factor of the scalar lower triangle `(col_ptr, row_idx)` (sorted
    /// rows), whose columns form `d × d` blocks ([`uniform_blocks`]). The tree and the column
    /// counts are faer's (`prefactorize_symbolic_cholesky`, `O(nnz(L))` without forming `L`).
    pub(super) fn new(d: usize, col_ptr: &[usize], row_idx: &[usize]) -> Self {
        let nb = (col_ptr.len() - 1) / d;
        // H's strict lower blocks by block column (the rows of every d-th row index)
        let mut h_ptr = Vec::with_capacity(nb + 1);
        let mut h_rows = Vec::new();
        h_ptr.push(0);
        for c in 0..nb {
            let col = &row_idx[col_ptr[c * d]..col_ptr[c * d + 1]];
            h_rows.extend(col[d..].iter().step_by(d).map(|&r| r / d));
            h_ptr.push(h_rows.len());
        }
        let (up_ptr, up_cols) = transpose(nb, &h_ptr, &h_rows);
        let upper = SymbolicSparseColMatRef::new_checked(nb, nb, &up_ptr, None, &up_cols);
        let mut etree = vec![0isize; nb];
        let mut counts = vec![0usize; nb];
        let mut mem = MemBuffer::new(simplicial::prefactorize_symbolic_cholesky_scratch::<usize>(
            nb,
            up_cols.len(),
        ));
        simplicial::prefactorize_symbolic_cholesky(
            &mut etree,
            &mut counts,
            upper,
            MemStack::new(&mut mem),
        );
        let parent = etree
            .iter()
            .map(|&p| usize::try_from(p).unwrap_or(usize::MAX))
            .collect();
        let mut col_ptr_l = vec![0usize; nb + 1];
        for c in 0..nb {
            col_ptr_l[c + 1] = col_ptr_l[c] + counts[c]; // the diagonal block counted
        }
        BlockPattern {
            d,
            up_ptr,
            up_cols,
            parent,
            col_ptr: col_ptr_l,
        }
    }

    /// Each block row's strict pattern: the reach of `H`'s row in the elimination tree, in
    /// topological order (each path from a non-zero up to a marked node is stacked above the
    /// paths found after it), by row.
    fn row_patterns(&self) -> (Vec<usize>, Vec<usize>) {
        let nb = self.parent.len();
        let mut row_ptr = Vec::with_capacity(nb + 1);
        let mut row_cols = Vec::with_capacity(self.col_ptr[nb] - nb);
        let mut mark = vec![usize::MAX; nb];
        let (mut path, mut stack) = (Vec::new(), vec![0usize; nb]);
        row_ptr.push(0);
        for k in 0..nb {
            let mut top = nb;
            mark[k] = k;
            for &i in &self.up_cols[self.up_ptr[k]..self.up_ptr[k + 1]] {
                let mut i = i;
                path.clear();
                while mark[i] != k {
                    mark[i] = k;
                    path.push(i);
                    i = self.parent[i];
                }
                for &v in path.iter().rev() {
                    top -= 1;
                    stack[top] = v;
                }
            }
            row_cols.extend_from_slice(&stack[top..]);
            row_ptr.push(row_cols.len());
        }
        (row_ptr, row_cols)
    }

    /// Scalar non-zeros of `L`.
    pub(super) fn factor_nnz(&self) -> usize {
        factor_nnz(self.d, &self.col_ptr)
    }

    /// The flops of the factorisation as faer counts them (per scalar column of `c` non-zeros,
    /// `c + c (c + 1) / 2`), over the scalar non-zeros of `L`.
    pub(super) fn flop_ratio(&self) -> f64 {
        let d = self.d;
        let mut flops = 0.0;
        for c in 0..self.col_ptr.len() - 1 {
            let below = (self.col_ptr[c + 1] - self.col_ptr[c] - 1) * d;
            for t in 0..d {
                let n = (below + d - t) as f64;
                flops += n + n * (n + 1.0) / 2.0;
            }
        }
        flops / self.factor_nnz().max(1) as f64
    }
}

/// Scalar non-zeros of a block factor of block size `d` with block columns `col_ptr`.
fn factor_nnz(d: usize, col_ptr: &[usize]) -> usize {
    let nb = col_ptr.len() - 1;
    (col_ptr[nb] - nb) * d * d + nb * d * (d + 1) / 2
}

impl BlockCholesky {
    /// The factorisation on `pattern`, the pattern of the factor of the scalar lower triangle
    /// `(col_ptr, row_idx)`: where each block of `L` lives and each value of `H` lands.
    pub(super) fn new(pattern: BlockPattern, col_ptr: &[usize], row_idx: &[usize]) -> Self {
        let (row_ptr, row_cols) = pattern.row_patterns();
        let BlockPattern {
            d,
            col_ptr: col_ptr_l,
            ..
        } = pattern;
        let nb = col_ptr_l.len() - 1;
        // L's columns: the rows k of each column i, in the order the rows come (ascending)
        let mut next: Vec<usize> = col_ptr_l[..nb].iter().map(|&p| p + 1).collect();
        let mut rows = vec![0usize; col_ptr_l[nb]];
        for c in 0..nb {
            rows[col_ptr_l[c]] = c;
        }
        let mut row_entries = Vec::with_capacity(row_cols.len());
        for k in 0..nb {
            for &i in &row_cols[row_ptr[k]..row_ptr[k + 1]] {
                rows[next[i]] = k;
                row_entries.push((i, next[i]));
                next[i] += 1;
            }
        }
        let dest = destinations(d, col_ptr, row_idx, &col_ptr_l, &rows);
        let slots = rows.len();
        BlockCholesky {
            d,
            col_ptr: col_ptr_l,
            rows,
            row_ptr,
            row_entries,
            dest,
            values: vec![0.0; slots * d * d],
            inv_diag: vec![0.0; nb * d * d],
            work: vec![0.0; nb * d * d],
        }
    }

    /// Scalar non-zeros of `L`.
    pub(super) fn factor_nnz(&self) -> usize {
        factor_nnz(self.d, &self.col_ptr)
    }

    /// Numeric `L Lᵀ = H` for the lower-triangle values `h`; a scalar pivot `≤ eps` becomes
    /// `delta` when `delta > 0`. `false` on a pivot that is not positive.
    pub(super) fn factorize(&mut self, h: &[f64], eps: f64, delta: f64) -> bool {
        match self.d {
            1 => self.numeric::<1>(h, eps, delta),
            2 => self.numeric::<2>(h, eps, delta),
            3 => self.numeric::<3>(h, eps, delta),
            _ => unreachable!("block sizes are 1, 2 or 3"),
        }
    }

    /// Solve `L Lᵀ x = rhs` in place.
    pub(super) fn solve_in_place(&self, rhs: &mut [f64]) {
        match self.d {
            1 => self.solve::<1>(rhs),
            2 => self.solve::<2>(rhs),
            3 => self.solve::<3>(rhs),
            _ => unreachable!("block sizes are 1, 2 or 3"),
        }
    }

    fn numeric<const D: usize>(&mut self, h: &[f64], eps: f64, delta: f64) -> bool {
        self.values.fill(0.0);
        for (&to, &v) in self.dest.iter().zip(h) {
            self.values[to] = v;
        }
        let nb = self.col_ptr.len() - 1;
        let (values, work, inv) = (&mut self.values, &mut self.work, &mut self.inv_diag);
        for k in 0..nb {
            let entries = &self.row_entries[self.row_ptr[k]..self.row_ptr[k + 1]];
            for &(i, p) in entries {
                put::<D>(work, i, &get::<D>(values, p));
            }
            let mut diag = get::<D>(values, self.col_ptr[k]);
            for &(i, p) in entries {
                let lki = get::<D>(work, i) * get::<D>(inv, i).transpose();
                for q in self.col_ptr[i] + 1..p {
                    let r = self.rows[q];
                    let update = lki * get::<D>(values, q).transpose();
                    sub::<D>(work, r, &update);
                }
                diag -= lki * lki.transpose();
                put::<D>(values, p, &lki);
            }
            let Some(l) = dense_cholesky(&diag, eps, delta) else {
                return false;
            };
            put::<D>(values, self.col_ptr[k], &l);
            put::<D>(inv, k, &lower_inverse(&l));
        }
        true
    }

    fn solve<const D: usize>(&self, b: &mut [f64]) {
        let nb = self.col_ptr.len() - 1;
        let vec = |b: &[f64], c: usize| SVector::<f64, D>::from_column_slice(&b[c * D..c * D + D]);
        for c in 0..nb {
            let y = get::<D>(&self.inv_diag, c) * vec(b, c);
            b[c * D..c * D + D].copy_from_slice(y.as_slice());
            for q in self.col_ptr[c] + 1..self.col_ptr[c + 1] {
                let r = self.rows[q];
                let t = get::<D>(&self.values, q) * y;
                for s in 0..D {
                    b[r * D + s] -= t[s];
                }
            }
        }
        for c in (0..nb).rev() {
            let mut s = vec(b, c);
            for q in self.col_ptr[c] + 1..self.col_ptr[c + 1] {
                s -= get::<D>(&self.values, q).transpose() * vec(b, self.rows[q]);
            }
            let x = get::<D>(&self.inv_diag, c).transpose() * s;
            b[c * D..c * D + D].copy_from_slice(x.as_slice());
        }
    }
}

/// The uniform block size of the scalar lower triangle `(col_ptr, row_idx)`: the largest `d` of
/// 3 and 2 such that every `d` consecutive columns hold a full lower diagonal block and then the
/// same whole, aligned `d × d` blocks; else 1.
pub(super) fn uniform_blocks(col_ptr: &[usize], row_idx: &[usize]) -> usize {
    let n = col_ptr.len() - 1;
    let column = |j: usize| &row_idx[col_ptr[j]..col_ptr[j + 1]];
    let blocked = |d: usize| {
        n.is_multiple_of(d)
            && (0..n / d).all(|c| {
                let base = c * d;
                let first = column(base);
                let whole = first.len() >= d
                    && first[..d].iter().copied().eq(base..base + d)
                    && (first.len() - d).is_multiple_of(d)
                    && first[d..]
                        .chunks(d)
                        .all(|g| g[0] % d == 0 && g.iter().copied().eq(g[0]..g[0] + d));
                whole && (1..d).all(|t| column(base + t) == &first[t..])
            })
    };
    [3, 2].into_iter().find(|&d| blocked(d)).unwrap_or(1)
}

/// The transpose of the pattern `(ptr, rows)` of `n` columns (sorted rows): each row's columns,
/// ascending; of a strict lower pattern, the strict upper one by column.
pub(super) fn transpose(nb: usize, ptr: &[usize], rows: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let mut up_ptr = vec![0usize; nb + 1];
    for &r in rows {
        up_ptr[r + 1] += 1;
    }
    for k in 0..nb {
        up_ptr[k + 1] += up_ptr[k];
    }
    let mut next = up_ptr[..nb].to_vec();
    let mut cols = vec![0usize; rows.len()];
    for c in 0..nb {
        for &r in &rows[ptr[c]..ptr[c + 1]] {
            cols[next[r]] = c;
            next[r] += 1;
        }
    }
    (up_ptr, cols)
}

/// For each scalar value of `H`'s lower triangle, its place in the block values of `L`.
fn destinations(
    d: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
    l_ptr: &[usize],
    l_rows: &[usize],
) -> Vec<usize> {
    let mut dest = Vec::with_capacity(row_idx.len());
    for (c, &diagonal) in l_ptr[..l_ptr.len() - 1].iter().enumerate() {
        for t in 0..d {
            let j = c * d + t;
            let mut slot = diagonal;
            for &r in &row_idx[col_ptr[j]..col_ptr[j + 1]] {
                // both ascending, and H's pattern lies within L's (no division: d is not known
                // to the compiler, and this runs once per value)
                while r >= (l_rows[slot] + 1) * d {
                    slot += 1;
                }
                dest.push(slot * d * d + t * d + (r - l_rows[slot] * d));
            }
        }
    }
    dest
}

fn get<const D: usize>(v: &[f64], slot: usize) -> SMatrix<f64, D, D> {
    SMatrix::from_column_slice(&v[slot * D * D..(slot + 1) * D * D])
}

fn put<const D: usize>(v: &mut [f64], slot: usize, m: &SMatrix<f64, D, D>) {
    v[slot * D * D..(slot + 1) * D * D].copy_from_slice(m.as_slice());
}

fn sub<const D: usize>(v: &mut [f64], slot: usize, m: &SMatrix<f64, D, D>) {
    for (a, b) in v[slot * D * D..(slot + 1) * D * D]
        .iter_mut()
        .zip(m.as_slice())
    {
        *a -= b;
    }
}

/// The lower Cholesky factor of the symmetric `a` (its lower triangle read), each scalar pivot
/// `≤ eps` replaced by `delta` when `delta > 0`; `None` when a pivot is not positive.
pub(super) fn dense_cholesky<const D: usize>(
    a: &SMatrix<f64, D, D>,
    eps: f64,
    delta: f64,
) -> Option<SMatrix<f64, D, D>> {
    let mut l = SMatrix::<f64, D, D>::zeros();
    for j in 0..D {
        let mut p = a[(j, j)];
        for m in 0..j {
            p -= l[(j, m)] * l[(j, m)];
        }
        if delta > 0.0 && p <= eps {
            p = delta;
        }
        if p.is_nan() || p <= 0.0 {
            return None;
        }
        let ljj = p.sqrt();
        l[(j, j)] = ljj;
        for i in j + 1..D {
            let mut s = a[(i, j)];
            for m in 0..j {
                s -= l[(i, m)] * l[(j, m)];
            }
            l[(i, j)] = s / ljj;
        }
    }
    Some(l)
}

/// The inverse of the lower-triangular `l` (non-zero diagonal), by forward substitution.
fn lower_inverse<const D: usize>(l: &SMatrix<f64, D, D>) -> SMatrix<f64, D, D> {
    let mut inv = SMatrix::<f64, D, D>::zeros();
    for c in 0..D {
        inv[(c, c)] = 1.0 / l[(c, c)];
        for i in c + 1..D {
            let mut s = 0.0;
            for m in c..i {
                s -= l[(i, m)] * inv[(m, c)];
            }
            inv[(i, c)] = s / l[(i, i)];
        }
    }
    inv
}
