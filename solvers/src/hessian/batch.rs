//! Linearising in batches, and adding each batch to `H` and `g`.

use super::{HessianPattern, FIXED};
use flatsam_factors::{FactorGraph, LinearizedFactor};

impl HessianPattern {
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
        if let ([ba, bb], 3) = (blocks, m) {
            if *ba != FIXED && *bb != FIXED && self.dims[*ba] == 3 && self.dims[*bb] == 3 {
                return self.scatter_pair3(lin, [*ba, *bb], entries, part);
            }
        }
        // the residual's size known to the compiler for the usual factors (the same sums)
        match m {
            1 => self.scatter_rows::<1>(lin, blocks, entries, part),
            2 => self.scatter_rows::<2>(lin, blocks, entries, part),
            3 => self.scatter_rows::<3>(lin, blocks, entries, part),
            _ => self.scatter_rows::<0>(lin, blocks, entries, part),
        }
    }

    /// [`HessianPattern::scatter_part`] for residuals of `M` rows (`0`: of any size).
    #[inline]
    fn scatter_rows<const M: usize>(
        &self,
        lin: &LinearizedFactor,
        blocks: &[usize],
        entries: &[usize],
        part: &mut Part,
    ) {
        let b = lin.residual.as_slice();
        let m = b.len();
        let dot = |x: &[f64], y: &[f64]| -> f64 {
            if M > 0 {
                let (x, y) = (&x[..M], &y[..M]);
                (0..M).map(|k| x[k] * y[k]).sum()
            } else {
                x.iter().zip(y).map(|(p, q)| p * q).sum()
            }
        };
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

    /// [`HessianPattern::scatter_part`] of a factor of 3 residuals on two free 3-dimensional
    /// variables (an SE(2) between factor): the same sums in the same order, in fixed sizes.
    #[inline]
    fn scatter_pair3(
        &self,
        lin: &LinearizedFactor,
        pair: [usize; 2],
        entries: &[usize],
        part: &mut Part,
    ) {
        let columns = |j: &[f64]| [[j[0], j[1], j[2]], [j[3], j[4], j[5]], [j[6], j[7], j[8]]];
        let j = [
            columns(lin.jacobians[0].as_slice()),
            columns(lin.jacobians[1].as_slice()),
        ];
        let b = lin.residual.as_slice();
        let b = [b[0], b[1], b[2]];
        let dot = |x: &[f64; 3], y: &[f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
        for (a, &blk) in pair.iter().enumerate() {
            if part.blocks.contains(&blk) {
                let o = self.offsets[blk] - part.g_base;
                for (g, column) in part.g[o..o + 3].iter_mut().zip(&j[a]) {
                    *g += dot(column, &b);
                }
            }
        }
        // the block pairs (a, a), (a, b), (b, b), in the order of the factor's entries
        for (e, (x, y)) in [(0, 0), (0, 1), (1, 1)].into_iter().enumerate() {
            let (ba, bb) = (pair[x], pair[y]);
            let (rb, cb) = (ba.max(bb), ba.min(bb));
            if !part.blocks.contains(&cb) {
                continue;
            }
            let (jr, jc) = if ba >= bb {
                (&j[x], &j[y])
            } else {
                (&j[y], &j[x])
            };
            let oc = self.offsets[cb];
            if rb == cb {
                for (t, ct) in jc.iter().enumerate() {
                    let start = self.col_ptr[oc + t] - part.h_base;
                    for (h, cr) in part.h[start..start + 3 - t].iter_mut().zip(&jr[t..]) {
                        *h += dot(cr, ct);
                    }
                }
            } else {
                let below = self.block_below_off[entries[e]];
                for (t, ct) in jc.iter().enumerate() {
                    let start = self.col_ptr[oc + t] + (3 - t) + below - part.h_base;
                    for (h, cr) in part.h[start..start + 3].iter_mut().zip(jr) {
                        *h += dot(cr, ct);
                    }
                }
            }
        }
    }

    /// Add the linearisations `lins` of factors `first..` to `h` and `g`, the block columns
    /// split in two between two threads when `threads > 1` and the batch holds at least
    /// [`PARALLEL_SCATTER_MIN`] factors (each entry summed in factor order either way: the same
    /// values bit for bit).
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
        if threads < 2 || lins.len() < PARALLEL_SCATTER_MIN || nb < 2 {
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

/// Batches of fewer factors are added to `H` on one thread: both threads read every factor, so
/// splitting pays only when the writes dominate. Measured on the whole assembly of an LM solve:
/// simulation-pose-pose (1,773 factors) 1.82 → 0.66 ms and intel (2,512) 1.40 → 0.71 ms on one
/// thread; M3500 (5,453) 2.10 against 2.12 ms.
pub const PARALLEL_SCATTER_MIN: usize = 8192;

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
