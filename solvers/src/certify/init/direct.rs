//! The chordal start on systems a sparse Cholesky factorisation solves: both linear problems
//! assembled straight on the pose graph's nodes ([`super::nodes`]), on one pattern and one
//! elimination order.
//!
//! - Rotations: `Σ ‖w (c_j − R̃ c_i)‖²`, `w = 2√κ`, over `c_i ∈ ℝ²` with `c_0` the anchor's
//!   column; `2 × 2` blocks.
//! - Positions for the rotations `R_i`: `Σ ‖S (R_iᵀ (t_j − t_i) − t̃)‖²`, `SᵀS = Λ_tt`, with
//!   `t_0` the anchor's. When every `Λ_tt = λ I` this is `λ ‖t_j − t_i − R_i t̃‖²`, the weighted
//!   Laplacian for each coordinate alike: one scalar factorisation serves both.
//!
//! These are the terms the factor-graph path ([`super::chordal_initialization_ordered`] on
//! larger graphs) linearises; the solutions agree to rounding.

use super::isotropic_weights;
use super::nodes::{NodePattern, NodeSystem, Term};
use crate::certify::relaxation::PlanarPoseGraph;
use crate::SolverError;
use flatsam_factors::nalgebra::{Matrix1, Matrix2, Vector1, Vector2};
use flatsam_factors::{Pose2, Rot2, Values};
use std::f64::consts::PI;

/// The chordal estimate, and the elimination order of its systems (node indices but 0).
pub(super) fn chordal(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
) -> Result<(Values, Vec<u64>), SolverError> {
    chordal_on(g, anchor, &NodePattern::new(g, 2, None)?)
}

/// [`chordal`] on `pattern` (for the rotations, and the positions unless the scalar system
/// takes the other solver).
pub(super) fn chordal_on(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
    pattern: &NodePattern,
) -> Result<(Values, Vec<u64>), SolverError> {
    let c0 = Vector2::new(anchor.r.cos(), anchor.r.sin());
    let fixed = |n: usize| if n == 0 { c0 } else { Vector2::zeros() };
    let terms = g
        .ends()
        .iter()
        .zip(g.weights())
        .map(|(&(i, j), (kappa, _, r, _))| {
            let w = 2.0 * kappa.sqrt();
            Term {
                i,
                j,
                ai: -r * w,
                aj: Matrix2::identity() * w,
                r: (fixed(j) - r * fixed(i)) * w,
            }
        });
    // the chordal cost is blind to one rotation of every column: near-null on a spanning tree
    let near_null = || {
        let tree = super::tree_angles(g, anchor.theta());
        let b = tree
            .iter()
            .flat_map(|t| {
                let (sn, cs) = t.sin_cos();
                [cs, -sn, sn, cs]
            })
            .collect();
        (b, 2)
    };
    let (mut system, b) = NodeSystem::<2>::new(pattern, terms, near_null)?;
    let x = system.solve(&b);
    let rot: Vec<Rot2> = (0..g.len())
        .map(|n| {
            let c = if n == 0 {
                c0
            } else {
                Vector2::new(x[2 * n], x[2 * n + 1])
            };
            // a vanishing column (no information about the pose's heading) keeps the anchor's
            Rot2::try_from_cos_sin(c.x, c.y).unwrap_or(anchor.r)
        })
        .collect();
    let values = positions(g, &rot, anchor, pattern)?;
    Ok((values, elimination_order(pattern)))
}

/// The LAGO estimate (Carlone et al.): angles minimising `Σ Λ_θθ (θ_j − θ_i − θ̃ − 2π k)²`, the
/// integers `k` fixed by the tree's unwrapped angles, then the positions for those headings;
/// both on one pattern. Also the elimination order (as [`chordal`] gives it).
pub(super) fn lago(g: &PlanarPoseGraph, anchor: &Pose2) -> Result<(Values, Vec<u64>), SolverError> {
    let pattern = NodePattern::new(g, 2, None)?;
    let tree = super::tree_angles(g, anchor.theta());
    let at = |n: usize| if n == 0 { anchor.theta() } else { 0.0 };
    let mut terms = Vec::with_capacity(g.edges().len());
    for (e, &(i, j)) in g.edges().iter().zip(g.ends()) {
        let weight = e.information[(2, 2)];
        if weight.is_nan() || weight <= 0.0 {
            return Err(SolverError::Factorization(format!(
                "the rotation information of edge {} → {} is not positive",
                e.i, e.j
            )));
        }
        let th = e.measured.theta();
        let wrapped = th + 2.0 * PI * ((tree[j] - tree[i] - th) / (2.0 * PI)).round();
        let s = weight.sqrt();
        terms.push(Term {
            i,
            j,
            ai: Matrix1::new(-s),
            aj: Matrix1::new(s),
            r: Vector1::new(s * (at(j) - at(i) - wrapped)),
        });
    }
    let ones = || (vec![1.0; g.len()], 1);
    let theta = {
        let (mut system, b) = NodeSystem::<1>::new(&pattern, terms.into_iter(), ones)?;
        system.solve(&b)
    };
    let rot: Vec<Rot2> = (0..g.len())
        .map(|n| Rot2::from_angle(if n == 0 { anchor.theta() } else { theta[n] }))
        .collect();
    let values = positions(g, &rot, anchor, &pattern)?;
    Ok((values, elimination_order(&pattern)))
}

/// The order to hand on: the pattern's, unless its systems were solved by multigrid (a
/// locality order, not one to factorise the pose graph in).
fn elimination_order(pattern: &NodePattern) -> Vec<u64> {
    if pattern.is_iterative() {
        Vec::new()
    } else {
        pattern.order().iter().map(|&n| n as u64).collect()
    }
}

/// Positions for the rotations `rot`, pose 0 at `anchor`, on `pattern`.
pub(super) fn positions(
    g: &PlanarPoseGraph,
    rot: &[Rot2],
    anchor: &Pose2,
    pattern: &NodePattern,
) -> Result<Values, SolverError> {
    let t = match isotropic_weights(g) {
        Some(weights) => {
            // one unknown per node: the scalar system may take the other solver
            let own;
            let scalar_iterative = crate::LinearSolver::Auto.is_iterative(g.len() - 1);
            let pattern = if scalar_iterative == pattern.is_iterative() {
                pattern
            } else {
                own = NodePattern::new(g, 1, None)?;
                &own
            };
            isotropic(g, rot, anchor, pattern, &weights)?
        }
        None => coupled(g, rot, anchor, pattern)?,
    };
    let mut out = Values::new();
    for (n, k) in g.keys().iter().enumerate() {
        out.set(*k, Pose2::from_parts(t[n], rot[n]));
    }
    Ok(out)
}

/// Each coordinate `u` of the positions: `Σ λ (u_j − u_i − d)²`, `d = R_i t̃`.
pub(super) fn isotropic(
    g: &PlanarPoseGraph,
    rot: &[Rot2],
    anchor: &Pose2,
    pattern: &NodePattern,
    weights: &[f64],
) -> Result<Vec<Vector2<f64>>, SolverError> {
    let d: Vec<Vector2<f64>> = g
        .edges()
        .iter()
        .zip(g.ends())
        .map(|(e, &(i, _))| rot[i].matrix() * e.measured.t)
        .collect();
    let terms = |axis: usize| {
        let at = move |n: usize| if n == 0 { anchor.t[axis] } else { 0.0 };
        g.ends()
            .iter()
            .zip(weights)
            .zip(&d)
            .map(move |((&(i, j), &l), d)| {
                let s = l.sqrt();
                Term {
                    i,
                    j,
                    ai: Matrix1::new(-s),
                    aj: Matrix1::new(s),
                    r: Vector1::new(s * (at(j) - at(i) - d[axis])),
                }
            })
    };
    let ones = || (vec![1.0; g.len()], 1);
    let (mut system, bx) = NodeSystem::<1>::new(pattern, terms(0), ones)?;
    let by = system.rhs(terms(1));
    let (x, y) = (system.solve(&bx), system.solve(&by));
    Ok(at_nodes(g, anchor, |n| Vector2::new(x[n], y[n])))
}

/// Both coordinates together, for any translation information.
pub(super) fn coupled(
    g: &PlanarPoseGraph,
    rot: &[Rot2],
    anchor: &Pose2,
    pattern: &NodePattern,
) -> Result<Vec<Vector2<f64>>, SolverError> {
    let at = |n: usize| if n == 0 { anchor.t } else { Vector2::zeros() };
    let mut terms = Vec::with_capacity(g.edges().len());
    for (e, &(i, j)) in g.edges().iter().zip(g.ends()) {
        let info: Matrix2<f64> = e.information.fixed_view::<2, 2>(0, 0).into_owned();
        let info = 0.5 * (info + info.transpose());
        let Some(l) = info.cholesky() else {
            return Err(SolverError::Factorization(format!(
                "the translation information of edge {} → {} is not positive definite",
                e.i, e.j
            )));
        };
        let s = l.l().transpose() * rot[i].matrix().transpose();
        terms.push(Term {
            i,
            j,
            ai: -s,
            aj: s,
            r: s * (at(j) - at(i)) - l.l().transpose() * e.measured.t,
        });
    }
    let translations = || {
        let b = (0..g.len()).flat_map(|_| [1.0, 0.0, 0.0, 1.0]).collect();
        (b, 2)
    };
    let (mut system, b) = NodeSystem::<2>::new(pattern, terms.into_iter(), translations)?;
    let x = system.solve(&b);
    Ok(at_nodes(g, anchor, |n| {
        Vector2::new(x[2 * n], x[2 * n + 1])
    }))
}

/// Each node's position: the anchor's for node 0, `solved(n)` for the others.
fn at_nodes(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
    solved: impl Fn(usize) -> Vector2<f64>,
) -> Vec<Vector2<f64>> {
    (0..g.len())
        .map(|n| if n == 0 { anchor.t } else { solved(n) })
        .collect()
}
