//! Every factor family's Jacobians against numerical differentiation, and the noise models and
//! kernels against their definitions.

use flatsam_factors::nalgebra::{DMatrix, DVector};
use flatsam_factors::pose_line::pose_line;
use flatsam_factors::pose_point::{pose_point, range_bearing};
use flatsam_factors::testing::check_factor_jacobians;
use flatsam_factors::{
    BetweenFactor, Cauchy, Chart, Dcs, Factor, FactorError, GemanMcClure, Huber, Key, Line2,
    LinearPrior, LinearizedFactor, NoiseModel, Point2, Pose2, PriorFactor, RobustKernel, Tukey,
    Values,
};
use std::sync::Arc;

fn info3() -> NoiseModel {
    NoiseModel::from_information(DMatrix::from_row_slice(
        3,
        3,
        &[40.0, 2.0, 1.0, 2.0, 30.0, -3.0, 1.0, -3.0, 90.0],
    ))
    .unwrap()
}

fn values() -> Values {
    let mut v = Values::new();
    v.insert(Key::pose(0), Pose2::new(0.5, -1.0, 0.4)).unwrap();
    v.insert(Key::pose(1), Pose2::new(2.0, 0.5, 2.9)).unwrap();
    v.insert(Key::landmark(0), Point2::new(4.0, 3.0)).unwrap();
    v.insert(Key::line(0), Line2::new(-2.5, 4.0)).unwrap();
    v
}

#[test]
fn between_both_charts() {
    let v = values();
    for chart in [Chart::Log, Chart::G2o] {
        for z in [Pose2::new(1.0, 0.3, 0.2), Pose2::new(-0.5, 2.0, -3.0)] {
            let f = BetweenFactor::new(Key::pose(0), Key::pose(1), z, info3())
                .unwrap()
                .with_chart(chart);
            check_factor_jacobians(&f, &v, 1e-6).unwrap();
        }
    }
}

#[test]
fn between_zero_at_measurement() {
    let v = values();
    let (a, b) = (
        v.get::<Pose2>(Key::pose(0)).unwrap(),
        v.get::<Pose2>(Key::pose(1)).unwrap(),
    );
    let f = BetweenFactor::new(Key::pose(0), Key::pose(1), a.between(b), info3()).unwrap();
    assert!(f.error(&v).unwrap() < 1e-20);
}

#[test]
fn priors() {
    let v = values();
    let f = PriorFactor::new(Key::pose(1), Pose2::new(1.0, 1.0, -2.8), info3()).unwrap();
    check_factor_jacobians(&f, &v, 1e-6).unwrap();
    let f = PriorFactor::new(
        Key::landmark(0),
        Point2::new(3.0, 3.5),
        NoiseModel::isotropic(2, 0.1).unwrap(),
    )
    .unwrap();
    check_factor_jacobians(&f, &v, 1e-6).unwrap();
    // the generic numerical local Jacobian (Line2 has no analytic override)
    let f = PriorFactor::new(
        Key::line(0),
        Line2::new(-2.4, 4.2),
        NoiseModel::from_sigmas(&[0.1, 0.2]).unwrap(),
    )
    .unwrap();
    check_factor_jacobians(&f, &v, 1e-5).unwrap();
    assert!(matches!(
        PriorFactor::new(Key::pose(0), Pose2::identity(), NoiseModel::unit(2)),
        Err(FactorError::DimensionMismatch { .. })
    ));
}

#[test]
fn pose_point_and_range_bearing() {
    let v = values();
    let n2 = NoiseModel::from_information(DMatrix::from_row_slice(2, 2, &[10.0, 1.0, 1.0, 20.0]))
        .unwrap();
    let f = pose_point(
        Key::pose(0),
        Key::landmark(0),
        Point2::new(3.0, 2.0),
        n2.clone(),
    )
    .unwrap();
    check_factor_jacobians(&f, &v, 1e-6).unwrap();
    let f = range_bearing(Key::pose(1), Key::landmark(0), 0.3, 2.5, n2).unwrap();
    check_factor_jacobians(&f, &v, 1e-6).unwrap();
}

#[test]
fn pose_line_both_orientations() {
    let v = values();
    let noise = NoiseModel::from_sigmas(&[0.05, 0.1]).unwrap();
    let line = *v.get::<Line2>(Key::line(0)).unwrap();
    for x in [Key::pose(0), Key::pose(1)] {
        let seen = line.transform_to(v.get::<Pose2>(x).unwrap());
        let f = pose_line(
            x,
            Key::line(0),
            Line2::new(seen.alpha() + 0.05, seen.rho() + 0.1),
            noise.clone(),
        )
        .unwrap();
        check_factor_jacobians(&f, &v, 1e-6).unwrap();
        // the exact measurement gives zero error
        let f = pose_line(x, Key::line(0), seen, noise.clone()).unwrap();
        assert!(f.error(&v).unwrap() < 1e-18);
    }
    // a landmark far from the origin, anchored where it is seen: the Jacobians are those of
    // its tangent (a turn about the anchor)
    let mut far = Values::new();
    let x = Pose2::new(310.0, -95.0, 2.0);
    let l = Line2::through_point(
        0.6,
        &(x.t + flatsam_factors::nalgebra::Vector2::new(2.0, 1.0)),
    );
    far.set(Key::pose(0), x);
    far.set(Key::line(0), l);
    let seen = l.transform_to(&x);
    let z = Line2::new(seen.alpha() + 0.02, seen.rho() - 0.05);
    let f = pose_line(Key::pose(0), Key::line(0), z, noise.clone()).unwrap();
    check_factor_jacobians(&f, &far, 1e-5).unwrap();
}

#[test]
fn robust_kernels_reweight_and_keep_jacobians_consistent() {
    let v = values();
    let kernels: [Arc<dyn RobustKernel>; 5] = [
        Arc::new(Huber(1.0)),
        Arc::new(Cauchy(1.0)),
        Arc::new(Tukey(50.0)),
        Arc::new(GemanMcClure(2.0)),
        Arc::new(Dcs(1.0)),
    ];
    for k in kernels {
        let z = Pose2::new(1.0, 0.3, 0.2);
        let plain = BetweenFactor::new(Key::pose(0), Key::pose(1), z, info3()).unwrap();
        let f = BetweenFactor::new(
            Key::pose(0),
            Key::pose(1),
            z,
            info3().robust_shared(k.clone()),
        )
        .unwrap();
        let e_plain = plain.error(&v).unwrap();
        let e = f.error(&v).unwrap();
        assert!(e < e_plain, "{k:?}: robust error {e} not below {e_plain}");
        // loss is the integral of e·w(e)
        let x = 2.5;
        let n = 20000;
        let integral: f64 = (0..n)
            .map(|i| {
                let t = (i as f64 + 0.5) * x / n as f64;
                t * k.weight(t) * x / n as f64
            })
            .sum();
        assert!(
            (integral - k.loss(x)).abs() < 1e-6,
            "{k:?}: ∫ e w(e) = {integral}, loss {}",
            k.loss(x)
        );
        let mut lin = LinearizedFactor::default();
        f.linearize(&v, &mut lin).unwrap();
        assert!((lin.error - e).abs() < 1e-12);
    }
}

#[test]
fn noise_models() {
    let cov = DMatrix::from_row_slice(3, 3, &[0.04, 0.01, 0.0, 0.01, 0.09, 0.02, 0.0, 0.02, 0.25]);
    let n = NoiseModel::from_covariance(cov.clone()).unwrap();
    assert!((n.covariance() - &cov).amax() < 1e-12);
    let info = n.information();
    assert!((&info * &cov - DMatrix::identity(3, 3)).amax() < 1e-10);
    // whitening: ‖R e‖² = eᵀ Λ e
    let e = DVector::from_column_slice(&[0.3, -0.2, 0.5]);
    let mut w = e.clone();
    n.whiten(w.as_mut_slice());
    assert!((w.norm_squared() - (e.transpose() * &info * &e)[(0, 0)]).abs() < 1e-10);
    let d = NoiseModel::from_sigmas(&[0.5, 2.0]).unwrap();
    assert!(
        (d.information() - DMatrix::from_diagonal(&DVector::from_column_slice(&[4.0, 0.25])))
            .amax()
            < 1e-12
    );
    let bad = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    assert_eq!(
        NoiseModel::from_information(bad).unwrap_err(),
        FactorError::NotPositiveDefinite
    );
    assert!(NoiseModel::from_sigmas(&[1.0, 0.0]).is_err());
    assert!(NoiseModel::from_sigmas(&[1.0, f64::NAN]).is_err());
    assert!(NoiseModel::isotropic(2, -1.0).is_err());
    let sqrt =
        NoiseModel::from_sqrt_information(DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 0.0, 3.0]))
            .unwrap();
    assert!(
        (sqrt.information() - DMatrix::from_row_slice(2, 2, &[4.0, 2.0, 2.0, 10.0])).amax() < 1e-12
    );
}

#[test]
fn linear_prior_reproduces_its_quadratic() {
    let v = values();
    let h = DMatrix::from_row_slice(
        5,
        5,
        &[
            4.0, 1.0, 0.0, 0.5, 0.0, 1.0, 3.0, 0.2, 0.0, 0.1, 0.0, 0.2, 2.0, 0.0, 0.0, 0.5, 0.0,
            0.0, 5.0, 1.0, 0.0, 0.1, 0.0, 1.0, 6.0,
        ],
    );
    let g = DVector::from_column_slice(&[0.1, -0.2, 0.3, 0.0, 0.5]);
    let p = LinearPrior::from_information(
        vec![Key::pose(0), Key::landmark(0)],
        &v,
        h.clone(),
        g.clone(),
    )
    .unwrap();
    assert!((p.information() - &h).amax() < 1e-10);
    // moving the variables by δ changes the cost by gᵀδ + ½ δᵀHδ
    let delta = [0.01, -0.02, 0.03, 0.05, -0.01];
    let mut moved = v.clone();
    moved.retract_key(Key::pose(0), &delta[..3]).unwrap();
    moved.retract_key(Key::landmark(0), &delta[3..]).unwrap();
    let d = DVector::from_column_slice(&delta);
    let expected = g.dot(&d) + 0.5 * (d.transpose() * &h * &d)[(0, 0)];
    let got = p.error(&moved).unwrap() - p.error(&v).unwrap();
    assert!((got - expected).abs() < 1e-10, "{got} vs {expected}");
    check_factor_jacobians(&p, &moved, 1e-3).unwrap_err(); // constant (first-estimate) Jacobians...
    check_factor_jacobians(&p, &v, 1e-6).unwrap(); // ...exact at the linearisation point
}

#[test]
fn values_are_typed_and_ordered() {
    let mut v = values();
    assert!(matches!(
        v.get::<Point2>(Key::pose(0)),
        Err(FactorError::WrongType { .. })
    ));
    assert!(matches!(
        v.get::<Pose2>(Key::pose(9)),
        Err(FactorError::MissingVariable(_))
    ));
    assert!(matches!(
        v.insert(Key::pose(0), Pose2::identity()),
        Err(FactorError::DuplicateVariable(_))
    ));
    let keys: Vec<Key> = v.keys().collect();
    let mut sorted = keys.clone();
    sorted.sort();
    assert_eq!(keys, sorted);
    v.retract_key(Key::landmark(0), &[1.0, 1.0]).unwrap();
    assert_eq!(
        *v.get::<Point2>(Key::landmark(0)).unwrap(),
        Point2::new(5.0, 4.0)
    );
    assert_eq!(Key::pose(12).to_string(), "x12");
    // unordered bulk insertion sorts once; the last of repeated keys wins
    let mut w = Values::new();
    w.extend([
        (
            Key::pose(5),
            Box::new(Pose2::identity()) as Box<dyn flatsam_factors::DynVariable>,
        ),
        (Key::pose(1), Box::new(Pose2::new(1.0, 0.0, 0.0))),
        (Key::pose(5), Box::new(Pose2::new(5.0, 0.0, 0.0))),
    ]);
    w.set(Key::pose(3), Pose2::new(3.0, 0.0, 0.0));
    assert_eq!(
        w.keys().collect::<Vec<_>>(),
        vec![Key::pose(1), Key::pose(3), Key::pose(5)]
    );
    assert_eq!(w.get::<Pose2>(Key::pose(5)).unwrap().x(), 5.0);
    assert!(w.remove(Key::pose(3)).is_some() && !w.contains(Key::pose(3)));
    assert_eq!(Key::landmark(3).chr(), 'l');
    // copies: in place for the same type, replaced for another type, inserted when missing
    let mut c = Values::new();
    c.set(Key::pose(1), Pose2::identity());
    c.set(Key::pose(5), Point2::new(0.0, 0.0));
    c.assign_copies(&w, [Key::pose(1), Key::pose(5)]).unwrap();
    c.assign_copies(&v, [Key::landmark(0)]).unwrap();
    assert_eq!(
        *c.get::<Pose2>(Key::pose(1)).unwrap(),
        Pose2::new(1.0, 0.0, 0.0)
    );
    assert_eq!(c.get::<Pose2>(Key::pose(5)).unwrap().x(), 5.0);
    assert_eq!(
        *c.get::<Point2>(Key::landmark(0)).unwrap(),
        Point2::new(5.0, 4.0)
    );
    assert!(matches!(
        c.assign_copies(&w, [Key::pose(3)]),
        Err(FactorError::MissingVariable(_))
    ));
}

#[test]
fn values_find_keys_in_runs_and_around_gaps() {
    // a run x3..x9, a gap, x20..x24, then landmarks: positions guessed from the first key hold
    // for the run and must not mislead past the gap
    let mut v = Values::new();
    let ids: Vec<u64> = (3..10).chain(20..25).collect();
    for &i in &ids {
        v.set(Key::pose(i), Pose2::new(i as f64, 0.0, 0.0));
    }
    for i in 0..4 {
        v.set(Key::landmark(i), Point2::new(i as f64, 1.0));
    }
    for &i in &ids {
        assert_eq!(v.get::<Pose2>(Key::pose(i)).unwrap().x(), i as f64);
    }
    for i in 0..4 {
        assert_eq!(v.get::<Point2>(Key::landmark(i)).unwrap().x, i as f64);
    }
    for missing in [0, 2, 10, 12, 19, 25, 1000] {
        assert!(!v.contains(Key::pose(missing)), "x{missing}");
    }
    // an insertion into the gap keeps every key found
    v.set(Key::pose(15), Pose2::new(15.0, 0.0, 0.0));
    for &i in ids.iter().chain(&[15]) {
        assert_eq!(v.get::<Pose2>(Key::pose(i)).unwrap().x(), i as f64);
    }
}
