//! Damped block Jacobi, the smoother of every level: each node's diagonal block inverted, and
//! the damping from the spectral radius of `D⁻¹A`.

use super::uniform;
use flatsam_factors::nalgebra::DMatrix;

/// Damped block Jacobi: each node's diagonal block inverted.
pub(super) struct Jacobi {
    /// Dof offset of each node (one more entry than nodes).
    pub(super) offsets: Vec<usize>,
    /// Inverse of each node's diagonal block, row-major, at `inv_start[u]`.
    pub(super) inv: Vec<f64>,
    pub(super) inv_start: Vec<usize>,
    /// The nodes' common dimension, if they have one.
    pub(super) dim: Option<usize>,
    /// Damping `4 / (3 ρ(D⁻¹A))`.
    pub(super) omega: f64,
}

impl Jacobi {
    /// The smoother of the inverses `inv` (starting at `inv_start`), its damping unset.
    pub(super) fn new(offsets: Vec<usize>, inv: Vec<f64>, inv_start: Vec<usize>) -> Self {
        Jacobi {
            dim: uniform(&offsets),
            offsets,
            inv,
            inv_start,
            omega: 0.0,
        }
    }
}

/// Power-method steps of the spectral radius estimate.
const POWER_STEPS: usize = 8;

/// The inverse of each node's diagonal block (row-major), with the start of each; `fill(u, m)`
/// writes node `u`'s block into the zero matrix `m`. A block that is not positive definite is
/// replaced by the inverse of what is positive of its diagonal.
pub(super) fn inverses(
    offsets: &[usize],
    mut fill: impl FnMut(usize, &mut DMatrix<f64>),
) -> (Vec<f64>, Vec<usize>) {
    let squares = offsets.windows(2).map(|w| (w[1] - w[0]).pow(2)).sum();
    let mut inv = Vec::with_capacity(squares);
    let mut start = Vec::with_capacity(offsets.len());
    for (u, w) in offsets.windows(2).enumerate() {
        let d = w[1] - w[0];
        let mut m = DMatrix::<f64>::zeros(d, d);
        fill(u, &mut m);
        let block = match m.clone().cholesky() {
            Some(ch) => ch.inverse(),
            None => DMatrix::from_fn(d, d, |i, j| {
                if i == j && m[(i, i)] > 0.0 {
                    1.0 / m[(i, i)]
                } else {
                    0.0
                }
            }),
        };
        start.push(inv.len());
        for i in 0..d {
            for j in 0..d {
                inv.push(block[(i, j)]);
            }
        }
    }
    start.push(inv.len());
    (inv, start)
}

/// `y ← D⁻¹ x`, node by node (nodes of one dimension split over threads).
pub(super) fn apply_block_inverse(jacobi: &Jacobi, x: &[f64], y: &mut [f64], threads: usize) {
    match jacobi.dim {
        Some(3) => uniform_inverse::<3>(jacobi, x, y, threads),
        Some(2) => uniform_inverse::<2>(jacobi, x, y, threads),
        Some(1) => uniform_inverse::<1>(jacobi, x, y, threads),
        _ => {
            for (u, w) in jacobi.offsets.windows(2).enumerate() {
                let (lo, d) = (w[0], w[1] - w[0]);
                let m = &jacobi.inv[jacobi.inv_start[u]..jacobi.inv_start[u + 1]];
                for (i, o) in y[lo..w[1]].iter_mut().enumerate() {
                    *o = (0..d).map(|j| m[i * d + j] * x[lo + j]).sum();
                }
            }
        }
    }
}

/// [`apply_block_inverse`] for nodes all of dimension `D`.
fn uniform_inverse<const D: usize>(jacobi: &Jacobi, x: &[f64], y: &mut [f64], threads: usize) {
    use rayon::prelude::*;
    let node = |u: usize, out: &mut [f64]| {
        let m = &jacobi.inv[u * D * D..(u + 1) * D * D];
        let xu = &x[u * D..(u + 1) * D];
        for (i, o) in out.iter_mut().enumerate() {
            *o = (0..D).map(|j| m[i * D + j] * xu[j]).sum();
        }
    };
    let nodes = y.len() / D;
    if threads > 1 && nodes >= 8192 {
        let per = nodes.div_ceil(4 * threads);
        y.par_chunks_mut(per * D).enumerate().for_each(|(t, part)| {
            part.chunks_mut(D)
                .enumerate()
                .for_each(|(k, out)| node(t * per + k, out));
        });
    } else {
        y.chunks_mut(D)
            .enumerate()
            .for_each(|(u, out)| node(u, out));
    }
}

/// `ρ(D⁻¹ A)` by [`POWER_STEPS`] steps of the power method from a fixed vector, as the Rayleigh
/// quotient `xᵀAx / xᵀDx` (a lower bound, raised by 10%); `ax(x, y)` sets `y = A x` and
/// `dxd(x)` gives `xᵀDx`, for an operator of dimension `n`.
pub(super) fn spectral_radius(
    n: usize,
    jacobi: &Jacobi,
    threads: usize,
    mut ax: impl FnMut(&[f64], &mut [f64]),
    dxd: impl Fn(&[f64]) -> f64,
) -> f64 {
    let mut x: Vec<f64> = (0..n)
        .map(|i| ((i as f64 + 1.0) * 0.618_033_988_749_895).fract() - 0.5)
        .collect();
    let (mut a_x, mut y) = (vec![0.0; n], vec![0.0; n]);
    let mut rho = 1.0;
    for _ in 0..POWER_STEPS {
        ax(&x, &mut a_x);
        apply_block_inverse(jacobi, &a_x, &mut y, threads);
        let xax = crate::optimizer::dot(&x, &a_x);
        let xdx = dxd(&x);
        if xdx > 0.0 {
            rho = xax / xdx;
        }
        let norm = crate::optimizer::dot(&y, &y).sqrt();
        if norm == 0.0 || !norm.is_finite() {
            break;
        }
        x.iter_mut().zip(&y).for_each(|(a, b)| *a = b / norm);
    }
    (rho * 1.1).max(f64::MIN_POSITIVE)
}
