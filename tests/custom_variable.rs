//! A variable type defined outside the crates — a scalar range bias — estimated jointly with poses
//! and points through a custom factor.

use flatsam::prelude::*;
use flatsam_factors::nalgebra::{DMatrix, DVector};
use flatsam_factors::testing::{check_factor_jacobians, check_variable_laws};

/// An additive range bias (metres).
#[derive(Clone, Debug, PartialEq)]
struct Bias(f64);

impl Variable for Bias {
    const DIM: usize = 1;
    const NAME: &'static str = "Bias";
    fn retract(&self, d: &[f64]) -> Self {
        Bias(self.0 + d[0])
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        DVector::from_element(1, o.0 - self.0)
    }
}

/// A biased range from a known pose to a known beacon position: `r = ‖p − t‖ + b − z`.
struct BiasedRange {
    beacon: Point2,
    z: f64,
}

impl Residual2 for BiasedRange {
    type A = Pose2;
    type B = Bias;
    const DIM: usize = 1;
    fn residual(
        &self,
        x: &Pose2,
        b: &Bias,
        jx: Option<&mut DMatrix<f64>>,
        jb: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        let d = self.beacon - x.t;
        let r = d.norm();
        if let Some(j) = jx {
            let q = x.r.unrotate(&d);
            j.copy_from_slice(&[-q.x / r, -q.y / r, 0.0]);
        }
        if let Some(j) = jb {
            j[(0, 0)] = 1.0;
        }
        DVector::from_element(1, r + b.0 - self.z)
    }
}

#[test]
fn custom_variable_is_estimated() {
    check_variable_laws(&Bias(0.3), &[0.1], 1e-12).unwrap();
    let beacons = [
        Point2::new(5.0, 0.0),
        Point2::new(0.0, 5.0),
        Point2::new(-4.0, -3.0),
        Point2::new(3.0, 3.0),
    ];
    let truth = Pose2::new(0.5, -0.5, 0.2);
    let bias = 0.25;
    let mut graph = FactorGraph::new();
    for b in beacons {
        let z = (b - truth.t).norm() + bias;
        graph.add(
            Factor2::new(
                Key::pose(0),
                Key::symbol('b', 0),
                NoiseModel::isotropic(1, 0.01).unwrap(),
                BiasedRange { beacon: b, z },
            )
            .unwrap(),
        );
    }
    // heading is unobservable from ranges: pin it with a loose prior
    graph.add(
        PriorFactor::new(
            Key::pose(0),
            Pose2::new(0.0, 0.0, 0.2),
            NoiseModel::from_sigmas(&[100.0, 100.0, 0.01]).unwrap(),
        )
        .unwrap(),
    );
    let mut init = Values::new();
    init.insert(Key::pose(0), Pose2::new(0.0, 0.0, 0.0))
        .unwrap();
    init.insert(Key::symbol('b', 0), Bias(0.0)).unwrap();
    check_factor_jacobians(graph.get(0).unwrap(), &init, 1e-6).unwrap();
    let mut opt = GaussNewton::new(&graph, init, GaussNewtonParams::default()).unwrap();
    opt.optimize().unwrap();
    let b = opt.values().get::<Bias>(Key::symbol('b', 0)).unwrap();
    let x = opt.values().get::<Pose2>(Key::pose(0)).unwrap();
    assert!((b.0 - bias).abs() < 1e-5, "bias {}", b.0);
    assert!((x.t - truth.t).norm() < 1e-4, "position {:?}", x.t);
    // the marginal covariance of the bias is available without inverting everything
    let mut m = Marginals::new(&graph, opt.values(), &Default::default()).unwrap();
    let c = m.marginal_covariance(Key::symbol('b', 0)).unwrap();
    assert!(c[(0, 0)] > 0.0 && c[(0, 0)] < 1e-3);
}
