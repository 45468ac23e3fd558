//! The V-cycle, the coarsest level's direct solve and conjugate gradients.

use super::jacobi::apply_block_inverse;
use super::{Level, Multigrid, PcgOutcome};
use crate::optimizer::dot;
use crate::SolverError;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::Llt;
use faer::sparse::SparseColMat;
use faer::{MatMut, Side};

/// `y = Mᵀ x`, column by column: for a symmetric `M` the product `M x`, for a prolongator `P`
/// the restriction `Pᵀ x`. Columns are split over threads; each sum runs in row order.
pub(super) fn gather(m: &SparseColMat<usize, f64>, x: &[f64], y: &mut [f64], threads: usize) {
    use rayon::prelude::*;
    let mr = m.as_ref();
    let col = |j: usize| -> f64 {
        mr.row_idx_of_col_raw(j)
            .iter()
            .zip(mr.val_of_col(j))
            .map(|(&i, &v)| v * x[i])
            .sum()
    };
    if threads <= 1 || y.len() < 16_384 {
        y.iter_mut().enumerate().for_each(|(j, v)| *v = col(j));
    } else {
        let chunk = y.len().div_ceil(4 * threads);
        y.par_chunks_mut(chunk).enumerate().for_each(|(c, part)| {
            part.iter_mut()
                .enumerate()
                .for_each(|(j, v)| *v = col(c * chunk + j));
        });
    }
}

/// The coarsest level, factorised by sparse Cholesky (faer's, with its own fill-reducing
/// ordering).
pub(super) struct CoarseSolver {
    pub(super) a: SparseColMat<usize, f64>,
    llt: Option<Llt<usize, f64>>,
    buf: Vec<f64>,
}

impl CoarseSolver {
    /// The factorisation of `a` (positive definite).
    pub(super) fn new(a: SparseColMat<usize, f64>) -> Result<Self, SolverError> {
        let llt = if a.nrows() == 0 {
            None
        } else {
            Some(a.as_ref().sp_cholesky(Side::Lower).map_err(|e| {
                SolverError::Factorization(format!("multigrid coarse level: {e:?}"))
            })?)
        };
        Ok(CoarseSolver {
            a,
            llt,
            buf: Vec::new(),
        })
    }
    pub(super) fn dim(&self) -> usize {
        self.a.nrows()
    }
    pub(super) fn nnz(&self) -> usize {
        self.a.compute_nnz()
    }
    fn solve(&self, x: &mut [f64]) {
        if let Some(llt) = &self.llt {
            let n = x.len();
            llt.solve_in_place(MatMut::from_column_major_slice_mut(x, n, 1));
        }
    }
}

/// `x ← x + ω D⁻¹ (b − A x)`, `sweeps` times (`x = 0` on entry when `zero`).
fn relax(level: &mut Level, sweeps: usize, zero: bool, threads: usize, tmp: &mut Vec<f64>) {
    let n = level.x.len();
    tmp.resize(n, 0.0);
    for s in 0..sweeps {
        if s == 0 && zero {
            level.res.copy_from_slice(&level.b);
        } else {
            residual(level, threads);
        }
        apply_block_inverse(&level.jacobi, &level.res, tmp, threads);
        let w = level.jacobi.omega;
        level
            .x
            .iter_mut()
            .zip(tmp.iter())
            .for_each(|(x, d)| *x += w * d);
    }
}

/// `res ← b − A x` on `level`.
fn residual(level: &mut Level, threads: usize) {
    level.a.gather(&level.x, &mut level.res, threads);
    level
        .res
        .iter_mut()
        .zip(&level.b)
        .for_each(|(r, b)| *r = b - *r);
}

/// One V-cycle on `levels[0]` with its `b`; the result in its `x`.
fn vcycle(
    levels: &mut [Level],
    coarse: &mut CoarseSolver,
    sweeps: usize,
    threads: usize,
    tmp: &mut Vec<f64>,
) {
    let Some((level, rest)) = levels.split_first_mut() else {
        return;
    };
    level.x.iter_mut().for_each(|v| *v = 0.0);
    relax(level, sweeps, true, threads, tmp);
    // residual, restricted
    residual(level, threads);
    let (p, r) = (&level.p, &level.r);
    match rest.first_mut() {
        Some(next) => {
            p.gather(&level.res, &mut next.b, threads);
            vcycle(rest, coarse, sweeps, threads, tmp);
            // prolong: P x_c, as the gather of Pᵀ's columns (`tmp` was the coarser levels')
            tmp.resize(level.x.len(), 0.0);
            r.gather(&rest[0].x, tmp, threads);
        }
        None => {
            let mut bc = std::mem::take(&mut coarse.buf);
            bc.resize(coarse.dim(), 0.0);
            p.gather(&level.res, &mut bc, threads);
            coarse.solve(&mut bc);
            tmp.resize(level.x.len(), 0.0);
            r.gather(&bc, tmp, threads);
            coarse.buf = bc;
        }
    }
    level
        .x
        .iter_mut()
        .zip(tmp.iter())
        .for_each(|(x, c)| *x += c);
    relax(level, sweeps, false, threads, tmp);
}

/// `z = M r`: one V-cycle, or the direct solve when the hierarchy is one level.
fn precondition(mg: &mut Multigrid, r: &[f64], z: &mut [f64]) {
    let mut tmp = std::mem::take(&mut mg.scratch);
    match mg.levels.first_mut() {
        Some(l0) => {
            l0.b.copy_from_slice(r);
            vcycle(
                &mut mg.levels,
                &mut mg.coarse,
                mg.params.sweeps,
                mg.threads,
                &mut tmp,
            );
            z.copy_from_slice(&mg.levels[0].x);
        }
        None => {
            z.copy_from_slice(r);
            mg.coarse.solve(z);
        }
    }
    mg.scratch = tmp;
}

/// Conjugate gradients on the finest operator, preconditioned by [`precondition`]; flexible
/// (Polak-Ribière `β`) when the cycle is rounded to single precision.
pub(super) fn pcg(mg: &mut Multigrid, b: &[f64], x: &mut [f64], tolerance: f64) -> PcgOutcome {
    let n = b.len();
    let [mut r, mut z, mut p, mut q, mut z_old] = std::mem::take(&mut mg.work);
    for v in [&mut r, &mut z, &mut p, &mut q, &mut z_old] {
        v.clear();
        v.resize(n, 0.0);
    }
    let flexible = mg.params.single_precision;
    x.iter_mut().for_each(|v| *v = 0.0);
    r.copy_from_slice(b);
    let b_norm = dot(b, b).sqrt();
    let mut out = PcgOutcome {
        relative_residual: if b_norm > 0.0 { 1.0 } else { 0.0 },
        converged: b_norm == 0.0,
        ..Default::default()
    };
    if !out.converged {
        precondition(mg, &r, &mut z);
        p.copy_from_slice(&z);
        let mut rz = dot(&r, &z);
        while out.iterations < mg.params.max_iterations {
            out.iterations += 1;
            match mg.levels.first() {
                Some(l0) => l0
                    .exact
                    .as_ref()
                    .unwrap_or(&l0.a)
                    .gather(&p, &mut q, mg.threads),
                None => gather(&mg.coarse.a, &p, &mut q, mg.threads),
            }
            let pq = dot(&p, &q);
            // a direction of no curvature (or NaN): nothing more to gain
            if pq.is_nan() || pq <= 0.0 {
                break;
            }
            let alpha = rz / pq;
            x.iter_mut().zip(&p).for_each(|(x, p)| *x += alpha * p);
            r.iter_mut().zip(&q).for_each(|(r, q)| *r -= alpha * q);
            out.relative_residual = dot(&r, &r).sqrt() / b_norm;
            if out.relative_residual <= tolerance {
                out.converged = true;
                break;
            }
            if flexible {
                std::mem::swap(&mut z, &mut z_old);
            }
            precondition(mg, &r, &mut z);
            let rz_new = dot(&r, &z);
            let beta = if flexible {
                (rz_new - dot(&r, &z_old)) / rz
            } else {
                rz_new / rz
            };
            rz = rz_new;
            p.iter_mut().zip(&z).for_each(|(p, z)| *p = z + beta * *p);
        }
    }
    mg.work = [r, z, p, q, z_old];
    out
}
