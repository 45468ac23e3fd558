//! A factor type defined outside the crates — a GPS-like absolute position fix on a pose — solved
//! in a graph with the crates' own factors, and its Jacobian checked with the public testing module.

use flatsam::prelude::*;
use flatsam_factors::nalgebra::{DMatrix, DVector};
use flatsam_factors::testing::check_factor_jacobians;

/// The pose's position measured in the world frame: `r = t − z`.
struct PositionFix {
    z: Point2,
}

impl Residual1 for PositionFix {
    type A = Pose2;
    const DIM: usize = 2;
    fn residual(&self, x: &Pose2, j: Option<&mut DMatrix<f64>>) -> DVector<f64> {
        if let Some(j) = j {
            // t ⊕ δ = t + R δ_v
            let r = x.r.matrix();
            j.view_mut((0, 0), (2, 2)).copy_from(&r);
        }
        DVector::from_column_slice((x.t - self.z).as_slice())
    }
}

#[test]
fn custom_factor_in_a_graph() {
    let mut graph = FactorGraph::new();
    let mut truth = Vec::new();
    let mut x = Pose2::identity();
    for i in 0..20 {
        truth.push(x);
        x = x.compose(&Pose2::new(1.0, 0.0, if i % 5 == 4 { 1.2 } else { 0.05 }));
    }
    let odo = NoiseModel::from_sigmas(&[0.05, 0.05, 0.01]).unwrap();
    for i in 0..19 {
        let z = truth[i].between(&truth[i + 1]);
        graph.add(
            BetweenFactor::new(Key::pose(i as u64), Key::pose(i as u64 + 1), z, odo.clone())
                .unwrap(),
        );
    }
    // position fixes on every 4th pose anchor the trajectory (no prior, no fixed variable)
    let gps = NoiseModel::isotropic(2, 0.1).unwrap();
    for i in (0..20).step_by(4) {
        graph.add(
            Factor1::new(
                Key::pose(i as u64),
                gps.clone(),
                PositionFix { z: truth[i].t },
            )
            .unwrap(),
        );
    }
    // start from a distorted guess
    let mut init = Values::new();
    for (i, p) in truth.iter().enumerate() {
        init.insert(Key::pose(i as u64), p.compose(&Pose2::new(0.3, -0.2, 0.1)))
            .unwrap();
    }
    check_factor_jacobians(graph.get(graph.len() - 1).unwrap(), &init, 1e-6).unwrap();
    let mut opt =
        LevenbergMarquardt::new(&graph, init, LevenbergMarquardtParams::default()).unwrap();
    let report = opt.optimize().unwrap();
    assert!(report.stop_reason.converged());
    assert!(
        report.final_error < 1e-12,
        "consistent data fit exactly: {}",
        report.final_error
    );
    for (i, p) in truth.iter().enumerate() {
        let got = opt.values().get::<Pose2>(Key::pose(i as u64)).unwrap();
        assert!(got.local(p).amax() < 1e-6, "pose {i}: {got:?} vs {p:?}");
    }
}
