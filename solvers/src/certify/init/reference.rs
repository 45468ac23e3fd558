//! The chordal start through factor graphs and [`LinearSystem`]s, as it was computed before
//! the assembly on the nodes ([`super::direct`]): the tests' independent reference.

use super::*;
use crate::certify::ambient::{ambient_graph, c_key};
use flatsam_factors::nalgebra::{Matrix2, Vector2};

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
    for (e, &w) in g.edges().iter().zip(weights) {
        let (i, j) = (g.index(e.i), g.index(e.j));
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
