//! The fixed-lag window: exactness on linear-Gaussian problems, agreement with the batch solve,
//! consistency (first-estimate Jacobians), late loop closures through the global graph.

mod common;
use common::{gn, v2, Draws, Linear, V2};
use flatsam_factors::pose_point::pose_point;
use flatsam_factors::{
    BetweenFactor, Factor, FactorGraph, Key, NoiseModel, Point2, Pose2, PriorFactor, Values,
};
use flatsam_solvers::{
    GaussNewton, GaussNewtonParams, LevenbergMarquardt, LevenbergMarquardtParams, Marginals,
    Optimizer, Placement, Window, WindowError, WindowParams,
};
use flatsam_solvers::{Lag, NonlinearParams};
use std::collections::BTreeSet;

#[test]
fn linear_gaussian_marginalisation_is_exact() {
    let mut rng = Draws::new(7);
    let n = 30;
    let lag = 4;
    let mut w = Window::new(gn(lag)).unwrap();
    let mut graph = FactorGraph::new();
    let mut rng2 = Draws::new(7);
    let mut factors = Vec::new();
    // a unary factor on x0, links to the previous one and to 2 and 3 back (within the lag)
    for i in 0..n as u64 {
        let mut fs = vec![if i == 0 {
            vec![Key::pose(0)]
        } else {
            vec![Key::pose(i - 1), Key::pose(i)]
        }];
        if i >= 3 && i % 2 == 1 {
            fs.push(vec![Key::pose(i - 3), Key::pose(i)]);
        }
        if i >= 2 && i % 3 == 0 {
            fs.push(vec![Key::pose(i), Key::pose(i - 2)]);
        }
        factors.push(fs);
    }
    for (i, fs) in factors.iter().enumerate() {
        w.add_variable(Key::pose(i as u64), v2(rng.next(), rng.next()), None)
            .unwrap();
        let _ = (rng2.next(), rng2.next());
        for keys in fs {
            assert_eq!(
                w.add_factor(Linear::random(keys.clone(), &mut rng))
                    .unwrap(),
                Placement::Window
            );
            graph.add(Linear::random(keys.clone(), &mut rng2));
        }
        w.update().unwrap();
    }
    let mut init = Values::new();
    for i in 0..n as u64 {
        init.insert(Key::pose(i), v2(0.0, 0.0)).unwrap();
    }
    let mut p = GaussNewtonParams::default();
    p.common.max_iterations = 3;
    let mut batch = GaussNewton::new(&graph, init, p).unwrap();
    batch.optimize().unwrap();
    let mut marg = Marginals::new(&graph, batch.values(), &BTreeSet::new()).unwrap();
    let active: Vec<Key> = w.active_states().collect();
    assert_eq!(active.len(), lag);
    assert!(w.stats().marginalized == n - lag);
    for k in active {
        let a = w.values().get::<V2>(k).unwrap().0;
        let b = batch.values().get::<V2>(k).unwrap().0;
        assert!((a - b).norm() < 1e-9, "{k}: window {a:?} batch {b:?}");
        let ca = w.marginal_covariance(k).unwrap();
        let cb = marg.marginal_covariance(k).unwrap();
        assert!((&ca - &cb).norm() < 1e-9 * cb.norm(), "{k}: {ca} vs {cb}");
    }
}

/// A noisy planar trajectory: poses, odometry and the loop closures `(i, j, z)` with `|i−j| ≥ 2`.
struct Trajectory {
    truth: Vec<Pose2>,
    odometry: Vec<Pose2>,
    loops: Vec<(usize, usize, Pose2)>,
}

fn trajectory(n: usize, seed: u64, closures: &[(usize, usize)], noise: f64) -> Trajectory {
    let mut rng = Draws::new(seed);
    let mut truth = vec![Pose2::identity()];
    for i in 1..n {
        let turn = if (i / 10) % 2 == 0 { 0.15 } else { -0.1 };
        truth.push(truth[i - 1].compose(&Pose2::new(1.0, 0.0, turn)));
    }
    let mut noisy = |p: Pose2| {
        p.compose(&Pose2::new(
            noise * rng.next(),
            noise * rng.next(),
            noise * 0.2 * rng.next(),
        ))
    };
    let odometry = (1..n)
        .map(|i| noisy(truth[i - 1].between(&truth[i])))
        .collect();
    let loops = closures
        .iter()
        .map(|&(i, j)| (i, j, noisy(truth[i].between(&truth[j]))))
        .collect();
    Trajectory {
        truth,
        odometry,
        loops,
    }
}

fn noise() -> NoiseModel {
    NoiseModel::from_sigmas(&[0.1, 0.1, 0.02]).unwrap()
}

/// Stream `t` through `w`; returns the batch graph and the odometry initial values.
fn stream(w: &mut Window, t: &Trajectory, prior: bool) -> (FactorGraph, Values) {
    let mut graph = FactorGraph::new();
    let mut init = Values::new();
    let tight = NoiseModel::from_sigmas(&[1e-3, 1e-3, 1e-3]).unwrap();
    for i in 0..t.truth.len() {
        let k = Key::pose(i as u64);
        let guess = if i == 0 {
            Pose2::identity()
        } else {
            w.value::<Pose2>(Key::pose(i as u64 - 1))
                .unwrap()
                .compose(&t.odometry[i - 1])
        };
        let odo_init = if i == 0 {
            Pose2::identity()
        } else {
            init.get::<Pose2>(Key::pose(i as u64 - 1))
                .unwrap()
                .compose(&t.odometry[i - 1])
        };
        init.insert(k, odo_init).unwrap();
        w.add_pose(k, guess, None).unwrap();
        if i == 0 && prior {
            let f = PriorFactor::new(k, Pose2::identity(), tight.clone()).unwrap();
            graph.add(f.clone());
            w.add_factor(f).unwrap();
        }
        if i > 0 {
            let f =
                BetweenFactor::new(Key::pose(i as u64 - 1), k, t.odometry[i - 1], noise()).unwrap();
            graph.add(f.clone());
            w.add_factor(f).unwrap();
        }
        for &(a, b, z) in t.loops.iter().filter(|l| l.0.max(l.1) == i) {
            let f =
                BetweenFactor::new(Key::pose(a as u64), Key::pose(b as u64), z, noise()).unwrap();
            graph.add(f.clone());
            w.add_factor(f).unwrap();
        }
        w.update().unwrap();
    }
    (graph, init)
}

fn batch(graph: &FactorGraph, init: Values) -> Values {
    let mut p = LevenbergMarquardtParams::default();
    p.common.relative_tolerance = 1e-12;
    p.common.absolute_tolerance = 1e-12;
    let mut lm = LevenbergMarquardt::new(graph, init, p).unwrap();
    lm.optimize().unwrap();
    lm.into_values()
}

#[test]
fn window_longer_than_the_trajectory_is_the_batch_solve() {
    let t = trajectory(60, 3, &[(0, 40), (5, 50), (12, 59), (30, 58)], 0.05);
    // the window stops on the batch solve's tolerances
    let mut params = WindowParams::with_lag(Lag::Poses(60));
    params.common.relative_tolerance = 1e-12;
    params.common.absolute_tolerance = 1e-12;
    let mut w = Window::new(params).unwrap();
    let (graph, init) = stream(&mut w, &t, true);
    assert_eq!(w.stats().marginalized, 0);
    for _ in 0..10 {
        w.update().unwrap();
    }
    let b = batch(&graph, init);
    let e = w.estimate();
    for (k, p) in b.iter_typed::<Pose2>() {
        let q = e.get::<Pose2>(k).unwrap();
        assert!(p.local(q).norm() < 1e-6, "{k}: {p:?} vs {q:?}");
    }
    let (eb, ew) = (graph.error(&b).unwrap(), graph.error(&e).unwrap());
    assert!((ew - eb).abs() <= 1e-9 * eb.max(1.0), "{ew} vs {eb}");
}

#[test]
fn odometry_chain_covariance_matches_batch() {
    let t = trajectory(40, 11, &[], 0.05);
    let mut w = Window::new(gn(5)).unwrap();
    let (graph, init) = stream(&mut w, &t, true);
    assert_eq!(w.stats().marginalized, 35);
    let b = batch(&graph, init);
    let newest = Key::pose(39);
    let mut m = Marginals::new(&graph, &b, &BTreeSet::new()).unwrap();
    let cb = m.marginal_covariance(newest).unwrap();
    let cw = w.marginal_covariance(newest).unwrap();
    assert!(
        (&cw - &cb).norm() <= 1e-9 * cb.norm(),
        "window {cw} batch {cb}"
    );
    // the prior sits on the oldest active pose only
    assert_eq!(w.prior_stats().variables, 1);
}

#[test]
fn gauge_free_prior_gains_no_information_along_the_gauge() {
    // no prior, nothing fixed, noisy start and loops inside the window: the estimates move between
    // marginalisations, yet the prior keeps exactly the 3-dimensional null space of the gauge
    let t = trajectory(
        50,
        5,
        &[(3, 9), (10, 17), (20, 26), (30, 36), (38, 45)],
        0.1,
    );
    let mut p = WindowParams::with_lag(Lag::Poses(8));
    p.common.max_iterations = 5;
    let mut w = Window::new(p).unwrap();
    stream(&mut w, &t, false);
    let prior = w.prior().expect("a prior");
    assert!(w.prior_stats().variables >= 2);
    let ev = prior.information().symmetric_eigenvalues();
    let max = ev.iter().cloned().fold(0.0, f64::max);
    let null = ev.iter().filter(|&&l| l.abs() < 1e-9 * max).count();
    assert_eq!(null, 3, "eigenvalues {ev}");
}

#[test]
fn late_loop_closure_goes_to_the_global_graph_and_lowers_the_error() {
    let n = 80;
    // a circle: the last pose comes back next to the first one, which has long left the window
    let mut t = trajectory(n, 9, &[], 0.08);
    t.truth = (0..n)
        .map(|i| {
            Pose2::exp(&(std::f64::consts::TAU * i as f64 / n as f64 * nalgebra_v3(12.0, 0.0, 1.0)))
        })
        .collect();
    let mut rng = Draws::new(21);
    t.odometry = (1..n)
        .map(|i| {
            t.truth[i - 1].between(&t.truth[i]).compose(&Pose2::new(
                0.05 * rng.next(),
                0.05 * rng.next(),
                0.01 * rng.next(),
            ))
        })
        .collect();
    let closure = t.truth[n - 1].between(&t.truth[0]);
    let last = Key::pose(n as u64 - 1);
    for anchored in [true, false] {
        let mut p = WindowParams::with_lag(Lag::Poses(10));
        p.anchor_late_factors = anchored;
        let mut w = Window::new(p).unwrap();
        let (mut graph, init) = stream(&mut w, &t, true);
        let f = BetweenFactor::new(last, Key::pose(0), closure, noise()).unwrap();
        graph.add(f.clone());
        assert_eq!(w.add_factor(f).unwrap(), Placement::Global { anchored });
        assert_eq!(w.pending_late_factors(), 1);
        assert_eq!(w.global_factors(), graph.len());
        let before = graph.error(&w.estimate()).unwrap();
        let c = w.solve_global().unwrap();
        assert_eq!(c.late_factors, 1);
        assert_eq!(w.pending_late_factors(), 0);
        assert!(c.error < 0.1 * before, "global {} vs {before}", c.error);
        w.update().unwrap();
        let after = graph.error(&w.estimate()).unwrap();
        let optimum = graph.error(&batch(&graph, init)).unwrap();
        if anchored {
            // the window takes the closure too: the whole trajectory is near the batch optimum
            assert!(
                after < (1.0 + 1e-6) * optimum,
                "{before} -> {after}, optimum {optimum}"
            );
        } else {
            assert!(
                after < 0.5 * before,
                "{before} -> {after}, optimum {optimum}"
            );
        }
    }
}

fn nalgebra_v3(x: f64, y: f64, z: f64) -> flatsam_factors::nalgebra::Vector3<f64> {
    flatsam_factors::nalgebra::Vector3::new(x, y, z)
}

#[test]
fn landmarks_stay_while_observed() {
    let mut w = Window::new(WindowParams::with_lag(Lag::Poses(3))).unwrap();
    let tight = NoiseModel::from_sigmas(&[1e-3, 1e-3, 1e-3]).unwrap();
    let pn = NoiseModel::from_sigmas(&[0.05, 0.05]).unwrap();
    let l = Key::landmark(0);
    for i in 0..8u64 {
        let k = Key::pose(i);
        w.add_pose(k, Pose2::new(i as f64, 0.0, 0.0), None).unwrap();
        if i == 0 {
            w.add_factor(PriorFactor::new(k, Pose2::identity(), tight.clone()).unwrap())
                .unwrap();
            w.add_landmark(l, Point2::new(2.0, 1.0)).unwrap();
        } else {
            w.add_factor(
                BetweenFactor::new(Key::pose(i - 1), k, Pose2::new(1.0, 0.0, 0.0), noise())
                    .unwrap(),
            )
            .unwrap();
        }
        if i <= 4 {
            let z = Point2::new(2.0 - i as f64, 1.0);
            w.add_factor(pose_point(k, l, z, pn.clone()).unwrap())
                .unwrap();
        }
        w.update().unwrap();
        // observed by pose 4 at the latest, so active until pose 4 leaves (after pose 7 arrives)
        assert_eq!(w.is_active(l), i < 7, "after pose {i}");
    }
    let p = w.value::<Point2>(l).unwrap();
    assert!((p - Point2::new(2.0, 1.0)).norm() < 1e-6);
}

#[test]
fn seconds_lag_and_input_errors() {
    let mut p = WindowParams::with_lag(Lag::Seconds(1.0));
    p.common = NonlinearParams::default();
    let mut w = Window::new(p).unwrap();
    assert!(matches!(
        w.add_pose(Key::pose(0), Pose2::identity(), None),
        Err(WindowError::MissingTimestamp(_))
    ));
    for i in 0..6u64 {
        w.add_pose(
            Key::pose(i),
            Pose2::new(i as f64, 0.0, 0.0),
            Some(0.5 * i as f64),
        )
        .unwrap();
        if i > 0 {
            w.add_factor(
                BetweenFactor::new(
                    Key::pose(i - 1),
                    Key::pose(i),
                    Pose2::new(1.0, 0.0, 0.0),
                    noise(),
                )
                .unwrap(),
            )
            .unwrap();
        }
        w.update().unwrap();
    }
    // times 1.5, 2.0, 2.5 are within a second of 2.5
    assert_eq!(w.active_states().count(), 3);
    assert!(matches!(
        w.add_pose(Key::pose(9), Pose2::identity(), Some(1.0)),
        Err(WindowError::BadTimestamp { .. })
    ));
    assert!(matches!(
        w.add_pose(Key::pose(1), Pose2::identity(), Some(9.0)),
        Err(WindowError::DuplicateVariable(_))
    ));
    let f = BetweenFactor::new(Key::pose(5), Key::pose(77), Pose2::identity(), noise()).unwrap();
    assert!(matches!(
        w.add_factor(f),
        Err(WindowError::UnknownVariable(_))
    ));
    assert!(matches!(
        w.marginal_covariance(Key::pose(0)),
        Err(WindowError::NotActive(_))
    ));
    assert!(Window::new(WindowParams::with_lag(Lag::Poses(0))).is_err());
}

#[test]
fn sliding_window_reuses_its_analysis_and_the_model_rule_costs_no_accuracy() {
    // loop closures inside the window; the window slides by one pose per update
    let closures: Vec<(usize, usize)> = (30..150).step_by(7).map(|j| (j - 12, j)).collect();
    let t = trajectory(150, 17, &closures, 0.05);
    let run = |model: bool| {
        let mut p = WindowParams::with_lag(Lag::Poses(25));
        p.common.model_convergence = model;
        let mut w = Window::new(p).unwrap();
        let (graph, init) = stream(&mut w, &t, true);
        (
            graph.error(&w.estimate()).unwrap(),
            w.stats().clone(),
            graph,
            init,
        )
    };
    let (with_rule, stats, graph, init) = run(true);
    let (without, plain, _, _) = run(false);
    // a chain that slides without changing shape: the analysis carries over between updates
    assert!(stats.reused_analyses > 0, "{stats:?}");
    assert!(
        stats.iterations < plain.iterations,
        "{stats:?} vs {plain:?}"
    );
    // the estimates differ a little (the prior's first estimates follow the path taken), but
    // the rule's is no worse
    let optimum = graph.error(&batch(&graph, init)).unwrap();
    assert!(
        with_rule <= 1.01 * without && optimum <= with_rule,
        "{with_rule} vs {without} (optimum {optimum})"
    );
}

#[test]
fn global_solves_on_another_thread_reach_the_map_and_keep_rotations_unit() {
    // a trajectory that keeps closing loops to poses long gone from a 15-pose window
    let n = 400;
    let closures: Vec<(usize, usize)> = (40..n).step_by(3).map(|j| (j % 29, j)).collect();
    let t = trajectory(n, 5, &closures, 0.01);
    let mut w = Window::new(WindowParams::with_lag(Lag::Poses(15))).unwrap();
    let mut graph = FactorGraph::new();
    let mut init = Values::new();
    let tight = NoiseModel::from_sigmas(&[1e-3, 1e-3, 1e-3]).unwrap();
    type Job = std::thread::JoinHandle<
        Result<flatsam_solvers::GlobalSolution, flatsam_solvers::SolverError>,
    >;
    let mut running: Option<(usize, Job)> = None;
    let mut applied = 0;
    for i in 0..n {
        let k = Key::pose(i as u64);
        let guess = match i {
            0 => Pose2::identity(),
            _ => w
                .value::<Pose2>(Key::pose(i as u64 - 1))
                .unwrap()
                .compose(&t.odometry[i - 1]),
        };
        let odo = match i {
            0 => Pose2::identity(),
            _ => init
                .get::<Pose2>(Key::pose(i as u64 - 1))
                .unwrap()
                .compose(&t.odometry[i - 1]),
        };
        init.insert(k, odo).unwrap();
        w.add_pose(k, guess, None).unwrap();
        fn add<F: Factor + Clone + 'static>(f: F, g: &mut FactorGraph, w: &mut Window) {
            g.add(f.clone());
            w.add_factor(f).unwrap();
        }
        if i == 0 {
            let f = PriorFactor::new(k, Pose2::identity(), tight.clone()).unwrap();
            add(f, &mut graph, &mut w);
        } else {
            let f = BetweenFactor::new(Key::pose(i as u64 - 1), k, t.odometry[i - 1], noise());
            add(f.unwrap(), &mut graph, &mut w);
        }
        for &(a, b, z) in t.loops.iter().filter(|l| l.1 == i) {
            let f = BetweenFactor::new(Key::pose(a as u64), Key::pose(b as u64), z, noise());
            add(f.unwrap(), &mut graph, &mut w);
        }
        w.update().unwrap();
        // a solve taken 4 updates ago is applied now: the window has moved on meanwhile
        if running.as_ref().is_some_and(|(at, _)| i >= at + 4) {
            let solution = running.take().unwrap().1.join().unwrap().unwrap();
            w.apply_global(solution).unwrap();
            applied += 1;
        }
        if running.is_none() && w.pending_late_factors() > 0 {
            let job = w.global_job();
            running = Some((i, std::thread::spawn(move || job.solve())));
        }
    }
    if let Some((_, h)) = running {
        w.apply_global(h.join().unwrap().unwrap()).unwrap();
    }
    w.solve_global().unwrap();
    w.update().unwrap();
    assert!(applied > 50, "{applied} solutions applied");
    let estimate = w.estimate();
    let optimum = graph.error(&batch(&graph, init)).unwrap();
    let e = graph.error(&estimate).unwrap();
    assert!(e <= 1.01 * optimum, "{e} vs optimum {optimum}");
    assert!(
        optimum < 3.0 * graph.len() as f64,
        "the batch is not at the optimum: {optimum}"
    );
    // every correction moved the window again: rounding must not have piled up
    for (k, p) in estimate.iter_typed::<Pose2>() {
        let (c, s) = (p.r.cos(), p.r.sin());
        assert!(
            (c * c + s * s - 1.0).abs() < 1e-12,
            "{k}: |R|² = {}",
            c * c + s * s
        );
    }
}

#[test]
fn the_global_snapshot_gives_the_joint_marginal_of_old_and_active_poses() {
    // a ring of 12 poses closed by a loop, in a window of 3: the first poses have left the
    // window, the last are active; the snapshot's joint covariance of one of each must be the
    // batch graph's at the same values, the loop's information included
    fn add<F: Factor + Clone + 'static>(f: F, g: &mut FactorGraph, w: &mut Window) {
        g.add(f.clone());
        w.add_factor(f).unwrap();
    }
    let mut w = Window::new(gn(3)).unwrap();
    let (mut graph, mut open) = (FactorGraph::new(), FactorGraph::new());
    let step = Pose2::new(1.0, 0.0, std::f64::consts::TAU / 12.0);
    let mut x = Pose2::identity();
    for i in 0..12u64 {
        let k = Key::pose(i);
        w.add_pose(k, x, None).unwrap();
        if i == 0 {
            let f = PriorFactor::new(k, x, noise()).unwrap();
            open.add(f.clone());
            add(f, &mut graph, &mut w);
        } else {
            let f = BetweenFactor::new(Key::pose(i - 1), k, step, noise()).unwrap();
            open.add(f.clone());
            add(f, &mut graph, &mut w);
        }
        if i == 11 {
            let f = BetweenFactor::new(k, Key::pose(0), step, noise()).unwrap();
            add(f, &mut graph, &mut w);
        }
        w.update().unwrap();
        x = x.compose(&step);
    }
    let (old, active) = (Key::pose(2), Key::pose(11));
    assert!(!w.is_active(old) && w.is_active(active));
    let joint = w
        .global_job()
        .marginals()
        .unwrap()
        .joint_marginal_covariance(&[old, active])
        .unwrap();
    let at = w.estimate();
    let none = BTreeSet::new();
    let expected = Marginals::new(&graph, &at, &none)
        .unwrap()
        .joint_marginal_covariance(&[old, active])
        .unwrap();
    let err = (&joint - &expected).abs().max() / expected.abs().max();
    assert!(err < 1e-9, "{joint} vs {expected}");
    // without the loop, pose 11 is eleven steps from the prior: the loop pins it far tighter
    let chain = Marginals::new(&open, &at, &none)
        .unwrap()
        .marginal_covariance(active)
        .unwrap();
    assert!(
        joint[(3, 3)] < 0.5 * chain[(0, 0)],
        "{} vs {}",
        joint[(3, 3)],
        chain[(0, 0)]
    );
}
