//! Initialisation from the edges alone: chordal relaxation and LAGO.
//!
//! Both estimate orientations first, by linear least squares, then positions given the
//! orientations, also by linear least squares (`R_iᵀ (t_j − t_i) ≈ t̃` is linear in `t` once `R_i`
//! is fixed), each solved exactly by one sparse Gauss-Newton step.
//!
//! - **Chordal**: orientations as free vectors `c_i ∈ ℝ²` minimising `Σ κ ‖c_j − R̃ c_i‖²`, then
//!   projected to the circle (`c_i / ‖c_i‖`). Both of its problems are assembled straight on
//!   the pose graph's nodes, on one pattern and one order (`direct.rs`, `nodes.rs`).
//! - **LAGO** (Carlone et al.): orientations as angles minimising `Σ Λ_θθ (θ_j − θ_i − θ̃ − 2π k)²`,
//!   with the integers `k` fixed beforehand by walking a spanning tree from the anchor (the wrap of
//!   each edge is resolved against the tree's unwrapped angles, so every cycle closes); its
//!   problems are assembled on the nodes too.
//!
//! The factor-graph formulation of both starts is kept as the tests' reference (`reference.rs`).

mod direct;
mod nodes;
#[cfg(test)]
mod reference;

use super::relaxation::PlanarPoseGraph;
use crate::SolverError;
use flatsam_factors::{Key, Pose2, Values};

/// Relative residual at which the starts' conjugate gradients stop: a start is refined by the
/// solve that follows, and at `10⁻⁴` its final error on the 1M-pose city is the same to eight
/// digits as at `10⁻⁸`, in half the iterations.
pub const START_TOLERANCE: f64 = 1e-4;

/// The pose keys of `g` in the elimination order `order` of its nodes but the anchor (node 0),
/// then the anchor: an order for the pose graph itself (see [`chordal_initialization_ordered`]).
fn pose_order(g: &PlanarPoseGraph, order: &[u64]) -> Vec<Key> {
    let keys = g.keys();
    order
        .iter()
        .map(|&n| keys[n as usize])
        .chain(keys.first().copied())
        .collect()
}

/// A graph of one pose: that pose at the anchor.
fn alone(g: &PlanarPoseGraph, anchor: &Pose2) -> Values {
    let mut v = Values::new();
    for k in g.keys() {
        v.set(*k, *anchor);
    }
    v
}

/// Each edge's translational weight `λ` when every edge's translation information is `λ I` (to
/// rounding), else `None`.
pub(super) fn isotropic_weights(g: &PlanarPoseGraph) -> Option<Vec<f64>> {
    g.edges()
        .iter()
        .map(|e| {
            let l = &e.information;
            let (a, c) = (l[(0, 0)], l[(1, 1)]);
            let b = 0.5 * (l[(0, 1)] + l[(1, 0)]);
            let s = a + c;
            (s > 0.0 && (a - c).abs() <= 1e-12 * s && b.abs() <= 1e-12 * s).then_some(0.5 * s)
        })
        .collect()
}

/// Chordal initialisation with the first pose at `anchor`.
pub fn chordal_initialization(g: &PlanarPoseGraph, anchor: &Pose2) -> Result<Values, SolverError> {
    chordal_initialization_ordered(g, anchor).map(|(v, _)| v)
}

/// [`chordal_initialization`], and the elimination order of the pose keys it computed (with
/// [`crate::Ordering::Auto`]) for its linear systems, which have the pose graph's block pattern: a
/// [`crate::Ordering::Custom`] order for solving the pose graph itself, the anchor last (empty when
/// the systems were solved by multigrid).
///
/// Both systems are assembled straight on the graph's nodes (`init/direct.rs`), factorised below
/// [`crate::backend::AUTO_MULTIGRID_DIM`] unknowns and solved by multigrid above.
pub fn chordal_initialization_ordered(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
) -> Result<(Values, Vec<Key>), SolverError> {
    on_nodes(g, anchor, direct::chordal)
}

/// A start on the nodes: the poses, and the elimination order of the nodes but 0 (empty when
/// solved by multigrid).
type NodeStart = fn(&PlanarPoseGraph, &Pose2) -> Result<(Values, Vec<u64>), SolverError>;

/// A start solved on the nodes by `solve` (for graphs of two poses or more), with its order of
/// the nodes but 0 made an order of the pose keys (none from systems solved by multigrid, whose
/// order is for locality, not fill).
fn on_nodes(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
    solve: NodeStart,
) -> Result<(Values, Vec<Key>), SolverError> {
    if g.len() < 2 {
        return Ok((alone(g, anchor), Vec::new()));
    }
    let (values, order) = solve(g, anchor)?;
    let order = if order.is_empty() {
        Vec::new()
    } else {
        pose_order(g, &order)
    };
    Ok((values, order))
}

/// Each node's heading unwrapped along a breadth-first spanning tree from node 0 at `theta0`.
pub(super) fn tree_angles(g: &PlanarPoseGraph, theta0: f64) -> Vec<f64> {
    let pairs = g.ends();
    let mut tree = vec![f64::NAN; g.len()];
    tree[0] = theta0;
    for s in crate::tree::spanning_forest(g.len(), pairs).1 {
        let th = g.edges()[s.edge].measured.theta();
        tree[s.node] = tree[s.parent] + if s.forward { th } else { -th };
    }
    tree
}

/// LAGO initialisation with the first pose at `anchor`.
pub fn lago_initialization(g: &PlanarPoseGraph, anchor: &Pose2) -> Result<Values, SolverError> {
    lago_initialization_ordered(g, anchor).map(|(v, _)| v)
}

/// [`lago_initialization`], and the elimination order of the pose keys (as
/// [`chordal_initialization_ordered`] gives it). Both of its problems are assembled on the
/// nodes, as the chordal start's are (`direct.rs`).
pub fn lago_initialization_ordered(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
) -> Result<(Values, Vec<Key>), SolverError> {
    on_nodes(g, anchor, direct::lago)
}

#[cfg(test)]
mod tests;
