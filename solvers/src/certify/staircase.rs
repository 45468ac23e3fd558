//! The global solve: a Riemannian staircase over rank-restricted relaxations.
//!
//! At rank `r` the rotation blocks `Y_i ∈ ℝ^{2×r}` (unit Frobenius norm) and translation blocks
//! `X_i` minimise the relaxed cost by Levenberg-Marquardt on the product of spheres (the rank-`r`
//! factor graph of [`super::relaxation`]). The critical point found is verified; if the certificate
//! fails, the eigenvector of the most negative eigenvalue of `S` is a descent direction out of the
//! saddle at rank `r + 1` (a new column), and the climb continues. Once certified at some rank, the
//! blocks are rounded to rotations (each `Y_i u` normalised, `u` the top eigenvector of
//! `Σ Y_iᵀ Y_i`), refined at rank 1 and verified again.

use super::ambient::TranslationSolver;
use super::local::local_solve;
use super::relaxation::{rank_graph, rank_values, PlanarPoseGraph};
use super::verify::{Certificate, CertifyParams, Verifier};
use crate::SolverError;
use flatsam_factors::nalgebra::{DMatrix, DVector, Vector2};
use flatsam_factors::{FactorError, Pose2, Rot2, Values};
use std::time::{Duration, Instant};

/// Parameters of [`solve_global`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct GlobalParams {
    /// Parameters of every verification.
    pub certify: CertifyParams,
    /// Highest rank the staircase climbs to (1 to 4).
    pub max_rank: usize,
    /// Iteration limit of each local solve.
    pub max_iterations: usize,
}

impl Default for GlobalParams {
    fn default() -> Self {
        GlobalParams {
            certify: CertifyParams::default(),
            max_rank: 4,
            max_iterations: 300,
        }
    }
}

/// The result of [`solve_global`].
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct GlobalSolution {
    /// The rounded, rank-1 critical point as poses (the first pose where the initial one was).
    #[cfg_attr(feature = "serde", serde(skip))]
    pub poses: Values,
    /// The certificate of `poses` for the relaxed cost; its lower bound is the best of the
    /// rank-1 and the highest-rank verification.
    pub certificate: Certificate,
    /// The rank at which the staircase was certified (or stopped).
    pub rank: usize,
    /// Relaxed cost after each rank's local solve, and its iterations.
    pub costs: Vec<f64>,
    /// Iterations of each rank's local solve.
    pub iterations: Vec<usize>,
    /// Total time, and time spent in verification alone.
    #[cfg_attr(
        feature = "serde",
        serde(rename = "seconds", serialize_with = "crate::serialize_seconds")
    )]
    pub time: Duration,
    /// Time spent in verification (serialised as seconds).
    #[cfg_attr(
        feature = "serde",
        serde(rename = "verify_seconds", serialize_with = "crate::serialize_seconds")
    )]
    pub verify_time: Duration,
}

pub(super) type Columns = Vec<Vec<Vector2<f64>>>;

/// Relative-decrease tolerances of the local solves: a first pass, and the polish applied when a
/// certificate fails for want of accuracy rather than for a negative direction.
const COARSE: f64 = 1e-9;
const FINE: f64 = 1e-13;

pub(super) fn err(e: FactorError) -> SolverError {
    SolverError::Factor {
        index: usize::MAX,
        source: e,
    }
}

/// Columns `[k][n]` to blocks `[n]` of length `2r`.
pub(super) fn to_blocks(cols: &Columns, n: usize) -> Vec<DVector<f64>> {
    (0..n)
        .map(|i| {
            let mut v = DVector::zeros(2 * cols.len());
            for (k, c) in cols.iter().enumerate() {
                v[2 * k] = c[i].x;
                v[2 * k + 1] = c[i].y;
            }
            v
        })
        .collect()
}

pub(super) fn to_columns(blocks: &[DVector<f64>]) -> Columns {
    let r = blocks.first().map_or(0, |b| b.len() / 2);
    (0..r)
        .map(|k| {
            blocks
                .iter()
                .map(|b| Vector2::new(b[2 * k], b[2 * k + 1]))
                .collect()
        })
        .collect()
}

fn rank_cost(g: &PlanarPoseGraph, ys: &Columns, xs: &Columns) -> Result<f64, SolverError> {
    let n = g.len();
    let (yb, xb) = (to_blocks(ys, n), to_blocks(xs, n));
    macro_rules! cost {
        ($n:literal) => {{
            let graph = rank_graph::<$n>(g);
            graph.error(&rank_values::<$n>(&yb, &xb)).map_err(err)
        }};
    }
    match ys.len() {
        1 => cost!(2),
        2 => cost!(4),
        3 => cost!(6),
        4 => cost!(8),
        r => Err(SolverError::Certification(format!(
            "rank {r} is not supported (1 to 4)"
        ))),
    }
}

/// Normalise every pose's block to unit Frobenius norm.
fn normalize(ys: &mut Columns) {
    let n = ys.first().map_or(0, |c| c.len());
    for i in 0..n {
        let s: f64 = ys.iter().map(|c| c[i].norm_squared()).sum::<f64>().sqrt();
        if s > 0.0 {
            for c in ys.iter_mut() {
                c[i] /= s;
            }
        }
    }
}

/// Re-solve each column's translations exactly for its rotations.
fn optimal_translations(ts: &mut TranslationSolver, ys: &Columns) -> Result<Columns, SolverError> {
    ys.iter().map(|c| ts.solve(c)).collect()
}

/// The first columns `(cos θ, sin θ)` of the poses' rotations, in key order.
fn rotation_columns(g: &PlanarPoseGraph, poses: &Values) -> Result<Vec<Vector2<f64>>, SolverError> {
    g.keys()
        .iter()
        .map(|k| {
            poses
                .get::<Pose2>(*k)
                .map(|p| Vector2::new(p.r.cos(), p.r.sin()))
                .map_err(err)
        })
        .collect()
}

/// Verify `poses` (a `Pose2` per key of `g`) as they are: translations are replaced by the optimal
/// ones for the given rotations, then the certificate is computed.
pub fn verify(
    g: &PlanarPoseGraph,
    poses: &Values,
    params: &CertifyParams,
) -> Result<Certificate, SolverError> {
    let mut ts = TranslationSolver::new(g)?;
    let ys = vec![rotation_columns(g, poses)?];
    let xs = optimal_translations(&mut ts, &ys)?;
    Verifier::new(g)?.verify(&ys, &xs, params)
}

/// Global solve from `initial` (a `Pose2` per key of `g`).
pub fn solve_global(
    g: &PlanarPoseGraph,
    initial: &Values,
    params: &GlobalParams,
) -> Result<GlobalSolution, SolverError> {
    let t0 = Instant::now();
    let n = g.len();
    let anchor = *initial.get::<Pose2>(g.keys()[0]).map_err(err)?;
    let mut ys: Columns = vec![rotation_columns(g, initial)?];
    let mut ts = TranslationSolver::new(g)?;
    let mut verifier = Verifier::new(g)?;
    let mut verify_time = Duration::ZERO;
    let mut xs = optimal_translations(&mut ts, &ys)?;
    let mut costs = Vec::new();
    let mut iterations = Vec::new();
    let max_rank = params.max_rank.clamp(1, 4);
    let mut best_lower = f64::NEG_INFINITY;
    let mut rank;
    let mut last;
    loop {
        rank = ys.len();
        let (y, _, f, it) = local_solve(g, &ys, &xs, params.max_iterations, COARSE)?;
        ys = y;
        xs = optimal_translations(&mut ts, &ys)?;
        let mut f = f;
        let mut it = it;
        let mut cert = verifier.verify(&ys, &xs, &params.certify)?;
        verify_time += cert.time;
        if !cert.certified && cert.eigenvector.is_none() {
            // no negative direction: the gap is the local solve's inaccuracy, so polish
            let (y, _, f2, it2) = local_solve(g, &ys, &xs, params.max_iterations, FINE)?;
            ys = y;
            xs = optimal_translations(&mut ts, &ys)?;
            f = f2;
            it += it2;
            cert = verifier.verify(&ys, &xs, &params.certify)?;
            verify_time += cert.time;
        }
        costs.push(f);
        iterations.push(it);
        best_lower = best_lower.max(cert.lower_bound);
        let stop = cert.certified || rank >= max_rank;
        last = cert;
        if stop {
            break;
        }
        let Some(u) = last.eigenvector.clone() else {
            break;
        };
        // escape along the new column, with a step that lowers the cost
        let Some((y2, x2)) = escape(g, &ys, &xs, &u, f)? else {
            break;
        };
        ys = y2;
        xs = x2;
    }
    // round to rank 1 and refine
    if ys.len() > 1 {
        let c = round_to_rank_one(&ys, n);
        ys = vec![c];
        xs = optimal_translations(&mut ts, &ys)?;
        let (y, _, f, it) = local_solve(g, &ys, &xs, params.max_iterations, FINE)?;
        ys = y;
        xs = optimal_translations(&mut ts, &ys)?;
        costs.push(f);
        iterations.push(it);
    }
    let mut cert = if rank > 1 {
        let c = verifier.verify(&ys, &xs, &params.certify)?;
        verify_time += c.time;
        c
    } else {
        last
    };
    keep_best_bound(&mut cert, best_lower, params);
    let poses = aligned_poses(g, &ys, &xs, &anchor);
    Ok(GlobalSolution {
        poses,
        certificate: cert,
        rank,
        costs,
        iterations,
        time: t0.elapsed(),
        verify_time,
    })
}

/// A step out of the saddle along the new column `u` (the certificate's eigenvector) that lowers
/// the cost below `f`: the largest of `1, ½, ¼, …` (30 tries) times `u` scaled to unit blocks.
fn escape(
    g: &PlanarPoseGraph,
    ys: &Columns,
    xs: &Columns,
    u: &[Vector2<f64>],
    f: f64,
) -> Result<Option<(Columns, Columns)>, SolverError> {
    let scale = u
        .iter()
        .map(|v| v.norm())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let mut eps = 1.0;
    for _ in 0..30 {
        let mut y2 = ys.clone();
        y2.push(u.iter().map(|v| v * (eps / scale)).collect());
        normalize(&mut y2);
        let mut x2 = xs.clone();
        x2.push(vec![Vector2::zeros(); g.len()]);
        if rank_cost(g, &y2, &x2)? < f {
            return Ok(Some((y2, x2)));
        }
        eps *= 0.5;
    }
    Ok(None)
}

/// The rank-1 rounding of the blocks: each `Y_i u` normalised, `u` the top eigenvector of
/// `Σ Y_iᵀ Y_i`.
fn round_to_rank_one(ys: &Columns, n: usize) -> Vec<Vector2<f64>> {
    let mut gram = DMatrix::<f64>::zeros(ys.len(), ys.len());
    for i in 0..n {
        let yi = DMatrix::from_fn(2, ys.len(), |r, k| ys[k][i][r]);
        gram += yi.transpose() * yi;
    }
    let eig = gram.symmetric_eigen();
    let top = eig
        .eigenvalues
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| i)
        .unwrap_or(0);
    let u = eig.eigenvectors.column(top);
    (0..n)
        .map(|i| {
            let v: Vector2<f64> = ys.iter().zip(u.iter()).map(|(col, w)| col[i] * *w).sum();
            let nrm = v.norm();
            if nrm > 0.0 {
                v / nrm
            } else {
                Vector2::new(1.0, 0.0)
            }
        })
        .collect()
}

/// A lower bound proved at a higher rank holds for the rounded solution too: keep the best, and
/// judge the gap by it.
fn keep_best_bound(cert: &mut Certificate, best_lower: f64, params: &GlobalParams) {
    if best_lower > cert.lower_bound {
        cert.lower_bound = best_lower;
        cert.duality_gap = cert.relaxed_cost - best_lower;
        cert.relative_gap = cert.duality_gap / cert.relaxed_cost.abs().max(f64::MIN_POSITIVE);
        let tol = params.certify.relative_gap_tolerance * cert.relaxed_cost.abs();
        cert.certified = cert.duality_gap <= tol + 1e-12 * cert.relaxed_cost.abs();
        if cert.certified {
            cert.eigenvector = None;
        }
    }
}

/// The rank-1 blocks as poses, aligned so the first sits at `anchor`.
fn aligned_poses(g: &PlanarPoseGraph, ys: &Columns, xs: &Columns, anchor: &Pose2) -> Values {
    let mut poses = Values::new();
    let p0 = Pose2::from_parts(
        xs[0][0],
        Rot2::try_from_cos_sin(ys[0][0].x, ys[0][0].y).unwrap_or_default(),
    );
    let align = anchor.compose(&p0.inverse());
    for (i, k) in g.keys().iter().enumerate() {
        let r = Rot2::try_from_cos_sin(ys[0][i].x, ys[0][i].y).unwrap_or_default();
        poses.set(*k, align.compose(&Pose2::from_parts(xs[0][i], r)));
    }
    poses
}
