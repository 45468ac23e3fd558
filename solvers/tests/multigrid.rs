//! The iterative linear solver (multigrid-preconditioned conjugate gradients) against sparse
//! Cholesky, inside the optimizers: the same solves, to the conjugate gradients' tolerance.

use flatsam_factors::nalgebra::Vector2;
use flatsam_factors::pose_point::RelativePoint;
use flatsam_factors::testing::Rng;
use flatsam_factors::{
    BetweenFactor, Factor2, FactorGraph, Key, NoiseModel, Point2, Pose2, PriorFactor, Values,
};
use flatsam_solvers::{
    Dogleg, DoglegParams, GaussNewton, GaussNewtonParams, LevenbergMarquardt,
    LevenbergMarquardtParams, LinearSolver, MultigridParams, NonlinearParams, Optimizer,
    SolveReport,
};
use std::collections::HashMap;

/// A walk of `n` poses on a street grid 1 m apart turning at random, odometry and a closure to
/// the last visit of each intersection (σ 2 cm, 2 cm, 0.5°), vertices at the odometry chain;
/// with `landmarks`, a point beside every intersection seen from the poses there.
fn city(n: usize, landmarks: bool, seed: u64) -> (FactorGraph, Values) {
    let (mut g, v) = free_city(n, landmarks, seed);
    g.add(
        PriorFactor::new(
            Key::pose(0),
            Pose2::identity(),
            NoiseModel::isotropic(3, 1e-3).unwrap(),
        )
        .unwrap(),
    );
    (g, v)
}

/// [`city`] without its prior: free to move as a whole.
fn free_city(n: usize, landmarks: bool, seed: u64) -> (FactorGraph, Values) {
    let mut rng = Rng::new(seed);
    let side = ((n as f64 / 8.0).sqrt().ceil() as i64).max(4);
    let sig = [0.02, 0.02, 0.5f64.to_radians()];
    let noise = NoiseModel::from_sigmas(&sig).unwrap();
    let mut noisy = |d: &Pose2| {
        Pose2::new(
            d.x() + sig[0] * rng.normal(),
            d.y() + sig[1] * rng.normal(),
            d.theta() + sig[2] * rng.normal(),
        )
    };
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    let (mut x, mut y, mut dir) = (side / 2, side / 2, 0i64);
    let mut truth: Vec<Pose2> = Vec::new();
    let mut last: HashMap<(i64, i64), usize> = HashMap::new();
    let mut chain = Pose2::identity();
    let mut turns = Rng::new(seed + 1);
    let mut looks = Rng::new(seed + 2);
    for i in 0..n {
        let p = Pose2::new(x as f64, y as f64, dir as f64 * std::f64::consts::FRAC_PI_2);
        if i > 0 {
            let z = noisy(&truth[i - 1].between(&p));
            chain = chain.compose(&z);
            g.add(
                BetweenFactor::new(
                    Key::pose(i as u64 - 1),
                    Key::pose(i as u64),
                    z,
                    noise.clone(),
                )
                .unwrap(),
            );
        }
        if let Some(&j) = last.get(&(x, y)) {
            if j + 1 < i {
                let z = noisy(&truth[j].between(&p));
                g.add(
                    BetweenFactor::new(Key::pose(j as u64), Key::pose(i as u64), z, noise.clone())
                        .unwrap(),
                );
            }
        }
        if landmarks {
            let id = (x * side + y) as u64;
            let l = Point2::new(x as f64 + 0.3, y as f64 + 0.2);
            let m = p.inverse().transform_from(&l);
            let seen = Vector2::new(m.x + 0.01 * looks.normal(), m.y + 0.01 * looks.normal());
            let pn = NoiseModel::isotropic(2, 0.01).unwrap();
            g.add(
                Factor2::new(
                    Key::pose(i as u64),
                    Key::landmark(id),
                    pn,
                    RelativePoint { measured: seen },
                )
                .unwrap(),
            );
            if !v.contains(Key::landmark(id)) {
                v.set(Key::landmark(id), chain.transform_from(&seen));
            }
        }
        last.insert((x, y), i);
        v.set(Key::pose(i as u64), chain);
        truth.push(p);
        dir = (dir + [0, 1, 3][turns.below(3)]) % 4;
        let (dx, dy) = [(1, 0), (0, 1), (-1, 0), (0, -1)][dir as usize];
        if !(0..side).contains(&(x + dx)) || !(0..side).contains(&(y + dy)) {
            dir = (dir + 2) % 4;
        }
        let (dx, dy) = [(1, 0), (0, 1), (-1, 0), (0, -1)][dir as usize];
        (x, y) = (x + dx, y + dy);
    }
    (g, v)
}

fn multigrid() -> LinearSolver {
    LinearSolver::Multigrid(MultigridParams::default())
}

fn common(solver: LinearSolver) -> NonlinearParams {
    let mut p = NonlinearParams::default();
    p.linear_solver = solver;
    p
}

fn lm(g: &FactorGraph, v: &Values, solver: LinearSolver) -> (SolveReport, Values) {
    let mut p = LevenbergMarquardtParams::default();
    p.common = common(solver);
    let mut opt = LevenbergMarquardt::new(g, v.clone(), p).unwrap();
    let r = opt.optimize().unwrap();
    (r, opt.into_values())
}

fn largest_difference(g: &FactorGraph, a: &Values, b: &Values) -> f64 {
    let _ = g;
    a.iter_typed::<Pose2>()
        .map(|(k, p)| {
            let q = b.get::<Pose2>(k).unwrap();
            (p.t - q.t).norm().max((p.theta() - q.theta()).abs())
        })
        .fold(0.0, f64::max)
}

#[test]
fn levenberg_marquardt_reaches_the_direct_solution() {
    let (g, v) = city(3000, false, 7);
    let (direct, vd) = lm(&g, &v, LinearSolver::Cholesky);
    let (iterative, vi) = lm(&g, &v, multigrid());
    assert!(direct.iterative.is_none());
    let it = iterative.iterative.clone().expect("solved iteratively");
    assert_eq!(it.unconverged, 0, "{it:?}");
    assert!(
        it.levels.len() >= 2,
        "a hierarchy, not one direct solve: {it:?}"
    );
    eprintln!("{it:?}");
    assert!(it.max_iterations <= 40, "{it:?}");
    let rel = (iterative.final_error - direct.final_error).abs() / direct.final_error;
    assert!(
        rel < 1e-8,
        "{} against {}",
        iterative.final_error,
        direct.final_error
    );
    assert!(iterative.final_error < 0.5 * iterative.initial_error);
    assert!(largest_difference(&g, &vi, &vd) < 1e-5);
}

#[test]
fn inexact_steps_reach_the_exact_steps_error_in_fewer_iterations() {
    let (g, v) = city(3000, false, 13);
    let mut exact = MultigridParams::default();
    exact.forcing = exact.tolerance; // every system solved to the tolerance
    let (e, ve) = lm(&g, &v, LinearSolver::Multigrid(exact));
    let (f, vf) = lm(&g, &v, multigrid());
    let (ie, iff) = (e.iterative.unwrap(), f.iterative.unwrap());
    assert_eq!(iff.unconverged, 0, "{iff:?}");
    assert!(
        iff.iterations < ie.iterations,
        "forcing: {iff:?}, exact: {ie:?}"
    );
    let rel = (f.final_error - e.final_error).abs() / e.final_error;
    assert!(rel < 1e-8, "{} against {}", f.final_error, e.final_error);
    assert!(largest_difference(&g, &vf, &ve) < 1e-5);
}

#[test]
fn gauss_newton_and_dogleg_reach_it_too() {
    let (g, v) = city(2000, false, 11);
    let (direct, _) = lm(&g, &v, LinearSolver::Cholesky);
    let mut gp = GaussNewtonParams::default();
    gp.common = common(multigrid());
    let gn = GaussNewton::new(&g, v.clone(), gp)
        .unwrap()
        .optimize()
        .unwrap();
    let mut dp = DoglegParams::default();
    dp.common = common(multigrid());
    let dl = Dogleg::new(&g, v.clone(), dp).unwrap().optimize().unwrap();
    for (name, r) in [("gn", gn), ("dogleg", dl)] {
        let rel = (r.final_error - direct.final_error).abs() / direct.final_error;
        assert!(
            rel < 1e-6,
            "{name}: {} against {}",
            r.final_error,
            direct.final_error
        );
        assert!(!r.rank_deficient, "{name}");
    }
}

#[test]
fn landmarks_take_the_rigid_motions_of_points() {
    let (g, v) = city(1500, true, 5);
    let (direct, _) = lm(&g, &v, LinearSolver::Cholesky);
    let (iterative, _) = lm(&g, &v, multigrid());
    let it = iterative.iterative.clone().unwrap();
    assert_eq!(it.unconverged, 0, "{it:?}");
    let rel = (iterative.final_error - direct.final_error).abs() / direct.final_error;
    assert!(
        rel < 1e-8,
        "{} against {}",
        iterative.final_error,
        direct.final_error
    );
}

#[test]
fn iterative_solves_are_deterministic_across_thread_counts() {
    let (g, v) = city(12_000, false, 3); // large enough for every parallel path
    let run = |threads: usize| {
        let mut p = LevenbergMarquardtParams::default();
        p.common = common(multigrid());
        p.common.threads = threads;
        let mut opt = LevenbergMarquardt::new(&g, v.clone(), p).unwrap();
        let r = opt.optimize().unwrap();
        (r.final_error, r.iterative, opt.into_values())
    };
    let (e1, r1, v1) = run(1);
    let (e2, r2, v2) = run(2);
    assert_eq!(e1.to_bits(), e2.to_bits());
    assert_eq!(r1, r2);
    assert_eq!(largest_difference(&g, &v1, &v2), 0.0);
}

#[test]
fn auto_chooses_by_size() {
    let at = flatsam_solvers::backend::AUTO_MULTIGRID_DIM;
    assert!(!LinearSolver::Auto.is_iterative(at - 1));
    assert!(LinearSolver::Auto.is_iterative(at));
    assert!(!LinearSolver::Cholesky.is_iterative(10_000_000));
    let (g, v) = city(500, false, 1);
    let (r, _) = lm(&g, &v, LinearSolver::Auto);
    assert!(r.iterative.is_none(), "a small graph is factorised");
}
