//! Preintegration against composition and Monte Carlo, keyframe selection, and the odometry
//! factor (the models themselves: `odometry_models.rs`).

mod odometry_common;
use odometry_common::*;

use flatsam_factors::nalgebra::{DMatrix, Matrix3, Vector3};
use flatsam_factors::odometry::{
    check_covariance, DiffDrive, DiffDriveParams, KeyframeReason, KeyframeSelector, OdometryFactor,
    OdometryIncrement, OdometryPreintegrator, PoseOdometryModel, PoseOdometryParams, TwistModel,
    TwistParams,
};
use flatsam_factors::testing::Rng;
use flatsam_factors::testing::{check_factor_jacobians, compare_matrices, numerical_jacobian};
use flatsam_factors::{Factor, FactorError, Huber, Key, LinearizedFactor, Pose2, Values};

// ---------------------------------------------------------------------------------------------
// preintegration

#[test]
fn preintegration_formula_is_the_first_order_composition() {
    // Log((ΔΔδ)⁻¹ · Δ Exp(e1) δ Exp(e2)) ≈ Ad(δ⁻¹) e1 + e2
    let big = Pose2::new(1.0, -2.0, 0.7);
    let small = Pose2::new(0.4, 0.1, -2.2);
    let both = big.compose(&small);
    let num = numerical_jacobian(
        |d| {
            let e1 = Pose2::exp(&Vector3::new(d[0], d[1], d[2]));
            let e2 = Pose2::exp(&Vector3::new(d[3], d[4], d[5]));
            local(&both, &big.compose(&e1).compose(&small).compose(&e2))
        },
        6,
        1e-6,
    );
    let mut want = DMatrix::zeros(3, 6);
    want.view_mut((0, 0), (3, 3))
        .copy_from(&dm(&small.inverse().adjoint()));
    want.view_mut((0, 3), (3, 3))
        .copy_from(&DMatrix::identity(3, 3));
    compare_matrices("[Ad(δ⁻¹) | I]", &want, &num, 1e-8).unwrap();
}

/// A wiggly path of wheel increments.
fn wheel_path(dd: &DiffDrive, n: usize) -> Vec<OdometryIncrement> {
    (0..n)
        .map(|k| {
            let th = 0.25 * ((k as f64) * 0.9).sin();
            let (pl, pr) = wheels_for(0.1 + 0.05 * (k % 3) as f64, th);
            dd.increment(pl, pr).unwrap()
        })
        .collect()
}

#[test]
fn preintegration_composes_and_matches_monte_carlo() {
    let mut p = diff_drive_params();
    p.k_left = 2e-5;
    p.k_right = 2e-5;
    p.floor_sigmas = [2e-4, 5e-4, 2e-4];
    let dd = DiffDrive::try_new(p).unwrap();
    let incs = wheel_path(&dd, 20);
    let mut pre = OdometryPreintegrator::new();
    let mut composed = OdometryIncrement::identity();
    for inc in &incs {
        pre.integrate_timed(inc, 0.05).unwrap();
        composed = composed.compose(inc);
    }
    let want = incs
        .iter()
        .fold(Pose2::identity(), |a, i| a.compose(&i.delta));
    let got = pre.increment();
    assert!(pose_close(&got.delta, &want, 1e-12));
    assert!((got.covariance - composed.covariance).amax() < 1e-15);
    assert_eq!(pre.count(), 20);
    assert!((pre.elapsed() - 1.0).abs() < 1e-12);
    let dist: f64 = incs.iter().map(|i| i.delta.log().xy().norm()).sum();
    let rot: f64 = incs.iter().map(|i| i.delta.theta().abs()).sum();
    assert!((pre.distance() - dist).abs() < 1e-12 && (pre.rotation() - rot).abs() < 1e-12);
    assert!(pre.distance() > 2.0);

    // Monte Carlo: compose the noisy increments
    let roots: Vec<Matrix3<f64>> = incs.iter().map(|i| sqrt_psd(&i.covariance)).collect();
    let mut rng = Rng::new(2024);
    let samples: Vec<Vector3<f64>> = (0..20_000)
        .map(|_| {
            let noisy = incs
                .iter()
                .zip(&roots)
                .fold(Pose2::identity(), |a, (i, s)| {
                    a.compose(&i.delta)
                        .compose(&Pose2::exp(&gaussian3(&mut rng, s)))
                });
            got.delta.between(&noisy).log()
        })
        .collect();
    assert_cov_close(
        "preintegrated",
        &sample_covariance(&samples),
        &got.covariance,
        0.05,
    );

    // take resets
    let taken = pre.take();
    assert_eq!(taken, got);
    assert!(pre.is_empty());
    assert_eq!(pre.increment(), OdometryIncrement::identity());
    assert_eq!(
        (pre.distance(), pre.rotation(), pre.elapsed()),
        (0.0, 0.0, 0.0)
    );
}

#[test]
fn lateral_error_grows_fastest_on_a_straight_line() {
    // CS283: odometry errors perpendicular to the motion grow much faster than along it.
    let dd = DiffDrive::try_new(DiffDriveParams::symmetric(0.1, 0.4)).unwrap();
    let mut pre = OdometryPreintegrator::new();
    let step = dd.increment(1.0, 1.0).unwrap(); // 10 cm straight ahead
    let mut lateral = Vec::new();
    for k in 1..=100 {
        pre.integrate(&step).unwrap();
        if k % 25 == 0 {
            lateral.push(pre.covariance()[(1, 1)]);
        }
    }
    let c = pre.covariance();
    assert!(c[(1, 1)] > 10.0 * c[(0, 0)], "{c}");
    // ~L³: doubling the distance multiplies the lateral variance by about 8
    let ratio = lateral[3] / lateral[1];
    assert!(ratio > 6.0 && ratio < 9.0, "ratio {ratio}");
}

#[test]
fn preintegrator_rejects_bad_input_without_change() {
    let mut pre = OdometryPreintegrator::new();
    let good = TwistModel::default().increment(0.5, 0.1, 0.1).unwrap();
    pre.integrate(&good).unwrap();
    let before = pre.clone();
    let mut bad = good;
    bad.covariance[(0, 0)] = f64::NAN;
    assert!(pre.integrate(&bad).is_err());
    let mut indefinite = good;
    indefinite.covariance[(1, 1)] = -1.0;
    assert!(pre.integrate(&indefinite).is_err());
    assert!(pre.integrate_timed(&good, -0.1).is_err());
    assert!(pre.advance_time(f64::NAN).is_err());
    assert_eq!(pre, before);
    assert!(OdometryIncrement::new(good.delta, indefinite.covariance).is_err());
}

// ---------------------------------------------------------------------------------------------
// keyframes

#[test]
fn keyframe_selector_triggers() {
    let s = KeyframeSelector::default();
    assert_eq!(
        (s.min_distance, s.min_rotation, s.max_interval),
        (0.5, 0.5, None)
    );
    assert_eq!(s.reason(0.49, 0.49, Some(1e6)), None);
    assert_eq!(s.reason(0.5, 0.0, None), Some(KeyframeReason::Distance));
    assert_eq!(s.reason(0.1, 0.6, None), Some(KeyframeReason::Rotation));
    assert_eq!(s.reason(0.7, 0.6, None), Some(KeyframeReason::Distance));
    assert!(!s.is_due(f64::NAN, f64::NAN, None));

    let timed = KeyframeSelector::new(1.0, f64::INFINITY, Some(2.0)).unwrap();
    assert_eq!(timed.reason(0.1, 10.0, Some(1.9)), None);
    assert_eq!(
        timed.reason(0.1, 0.0, Some(2.0)),
        Some(KeyframeReason::Interval)
    );
    assert_eq!(timed.reason(0.1, 0.0, None), None);

    // on a preintegrator: 12.5 cm steps at 8 Hz (binary-exact sums)
    let m = TwistModel::default();
    let step = m.increment(1.0, 0.0, 0.125).unwrap();
    let mut pre = OdometryPreintegrator::new();
    let mut n = 0;
    while !s.is_due_for(&pre) {
        pre.integrate_timed(&step, 0.125).unwrap();
        n += 1;
    }
    assert_eq!(n, 4);
    assert_eq!(s.reason_for(&pre), Some(KeyframeReason::Distance));
    // turning in place
    pre.reset();
    let spin = m.increment(0.0, 1.0, 0.1).unwrap();
    for _ in 0..6 {
        pre.integrate_timed(&spin, 0.1).unwrap();
    }
    assert_eq!(s.reason_for(&pre), Some(KeyframeReason::Rotation));
    // standing still, with a time trigger
    pre.reset();
    let still = m.increment(0.0, 0.0, 0.1).unwrap();
    for _ in 0..25 {
        pre.integrate_timed(&still, 0.1).unwrap();
    }
    assert!(!s.is_due_for(&pre));
    assert_eq!(timed.reason_for(&pre), Some(KeyframeReason::Interval));

    for bad in [
        KeyframeSelector::new(0.0, 0.5, None),
        KeyframeSelector::new(0.5, -1.0, None),
        KeyframeSelector::new(f64::NAN, 0.5, None),
        KeyframeSelector::new(0.5, 0.5, Some(0.0)),
    ] {
        assert!(matches!(bad, Err(FactorError::InvalidParameter(_))));
    }
}

// ---------------------------------------------------------------------------------------------
// the factor

#[test]
fn odometry_factor_jacobians_and_noise() {
    let dd = DiffDrive::try_new(DiffDriveParams::symmetric(0.1, 0.4)).unwrap();
    let mut pre = OdometryPreintegrator::new();
    for inc in wheel_path(&dd, 8) {
        pre.integrate(&inc).unwrap();
    }
    let inc = pre.increment();
    let (i, j) = (Key::pose(3), Key::pose(4));
    let f = OdometryFactor::new(i, j, &inc).unwrap();
    assert_eq!(f.keys(), &[i, j]);
    assert_eq!(f.dim(), 3);
    // the noise model is the increment's covariance
    let cov = f.noise().covariance();
    assert!((cov - dm(&inc.covariance)).amax() < 1e-9 * inc.covariance.amax());

    let x0 = Pose2::new(1.0, 2.0, -0.4);
    let mut v = Values::new();
    v.insert(i, x0).unwrap();
    v.insert(j, x0.compose(&inc.delta)).unwrap();
    assert!(f.error(&v).unwrap() < 1e-18);
    v.set(
        j,
        x0.compose(&inc.delta)
            .retract(&Vector3::new(0.05, -0.03, 0.1)),
    );
    check_factor_jacobians(&f, &v, 1e-6).unwrap();
    // a robust kernel: IRLS scales the whitened residual and Jacobians by √w(e)
    let r = OdometryFactor::robust(i, j, &inc, Huber(1.0)).unwrap();
    let wide = OdometryFactor::robust(i, j, &inc, Huber(1e6)).unwrap();
    let far = [
        (Pose2::new(-3.0, 0.5, 2.9), Pose2::new(1.0, 1.0, -2.9)),
        (
            x0,
            x0.compose(&inc.delta)
                .retract(&Vector3::new(0.05, -0.03, 0.1)),
        ),
    ];
    for (a, b) in far {
        v.set(i, a);
        v.set(j, b);
        check_factor_jacobians(&f, &v, 1e-6).unwrap();
        check_factor_jacobians(&wide, &v, 1e-6).unwrap();
        assert!(r.error(&v).unwrap() < f.error(&v).unwrap());
        let (mut lf, mut lr) = (LinearizedFactor::default(), LinearizedFactor::default());
        f.linearize(&v, &mut lf).unwrap();
        r.linearize(&v, &mut lr).unwrap();
        let sw = lr.residual.norm() / lf.residual.norm();
        assert!(sw < 1.0);
        for k in 0..2 {
            let want = &lf.jacobians[k] * sw;
            compare_matrices("robust Jacobian", &lr.jacobians[k], &want, 1e-12).unwrap();
        }
    }
}

#[test]
fn odometry_factor_rejects_singular_covariance() {
    let mut p = diff_drive_params();
    p.floor_sigmas = [0.0; 3];
    let inc = DiffDrive::try_new(p).unwrap().increment(3.0, 3.5).unwrap();
    assert!(matches!(
        OdometryFactor::new(Key::pose(0), Key::pose(1), &inc),
        Err(FactorError::NotPositiveDefinite)
    ));
    assert!(matches!(
        OdometryFactor::new(Key::pose(0), Key::pose(1), &OdometryIncrement::identity()),
        Err(FactorError::NotPositiveDefinite)
    ));
    let mut asym = TwistModel::default().increment(0.5, 0.2, 0.1).unwrap();
    assert!(OdometryFactor::new(Key::pose(0), Key::pose(1), &asym).is_ok());
    asym.covariance[(0, 1)] += 1e-3;
    assert!(OdometryFactor::new(Key::pose(0), Key::pose(1), &asym).is_err());
    let mut nan = asym;
    nan.delta = Pose2::new(f64::NAN, 0.0, 0.0);
    assert!(OdometryFactor::new(Key::pose(0), Key::pose(1), &nan).is_err());
    assert!(check_covariance(&Matrix3::identity(), true).is_ok());
}

// ---------------------------------------------------------------------------------------------
// parameters and inputs

#[test]
fn invalid_parameters_are_errors() {
    let ok = diff_drive_params();
    let mut cases = Vec::new();
    let mut p = ok;
    p.wheel_radius_left = -0.1;
    cases.push(p);
    let mut p = ok;
    p.wheel_radius_right = 0.0;
    cases.push(p);
    let mut p = ok;
    p.axle_length = 0.0;
    cases.push(p);
    let mut p = ok;
    p.axle_length = f64::NAN;
    cases.push(p);
    let mut p = ok;
    p.k_left = -1e-4;
    cases.push(p);
    let mut p = ok;
    p.ticks_per_revolution = Some(0.0);
    cases.push(p);
    let mut p = ok;
    p.floor_sigmas[1] = -1.0;
    cases.push(p);
    for p in cases {
        assert!(
            matches!(DiffDrive::try_new(p), Err(FactorError::InvalidParameter(_))),
            "{p:?}"
        );
    }
    assert!(TwistModel::try_new(TwistParams {
        alpha_vw: -0.1,
        ..TwistParams::default()
    })
    .is_err());
    assert!(TwistModel::try_new(TwistParams {
        sigma_w0: f64::INFINITY,
        ..TwistParams::default()
    })
    .is_err());
    assert!(PoseOdometryModel::try_new(PoseOdometryParams {
        heading_per_meter: -1.0,
        ..PoseOdometryParams::default()
    })
    .is_err());
    assert!(PoseOdometryModel::try_new(PoseOdometryParams::default()).is_ok());
    assert!(TwistModel::try_new(TwistParams::default()).unwrap() == TwistModel::default());

    // bad inputs are errors, not panics or NaN increments
    let dd = DiffDrive::try_new(ok).unwrap();
    assert!(matches!(
        dd.increment(f64::NAN, 0.0),
        Err(FactorError::NonFinite(_))
    ));
    let m = TwistModel::default();
    assert!(m.increment(1.0, f64::INFINITY, 0.1).is_err());
    assert!(matches!(
        m.increment(1.0, 0.0, -0.1),
        Err(FactorError::InvalidParameter(_))
    ));
    assert!(m.increment(1.0, 0.0, 0.0).unwrap().is_positive_definite());
    let pm = PoseOdometryModel::default();
    assert!(pm
        .increment(&Pose2::new(f64::NAN, 0.0, 0.0), &Pose2::identity())
        .is_err());
    assert!(pm
        .increment(&Pose2::identity(), &Pose2::new(0.0, f64::INFINITY, 0.0))
        .is_err());
}
