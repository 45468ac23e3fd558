//! The starts against each other: the direct and factor-graph paths, scalar and coupled positions.

use super::reference::*;
use super::*;
use crate::certify::PlanarEdge;
use flatsam_factors::nalgebra::{Matrix3, Vector3};
use flatsam_factors::Rot2;
use std::f64::consts::PI;

/// A square loop walked twice with a closure at each corner, measurements bent by a
/// deterministic pattern, and the orientations of the truth turned a little.
fn graph(information: Matrix3<f64>) -> (PlanarPoseGraph, Vec<Rot2>) {
    let mut truth = vec![Pose2::new(2.0, -1.0, 0.3)];
    for k in 1..24 {
        let turn = if k % 3 == 0 {
            std::f64::consts::FRAC_PI_2
        } else {
            0.0
        };
        truth.push(truth[k - 1].compose(&Pose2::new(1.0, 0.0, turn)));
    }
    let bend = |k: usize| 0.03 * ((k as f64) * 1.7).sin();
    let mut edges = Vec::new();
    let mut add = |i: usize, j: usize| {
        let z = truth[i].between(&truth[j]);
        let k = edges.len();
        edges.push(PlanarEdge {
            i: Key::pose(i as u64),
            j: Key::pose(j as u64),
            measured: Pose2::new(z.x() + bend(k), z.y() - bend(k + 5), z.theta()),
            information,
        });
    };
    for i in 0..23 {
        add(i, i + 1);
    }
    for i in 0..12 {
        add(i, i + 12);
    }
    let rot = truth
        .iter()
        .enumerate()
        .map(|(k, p)| Rot2::from_angle(p.theta() + 0.01 * bend(k)))
        .collect();
    (PlanarPoseGraph::new(edges).unwrap(), rot)
}

#[test]
fn the_scalar_position_solve_equals_the_coupled_one() {
    let information = Matrix3::from_diagonal(&Vector3::new(250.0, 250.0, 900.0));
    let (g, rot) = graph(information);
    let anchor = Pose2::new(2.0, -1.0, 0.3);
    assert!(isotropic_weights(&g).is_some());
    let scalar = direct_positions(&g, &rot, &anchor, None).unwrap();
    let coupled = coupled_positions(&g, &rot, &anchor, None).unwrap();
    let mut moved = 0.0f64;
    for k in g.keys() {
        let (a, b) = (
            scalar.get::<Pose2>(*k).unwrap(),
            coupled.get::<Pose2>(*k).unwrap(),
        );
        assert!((a.t - b.t).norm() < 1e-10, "{k:?}: {a:?} against {b:?}");
        assert_eq!(a.r, b.r);
        moved = moved.max((a.t - anchor.t).norm());
    }
    assert_eq!(scalar.get::<Pose2>(g.keys()[0]).unwrap().t, anchor.t);
    assert!(
        moved > 2.0,
        "the poses were solved for, not left at the anchor"
    );
}

/// Both chordal paths on `g`: the same poses to `tol`, and the same elimination order.
/// A start, from the anchor, with its elimination order.
type Start = fn(&PlanarPoseGraph, &Pose2) -> Result<(Values, Vec<Key>), SolverError>;

fn both_paths_agree(g: &PlanarPoseGraph, tol: f64) {
    starts_agree(g, tol, chordal_initialization_ordered, factor_graph_chordal);
}

fn starts_agree(g: &PlanarPoseGraph, tol: f64, start: Start, reference: Start) {
    let anchor = Pose2::new(2.0, -1.0, 0.3);
    let (direct, order) = start(g, &anchor).unwrap();
    let (factors, generic_order) = reference(g, &anchor).unwrap();
    assert_eq!(order, generic_order);
    let mut moved = 0.0f64;
    for k in g.keys() {
        let (a, b) = (
            direct.get::<Pose2>(*k).unwrap(),
            factors.get::<Pose2>(*k).unwrap(),
        );
        assert!((a.t - b.t).norm() < tol, "{k:?}: {a:?} against {b:?}");
        assert!(
            (a.theta() - b.theta()).abs() < tol,
            "{k:?}: {a:?} against {b:?}"
        );
        moved = moved.max((a.t - anchor.t).norm());
    }
    assert_eq!(direct.get::<Pose2>(g.keys()[0]).unwrap(), &anchor);
    assert!(moved > 2.0, "the poses were solved for");
}

#[test]
fn the_direct_lago_start_equals_the_factor_graph_one() {
    let isotropic = Matrix3::from_diagonal(&Vector3::new(250.0, 250.0, 900.0));
    let mut coupled = Matrix3::from_diagonal(&Vector3::new(250.0, 40.0, 900.0));
    coupled[(0, 1)] = 10.0;
    coupled[(1, 0)] = 10.0;
    for information in [isotropic, coupled] {
        starts_agree(
            &graph(information).0,
            1e-10,
            lago_initialization_ordered,
            factor_graph_lago,
        );
    }
}

#[test]
fn the_direct_chordal_start_equals_the_factor_graph_one() {
    let isotropic = Matrix3::from_diagonal(&Vector3::new(250.0, 250.0, 900.0));
    both_paths_agree(&graph(isotropic).0, 1e-10);
    let mut coupled = Matrix3::from_diagonal(&Vector3::new(250.0, 40.0, 900.0));
    coupled[(0, 1)] = 10.0;
    coupled[(1, 0)] = 10.0;
    both_paths_agree(&graph(coupled).0, 1e-10);
}

#[test]
fn a_given_order_is_kept_and_a_wrong_one_refused() {
    let information = Matrix3::from_diagonal(&Vector3::new(250.0, 250.0, 900.0));
    let (g, _) = graph(information);
    let order: Vec<u64> = (1..g.len() as u64).rev().collect();
    let pattern = nodes::NodePattern::new(&g, 2, Some(&order)).unwrap();
    assert!(pattern
        .order()
        .iter()
        .map(|&n| n as u64)
        .eq(order.iter().copied()));
    for wrong in [vec![0, 1], vec![1, 1], (1..g.len() as u64 - 1).collect()] {
        assert!(
            nodes::NodePattern::new(&g, 2, Some(&wrong)).is_err(),
            "{wrong:?}"
        );
    }
}

#[test]
fn anisotropic_translation_information_takes_the_coupled_solve() {
    let mut information = Matrix3::from_diagonal(&Vector3::new(250.0, 40.0, 900.0));
    information[(0, 1)] = 10.0;
    information[(1, 0)] = 10.0;
    let (g, _) = graph(information);
    assert!(isotropic_weights(&g).is_none());
}

/// The largest distance between the positions, and between the headings, of `a` and `b`.
fn gaps(g: &PlanarPoseGraph, a: &Values, b: &Values) -> (f64, f64) {
    g.keys().iter().fold((0.0f64, 0.0f64), |(dt, dr), k| {
        let (p, q) = (a.get::<Pose2>(*k).unwrap(), b.get::<Pose2>(*k).unwrap());
        let turn = (p.theta() - q.theta() + PI).rem_euclid(2.0 * PI) - PI;
        (dt.max((p.t - q.t).norm()), dr.max(turn.abs()))
    })
}

#[test]
fn the_multigrid_systems_on_the_nodes_agree_with_the_factor_graph_start() {
    // what graphs of 600,000 unknowns and more take, forced on a small one
    let anchor = Pose2::new(2.0, -1.0, 0.3);
    let isotropic = Matrix3::from_diagonal(&Vector3::new(250.0, 250.0, 900.0));
    let mut anisotropic = Matrix3::from_diagonal(&Vector3::new(250.0, 40.0, 900.0));
    anisotropic[(0, 1)] = 10.0;
    anisotropic[(1, 0)] = 10.0;
    for information in [isotropic, anisotropic] {
        let (g, rot) = graph(information);
        let pattern = nodes::NodePattern::with_solver(&g, None, true).unwrap();
        assert!(pattern.is_iterative());
        let (reference, _) = factor_graph_chordal(&g, &anchor).unwrap();
        let (values, order) = direct::chordal_on(&g, &anchor, &pattern).unwrap();
        assert!(order.is_empty(), "a locality order is not handed on");
        // conjugate gradients stop at a relative residual of 1e-4
        let (dt, dr) = gaps(&g, &values, &reference);
        assert!(dt < 1e-3 && dr < 1e-4, "{dt} m, {dr} rad");
        let direct_pattern = nodes::NodePattern::with_solver(&g, None, false).unwrap();
        let exact = match isotropic_weights(&g) {
            Some(w) => direct::isotropic(&g, &rot, &anchor, &direct_pattern, &w).unwrap(),
            None => direct::coupled(&g, &rot, &anchor, &direct_pattern).unwrap(),
        };
        let iterated = match isotropic_weights(&g) {
            Some(w) => direct::isotropic(&g, &rot, &anchor, &pattern, &w).unwrap(),
            None => direct::coupled(&g, &rot, &anchor, &pattern).unwrap(),
        };
        let worst = exact
            .iter()
            .zip(&iterated)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(worst < 1e-3, "{worst} m");
        assert!(exact.iter().any(|t| (t - anchor.t).norm() > 2.0));
    }
}
