//! The solvers on problems with known answers: linear least squares (one Gauss-Newton step is
//! exact), rank deficiency, marginals against the dense inverse, and orderings.

use flatsam_factors::nalgebra::{DMatrix, DVector, Vector3};
use flatsam_factors::{
    BetweenFactor, FactorGraph, Key, NoiseModel, Point2, Pose2, PriorFactor, Values,
};
use flatsam_solvers::{
    Dogleg, DoglegParams, GaussNewton, GaussNewtonParams, Hybrid, HybridParams, LevenbergMarquardt,
    LevenbergMarquardtParams, LinearSystem, Marginals, NonlinearParams, Optimizer, Ordering,
    StopReason,
};
use std::collections::BTreeSet;

mod common;

/// One scalar equation on the x-coordinates: coefficients, right-hand side, sigma.
type Row = (Vec<(usize, f64)>, f64, f64);

/// Points on a line with relative measurements (a linear problem): the optimum is the weighted
/// least-squares solution, computed densely here as the reference.
fn chain(n: usize) -> (FactorGraph, Values, DVector<f64>) {
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    let mut rows: Vec<Row> = Vec::new();
    g.add(
        PriorFactor::new(
            Key::landmark(0),
            Point2::new(0.0, 0.0),
            NoiseModel::isotropic(2, 0.1).unwrap(),
        )
        .unwrap(),
    );
    rows.push((vec![(0, 1.0)], 0.0, 0.1));
    for i in 0..n {
        v.insert(Key::landmark(i as u64), Point2::new(i as f64 * 0.7, 1.0))
            .unwrap();
    }
    let mut add = |g: &mut FactorGraph, i: usize, j: usize, d: f64, s: f64| {
        g.add(
            flatsam_factors::Factor2::new(
                Key::landmark(i as u64),
                Key::landmark(j as u64),
                NoiseModel::isotropic(2, s).unwrap(),
                Diff(Point2::new(d, 0.0)),
            )
            .unwrap(),
        );
        rows.push((vec![(j, 1.0), (i, -1.0)], d, s));
    };
    for i in 0..n - 1 {
        add(&mut g, i, i + 1, 1.0 + 0.01 * i as f64, 0.2);
    }
    add(&mut g, 0, n - 1, (n - 1) as f64 * 1.05, 0.5);
    add(&mut g, 2, n - 3, (n - 5) as f64 * 0.97, 0.3);
    // dense weighted least squares on the x-coordinates
    let mut a = DMatrix::zeros(rows.len(), n);
    let mut b = DVector::zeros(rows.len());
    for (r, (coeffs, rhs, s)) in rows.iter().enumerate() {
        for (c, w) in coeffs {
            a[(r, *c)] = w / s;
        }
        b[r] = rhs / s;
    }
    let x = (a.transpose() * &a)
        .lu()
        .solve(&(a.transpose() * b))
        .unwrap();
    (g, v, x)
}

/// `r = b − a − d`: linear in the two points.
struct Diff(Point2);
impl flatsam_factors::Residual2 for Diff {
    type A = Point2;
    type B = Point2;
    const DIM: usize = 2;
    fn residual(
        &self,
        a: &Point2,
        b: &Point2,
        ja: Option<&mut DMatrix<f64>>,
        jb: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        if let Some(j) = ja {
            j.copy_from(&-DMatrix::<f64>::identity(2, 2));
        }
        if let Some(j) = jb {
            j.copy_from(&DMatrix::<f64>::identity(2, 2));
        }
        DVector::from_column_slice((b - a - self.0).as_slice())
    }
}

fn check_solution(values: &Values, x: &DVector<f64>) {
    for i in 0..x.len() {
        let p = values.get::<Point2>(Key::landmark(i as u64)).unwrap();
        assert!((p.x - x[i]).abs() < 1e-9, "x{i}: {} vs {}", p.x, x[i]);
    }
}

#[test]
fn gauss_newton_solves_a_linear_problem_in_one_step() {
    let (g, v, x) = chain(12);
    let mut opt = GaussNewton::new(&g, v, GaussNewtonParams::default()).unwrap();
    let r1 = opt.iterate().unwrap();
    check_solution(opt.values(), &x);
    let report = opt.optimize().unwrap();
    assert!(report.stop_reason.converged());
    assert!(report.iterations <= 2, "{} iterations", report.iterations);
    assert!((report.final_error - r1.error).abs() < 1e-9);
}

#[test]
fn every_optimizer_and_ordering_agrees() {
    let (g, v, x) = chain(30);
    let orders = [
        Ordering::Natural,
        Ordering::Amd,
        Ordering::NestedDissection,
        Ordering::Auto,
        Ordering::Custom((0..30u64).rev().map(Key::landmark).collect()),
    ];
    for ord in orders {
        let mut common = NonlinearParams::default();
        common.ordering = ord.clone();
        common.relative_tolerance = 1e-12;
        common.absolute_tolerance = 1e-12;
        let mut p = LevenbergMarquardtParams::default();
        p.common = common.clone();
        let mut lm = LevenbergMarquardt::new(&g, v.clone(), p).unwrap();
        lm.optimize().unwrap();
        check_solution(lm.values(), &x);
        let mut p = DoglegParams::default();
        p.common = common.clone();
        let mut dl = Dogleg::new(&g, v.clone(), p).unwrap();
        dl.optimize().unwrap();
        check_solution(dl.values(), &x);
        let mut p = HybridParams::default();
        p.common = common.clone();
        let mut hy = Hybrid::new(&g, v.clone(), p).unwrap();
        let report = hy.optimize().unwrap();
        check_solution(hy.values(), &x);
        // a linear problem: the full step is exact, no damping ever needed
        assert!(!hy.is_damped() && report.iterations <= 2, "{ord:?}");
    }
    let mut bad = NonlinearParams::default();
    bad.ordering = Ordering::Custom(vec![Key::landmark(0)]);
    let mut p = GaussNewtonParams::default();
    p.common = bad;
    assert!(GaussNewton::new(&g, v, p).is_err());
}

#[test]
fn marginals_equal_the_dense_inverse() {
    let (g, v, _) = chain(10);
    let mut sys = LinearSystem::new(&g, &v, &BTreeSet::new(), &Ordering::Natural, 1).unwrap();
    sys.linearize(&g, &v).unwrap();
    // dense H from the stored lower triangle
    let n = sys.layout().dim();
    let mut h = DMatrix::zeros(n, n);
    for c in 0..n {
        let mut e = vec![0.0; n];
        e[c] = 1.0;
        let col = sys.multiply(&e);
        h.set_column(c, &DVector::from_vec(col));
    }
    let cov = h.try_inverse().unwrap();
    let mut m = Marginals::new(&g, &v, &BTreeSet::new()).unwrap();
    let keys = [Key::landmark(3), Key::landmark(7)];
    let joint = m.joint_marginal_covariance(&keys).unwrap();
    let layout = sys.layout();
    let idx: Vec<usize> = keys
        .iter()
        .flat_map(|k| {
            let o = layout.offsets()[layout.block(*k).unwrap()];
            [o, o + 1]
        })
        .collect();
    for (i, &r) in idx.iter().enumerate() {
        for (j, &c) in idx.iter().enumerate() {
            assert!((joint[(i, j)] - cov[(r, c)]).abs() < 1e-12, "({i},{j})");
        }
    }
    assert!(m.marginal_covariance(Key::pose(0)).is_err());
}

#[test]
fn rank_deficiency_is_reported_not_fatal() {
    // two poses tied together, nothing anchoring them: a 3-dimensional gauge freedom
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    v.insert(Key::pose(0), Pose2::new(0.1, 0.2, 0.0)).unwrap();
    v.insert(Key::pose(1), Pose2::new(1.5, 0.0, 0.3)).unwrap();
    g.add(
        BetweenFactor::new(
            Key::pose(0),
            Key::pose(1),
            Pose2::new(1.0, 0.0, 0.0),
            NoiseModel::unit(3),
        )
        .unwrap(),
    );
    let mut opt = GaussNewton::new(&g, v, GaussNewtonParams::default()).unwrap();
    let report = opt.optimize().unwrap();
    assert!(report.final_error < 1e-12, "error {}", report.final_error);
    assert!(report.rank_deficient);
    let a = opt.values().get::<Pose2>(Key::pose(0)).unwrap();
    let b = opt.values().get::<Pose2>(Key::pose(1)).unwrap();
    assert!((a.between(b).log() - Vector3::new(1.0, 0.0, 0.0)).amax() < 1e-9);
}

#[test]
fn unconstrained_variables_are_named() {
    // a point only observed by a range (1-D) factor cannot be located
    struct Range(f64);
    impl flatsam_factors::Residual2 for Range {
        type A = Pose2;
        type B = Point2;
        const DIM: usize = 1;
        fn residual(
            &self,
            x: &Pose2,
            p: &Point2,
            jx: Option<&mut DMatrix<f64>>,
            jp: Option<&mut DMatrix<f64>>,
        ) -> DVector<f64> {
            let d = p - x.t;
            let r = d.norm();
            if let Some(j) = jx {
                let q = x.r.unrotate(&d);
                j.copy_from_slice(&[-q.x / r, -q.y / r, 0.0]);
            }
            if let Some(j) = jp {
                j.copy_from_slice(&[d.x / r, d.y / r]);
            }
            DVector::from_element(1, r - self.0)
        }
    }
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    v.insert(Key::pose(0), Pose2::identity()).unwrap();
    v.insert(Key::landmark(0), Point2::new(3.0, 0.1)).unwrap();
    g.add(PriorFactor::new(Key::pose(0), Pose2::identity(), NoiseModel::unit(3)).unwrap());
    g.add(
        flatsam_factors::Factor2::new(
            Key::pose(0),
            Key::landmark(0),
            NoiseModel::unit(1),
            Range(2.0),
        )
        .unwrap(),
    );
    let mut opt = LevenbergMarquardt::new(&g, v, LevenbergMarquardtParams::default()).unwrap();
    let report = opt.optimize().unwrap();
    assert_eq!(report.unconstrained, vec![Key::landmark(0)]);
    let p = opt.values().get::<Point2>(Key::landmark(0)).unwrap();
    assert!((p.norm() - 2.0).abs() < 1e-6, "range met: {}", p.norm());
    // and a variable no factor touches
    let mut v2 = opt.values().clone();
    v2.insert(Key::landmark(5), Point2::new(1.0, 1.0)).unwrap();
    let mut gn = GaussNewton::new(&g, v2, GaussNewtonParams::default()).unwrap();
    let rep = gn.optimize().unwrap();
    assert!(
        rep.unconstrained.contains(&Key::landmark(5)),
        "{:?}",
        rep.unconstrained
    );
}

#[test]
fn fixed_variables_do_not_move_and_zero_iterations_do_nothing() {
    let (g, v, _) = chain(8);
    let mut p = LevenbergMarquardtParams::default();
    p.common.fixed.insert(Key::landmark(4));
    let before = *v.get::<Point2>(Key::landmark(4)).unwrap();
    let mut lm = LevenbergMarquardt::new(&g, v.clone(), p).unwrap();
    lm.optimize().unwrap();
    assert_eq!(
        *lm.values().get::<Point2>(Key::landmark(4)).unwrap(),
        before
    );
    let mut p = GaussNewtonParams::default();
    p.common.max_iterations = 0;
    let mut gn = GaussNewton::new(&g, v.clone(), p).unwrap();
    let r = gn.optimize().unwrap();
    assert_eq!(r.iterations, 0);
    assert_eq!(r.stop_reason, StopReason::MaxIterations);
    assert_eq!(r.final_error, g.error(&v).unwrap());
}

#[test]
fn thread_count_does_not_change_results() {
    // large enough to take the parallel paths (linearisation and assembly)
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    let n = flatsam_solvers::hessian::PARALLEL_SCATTER_MIN as u64 + 1000;
    for i in 0..n {
        v.insert(
            Key::pose(i),
            Pose2::new(i as f64 * 1.1, 0.05 * (i % 7) as f64, 0.01 * (i % 5) as f64),
        )
        .unwrap();
    }
    g.add(PriorFactor::new(Key::pose(0), Pose2::identity(), NoiseModel::unit(3)).unwrap());
    for i in 0..n - 1 {
        g.add(
            BetweenFactor::new(
                Key::pose(i),
                Key::pose(i + 1),
                Pose2::new(1.0, 0.0, 0.001),
                NoiseModel::unit(3),
            )
            .unwrap(),
        );
    }
    let run = |threads: usize| {
        let mut p = GaussNewtonParams::default();
        p.common.threads = threads;
        let mut opt = GaussNewton::new(&g, v.clone(), p).unwrap();
        let r = opt.optimize().unwrap();
        (
            r.final_error,
            *opt.values().get::<Pose2>(Key::pose(n - 1)).unwrap(),
        )
    };
    let (e1, p1) = run(1);
    let (e2, p2) = run(2);
    assert_eq!(e1.to_bits(), e2.to_bits());
    assert_eq!(p1, p2);
}

fn model_rule(p: &mut NonlinearParams) {
    p.model_convergence = true;
}

#[test]
fn model_convergence_stops_after_the_exact_step_of_a_linear_problem() {
    let (g, v, x) = chain(12);
    // GTSAM's rule needs a second iteration to see that the first was exact
    let mut plain = GaussNewton::new(&g, v.clone(), GaussNewtonParams::default()).unwrap();
    assert_eq!(plain.optimize().unwrap().iterations, 2);
    let mut p = GaussNewtonParams::default();
    model_rule(&mut p.common);
    let mut gn = GaussNewton::new(&g, v.clone(), p).unwrap();
    let r = gn.optimize().unwrap();
    assert_eq!(
        (r.iterations, r.stop_reason),
        (1, StopReason::ModelAgreement)
    );
    check_solution(gn.values(), &x);
    let mut p = LevenbergMarquardtParams::default();
    model_rule(&mut p.common);
    let mut lm = LevenbergMarquardt::new(&g, v, p).unwrap();
    let r = lm.optimize().unwrap();
    // LM's first step is damped (λ = 1e-5), so only near the optimum: within the tolerance
    assert_eq!(
        (r.iterations, r.stop_reason),
        (1, StopReason::ModelAgreement)
    );
    assert!(
        r.final_error - gn.error() <= 1e-5,
        "{} vs {}",
        r.final_error,
        gn.error()
    );
}

#[test]
fn model_convergence_does_not_stop_on_a_damped_step() {
    // with heavy damping the model predicts the short step exactly, but the step is far from the
    // optimum: the damping term keeps the rule from firing
    let (g, v, _) = chain(12);
    let mut exact = GaussNewton::new(&g, v.clone(), GaussNewtonParams::default()).unwrap();
    exact.optimize().unwrap();
    let mut p = LevenbergMarquardtParams::default();
    model_rule(&mut p.common);
    p.lambda_initial = 1e3;
    p.common.max_iterations = 200;
    let mut lm = LevenbergMarquardt::new(&g, v, p).unwrap();
    let first = lm.iterate().unwrap();
    assert_eq!(first.stop, None, "stopped after a damped step: {first:?}");
    assert!(first.error - exact.error() > 1.0, "{first:?}");
    let r = lm.optimize().unwrap();
    assert!(r.stop_reason.converged(), "{:?}", r.stop_reason);
    assert!(
        r.final_error - exact.error() <= 1e-5,
        "{} vs {}",
        r.final_error,
        exact.error()
    );
}

#[test]
fn model_convergence_saves_iterations_on_a_pose_graph_not_accuracy() {
    // a noisy ring of poses with loop closures, from a drifted start
    let n = 60u64;
    let mut rng = common::Draws::new(7);
    let step = Pose2::new(1.0, 0.0, std::f64::consts::TAU / n as f64);
    let noise = NoiseModel::from_sigmas(&[0.05, 0.05, 0.01]).unwrap();
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    let mut x = Pose2::identity();
    g.add(PriorFactor::new(Key::pose(0), x, NoiseModel::isotropic(3, 1e-3).unwrap()).unwrap());
    let truth = |k: u64| (0..k).fold(Pose2::identity(), |p, _| p.compose(&step));
    for i in 0..n {
        v.insert(Key::pose(i), x).unwrap();
        let z = step.compose(&Pose2::new(
            0.05 * rng.next(),
            0.05 * rng.next(),
            0.01 * rng.next(),
        ));
        let j = (i + 1) % n;
        g.add(BetweenFactor::new(Key::pose(i), Key::pose(j), z, noise.clone()).unwrap());
        // chords across the ring
        if i % 7 == 3 && i + n / 2 < n {
            let far = i + n / 2;
            let zc = truth(n / 2).compose(&Pose2::new(0.05 * rng.next(), 0.0, 0.0));
            g.add(BetweenFactor::new(Key::pose(i), Key::pose(far), zc, noise.clone()).unwrap());
        }
        x = x.compose(&z);
    }
    let solve = |model: bool| {
        let mut p = LevenbergMarquardtParams::default();
        p.common.model_convergence = model;
        let mut lm = LevenbergMarquardt::new(&g, v.clone(), p).unwrap();
        lm.optimize().unwrap()
    };
    let (gtsam_rule, model) = (solve(false), solve(true));
    assert!(gtsam_rule.stop_reason.converged() && model.stop_reason.converged());
    assert!(
        model.iterations < gtsam_rule.iterations,
        "{} vs {} iterations",
        model.iterations,
        gtsam_rule.iterations
    );
    // what the skipped iterations would have gained is below the tolerance
    let tol = 1e-5f64.max(1e-5 * gtsam_rule.final_error);
    assert!(
        model.final_error - gtsam_rule.final_error <= tol,
        "{} vs {}",
        model.final_error,
        gtsam_rule.final_error
    );
}
