//! The hierarchy built on dense blocks: when every node of a level has the same dimension (a
//! pose graph's), its operator, prolongator and Galerkin product are stored and multiplied as
//! blocks, with one index per block instead of one per value. Against scalar products this
//! streams about half the memory and keeps no scalar copy of any of them.
//!
//! A block product `C = L R` runs Gustavson's algorithm on block columns: block column `j` of
//! `C` accumulates `L_{·k} R_{kj}` over the stored blocks `R_{kj}`, in a dense scatter of block
//! rows, and is written with its block rows sorted. Columns are split into ranges over threads,
//! each column computed alone in a fixed order, so the result does not depend on the threads.

use super::blocks::BlockCols;
use super::jacobi::{inverses, spectral_radius};
use super::setup::{greedy, tentative};
use super::{Jacobi, Level, MultigridParams, Operator};
use std::borrow::Cow;

const UNSET: u32 = u32::MAX;

/// Where the block hierarchy stopped: the last level's operator (to be coarsened further, or
/// factorised), its node offsets and near-null space.
pub(super) type Rest<'a> = (BlockCols<f64>, Vec<usize>, Cow<'a, [f64]>);

/// Coarsen `a` (uniform blocks of the nodes' dimension) while the coarse levels stay uniform,
/// pushing each level built onto `levels`.
pub(super) fn coarsen<'a>(
    mut a: BlockCols<f64>,
    mut offsets: Vec<usize>,
    mut b: Cow<'a, [f64]>,
    k: usize,
    params: &MultigridParams,
    levels: &mut Vec<Level>,
    threads: usize,
) -> Rest<'a> {
    loop {
        let nodes = offsets.len() - 1;
        if nodes <= params.coarse_nodes {
            return (a, offsets, b);
        }
        let (d, _) = a.block_size();
        let (agg, count) = greedy(&neighbours(&a));
        if count == 0 || count * 10 > nodes * 8 {
            return (a, offsets, b); // stopped shrinking
        }
        let (csc, coarse_offsets, coarse_b) = tentative(&offsets, &agg, count, &b, k);
        let Some(dc) = super::uniform(&coarse_offsets) else {
            return (a, offsets, b);
        };
        let Some(p0) = BlockCols::from_csc(&csc, d, dc) else {
            return (a, offsets, b);
        };
        drop(csc); // not kept through the products: the build is the solve's peak of memory
        let n = a.block_dims().1 * d;
        let mut jacobi = block_jacobi(&a, offsets);
        jacobi.omega = 4.0
            / (3.0
                * spectral_radius(
                    n,
                    &jacobi,
                    threads,
                    |x, y| a.gather(x, y, threads),
                    |x| d_inner(&a, x),
                ));
        let p = if params.smooth {
            let smoothed = smooth(product(&a, &p0, threads), &p0, &agg, &jacobi);
            drop(p0);
            smoothed
        } else {
            p0
        };
        drop(agg);
        let r = p.transpose();
        let coarse = galerkin(&r, &a, &p, threads);
        let single = params.single_precision;
        // the transfers in single precision before the operator's copy: fewer large matrices
        // alive at once (the hierarchy's build is the solve's peak of memory)
        let transfers = (
            Operator::from_blocks(p, single),
            Operator::from_blocks(r, single),
        );
        let ops = Operator::pair_blocks(a, levels.is_empty(), single);
        levels.push(Level::new(ops, jacobi, transfers, n));
        a = coarse;
        offsets = coarse_offsets;
        b = Cow::Owned(coarse_b);
    }
}

/// The nodes coupled to each node (the other block rows of its block column).
fn neighbours(a: &BlockCols<f64>) -> Vec<Vec<usize>> {
    (0..a.block_dims().1)
        .map(|u| {
            a.col(u)
                .0
                .iter()
                .map(|&v| v as usize)
                .filter(|&v| v != u)
                .collect()
        })
        .collect()
}

/// Block Jacobi of `a` (its `omega` unset).
pub(super) fn block_jacobi(a: &BlockCols<f64>, offsets: Vec<usize>) -> Jacobi {
    let (d, _) = a.block_size();
    let (inv, inv_start) = inverses(&offsets, |u, m| {
        if let Some(blk) = a.find(u, u) {
            for c in 0..d {
                for r in 0..d {
                    m[(r, c)] = blk[c * d + r];
                }
            }
        }
    });
    Jacobi::new(offsets, inv, inv_start)
}

/// `xᵀ D x` with `D` the block diagonal of `a`.
fn d_inner(a: &BlockCols<f64>, x: &[f64]) -> f64 {
    let (d, _) = a.block_size();
    let mut s = 0.0;
    for u in 0..a.block_dims().1 {
        if let Some(blk) = a.find(u, u) {
            let xu = &x[u * d..(u + 1) * d];
            for c in 0..d {
                for r in 0..d {
                    s += xu[r] * blk[c * d + r] * xu[c];
                }
            }
        }
    }
    s
}

/// `P = P̂ − ω D⁻¹ (A P̂)`, from `ap = A P̂` (whose pattern holds `P̂`'s, since `A` stores its
/// diagonal blocks); `agg` gives the one block column of each of `P̂`'s block rows.
fn smooth(
    mut ap: BlockCols<f64>,
    p0: &BlockCols<f64>,
    agg: &[usize],
    jacobi: &Jacobi,
) -> BlockCols<f64> {
    let (d, dc) = ap.block_size();
    let mut t = vec![0.0; d * dc];
    ap.for_each_block_mut(|ib, jb, blk| {
        let m = &jacobi.inv[jacobi.inv_start[ib]..jacobi.inv_start[ib + 1]];
        for c in 0..dc {
            for r in 0..d {
                t[c * d + r] = (0..d).map(|j| m[r * d + j] * blk[c * d + j]).sum();
            }
        }
        let own = (agg[ib] == jb).then(|| p0.find(ib, jb)).flatten();
        for (i, v) in blk.iter_mut().enumerate() {
            *v = own.map_or(0.0, |p| p[i]) - jacobi.omega * t[i];
        }
    });
    ap
}

/// `l · r`, blocks `p × q` times `q × s` (see the module docs).
pub(super) fn product(l: &BlockCols<f64>, r: &BlockCols<f64>, threads: usize) -> BlockCols<f64> {
    let ((p, q), (q2, s)) = (l.block_size(), r.block_size());
    debug_assert_eq!(q, q2, "inner block sizes");
    // sizes known at compile time unroll the block products; 0 is "read at run time"
    match (p, q, s) {
        (3, 3, 3) => product_with::<3, 3, 3>(l, r, threads),
        (2, 2, 2) => product_with::<2, 2, 2>(l, r, threads),
        (1, 1, 1) => product_with::<1, 1, 1>(l, r, threads),
        _ => product_with::<0, 0, 0>(l, r, threads),
    }
}

fn product_with<const P: usize, const Q: usize, const S: usize>(
    l: &BlockCols<f64>,
    r: &BlockCols<f64>,
    threads: usize,
) -> BlockCols<f64> {
    let (p, q) = l.block_size();
    let s = r.block_size().1;
    let nrb = l.block_dims().0;
    by_columns(r, threads, nrb, (p, s), |range, out| {
        let (p, q, s) = (known(P, p), known(Q, q), known(S, s));
        let mut c = Scatter::new(nrb, p * s);
        for jb in range {
            let (rk, sk) = r.col(jb);
            for (t, &kb) in rk.iter().enumerate() {
                let (li, sl) = l.col(kb as usize);
                for (u, &ib) in li.iter().enumerate() {
                    madd(c.slot(ib), l.block(sl + u), r.block(sk + t), (p, q, s));
                }
            }
            c.drain_sorted(|ib, blk| out.push(ib, blk));
            out.end_column();
        }
    })
}

/// The Galerkin product `r · a · p` (`r = pᵀ`), column by column without storing `a · p`:
/// column `J` of `a p` is gathered in a scatter over `a`'s block rows, then multiplied by `r`
/// in its sorted row order, so the result is the same as `product(r, product(a, p))` bit for
/// bit.
pub(super) fn galerkin(
    r: &BlockCols<f64>,
    a: &BlockCols<f64>,
    p: &BlockCols<f64>,
    threads: usize,
) -> BlockCols<f64> {
    match (a.block_size().0, p.block_size().1) {
        (3, 3) => galerkin_with::<3, 3>(r, a, p, threads),
        (2, 2) => galerkin_with::<2, 2>(r, a, p, threads),
        (1, 1) => galerkin_with::<1, 1>(r, a, p, threads),
        _ => galerkin_with::<0, 0>(r, a, p, threads),
    }
}

fn galerkin_with<const D: usize, const C: usize>(
    r: &BlockCols<f64>,
    a: &BlockCols<f64>,
    p: &BlockCols<f64>,
    threads: usize,
) -> BlockCols<f64> {
    let (d, dc) = p.block_size();
    let (fine, coarse) = (a.block_dims().0, r.block_dims().0);
    by_columns(p, threads, coarse, (dc, dc), |range, out| {
        let (d, dc) = (known(D, d), known(C, dc));
        let (mut w, mut c) = (Scatter::new(fine, d * dc), Scatter::new(coarse, dc * dc));
        for jb in range {
            let (pk, sk) = p.col(jb);
            for (t, &kb) in pk.iter().enumerate() {
                let (ai, sa) = a.col(kb as usize);
                for (u, &ib) in ai.iter().enumerate() {
                    madd(w.slot(ib), a.block(sa + u), p.block(sk + t), (d, d, dc));
                }
            }
            w.drain_sorted(|kb, wblk| {
                let (ri, sr) = r.col(kb as usize);
                for (u, &ib) in ri.iter().enumerate() {
                    madd(c.slot(ib), r.block(sr + u), wblk, (dc, d, dc));
                }
            });
            c.drain_sorted(|ib, blk| out.push(ib, blk));
            out.end_column();
        }
    })
}

/// `c += l · r` for column-major blocks `p × q` and `q × s`.
#[inline(always)]
fn madd(c: &mut [f64], l: &[f64], r: &[f64], (p, q, s): (usize, usize, usize)) {
    for col in 0..s {
        for i in 0..q {
            let x = r[col * q + i];
            for row in 0..p {
                c[col * p + row] += l[i * p + row] * x;
            }
        }
    }
}

/// A column being accumulated: a dense map from block rows to slots of summed blocks.
struct Scatter {
    pos: Vec<u32>,
    touched: Vec<u32>,
    acc: Vec<f64>,
    bs: usize,
}

impl Scatter {
    fn new(rows: usize, bs: usize) -> Self {
        Scatter {
            pos: vec![UNSET; rows],
            touched: Vec::new(),
            acc: Vec::new(),
            bs,
        }
    }
    /// The block summed at block row `ib` (zero when new).
    #[inline(always)]
    fn slot(&mut self, ib: u32) -> &mut [f64] {
        let bs = self.bs;
        let k = match self.pos[ib as usize] {
            UNSET => {
                self.pos[ib as usize] = self.touched.len() as u32;
                self.touched.push(ib);
                self.acc.resize(self.acc.len() + bs, 0.0);
                self.touched.len() - 1
            }
            v => v as usize,
        };
        &mut self.acc[k * bs..(k + 1) * bs]
    }
    /// Each summed block by ascending block row, then empty.
    fn drain_sorted(&mut self, mut f: impl FnMut(u32, &[f64])) {
        self.touched.sort_unstable();
        for &ib in &self.touched {
            let k = self.pos[ib as usize] as usize;
            self.pos[ib as usize] = UNSET;
            f(ib, &self.acc[k * self.bs..(k + 1) * self.bs]);
        }
        self.touched.clear();
        self.acc.clear();
    }
}

/// The columns of a product being written, for one range of columns.
#[derive(Default)]
struct Columns {
    ends: Vec<usize>,
    rows: Vec<u32>,
    vals: Vec<f64>,
}

impl Columns {
    fn push(&mut self, ib: u32, blk: &[f64]) {
        self.rows.push(ib);
        self.vals.extend_from_slice(blk);
    }
    fn end_column(&mut self) {
        self.ends.push(self.rows.len());
    }
}

/// The product whose block columns are those of `by`, of `nrb` block rows and blocks `size`:
/// `fill(range, out)` writes the columns of each range (see [`column_ranges`]), one range per
/// thread, and the ranges are joined in order.
fn by_columns(
    by: &BlockCols<f64>,
    threads: usize,
    nrb: usize,
    size: (usize, usize),
    fill: impl Fn(std::ops::Range<usize>, &mut Columns) + Sync,
) -> BlockCols<f64> {
    use rayon::prelude::*;
    let ranges = column_ranges(by, threads);
    let run = |&(lo, hi): &(usize, usize)| {
        let mut out = Columns::default();
        fill(lo..hi, &mut out);
        out
    };
    let parts: Vec<Columns> = if ranges.len() == 1 {
        ranges.iter().map(run).collect()
    } else {
        ranges.par_iter().map(run).collect()
    };
    let mut col_ptr = Vec::with_capacity(by.block_dims().1 + 1);
    col_ptr.push(0);
    let (mut rows, mut vals) = (Vec::new(), Vec::new());
    for part in parts {
        let base = rows.len();
        col_ptr.extend(part.ends.iter().map(|e| e + base));
        if rows.is_empty() {
            (rows, vals) = (part.rows, part.vals);
        } else {
            rows.extend_from_slice(&part.rows);
            vals.extend_from_slice(&part.vals);
        }
    }
    BlockCols::from_parts(nrb, size, col_ptr, rows, vals)
}

/// `c`, or `run` when `c` is 0 (a size not known at compile time).
#[inline(always)]
fn known(c: usize, run: usize) -> usize {
    if c == 0 {
        run
    } else {
        c
    }
}

/// `threads` ranges of `r`'s block columns with about equal stored blocks each.
fn column_ranges(r: &BlockCols<f64>, threads: usize) -> Vec<(usize, usize)> {
    let nbc = r.block_dims().1;
    if threads <= 1 || nbc < 1024 {
        return vec![(0, nbc)];
    }
    let total = r.col(nbc - 1).1 + r.col(nbc - 1).0.len();
    let mut bounds = vec![0];
    let mut jb = 0;
    for t in 1..threads {
        let target = total * t / threads;
        while jb < nbc && r.col(jb).1 < target {
            jb += 1;
        }
        bounds.push(jb);
    }
    bounds.push(nbc);
    bounds.windows(2).map(|w| (w[0], w[1])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::multigrid::blocks::dense;
    use faer::sparse::{SparseColMat, Triplet};

    /// A random matrix of full `rb × cb` blocks, `nr × nc` blocks, a quarter of them stored.
    fn random(
        nr: usize,
        nc: usize,
        (rb, cb): (usize, usize),
        seed: u64,
    ) -> SparseColMat<usize, f64> {
        let mut rng = flatsam_factors::testing::Rng::new(seed);
        let mut t = Vec::new();
        for jb in 0..nc {
            for ib in 0..nr {
                if rng.below(4) == 0 {
                    for c in 0..cb {
                        for r in 0..rb {
                            t.push(Triplet::new(rb * ib + r, cb * jb + c, rng.symmetric(1.0)));
                        }
                    }
                }
            }
        }
        SparseColMat::try_new_from_triplets(nr * rb, nc * cb, &t).unwrap()
    }

    #[test]
    fn block_products_equal_dense_ones_for_any_thread_count() {
        for (p, q, s) in [(3, 3, 3), (3, 2, 1), (1, 2, 3)] {
            // enough columns for the product to split over two threads
            let (lm, rm) = (random(60, 30, (p, q), 1), random(30, 1100, (q, s), 2));
            let (l, r) = (
                BlockCols::from_csc(&lm, p, q).unwrap(),
                BlockCols::from_csc(&rm, q, s).unwrap(),
            );
            let c1 = product(&l, &r, 1).to_csc();
            let c2 = product(&l, &r, 2).to_csc();
            assert_eq!(c1.as_ref().row_idx(), c2.as_ref().row_idx());
            assert_eq!(c1.as_ref().val(), c2.as_ref().val(), "bit-identical");
            let (dl, dr, dc) = (dense(&lm), dense(&rm), dense(&c1));
            for (i, row) in dc.iter().enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    let want: f64 = (0..30 * q).map(|k| dl[i][k] * dr[k][j]).sum();
                    assert!((v - want).abs() < 1e-12, "({i}, {j}): {v} against {want}");
                }
            }
        }
    }

    #[test]
    fn the_fused_galerkin_product_is_the_two_products() {
        for (d, dc) in [(3, 3), (2, 1)] {
            // enough coarse columns for the product to split over two threads
            let a = BlockCols::from_csc(&random(40, 40, (d, d), 3), d, d).unwrap();
            let p = BlockCols::from_csc(&random(40, 1100, (d, dc), 4), d, dc).unwrap();
            let r = p.transpose();
            let two = product(&r, &product(&a, &p, 1), 1).to_csc();
            for threads in [1, 2] {
                let fused = galerkin(&r, &a, &p, threads).to_csc();
                assert_eq!(fused.as_ref().col_ptr(), two.as_ref().col_ptr());
                assert_eq!(fused.as_ref().row_idx(), two.as_ref().row_idx());
                assert_eq!(fused.as_ref().val(), two.as_ref().val(), "bit for bit");
            }
        }
    }

    #[test]
    fn transpose_and_scalar_form_keep_every_entry() {
        let m = random(30, 20, (3, 2), 5);
        let b = BlockCols::<f64>::from_csc(&m, 3, 2).unwrap();
        assert_eq!(dense(&b.to_csc()), dense(&m));
        let t = dense(&b.transpose().to_csc());
        let d = dense(&m);
        for (i, row) in d.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                assert_eq!(t[j][i], v);
            }
        }
    }
}
