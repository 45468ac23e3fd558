//! Robust kernels on a graph built outside the crates: an outlier loop closure is downweighted so
//! the trajectory stays where the consistent measurements put it.

use flatsam::prelude::*;

#[test]
fn robust_loop_closure_rejects_an_outlier() {
    let n = 30u64;
    let odo = NoiseModel::from_sigmas(&[0.1, 0.1, 0.02]).unwrap();
    let step = Pose2::new(1.0, 0.0, 2.0 * std::f64::consts::PI / n as f64);
    let mut init = Values::new();
    let mut x = Pose2::identity();
    for i in 0..n {
        init.insert(Key::pose(i), x).unwrap();
        x = x.compose(&step);
    }
    let solve = |kernel: Option<RobustKernel>| {
        let mut g = FactorGraph::new();
        for i in 0..n {
            g.add(
                BetweenFactor::new(Key::pose(i), Key::pose((i + 1) % n), step, odo.clone())
                    .unwrap(),
            );
        }
        // a wrong loop closure claiming poses 0 and 15 coincide
        let noise = match kernel {
            Some(k) => odo.clone().robust(k),
            None => odo.clone(),
        };
        g.add(BetweenFactor::new(Key::pose(0), Key::pose(15), Pose2::identity(), noise).unwrap());
        let mut p = LevenbergMarquardtParams::default();
        p.common.fixed.insert(Key::pose(0));
        let mut opt = LevenbergMarquardt::new(&g, init.clone(), p).unwrap();
        opt.optimize().unwrap();
        *opt.values().get::<Pose2>(Key::pose(15)).unwrap()
    };
    let truth = *init.get::<Pose2>(Key::pose(15)).unwrap();
    let plain = solve(None);
    let dcs = solve(Some(RobustKernel::Dcs(1.0)));
    let cauchy = solve(Some(RobustKernel::Cauchy(1.0)));
    assert!(
        (plain.t - truth.t).norm() > 1.0,
        "the outlier drags a plain solve: {plain:?}"
    );
    assert!(
        (dcs.t - truth.t).norm() < 0.05,
        "DCS keeps the ring: {dcs:?} vs {truth:?}"
    );
    assert!(
        (cauchy.t - truth.t).norm() < 0.5,
        "Cauchy mostly keeps the ring: {cauchy:?}"
    );
}
