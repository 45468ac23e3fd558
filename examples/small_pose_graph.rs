//! Build and solve a small pose graph in code: a square loop with noisy odometry and one loop
//! closure, then read the marginal covariance of the last pose.
//!
//! `cargo run --example small_pose_graph`

use flatsam::prelude::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let odometry = NoiseModel::from_sigmas(&[0.05, 0.05, 0.02])?;
    let mut graph = FactorGraph::new();
    // anchor the first pose (the gauge) with a tight prior
    graph.add(PriorFactor::new(
        Key::pose(0),
        Pose2::identity(),
        NoiseModel::from_sigmas(&[1e-3, 1e-3, 1e-4])?,
    )?);
    let step = Pose2::new(2.0, 0.0, std::f64::consts::FRAC_PI_2);
    for i in 0..4 {
        graph.add(BetweenFactor::new(
            Key::pose(i),
            Key::pose(i + 1),
            step,
            odometry.clone(),
        )?);
    }
    // loop closure: pose 4 is back at pose 0
    graph.add(BetweenFactor::new(
        Key::pose(4),
        Key::pose(0),
        Pose2::identity(),
        odometry.clone(),
    )?);

    // a deliberately poor initial guess
    let mut initial = Values::new();
    for (i, (x, y, th)) in [
        (0.0, 0.0, 0.0),
        (2.3, 0.1, 1.4),
        (2.1, 2.4, 3.0),
        (-0.2, 2.2, -1.4),
        (0.3, -0.2, 0.2),
    ]
    .into_iter()
    .enumerate()
    {
        initial.insert(Key::pose(i as u64), Pose2::new(x, y, th))?;
    }

    let mut optimizer =
        LevenbergMarquardt::new(&graph, initial, LevenbergMarquardtParams::default())?;
    let report = optimizer.optimize()?;
    println!(
        "error {:.6} -> {:.3e} in {} iterations ({})",
        report.initial_error, report.final_error, report.iterations, report.stop_reason
    );
    for i in 0..5 {
        let p = optimizer.values().get::<Pose2>(Key::pose(i))?;
        println!("x{i}: ({:7.4}, {:7.4}, {:7.4})", p.x(), p.y(), p.theta());
    }
    let mut marginals = Marginals::new(&graph, optimizer.values(), &Default::default())?;
    println!(
        "covariance of x2:\n{}",
        marginals.marginal_covariance(Key::pose(2))?
    );
    Ok(())
}
