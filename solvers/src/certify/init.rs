//! Initialisation from the edges alone: chordal relaxation and LAGO.
//!
//! Both estimate orientations first, by linear least squares, then positions given the
//! orientations, also by linear least squares (`R_iᵀ (t_j − t_i) ≈ t̃` is linear in `t` once `R_i`
//! is fixed), each solved exactly by one sparse Gauss-Newton step.
//!
//! - **Chordal**: orientations as free vectors `c_i ∈ ℝ²` minimising `Σ κ ‖c_j − R̃ c_i‖²`, then
//!   projected to the circle (`c_i / ‖c_i‖`).
//! - **LAGO** (Carlone et al.): orientations as angles minimising `Σ Λ_θθ (θ_j − θ_i − θ̃ − 2π k)²`,
//!   with the integers `k` fixed beforehand by walking a spanning tree from the anchor (the wrap of
//!   each edge is resolved against the tree's unwrapped angles, so every cycle closes).

use super::ambient::{ambient_graph, c_key};
use super::relaxation::PlanarPoseGraph;
use crate::{LinearSystem, Ordering, SolverError};
use flatsam_factors::nalgebra::{DMatrix, DVector, Matrix2, Vector1, Vector2};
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
fn solve_linear(
    graph: &FactorGraph,
    values: &Values,
    fixed: &BTreeSet<Key>,
    ordering: &Ordering,
) -> Result<(Values, Vec<u64>), SolverError> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut sys = LinearSystem::new(graph, values, fixed, ordering, threads)?;
    sys.linearize(graph, values)?;
    sys.factorize(0.0)?;
    let d = sys.solve();
    let mut v = values.clone();
    v.retract_slices(sys.layout().key_offsets(), &d)
        .map_err(|source| SolverError::Factor {
            index: usize::MAX,
            source,
        })?;
    let order = sys.layout().keys().iter().map(|k| k.index()).collect();
    Ok((v, order))
}

/// `order` (node indices) as an ordering of the keys `chr(n)`.
fn ordering_of(chr: char, order: &[u64]) -> Ordering {
    Ordering::Custom(order.iter().map(|&n| Key::symbol(chr, n)).collect())
}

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

/// `R_iᵀ (t_j − t_i) − t̃` for a known `R_i`.
struct RelativeTranslation {
    rt: Matrix2<f64>,
    t: Vector2<f64>,
}

impl Residual2 for RelativeTranslation {
    type A = VectorVar<2>;
    type B = VectorVar<2>;
    const DIM: usize = 2;
    fn residual(
        &self,
        a: &VectorVar<2>,
        b: &VectorVar<2>,
        ja: Option<&mut DMatrix<f64>>,
        jb: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        if let Some(j) = ja {
            j.copy_from(&(-self.rt));
        }
        if let Some(j) = jb {
            j.copy_from(&self.rt);
        }
        DVector::from_column_slice((self.rt * (b.0 - a.0) - self.t).as_slice())
    }
}

/// `θ_j − θ_i − θ̃'` with the wrap already resolved in `θ̃'`.
struct AngleDifference(f64);

impl Residual2 for AngleDifference {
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
pub(crate) fn positions(
    g: &PlanarPoseGraph,
    rot: &[Rot2],
    anchor: &Pose2,
    order: Option<&[u64]>,
) -> Result<Values, SolverError> {
    let mut fg = FactorGraph::new();
    for e in g.edges() {
        let (i, j) = (g.index(e.i), g.index(e.j));
        let info = e.information.fixed_view::<2, 2>(0, 0).into_owned();
        let noise = NoiseModel::from_information(DMatrix::from_column_slice(2, 2, info.as_slice()))
            .map_err(err)?;
        let f = Factor2::new(
            Key::symbol('T', i as u64),
            Key::symbol('T', j as u64),
            noise,
            RelativeTranslation {
                rt: rot[i].matrix().transpose(),
                t: e.measured.t,
            },
        )
        .map_err(err)?;
        fg.add(f);
    }
    let mut v = Values::new();
    for n in 0..g.len() {
        v.set(
            Key::symbol('T', n as u64),
            VectorVar(if n == 0 { anchor.t } else { Vector2::zeros() }),
        );
    }
    let fixed: BTreeSet<Key> = [Key::symbol('T', 0)].into_iter().collect();
    let ordering = order.map_or(Ordering::Auto, |o| ordering_of('T', o));
    let (sol, _) = solve_linear(&fg, &v, &fixed, &ordering)?;
    let mut out = Values::new();
    for (n, k) in g.keys().iter().enumerate() {
        let t = sol
            .get::<VectorVar<2>>(Key::symbol('T', n as u64))
            .map_err(err)?
            .0;
        out.set(*k, Pose2::from_parts(t, rot[n]));
    }
    Ok(out)
}

/// Chordal initialisation with the first pose at `anchor`.
pub fn chordal_initialization(g: &PlanarPoseGraph, anchor: &Pose2) -> Result<Values, SolverError> {
    chordal_initialization_ordered(g, anchor).map(|(v, _)| v)
}

/// [`chordal_initialization`], and the elimination order of the pose keys it computed (with
/// [`Ordering::Auto`]) for its linear systems, which have the pose graph's block pattern: a
/// [`Ordering::Custom`] order for solving the pose graph itself, the anchor last.
pub fn chordal_initialization_ordered(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
) -> Result<(Values, Vec<Key>), SolverError> {
    let fg = ambient_graph(g, true);
    let mut v = Values::new();
    for n in 0..g.len() {
        let c = if n == 0 {
            Vector2::new(anchor.r.cos(), anchor.r.sin())
        } else {
            Vector2::zeros()
        };
        v.set(c_key(n), VectorVar(c));
    }
    let fixed: BTreeSet<Key> = [c_key(0)].into_iter().collect();
    let (sol, order) = solve_linear(&fg, &v, &fixed, &Ordering::Auto)?;
    let mut rot = Vec::with_capacity(g.len());
    for n in 0..g.len() {
        let c = sol.get::<VectorVar<2>>(c_key(n)).map_err(err)?.0;
        // a vanishing column (no information about the pose's heading) keeps the anchor's
        rot.push(Rot2::try_from_cos_sin(c.x, c.y).unwrap_or(anchor.r));
    }
    let values = positions(g, &rot, anchor, Some(&order))?;
    Ok((values, pose_order(g, &order)))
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
    // unwrapped angles along a breadth-first spanning tree
    let pairs: Vec<(usize, usize)> = g
        .edges()
        .iter()
        .map(|e| (g.index(e.i), g.index(e.j)))
        .collect();
    let mut tree = vec![f64::NAN; n];
    tree[0] = anchor.theta();
    for s in crate::tree::spanning_forest(n, &pairs).1 {
        let th = g.edges()[s.edge].measured.theta();
        tree[s.node] = tree[s.parent] + if s.forward { th } else { -th };
    }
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
            AngleDifference(th + 2.0 * PI * k),
        )
        .map_err(err)?;
        fg.add(f);
    }
    let mut v = Values::new();
    for (i, t) in tree.iter().enumerate() {
        v.set(Key::symbol('A', i as u64), VectorVar(Vector1::new(*t)));
    }
    let fixed: BTreeSet<Key> = [Key::symbol('A', 0)].into_iter().collect();
    let (sol, order) = solve_linear(&fg, &v, &fixed, &Ordering::Auto)?;
    let rot: Vec<Rot2> = (0..n)
        .map(|i| {
            sol.get::<VectorVar<1>>(Key::symbol('A', i as u64))
                .map(|a| Rot2::from_angle(a.0[0]))
                .map_err(err)
        })
        .collect::<Result<_, _>>()?;
    let values = positions(g, &rot, anchor, Some(&order))?;
    Ok((values, pose_order(g, &order)))
}
