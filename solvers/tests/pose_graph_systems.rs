//! The solvers on pose graphs of known shape: the symbolic analysis reused only for the same
//! shape, model convergence in Dogleg and Gauss-Newton, and the orderings (nested dissection
//! against AMD on a grid, AMD on small graphs).

use flatsam_factors::{BetweenFactor, FactorGraph, Key, NoiseModel, Pose2, PriorFactor, Values};
use flatsam_solvers::{
    Dogleg, DoglegParams, GaussNewton, GaussNewtonParams, LinearSystem, Optimizer, Ordering,
};
use std::collections::BTreeSet;

mod common;

/// A pose chain on keys `first..first + n` with a prior, odometry and, optionally, one loop
/// closure; the same measurements whatever `first`.
fn renamed_chain(first: u64, n: u64, with_loop: bool) -> (FactorGraph, Values) {
    let noise = NoiseModel::from_sigmas(&[0.1, 0.1, 0.02]).unwrap();
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    let mut rng = common::Draws::new(5);
    let key = |i: u64| Key::pose(first + i);
    g.add(PriorFactor::new(key(0), Pose2::identity(), noise.clone()).unwrap());
    let mut x = Pose2::identity();
    for i in 0..n {
        v.insert(key(i), x).unwrap();
        let z = Pose2::new(
            1.0 + 0.1 * rng.next(),
            0.1 * rng.next(),
            0.2 + 0.05 * rng.next(),
        );
        if i + 1 < n {
            g.add(BetweenFactor::new(key(i), key(i + 1), z, noise.clone()).unwrap());
            x = x.compose(&Pose2::new(1.0, 0.0, 0.2));
        }
    }
    if with_loop {
        let z = Pose2::new(0.5, 2.0, 1.0);
        g.add(BetweenFactor::new(key(n - 1), key(1), z, noise).unwrap());
    }
    (g, v)
}

fn gauss_newton_step(sys: &mut LinearSystem, g: &FactorGraph, v: &Values) -> Vec<f64> {
    sys.linearize(g, v).unwrap();
    sys.factorize(0.0).unwrap();
    sys.solve()
}

#[test]
fn reanalysis_reuses_the_symbolic_factorisation_only_for_the_same_shape() {
    let fixed = BTreeSet::new();
    let (ga, va) = renamed_chain(0, 30, true);
    let (gb, vb) = renamed_chain(7, 30, true);
    let (gc, vc) = renamed_chain(7, 30, false);
    let fresh = |g: &FactorGraph, v: &Values| {
        let mut s = LinearSystem::new(g, v, &fixed, &Ordering::Amd, 1).unwrap();
        gauss_newton_step(&mut s, g, v)
    };
    let close = |a: &[f64], b: &[f64]| {
        assert_eq!(a.len(), b.len());
        let d = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-12, "steps differ by {d}");
    };
    let mut a = LinearSystem::new(&ga, &va, &fixed, &Ordering::Amd, 1).unwrap();
    assert!(!a.reused_analysis());
    let step_a = gauss_newton_step(&mut a, &ga, &va);
    // the same graph under other keys: reused, and the same step
    let mut b = a.reanalyze(&gb, &vb, &fixed, &Ordering::Amd, 1).unwrap();
    assert!(b.reused_analysis());
    assert!(b.layout().keys().iter().all(|k| vb.contains(*k)));
    let step_b = gauss_newton_step(&mut b, &gb, &vb);
    close(&step_b, &step_a);
    close(&step_b, &fresh(&gb, &vb));
    // without the loop closure the shape differs: analysed afresh, still right
    let mut c = b.reanalyze(&gc, &vc, &fixed, &Ordering::Amd, 1).unwrap();
    assert!(!c.reused_analysis());
    close(&gauss_newton_step(&mut c, &gc, &vc), &fresh(&gc, &vc));
    // an ordering that names keys is never carried over
    let keys: Vec<Key> = (0..30).rev().map(|i| Key::pose(7 + i)).collect();
    let d = c
        .reanalyze(&gc, &vc, &fixed, &Ordering::Custom(keys), 1)
        .unwrap();
    assert!(!d.reused_analysis());
}

#[test]
fn model_convergence_in_dogleg_and_gauss_newton_on_a_pose_graph() {
    let (g, v) = renamed_chain(0, 40, true);
    let tol = |e: f64| 1e-5f64.max(1e-5 * e);
    let mut p = DoglegParams::default();
    let mut plain = Dogleg::new(&g, v.clone(), p.clone()).unwrap();
    let plain = plain.optimize().unwrap();
    p.common.model_convergence = true;
    let mut dl = Dogleg::new(&g, v.clone(), p).unwrap();
    let r = dl.optimize().unwrap();
    assert!(r.stop_reason.converged() && r.iterations <= plain.iterations);
    assert!(r.final_error - plain.final_error <= tol(plain.final_error));
    let mut p = GaussNewtonParams::default();
    let mut plain = GaussNewton::new(&g, v.clone(), p.clone()).unwrap();
    let plain = plain.optimize().unwrap();
    p.common.model_convergence = true;
    let mut gn = GaussNewton::new(&g, v, p).unwrap();
    let r = gn.optimize().unwrap();
    assert!(r.stop_reason.converged() && r.iterations <= plain.iterations);
    assert!(r.final_error - plain.final_error <= tol(plain.final_error));
}

/// A `side × side` grid of poses 1 m apart, each tied to its right and upper neighbours by an
/// exact odometry measurement, the first pose fixed: the pattern of a city's pose graph.
fn grid(side: u64) -> (FactorGraph, Values, BTreeSet<Key>) {
    let noise = NoiseModel::from_sigmas(&[0.1, 0.1, 0.02]).unwrap();
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    let key = |i: u64, j: u64| Key::pose(i * side + j);
    for i in 0..side {
        for j in 0..side {
            v.insert(key(i, j), Pose2::new(j as f64, i as f64, 0.0))
                .unwrap();
            if j + 1 < side {
                let z = Pose2::new(1.0, 0.0, 0.0);
                g.add(BetweenFactor::new(key(i, j), key(i, j + 1), z, noise.clone()).unwrap());
            }
            if i + 1 < side {
                let z = Pose2::new(0.0, 1.0, 0.0);
                g.add(BetweenFactor::new(key(i, j), key(i + 1, j), z, noise.clone()).unwrap());
            }
        }
    }
    (g, v, [key(0, 0)].into_iter().collect())
}

#[test]
fn nested_dissection_factorises_a_large_grid_cheaper_than_amd_and_auto_takes_it() {
    use flatsam_solvers::ordering::{fill, AUTO_MIN_BLOCKS};
    use flatsam_solvers::Layout;
    let side = 150;
    assert!(side * side > AUTO_MIN_BLOCKS as u64);
    let (g, v, fixed) = grid(side);
    let layout = Layout::new(&g, &v, &fixed).unwrap();
    let order = |o: Ordering| o.block_order(&layout, &g).unwrap();
    let cost = |order: &[usize]| {
        let keys: Vec<Key> = order.iter().map(|&b| layout.keys()[b]).collect();
        let sys = LinearSystem::new(&g, &v, &fixed, &Ordering::Custom(keys), 1).unwrap();
        sys.factor_nnz()
    };
    let (amd, nd, auto) = (
        order(Ordering::Amd),
        order(Ordering::NestedDissection),
        order(Ordering::Auto),
    );
    // the exact factor sizes (faer's symbolic analysis), not the estimate auto decides on
    let (amd_nnz, nd_nnz) = (cost(&amd), cost(&nd));
    assert!(
        (nd_nnz as f64) < 0.9 * amd_nnz as f64,
        "nested dissection {nd_nnz} against AMD {amd_nnz}"
    );
    assert_eq!(auto, nd, "auto keeps the cheaper order");
    // the estimate auto decides on ranks them as the factorisation does
    let (est_amd, est_nd) = (
        fill::graph_cost(&layout, &g, &amd),
        fill::graph_cost(&layout, &g, &nd),
    );
    assert!(est_nd.nnz < est_amd.nnz && est_nd.flops < est_amd.flops);
    // 3 × 3 blocks: the block count times 9 bounds the scalar factor of the simplicial
    // pattern, which the supernodal one only pads
    assert!(9 * est_nd.nnz as usize <= nd_nnz + 9 * 22_500);
    // the same order every time, also while another thread orders a graph too
    let again = std::thread::scope(|s| {
        let other = s.spawn(|| order(Ordering::NestedDissection));
        let mine = order(Ordering::NestedDissection);
        assert_eq!(other.join().unwrap(), nd);
        mine
    });
    assert_eq!(again, nd);
}

#[test]
fn small_graphs_take_amd_under_auto() {
    let (g, v, fixed) = grid(20);
    let layout = flatsam_solvers::Layout::new(&g, &v, &fixed).unwrap();
    assert_eq!(
        Ordering::Auto.block_order(&layout, &g).unwrap(),
        Ordering::Amd.block_order(&layout, &g).unwrap()
    );
}
