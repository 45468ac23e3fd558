//! The chordal start through factor graphs and [`LinearSystem`]s, as it was computed before
//! the assembly on the nodes ([`super::direct`]): the tests' independent reference.

use super::*;
use crate::certify::ambient::{ambient_graph, c_key};
use crate::{LinearSolver, LinearSystem, Ordering};
use flatsam_factors::nalgebra::{DMatrix, DVector, Matrix2, Vector1, Vector2};
use flatsam_factors::{Factor2, FactorGraph, NoiseModel, Residual2, Rot2, VectorVar};
use std::collections::BTreeSet;
use std::f64::consts::PI;

/// `order` (node indices) as an ordering of the keys `chr(n)`.
pub(super) fn ordering_of(chr: char, order: &[u64]) -> Ordering {
    Ordering::Custom(order.iter().map(|&n| Key::symbol(chr, n)).collect())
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

/// [`chordal_initialization_ordered`] through factor graphs and [`LinearSystem`]s, which take
/// the multigrid solver on large graphs.
pub(super) fn factor_graph_chordal(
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
    // the chordal cost is blind to one rotation of every column: near-null on a spanning tree
    let tree = tree_angles(g, anchor.theta());
    let rotations = |layout: &crate::Layout| {
        let mut b = vec![0.0; layout.dim() * 2];
        for (key, off) in layout.key_offsets() {
            let (sn, cs) = tree[key.index() as usize].sin_cos();
            b[off * 2..off * 2 + 4].copy_from_slice(&[cs, -sn, sn, cs]);
        }
        (b, 2)
    };
    let (sol, order) = solve_linear(&fg, &v, &fixed, &Ordering::Auto, Some(&rotations))?;
    let mut rot = Vec::with_capacity(g.len());
    for n in 0..g.len() {
        let c = sol.get::<VectorVar<2>>(c_key(n)).map_err(err)?.0;
        // a vanishing column (no information about the pose's heading) keeps the anchor's
        rot.push(Rot2::try_from_cos_sin(c.x, c.y).unwrap_or(anchor.r));
    }
    let values = match isotropic_weights(g) {
        Some(w) => isotropic_positions(g, &rot, anchor, order.as_deref(), &w)?,
        None => coupled_positions(g, &rot, anchor, order.as_deref())?,
    };
    Ok((values, order.map_or_else(Vec::new, |o| pose_order(g, &o))))
}

/// [`positions`] for isotropic translation weights `λ`: `Σ λ (u_j − u_i − d)²` per coordinate,
/// `d = R_i t̃`, on one scalar system factorised once. The x coordinate's gradient comes from
/// linearising its graph, the y coordinate's from the same sum by hand.
pub(super) fn isotropic_positions(
    g: &PlanarPoseGraph,
    rot: &[Rot2],
    anchor: &Pose2,
    order: Option<&[u64]>,
    weights: &[f64],
) -> Result<Values, SolverError> {
    let key = |n: usize| Key::symbol('T', n as u64);
    let mut fg = FactorGraph::new();
    let mut d = Vec::with_capacity(g.edges().len());
    for ((e, &w), &(i, j)) in g.edges().iter().zip(weights).zip(g.ends()) {
        let dij = rot[i].matrix() * e.measured.t;
        let noise = NoiseModel::from_information(DMatrix::from_element(1, 1, w)).map_err(err)?;
        fg.add(Factor2::new(key(i), key(j), noise, Difference(dij.x)).map_err(err)?);
        d.push((i, j, dij.y, w));
    }
    let mut v = Values::new();
    for n in 0..g.len() {
        let u = if n == 0 { anchor.t.x } else { 0.0 };
        v.set(key(n), VectorVar(Vector1::new(u)));
    }
    let fixed: BTreeSet<Key> = [key(0)].into_iter().collect();
    let ordering = order.map_or(Ordering::Auto, |o| ordering_of('T', o));
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let solver = start_solver(g.len().saturating_sub(1));
    let mut sys = LinearSystem::with_solver(&fg, &v, &fixed, &ordering, &solver, threads)?;
    sys.linearize(&fg, &v)?;
    sys.factorize(0.0)?;
    let dx = sys.solve();
    // the y coordinate: gradient λ Jᵀ r at u = 0 (the anchor at its y), J = (−1, 1)
    let layout = sys.layout();
    let offset = |n: usize| layout.block(key(n)).map(|b| layout.offsets()[b]);
    let mut rhs = vec![0.0; layout.dim()];
    for &(i, j, dy, w) in &d {
        let at = |n: usize| if n == 0 { anchor.t.y } else { 0.0 };
        let r = at(j) - at(i) - dy;
        if let Some(o) = offset(i) {
            rhs[o] += w * r;
        }
        if let Some(o) = offset(j) {
            rhs[o] -= w * r;
        }
    }
    let slots: Vec<Option<usize>> = (0..g.len()).map(offset).collect();
    sys.solve_in_place(&mut rhs);
    let mut out = Values::new();
    for (n, k) in g.keys().iter().enumerate() {
        let t = match slots[n] {
            Some(o) => Vector2::new(dx[o], rhs[o]),
            None => anchor.t,
        };
        out.set(*k, Pose2::from_parts(t, rot[n]));
    }
    Ok(out)
}

/// [`positions`] for any translation information: both coordinates in one system.
pub(super) fn coupled_positions(
    g: &PlanarPoseGraph,
    rot: &[Rot2],
    anchor: &Pose2,
    order: Option<&[u64]>,
) -> Result<Values, SolverError> {
    let mut fg = FactorGraph::new();
    for (e, &(i, j)) in g.edges().iter().zip(g.ends()) {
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
    let (sol, _) = solve_linear(&fg, &v, &fixed, &ordering, None)?;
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
pub(super) fn direct_positions(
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

/// [`lago_initialization_ordered`] through factor graphs and [`LinearSystem`]s, as it was
/// computed before the assembly on the nodes.
pub(super) fn factor_graph_lago(
    g: &PlanarPoseGraph,
    anchor: &Pose2,
) -> Result<(Values, Vec<Key>), SolverError> {
    let n = g.len();
    let tree = tree_angles(g, anchor.theta());
    let mut fg = FactorGraph::new();
    for (e, &(i, j)) in g.edges().iter().zip(g.ends()) {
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
    let values = match isotropic_weights(g) {
        Some(w) => isotropic_positions(g, &rot, anchor, order.as_deref(), &w)?,
        None => coupled_positions(g, &rot, anchor, order.as_deref())?,
    };
    Ok((values, order.map_or_else(Vec::new, |o| pose_order(g, &o))))
}
