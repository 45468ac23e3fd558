//! Building the hierarchy: aggregates, tentative and smoothed prolongators, Galerkin products.

use super::cycle::{gather, CoarseSolver};
use super::jacobi::{inverses, spectral_radius};
use super::{galerkin, uniform, Jacobi, Level, Multigrid, MultigridParams, Operator};
use crate::SolverError;
use faer::sparse::linalg::matmul::sparse_sparse_matmul;
use faer::sparse::SparseColMat;
use faer::Par;
use std::borrow::Cow;

const NONE: usize = usize::MAX;

pub(super) fn build(
    a: super::Full,
    offsets: Vec<usize>,
    near_null: &[f64],
    k: usize,
    params: MultigridParams,
    threads: usize,
) -> Result<Multigrid, SolverError> {
    let mut levels = Vec::new();
    // the finest level's near-null space is borrowed, the coarser ones are built here
    let b = Cow::Borrowed(near_null);
    // uniform nodes: the levels on blocks for as long as they stay uniform, then scalar ones
    let blocks = a.into_blocks(uniform(&offsets));
    let (a, offsets, b) = match blocks {
        Ok(blocks) => {
            let (rest, offsets, b) =
                galerkin::coarsen(blocks, offsets, b, k, &params, &mut levels, threads);
            (rest.to_csc(), offsets, b)
        }
        Err(a) => (a, offsets, b),
    };
    let a = coarsen_scalar(a, offsets, b, k, &params, &mut levels, threads)?;
    let coarse = CoarseSolver::new(a)?;
    Ok(Multigrid {
        levels,
        coarse,
        params,
        threads,
        work: Default::default(),
        scratch: Vec::new(),
    })
}

/// Coarsen `a` on scalar columns, pushing each level built onto `levels`; returns the coarsest
/// operator.
fn coarsen_scalar(
    mut a: SparseColMat<usize, f64>,
    mut offsets: Vec<usize>,
    mut b: Cow<'_, [f64]>,
    k: usize,
    params: &MultigridParams,
    levels: &mut Vec<Level>,
    threads: usize,
) -> Result<SparseColMat<usize, f64>, SolverError> {
    loop {
        let nodes = offsets.len() - 1;
        if nodes <= params.coarse_nodes {
            return Ok(a);
        }
        let (aggregates, count) = aggregate(&a, &offsets);
        if count == 0 || count * 10 > nodes * 8 {
            return Ok(a); // stopped shrinking
        }
        let (p0, coarse_offsets, coarse_b) = tentative(&offsets, &aggregates, count, &b, k);
        let (inv, inv_start) = block_inverses(&a, &offsets);
        let mut jacobi = Jacobi::new(offsets, inv, inv_start);
        let n = a.nrows();
        let rho = spectral_radius(
            n,
            &jacobi,
            threads,
            |x, y| gather(&a, x, y, threads),
            |x| d_inner(&a, &jacobi.offsets, x),
        );
        jacobi.omega = 4.0 / (3.0 * rho);
        let p = if params.smooth {
            smooth(&a, &jacobi, &p0, threads)?
        } else {
            p0
        };
        let r = transpose(&p)?;
        let ap = product(&a, &p, threads)?;
        // each scalar matrix is turned into blocks, and freed, once no product needs it
        let (d, dc) = (uniform(&jacobi.offsets), uniform(&coarse_offsets));
        let single = params.single_precision;
        let ops = Operator::pair(a, d, single && levels.is_empty(), single);
        let p = Operator::new(p, d, dc, single);
        let coarse = product(&r, &ap, threads)?;
        drop(ap);
        let transfers = (p, Operator::new(r, dc, d, single));
        levels.push(Level::new(ops, jacobi, transfers, n));
        a = coarse;
        offsets = coarse_offsets;
        b = Cow::Owned(coarse_b);
    }
}

/// `l · r`, the columns of `r` split into `threads` ranges of about equal non-zeros, each
/// multiplied on its own thread by faer's sequential product (each column of the result is
/// computed alone, so the result does not depend on `threads`).
fn product(
    l: &SparseColMat<usize, f64>,
    r: &SparseColMat<usize, f64>,
    threads: usize,
) -> Result<SparseColMat<usize, f64>, SolverError> {
    use rayon::prelude::*;
    let rr = r.as_ref();
    let ptr = rr.col_ptr();
    let n = r.ncols();
    if threads <= 1 || n < 1024 {
        return sparse_sparse_matmul(l.as_ref(), rr, 1.0, Par::Seq).map_err(oom);
    }
    let nnz = ptr[n];
    let mut bounds = vec![0];
    for t in 1..threads {
        let target = nnz * t / threads;
        bounds.push(ptr.partition_point(|&p| p < target).min(n));
    }
    bounds.push(n);
    let parts: Vec<SparseColMat<usize, f64>> = bounds
        .windows(2)
        .collect::<Vec<_>>()
        .par_iter()
        .map(|w| {
            // a view of the range's columns: no copy
            let sym = faer::sparse::SymbolicSparseColMatRef::new_checked(
                r.nrows(),
                w[1] - w[0],
                &ptr[w[0]..=w[1]],
                None,
                rr.row_idx(),
            );
            let part = faer::sparse::SparseColMatRef::new(sym, rr.val());
            sparse_sparse_matmul(l.as_ref(), part, 1.0, Par::Seq).map_err(oom)
        })
        .collect::<Result<_, _>>()?;
    // the ranges' columns, one after the other, each part freed once moved
    let mut col_ptr = vec![0usize];
    let (mut rows, mut vals) = (Vec::new(), Vec::new());
    for part in parts {
        let (sym, v) = part.into_parts();
        let (_, _, p, _, ri) = sym.into_parts();
        let base = rows.len();
        col_ptr.extend(p[1..].iter().map(|q| q + base));
        if rows.is_empty() {
            (rows, vals) = (ri, v);
        } else {
            rows.extend_from_slice(&ri);
            vals.extend_from_slice(&v);
        }
    }
    Ok(SparseColMat::new(
        faer::sparse::SymbolicSparseColMat::new_checked(l.nrows(), n, col_ptr, None, rows),
        vals,
    ))
}

fn oom(e: faer::sparse::FaerError) -> SolverError {
    SolverError::Factorization(format!("multigrid setup: {e:?}"))
}

/// The node of every unknown.
fn node_of(offsets: &[usize]) -> Vec<usize> {
    let mut node = vec![0; *offsets.last().unwrap_or(&0)];
    for (u, w) in offsets.windows(2).enumerate() {
        node[w[0]..w[1]].iter_mut().for_each(|v| *v = u);
    }
    node
}

/// The nodes coupled to each node, from the first column of its block (rows sorted).
fn neighbours(a: &SparseColMat<usize, f64>, offsets: &[usize], node: &[usize]) -> Vec<Vec<usize>> {
    let ar = a.as_ref();
    (0..offsets.len() - 1)
        .map(|u| {
            let mut out: Vec<usize> = Vec::new();
            for &i in ar.row_idx_of_col_raw(offsets[u]) {
                let v = node[i];
                if v != u && out.last() != Some(&v) {
                    out.push(v);
                }
            }
            out
        })
        .collect()
}

/// Greedy aggregation (see the module docs): the aggregate of every node, and their count.
fn aggregate(a: &SparseColMat<usize, f64>, offsets: &[usize]) -> (Vec<usize>, usize) {
    let node = node_of(offsets);
    greedy(&neighbours(a, offsets, &node))
}

/// Greedy aggregation of a graph given by its adjacency lists.
pub(super) fn greedy(nbrs: &[Vec<usize>]) -> (Vec<usize>, usize) {
    let n = nbrs.len();
    let mut agg = vec![NONE; n];
    let mut count = 0;
    for u in 0..n {
        if agg[u] == NONE && nbrs[u].iter().all(|&v| agg[v] == NONE) {
            agg[u] = count;
            nbrs[u].iter().for_each(|&v| agg[v] = count);
            count += 1;
        }
    }
    let seeded = agg.clone();
    for u in 0..n {
        if agg[u] == NONE {
            if let Some(&v) = nbrs[u].iter().find(|&&v| seeded[v] != NONE) {
                agg[u] = seeded[v];
            } else {
                agg[u] = count;
                count += 1;
            }
        }
    }
    (agg, count)
}

/// The tentative prolongator: each aggregate's near-null rows orthonormalised (modified
/// Gram-Schmidt, dependent columns dropped). Returns it, the coarse offsets and the coarse
/// near-null space (each aggregate's `R`, `r_a × k`, row-major).
pub(super) fn tentative(
    offsets: &[usize],
    agg: &[usize],
    count: usize,
    b: &[f64],
    k: usize,
) -> (SparseColMat<usize, f64>, Vec<usize>, Vec<f64>) {
    // members of each aggregate, ascending
    let mut start = vec![0usize; count + 1];
    agg.iter().for_each(|&g| start[g + 1] += 1);
    for g in 0..count {
        start[g + 1] += start[g];
    }
    let mut fill = start.clone();
    let mut members = vec![0; agg.len()];
    for (u, &g) in agg.iter().enumerate() {
        members[fill[g]] = u;
        fill[g] += 1;
    }
    let n = *offsets.last().unwrap_or(&0);
    let mut col_ptr = vec![0usize];
    let mut row_idx = Vec::new();
    let mut vals = Vec::new();
    let mut coarse_offsets = vec![0usize];
    let mut coarse_b = Vec::new();
    for g in 0..count {
        let nodes = &members[start[g]..start[g + 1]];
        let rows: Vec<usize> = nodes
            .iter()
            .flat_map(|&u| offsets[u]..offsets[u + 1])
            .collect();
        let m = rows.len();
        // columns of B restricted to the aggregate
        let mut q: Vec<Vec<f64>> = Vec::new();
        let mut rmat: Vec<Vec<f64>> = Vec::new(); // rows of R, length k
        let scale = (0..k)
            .map(|c| rows.iter().map(|&i| b[i * k + c].powi(2)).sum::<f64>())
            .fold(0.0, f64::max)
            .sqrt();
        for c in 0..k {
            let mut v: Vec<f64> = rows.iter().map(|&i| b[i * k + c]).collect();
            let mut coef = vec![0.0; q.len()];
            for (j, qj) in q.iter().enumerate() {
                let d: f64 = qj.iter().zip(&v).map(|(x, y)| x * y).sum();
                v.iter_mut().zip(qj).for_each(|(x, y)| *x -= d * y);
                coef[j] = d;
            }
            for (j, d) in coef.into_iter().enumerate() {
                rmat[j][c] = d;
            }
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm > 1e-10 * scale && q.len() < m {
                v.iter_mut().for_each(|x| *x /= norm);
                q.push(v);
                let mut row = vec![0.0; k];
                row[c] = norm;
                rmat.push(row);
            }
        }
        for qj in &q {
            row_idx.extend_from_slice(&rows);
            vals.extend_from_slice(qj);
            col_ptr.push(row_idx.len());
        }
        coarse_offsets.push(coarse_offsets.last().unwrap() + q.len());
        rmat.iter().for_each(|row| coarse_b.extend_from_slice(row));
    }
    let nc = *coarse_offsets.last().unwrap();
    let p0 = SparseColMat::new(
        faer::sparse::SymbolicSparseColMat::new_checked(n, nc, col_ptr, None, row_idx),
        vals,
    );
    (p0, coarse_offsets, coarse_b)
}

/// The inverse of each node's diagonal block of `a` (row-major), with the start of each.
pub(super) fn block_inverses(
    a: &SparseColMat<usize, f64>,
    offsets: &[usize],
) -> (Vec<f64>, Vec<usize>) {
    inverses(offsets, |u, m| {
        let lo = offsets[u];
        diagonal_block(a.as_ref(), lo, offsets[u + 1], |i, c, v| {
            m[(i - lo, c - lo)] = v
        });
    })
}

/// `xᵀ D x` with `D` the block diagonal of `a` on the nodes at `offsets`.
fn d_inner(a: &SparseColMat<usize, f64>, offsets: &[usize], x: &[f64]) -> f64 {
    let mut s = 0.0;
    for w in offsets.windows(2) {
        diagonal_block(a.as_ref(), w[0], w[1], |i, c, v| s += x[i] * v * x[c]);
    }
    s
}

/// Each entry `(i, c, a_ic)` of the diagonal block of the unknowns `lo..hi`.
fn diagonal_block(
    a: faer::sparse::SparseColMatRef<'_, usize, f64>,
    lo: usize,
    hi: usize,
    mut f: impl FnMut(usize, usize, f64),
) {
    for c in lo..hi {
        let rows = a.row_idx_of_col_raw(c);
        let vals = a.val_of_col(c);
        let s = rows.partition_point(|&i| i < lo);
        for (&i, &v) in rows[s..].iter().zip(&vals[s..]) {
            if i >= hi {
                break;
            }
            f(i, c, v);
        }
    }
}

/// `P = P̂ − ω D⁻¹ (A P̂)`.
fn smooth(
    a: &SparseColMat<usize, f64>,
    jacobi: &Jacobi,
    p0: &SparseColMat<usize, f64>,
    threads: usize,
) -> Result<SparseColMat<usize, f64>, SolverError> {
    let ap = product(a, p0, threads)?;
    let apr = ap.as_ref();
    let p0r = p0.as_ref();
    let offsets = &jacobi.offsets;
    let node = node_of(offsets);
    let nc = p0.ncols();
    let mut col_ptr = Vec::with_capacity(nc + 1);
    col_ptr.push(0);
    let mut row_idx = Vec::with_capacity(apr.compute_nnz());
    let mut vals = Vec::with_capacity(apr.compute_nnz());
    let mut seg = Vec::new();
    for c in 0..nc {
        let rows = apr.row_idx_of_col_raw(c);
        let v = apr.val_of_col(c);
        let (r0, v0) = (p0r.row_idx_of_col_raw(c), p0r.val_of_col(c));
        let mut t = 0; // position in P̂'s column
        let mut s = 0;
        while s < rows.len() {
            let u = node[rows[s]];
            let (lo, hi) = (offsets[u], offsets[u + 1]);
            let d = hi - lo;
            let e = s + rows[s..].partition_point(|&i| i < hi);
            // the node's segment, zeros where the column has no entry
            seg.clear();
            seg.resize(d, 0.0);
            for (&i, &x) in rows[s..e].iter().zip(&v[s..e]) {
                seg[i - lo] = x;
            }
            let m = &jacobi.inv[jacobi.inv_start[u]..jacobi.inv_start[u + 1]];
            for &i in &rows[s..e] {
                let r = i - lo;
                let dx: f64 = (0..d).map(|j| m[r * d + j] * seg[j]).sum();
                let mut val = -jacobi.omega * dx;
                while t < r0.len() && r0[t] < i {
                    t += 1; // P̂'s rows lie within A P̂'s (A has its diagonal blocks)
                }
                if t < r0.len() && r0[t] == i {
                    val += v0[t];
                }
                row_idx.push(i);
                vals.push(val);
            }
            s = e;
        }
        col_ptr.push(row_idx.len());
    }
    Ok(SparseColMat::new(
        faer::sparse::SymbolicSparseColMat::new_checked(p0.nrows(), nc, col_ptr, None, row_idx),
        vals,
    ))
}

/// `Pᵀ` stored by columns.
fn transpose(p: &SparseColMat<usize, f64>) -> Result<SparseColMat<usize, f64>, SolverError> {
    p.as_ref().transpose().to_col_major().map_err(oom)
}
