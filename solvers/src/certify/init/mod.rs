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
//!   each edge is resolved against the tree's unwrapped angles, so every cycle closes).

mod direct;
mod nodes;
#[cfg(test)]
mod reference;

use super::relaxation::PlanarPoseGraph;
use crate::{LinearSolver, LinearSystem, Ordering, SolverError};
use flatsam_factors::nalgebra::{DMatrix, DVector, Vector1};
use flatsam_factors::{
    Factor2, FactorGraph, Key, NoiseModel, Pose2, Residual2, Rot2, Values, VectorVar,
};
use std::collections::BTreeSet;
use std::f64::consts::PI;

/// One exact Gauss-Newton step of a linear least-squares problem, from `values`, under
/// `ordering`; also the indices of the estimated keys in the elimination order it used.
///
/// The orientation and position systems of one pose graph have the same block pattern, and so
/// does the pose graph itself: the order computed for the first serves the others (on large
/// graphs nested dissection's order costs as much as a factorisation).
///
/// Systems of [`crate::backend::AUTO_MULTIGRID_DIM`] unknowns or more are solved by multigrid
/// ([`start_solver`]), with the near-null space `near_null` gives for the layout when
/// given; they return no order.
fn solve_linear(
    graph: &FactorGraph,
    values: &Values,
    fixed: &BTreeSet<Key>,
    ordering: &Ordering,
    near_null: Option<&NearNull<'_>>,
) -> Result<(Values, Option<Vec<u64>>), SolverError> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let dim = values
        .iter()
        .filter(|(k, _)| !fixed.contains(k))
        .map(|(_, v)| v.dim())
        .sum();
    let mut sys =
        LinearSystem::with_solver(graph, values, fixed, ordering, &start_solver(dim), threads)?;
    sys.linearize(graph, values)?;
    if let (true, Some(f)) = (sys.is_iterative(), near_null) {
        let (b, k) = f(sys.layout());
        sys.set_near_null_space(b, k);
    }
    sys.factorize(0.0)?;
    let d = sys.solve();
    let mut v = values.clone();
    v.retract_slices(sys.layout().key_offsets(), &d)
        .map_err(|source| SolverError::Factor {
            index: usize::MAX,
            source,
        })?;
    let order =
        (!sys.is_iterative()).then(|| sys.layout().keys().iter().map(|k| k.index()).collect());
    Ok((v, order))
}

/// A near-null space for a layout (see [`crate::multigrid::near_null_space`]).
type NearNull<'a> = dyn Fn(&crate::Layout) -> (Vec<f64>, usize) + 'a;

/// The starts' linear solver for `dim` unknowns: [`LinearSolver::Auto`]'s choice, with conjugate
/// gradients stopped at a relative residual of [`START_TOLERANCE`].
fn start_solver(dim: usize) -> LinearSolver {
    if LinearSolver::Auto.is_iterative(dim) {
        LinearSolver::Multigrid(crate::MultigridParams {
            tolerance: START_TOLERANCE,
            forcing: START_TOLERANCE,
            ..Default::default()
        })
    } else {
        LinearSolver::Cholesky
    }
}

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

/// `b − a − c` for scalars: an angle difference `θ_j − θ_i − θ̃'` with the wrap already resolved
/// in `θ̃'`, or one coordinate of a position difference.
struct Difference(f64);

impl Residual2 for Difference {
    type A = VectorVar<1>;
    type B = VectorVar<1>;
    const DIM: usize = 1;
    fn residual(
        &self,
        a: &VectorVar<1>,
        b: &VectorVar<1>,
        ja: Option<&mut DMatrix<f64>>,
        jb: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        if let Some(j) = ja {
            j[(0, 0)] = -1.0;
        }
        if let Some(j) = jb {
            j[(0, 0)] = 1.0;
        }
        DVector::from_element(1, b.0[0] - a.0[0] - self.0)
    }
}

fn err(e: flatsam_factors::FactorError) -> SolverError {
    SolverError::Factor {
        index: usize::MAX,
        source: e,
    }
}

/// Positions by linear least squares for fixed orientations `rot[n]`, pose 0 at `anchor`,
/// eliminated in `order` (node indices but 0, as [`solve_linear`] returns them) when given.
///
/// When every edge's translation information is isotropic (`Λ_tt = λ I`, as in most pose-graph
/// files), `λ ‖R_iᵀ (t_j − t_i) − t̃‖² = λ ‖t_j − t_i − R_i t̃‖²`: the normal matrix is the graph's
/// weighted Laplacian for each coordinate alike, so one scalar system (a ninth of a pose
/// graph's, a quarter of the coupled system's) serves both. Both are assembled on the nodes
/// ([`direct`]).
pub(crate) fn positions(
    g: &PlanarPoseGraph,
    rot: &[Rot2],
    anchor: &Pose2,
    order: Option<&[u64]>,
) -> Result<Values, SolverError> {
    if g.len() < 2 {
        return Ok(alone(g, anchor));
    }
    direct::positions(g, rot, anchor, &nodes::NodePattern::new(g, 2, order)?)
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
/// [`Ordering::Auto`]) for its linear systems, which have the pose graph's block pattern: a
/// [`Ordering::Custom`] order for solving the pose graph itself, the anchor last (empty when
/// the systems were solved by multigrid).
///
/// Both systems are assembled straight on the graph's nodes (`init/direct.rs`), factorised below
/// [`crate::backend::AUTO_MULTIGRID_DIM`] unknowns and solved by multigrid above.
pub fn chordal_initialization_ordered(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
) -> Result<(Values, Vec<Key>), SolverError> {
    if g.len() < 2 {
        return Ok((alone(g, anchor), Vec::new()));
    }
    let (values, order) = direct::chordal(g, anchor)?;
    // no order from systems solved by multigrid (theirs is for locality, not fill)
    let order = if order.is_empty() {
        Vec::new()
    } else {
        pose_order(g, &order)
    };
    Ok((values, order))
}

/// Each node's heading unwrapped along a breadth-first spanning tree from node 0 at `theta0`.
pub(super) fn tree_angles(g: &PlanarPoseGraph, theta0: f64) -> Vec<f64> {
    let pairs: Vec<(usize, usize)> = g
        .edges()
        .iter()
        .map(|e| (g.index(e.i), g.index(e.j)))
        .collect();
    let mut tree = vec![f64::NAN; g.len()];
    tree[0] = theta0;
    for s in crate::tree::spanning_forest(g.len(), &pairs).1 {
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
/// [`chordal_initialization_ordered`] gives it).
pub fn lago_initialization_ordered(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
) -> Result<(Values, Vec<Key>), SolverError> {
    let n = g.len();
    let tree = tree_angles(g, anchor.theta());
    let mut fg = FactorGraph::new();
    for e in g.edges() {
        let (i, j) = (g.index(e.i), g.index(e.j));
        let th = e.measured.theta();
        let k = ((tree[j] - tree[i] - th) / (2.0 * PI)).round();
        let noise =
            NoiseModel::from_information(DMatrix::from_element(1, 1, e.information[(2, 2)]))
                .map_err(err)?;
        let f = Factor2::new(
            Key::symbol('A', i as u64),
            Key::symbol('A', j as u64),
            noise,
            Difference(th + 2.0 * PI * k),
        )
        .map_err(err)?;
        fg.add(f);
    }
    let mut v = Values::new();
    for (i, t) in tree.iter().enumerate() {
        v.set(Key::symbol('A', i as u64), VectorVar(Vector1::new(*t)));
    }
    let fixed: BTreeSet<Key> = [Key::symbol('A', 0)].into_iter().collect();
    let (sol, order) = solve_linear(&fg, &v, &fixed, &Ordering::Auto, None)?;
    let rot: Vec<Rot2> = (0..n)
        .map(|i| {
            sol.get::<VectorVar<1>>(Key::symbol('A', i as u64))
                .map(|a| Rot2::from_angle(a.0[0]))
                .map_err(err)
        })
        .collect::<Result<_, _>>()?;
    let values = positions(g, &rot, anchor, order.as_deref())?;
    Ok((values, order.map_or_else(Vec::new, |o| pose_order(g, &o))))
}

#[cfg(test)]
mod tests;
