//! The Schur complement of a leading block-diagonal part: many small independent variables (the
//! refined readings' ranges, landmarks) eliminated first, then the rest in `D × D` blocks.
//!
//! Ordered first ([`crate::Ordering::EliminateFirst`]), variables that share no factor leave `H`
//! in the form
//!
//! ```text
//!     H = [ H_EE  Cᵀ  ]      H_EE = diag(H_11, …, H_mm), each H_ee of size 1 to 3
//!         [ C     H_RR ]
//! ```
//!
//! and the first steps of the factorisation are independent small ones. With `H_ee = L_e L_eᵀ`
//! and `Y_e = L_e⁻¹ C_eᵀ` (the rows of `e` against the rest), what they leave on the rest is
//!
//! ```text
//!     S = H_RR − Σ_e Y_eᵀ Y_e,
//! ```
//!
//! whose pattern joins the rest's blocks that a variable of `E` touches (the cliques
//! [`crate::Ordering::EliminateFirst`] ordered the rest for). `S` is factorised by the parent
//! [`SparseCholesky`] (in blocks when it is sparse), and a solve runs
//!
//! ```text
//!     z_e = L_e⁻¹ b_e,   S x_R = b_R − Σ_e Y_eᵀ z_e,   x_e = L_e⁻ᵀ (z_e − Y_e x_R).
//! ```
//!
//! This is the same factorisation as the scalar one in the same order, pivot for pivot, so the
//! regularisation rule is the same; what it saves is the scalar analysis and index work over the
//! eliminated columns, each of which is a dense product of a few small blocks here.

use super::blocked::dense_cholesky;
use super::SparseCholesky;
use crate::SolverError;
use faer::Par;
use flatsam_factors::nalgebra::SMatrix;
use pattern::{group_blocks, s_columns, BlockLayout, Split};

mod pattern;
#[cfg(test)]
pub(in crate::cholesky) use pattern::independent_prefix_for_tests;

/// The Schur path is taken when the eliminated variables are at least this share of the unknowns…
pub(super) const MIN_ELIMINATED_SHARE: f64 = 0.5;

/// …and at least this many: below, there is no index work worth saving (the window's small
/// systems of a few poses and lines keep the scalar factorisation, and its rounding).
pub(super) const MIN_ELIMINATED: usize = 1024;

/// One eliminated variable: its columns and its blocks of the rest.
#[derive(Clone, Copy, Debug)]
struct Group {
    /// First scalar column.
    start: usize,
    /// Its size (1 to 3).
    size: usize,
    /// Its blocks of the rest: `blocks[first..first + count]`.
    first: usize,
    count: usize,
    /// Offset of its `Y` (`size × count·D`, row after row) in the values.
    y: usize,
    /// Offset of its block pairs in `pair_block`.
    pairs: usize,
}

/// The analysis and the numeric state of the Schur path.
pub(super) struct SchurCholesky {
    /// Eliminated unknowns (the prefix).
    m: usize,
    /// The rest's block size.
    d: usize,
    groups: Vec<Group>,
    /// The rest's block indices each group touches, ascending per group.
    blocks: Vec<u32>,
    /// The `S` block of each pair `(a ≥ b)` of a group's blocks.
    pair_block: Vec<u32>,
    /// For each `S` block, the position in `s_values` of its first entry in each of its columns.
    s_base: Vec<usize>,
    /// Whether each `S` block is on the diagonal (only its lower triangle stored).
    s_diag: Vec<bool>,
    /// For each value of `H_RR` (the values of `h` from column `m` on, in order), its position in
    /// `s_values`.
    rr_dest: Vec<usize>,
    s_values: Vec<f64>,
    /// The factorisation of `S`.
    inner: Box<SparseCholesky>,
    /// Each group's `L_e` (3 × 3, column-major, lower).
    l: Vec<[f64; 9]>,
    /// The groups' `Y_e`.
    y: Vec<f64>,
}

impl SchurCholesky {
    /// The Schur path for the lower pattern `(col_ptr, row_idx)`, when its independent prefix
    /// holds at least [`MIN_ELIMINATED_SHARE`] of the unknowns and `min_eliminated` of them
    /// ([`MIN_ELIMINATED`] in use) and the rest is made of whole `2 × 2` or `3 × 3` blocks;
    /// `None` otherwise.
    pub(super) fn analyze(
        col_ptr: &[usize],
        row_idx: &[usize],
        par: Par,
        min_eliminated: usize,
    ) -> Result<Option<Self>, SolverError> {
        let n = col_ptr.len() - 1;
        let Some(Split {
            spans,
            m,
            rr_ptr,
            rr_rows,
            d,
        }) = Split::find(col_ptr, row_idx, min_eliminated)
        else {
            return Ok(None);
        };
        let Some((groups, blocks, y, pairs)) = group_blocks(&spans, col_ptr, row_idx, m, d) else {
            return Ok(None);
        };
        let pattern = BlockLayout::new(
            s_columns(&groups, &blocks, &rr_ptr, &rr_rows, (n - m) / d, d),
            d,
        );
        let mut pair_block = Vec::with_capacity(pairs);
        for g in &groups {
            let own = &blocks[g.first..g.first + g.count];
            for (a, &ba) in own.iter().enumerate() {
                for &bb in &own[..=a] {
                    pair_block.push(pattern.block(ba, bb) as u32);
                }
            }
        }
        let mut rr_dest = Vec::with_capacity(rr_rows.len());
        for jr in 0..n - m {
            for &rr in &rr_rows[rr_ptr[jr]..rr_ptr[jr + 1]] {
                let id = pattern.block((rr / d) as u32, (jr / d) as u32);
                rr_dest.push(pattern.position(id, rr % d, jr % d));
            }
        }
        let inner = Box::new(SparseCholesky::analyze(
            &pattern.col_ptr,
            &pattern.row_idx,
            par,
        )?);
        Ok(Some(SchurCholesky {
            m,
            d,
            l: vec![[0.0; 9]; groups.len()],
            groups,
            blocks,
            pair_block,
            s_values: vec![0.0; pattern.row_idx.len()],
            s_base: pattern.base,
            s_diag: pattern.diag,
            rr_dest,
            inner,
            y: vec![0.0; y],
        }))
    }

    /// Non-zeros of the factor: the groups' `L_e` and `Y_e`, and `S`'s factor.
    pub(super) fn factor_nnz(&self) -> usize {
        let own: usize = self.groups.iter().map(|g| g.size * (g.size + 1) / 2).sum();
        own + self.y.len() + self.inner.factor_nnz()
    }

    /// Whether `S`'s factorisation is supernodal.
    pub(super) fn is_supernodal(&self) -> bool {
        self.inner.is_supernodal()
    }

    /// Numeric factorisation of the lower-triangle values `h`, pivots `≤ eps` becoming `delta`
    /// when `delta > 0`; `false` on a pivot that is not positive.
    /// `col_ptr`: the analysed pattern's column pointers, where each column's values start in `h`.
    pub(super) fn factorize(&mut self, col_ptr: &[usize], h: &[f64], eps: f64, delta: f64) -> bool {
        self.s_values.iter_mut().for_each(|v| *v = 0.0);
        let rr = &h[col_ptr[self.m]..];
        for (&dest, &v) in self.rr_dest.iter().zip(rr) {
            self.s_values[dest] = v;
        }
        let ok = match self.d {
            2 => self.eliminate::<2>(col_ptr, h, eps, delta),
            _ => self.eliminate::<3>(col_ptr, h, eps, delta),
        };
        ok && self.inner.numeric(&self.s_values, eps, delta)
    }

    /// Each group's `L_e` and `Y_e`, and `S −= Y_eᵀ Y_e`.
    fn eliminate<const D: usize>(
        &mut self,
        col_ptr: &[usize],
        h: &[f64],
        eps: f64,
        delta: f64,
    ) -> bool {
        for (gi, g) in self.groups.iter().enumerate() {
            let (s, k) = (g.size, g.count * D);
            // the dense H_ee, then its factor
            let mut a = [0.0; 9];
            for t in 0..s {
                let p = col_ptr[g.start + t];
                for r in t..s {
                    a[t * 3 + r] = h[p + r - t];
                }
            }
            let l = match s {
                1 => small_cholesky::<1>(&a, eps, delta),
                2 => small_cholesky::<2>(&a, eps, delta),
                _ => small_cholesky::<3>(&a, eps, delta),
            };
            let Some(l) = l else {
                return false;
            };
            self.l[gi] = l;
            // Y_e = L_e⁻¹ C_e, row after row
            let y = &mut self.y[g.y..g.y + s * k];
            for t in 0..s {
                let c = col_ptr[g.start + t] + s - t;
                for i in 0..k {
                    let mut v = h[c + i];
                    for u in 0..t {
                        v -= l[u * 3 + t] * y[u * k + i];
                    }
                    y[t * k + i] = v / l[t * 3 + t];
                }
            }
            // S −= Y_eᵀ Y_e, the group's size known to the compiler
            let pairs = &self.pair_block[g.pairs..g.pairs + g.count * (g.count + 1) / 2];
            let (base, diag) = (&self.s_base[..], &self.s_diag[..]);
            let out = &mut self.s_values[..];
            match s {
                1 => downdate::<D, 1>(y, g.count, pairs, base, diag, out),
                2 => downdate::<D, 2>(y, g.count, pairs, base, diag, out),
                _ => downdate::<D, 3>(y, g.count, pairs, base, diag, out),
            }
        }
        true
    }

    /// Solve `H x = rhs` in place with the last factorisation.
    pub(super) fn solve_in_place(&mut self, rhs: &mut [f64]) {
        let (m, d) = (self.m, self.d);
        let (e, rest) = rhs.split_at_mut(m);
        for (g, l) in self.groups.iter().zip(&self.l) {
            let (s, k) = (g.size, g.count * d);
            let z = &mut e[g.start..g.start + s];
            for t in 0..s {
                let mut v = z[t];
                for u in 0..t {
                    v -= l[u * 3 + t] * z[u];
                }
                z[t] = v / l[t * 3 + t];
            }
            let y = &self.y[g.y..g.y + s * k];
            for (i, &b) in self.blocks[g.first..g.first + g.count].iter().enumerate() {
                for r in 0..d {
                    let mut v = 0.0;
                    for t in 0..s {
                        v += y[t * k + i * d + r] * z[t];
                    }
                    rest[b as usize * d + r] -= v;
                }
            }
        }
        self.inner.solve_in_place(rest);
        for (g, l) in self.groups.iter().zip(&self.l) {
            let (s, k) = (g.size, g.count * d);
            let y = &self.y[g.y..g.y + s * k];
            let z = &mut e[g.start..g.start + s];
            for t in 0..s {
                let mut v = 0.0;
                for (i, &b) in self.blocks[g.first..g.first + g.count].iter().enumerate() {
                    for r in 0..d {
                        v += y[t * k + i * d + r] * rest[b as usize * d + r];
                    }
                }
                z[t] -= v;
            }
            for t in (0..s).rev() {
                let mut v = z[t];
                for u in t + 1..s {
                    v -= l[t * 3 + u] * z[u];
                }
                z[t] = v / l[t * 3 + t];
            }
        }
    }
}

/// `S −= Y_eᵀ Y_e` for a group of `R` rows whose `Y_e` (`R × count·D`, row after row) is `y`, block
/// pair by block pair (`pairs`: the `S` block of each pair `(a ≥ b)` of its blocks).
#[inline]
fn downdate<const D: usize, const R: usize>(
    y: &[f64],
    count: usize,
    pairs: &[u32],
    s_base: &[usize],
    s_diag: &[bool],
    s_values: &mut [f64],
) {
    let k = count * D;
    let mut p = 0;
    for a in 0..count {
        for b in 0..=a {
            let id = pairs[p] as usize;
            p += 1;
            let from_diag = s_diag[id];
            for c in 0..D {
                let base = s_base[id * D + c];
                let from = if from_diag { c } else { 0 };
                let yc: [f64; R] = std::array::from_fn(|t| y[t * k + b * D + c]);
                for r in from..D {
                    let mut v = 0.0;
                    for (t, &yct) in yc.iter().enumerate() {
                        v += y[t * k + a * D + r] * yct;
                    }
                    s_values[base + r - from] -= v;
                }
            }
        }
    }
}

/// The lower Cholesky factor of the symmetric `S × S` leading block of `a` (lower triangle,
/// column-major in a 3 × 3 array) by the blocked factorisation's dense kernel (its pivot rule),
/// in the same layout; `None` when a pivot is not positive.
fn small_cholesky<const S: usize>(a: &[f64; 9], eps: f64, delta: f64) -> Option<[f64; 9]> {
    let m = SMatrix::<f64, S, S>::from_fn(|r, c| a[c * 3 + r]);
    let l = dense_cholesky(&m, eps, delta)?;
    let mut out = [0.0; 9];
    for c in 0..S {
        for r in c..S {
            out[c * 3 + r] = l[(r, c)];
        }
    }
    Some(out)
}
