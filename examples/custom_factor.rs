//! A custom factor in a few lines: a compass (absolute heading) measurement on a pose, implemented
//! through `Residual1` and combined with odometry.
//!
//! `cargo run --example custom_factor`

use flatsam::factors::nalgebra::{DMatrix, DVector};
use flatsam::factors::testing::check_factor_jacobians;
use flatsam::factors::wrap_angle;
use flatsam::prelude::*;

/// Heading measured in the world frame: `r = wrap(θ − z)`, `∂r/∂δ = [0, 0, 1]`.
struct Compass(f64);

impl Residual1 for Compass {
    type A = Pose2;
    const DIM: usize = 1;
    fn residual(&self, x: &Pose2, j: Option<&mut DMatrix<f64>>) -> DVector<f64> {
        if let Some(j) = j {
            j[(0, 2)] = 1.0;
        }
        DVector::from_element(1, wrap_angle(x.theta() - self.0))
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut graph = FactorGraph::new();
    let odo = NoiseModel::from_sigmas(&[0.05, 0.05, 0.1])?;
    let step = Pose2::new(1.0, 0.0, 0.1);
    for i in 0..10 {
        graph.add(BetweenFactor::new(
            Key::pose(i),
            Key::pose(i + 1),
            step,
            odo.clone(),
        )?);
    }
    // the compass says the heading drifts less than odometry claims
    for i in 0..=10 {
        graph.add(Factor1::new(
            Key::pose(i),
            NoiseModel::isotropic(1, 0.01)?,
            Compass(0.05 * i as f64),
        )?);
    }
    let mut initial = Values::new();
    let mut x = Pose2::identity();
    for i in 0..=10 {
        initial.insert(Key::pose(i), x)?;
        x = x.compose(&step);
    }
    // check the hand-written Jacobian numerically
    check_factor_jacobians(graph.get(graph.len() - 1).unwrap(), &initial, 1e-6)?;
    let mut params = LevenbergMarquardtParams::default();
    params.common.fixed.insert(Key::pose(0));
    let mut opt = LevenbergMarquardt::new(&graph, initial, params)?;
    let report = opt.optimize()?;
    let last = opt.values().get::<Pose2>(Key::pose(10))?;
    println!(
        "final error {:.6}, last heading {:.4} rad (compass 0.5, odometry 1.0)",
        report.final_error,
        last.theta()
    );
    Ok(())
}
