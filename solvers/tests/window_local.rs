//! The window's local variables: kept out of the global graph, marginalised by the Schur
//! complement when retired or when a state they share a factor with leaves, and exact on
//! linear-Gaussian problems like every other variable.

mod common;
use common::{gn, v2, Draws, Linear, V2};
use flatsam_factors::{FactorGraph, Key, Values};
use flatsam_solvers::{GaussNewton, GaussNewtonParams, Marginals, Optimizer, Window, WindowError};
use std::collections::BTreeSet;

/// The key of local variable `j` of state `i`.
fn local(i: u64, j: u64) -> Key {
    Key::symbol('r', i * 1000 + j)
}

const READINGS: u64 = 40;

/// A stream of states with a chain between them; each state has `READINGS` local variables, tied
/// to it and to the state before it, and one more factor to the state after it when that one
/// arrives. With `retire`, the locals of a state are retired once the next state is in; without,
/// they leave with the state before theirs. Returns the window, the batch graph of every factor
/// the window saw, and the global-only factors given.
fn run(lag: usize, retire: bool) -> (Window, FactorGraph, usize) {
    let n = 12u64;
    let mut w = Window::new(gn(lag)).unwrap();
    let mut batch = FactorGraph::new();
    let mut rng = Draws::new(11);
    let mut both = |w: &mut Window, batch: &mut FactorGraph, keys: Vec<Key>, local: bool| {
        let f = Linear::random(keys.clone(), &mut rng);
        let copy = Linear {
            keys: f.keys.clone(),
            a: f.a.clone(),
            z: f.z.clone(),
        };
        batch.add(copy);
        if local {
            w.add_local_factor(f).unwrap();
        } else {
            w.add_factor(f).unwrap();
        }
    };
    let mut global_only = 0;
    for i in 0..n {
        w.add_variable(Key::pose(i), v2(0.0, 0.0), None).unwrap();
        if i == 0 {
            both(&mut w, &mut batch, vec![Key::pose(0)], false);
        } else {
            both(
                &mut w,
                &mut batch,
                vec![Key::pose(i - 1), Key::pose(i)],
                false,
            );
            // the map takes the pairwise measurement in the locals' place
            w.add_global_factor(Linear::random(
                vec![Key::pose(i - 1), Key::pose(i)],
                &mut Draws::new(i),
            ))
            .unwrap();
            global_only += 1;
        }
        for j in 0..READINGS {
            w.add_local_variable(local(i, j), v2(0.0, 0.0)).unwrap();
            both(&mut w, &mut batch, vec![local(i, j)], true);
            if i > 0 {
                let keys = vec![local(i, j), Key::pose(i), Key::pose(i - 1)];
                both(&mut w, &mut batch, keys, true);
                if w.is_active(local(i - 1, j)) {
                    both(
                        &mut w,
                        &mut batch,
                        vec![local(i - 1, j), Key::pose(i)],
                        true,
                    );
                }
            }
        }
        if retire && i > 0 {
            w.retire((0..READINGS).map(|j| local(i - 1, j))).unwrap();
        }
        w.update().unwrap();
    }
    (w, batch, global_only)
}

fn batch_solve(graph: &FactorGraph) -> Values {
    let mut init = Values::new();
    for k in graph.keys() {
        init.insert(k, v2(0.0, 0.0)).unwrap();
    }
    let mut p = GaussNewtonParams::default();
    p.common.max_iterations = 3;
    let mut gn = GaussNewton::new(graph, init, p).unwrap();
    gn.optimize().unwrap();
    gn.values().clone()
}

#[test]
fn local_variables_leave_by_the_schur_complement_and_the_window_stays_exact() {
    for (lag, retire) in [(3, true), (3, false), (5, true)] {
        let (w, graph, global_only) = run(lag, retire);
        let solved = batch_solve(&graph);
        let mut marg = Marginals::new(&graph, &solved, &BTreeSet::new()).unwrap();
        // with retiring, only the newest state's locals are active; without, those of the states
        // whose predecessor is still in the window
        let active_locals = w.active_landmarks().count() as u64;
        let expected = if retire { 1 } else { lag as u64 - 1 } * READINGS;
        assert_eq!(active_locals, expected, "lag {lag}, retire {retire}");
        for k in w.active_states().chain(w.active_landmarks()) {
            let a = w.values().get::<V2>(k).unwrap().0;
            let b = solved.get::<V2>(k).unwrap().0;
            assert!((a - b).norm() < 1e-8, "{k}: window {a:?} batch {b:?}");
        }
        for k in w.active_states() {
            let ca = w.marginal_covariance(k).unwrap();
            let cb = marg.marginal_covariance(k).unwrap();
            assert!((&ca - &cb).norm() < 1e-8 * cb.norm(), "{k}: {ca} vs {cb}");
        }
        // the global graph: the states, their chain and the global-only factors, no local
        let job = w.global_job();
        assert_eq!(job.variables(), 12);
        assert_eq!(job.factors(), 12 + global_only);
        assert!(w.estimate().keys().all(|k| !w.is_local(k)));
        assert_eq!(w.stats().global_only_factors, global_only);
        assert!(w.stats().local_factors > 12 * READINGS as usize);
        // solving it does not need the locals
        let mut w = w;
        w.solve_global().unwrap();
    }
}

#[test]
fn local_variables_are_kept_from_the_global_graph() {
    let mut w = Window::new(gn(2)).unwrap();
    let mut rng = Draws::new(3);
    w.add_variable(Key::pose(0), v2(0.0, 0.0), None).unwrap();
    w.add_local_variable(local(0, 0), v2(0.0, 0.0)).unwrap();
    // a shared factor may not touch a local variable, in the window or the global graph
    let bad = vec![Key::pose(0), local(0, 0)];
    assert!(matches!(
        w.add_factor(Linear::random(bad.clone(), &mut rng)),
        Err(WindowError::LocalVariable(_))
    ));
    assert!(matches!(
        w.add_global_factor(Linear::random(bad.clone(), &mut rng)),
        Err(WindowError::LocalVariable(_))
    ));
    w.add_local_factor(Linear::random(bad, &mut rng)).unwrap();
    w.add_factor(Linear::random(vec![Key::pose(0)], &mut rng))
        .unwrap();
    // only a local variable can be retired
    assert!(matches!(
        w.retire([Key::pose(0)]),
        Err(WindowError::InvalidParameter(_))
    ));
    w.retire([local(0, 0)]).unwrap();
    let report = w.update().unwrap();
    assert_eq!(report.marginalized, vec![local(0, 0)]);
    assert!(!w.is_active(local(0, 0)) && w.is_local(local(0, 0)));
    // once gone it is gone: no local factor on it, no value outside
    assert!(matches!(
        w.add_local_factor(Linear::random(vec![Key::pose(0), local(0, 0)], &mut rng)),
        Err(WindowError::NotActive(_))
    ));
    assert!(w.value::<V2>(local(0, 0)).is_err());
    // what it told stays in the prior, on the state it touched
    assert!(w
        .prior()
        .is_some_and(|p| flatsam_factors::Factor::keys(p) == [Key::pose(0)]));
}

/// A square driven with odometry that turns too little, then a late closure to the start: the
/// map bends the loop. With `adopt_global` the active poses take the map's values; without, the
/// window keeps its own shape, moved rigidly onto the map at the newest pose that left.
#[test]
fn a_window_that_keeps_its_shape_is_moved_rigidly_onto_the_map() {
    use flatsam_factors::{BetweenFactor, NoiseModel, Pose2, PriorFactor};
    use flatsam_solvers::{Lag, WindowParams};
    let run = |adopt: bool| {
        let mut p = WindowParams::with_lag(Lag::Poses(4));
        p.adopt_global = adopt;
        let mut w = Window::new(p).unwrap();
        let noise = NoiseModel::from_sigmas(&[0.05, 0.05, 0.02]).unwrap();
        let step = Pose2::new(1.0, 0.0, 0.5 * std::f64::consts::FRAC_PI_2);
        let mut x = Pose2::identity();
        for i in 0..8u64 {
            let k = Key::pose(i);
            w.add_pose(k, x, None).unwrap();
            if i == 0 {
                let tight = NoiseModel::isotropic(3, 1e-3).unwrap();
                w.add_factor(PriorFactor::new(k, x, tight).unwrap())
                    .unwrap();
            } else {
                let f = BetweenFactor::new(Key::pose(i - 1), k, step, noise.clone());
                w.add_factor(f.unwrap()).unwrap();
            }
            w.update().unwrap();
            x = x.compose(&step);
        }
        // the truth turns by 90° per step: pose 7 is one step before the start
        let back = Pose2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2).inverse();
        let f = BetweenFactor::new(Key::pose(7), Key::pose(0), back.inverse(), noise);
        w.add_factor(f.unwrap()).unwrap();
        w.update().unwrap();
        let before: Vec<Pose2> = w
            .active_states()
            .map(|k| *w.value::<Pose2>(k).unwrap())
            .collect();
        let job = w.global_job();
        let solution = job.solve().unwrap();
        let solved: Vec<Pose2> = w
            .active_states()
            .map(|k| *solution.values().get::<Pose2>(k).unwrap())
            .collect();
        w.apply_global(solution).unwrap();
        let after: Vec<Pose2> = w
            .active_states()
            .map(|k| *w.value::<Pose2>(k).unwrap())
            .collect();
        (before, solved, after)
    };
    let close = |a: &Pose2, b: &Pose2| a.local(b).norm() < 1e-9;
    let (before, solved, after) = run(true);
    assert!(after.iter().zip(&solved).all(|(a, s)| close(a, s)));
    // the map changed the window's shape
    let step = |v: &[Pose2], i: usize| v[i].between(&v[i + 1]);
    assert!(!close(&step(&before, 0), &step(&solved, 0)));
    let (before, _, after) = run(false);
    for i in 0..before.len() - 1 {
        assert!(close(&step(&before, i), &step(&after, i)), "step {i}");
    }
    assert!(!close(&before[0], &after[0]), "moved onto the map");
}
