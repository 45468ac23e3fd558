//! The odometry models against numerical differentiation and Monte Carlo: the arc, the
//! differential drive, the twist model and pose odometry.

mod odometry_common;
use odometry_common::*;

use flatsam_factors::nalgebra::{DMatrix, Matrix3, Vector3};
use flatsam_factors::odometry::arc::{self, ArcCoefficients};
use flatsam_factors::odometry::{
    DiffDrive, PoseOdometryModel, PoseOdometryParams, TwistModel, TwistParams,
};
use flatsam_factors::testing::Rng;
use flatsam_factors::testing::{compare_matrices, numerical_jacobian};
use flatsam_factors::{FactorError, Pose2};

// ---------------------------------------------------------------------------------------------
// the arc

#[test]
fn arc_matches_pose2_exp_and_right_jacobian() {
    for &th in &TURNS {
        for s in [0.0, 0.4, -1.3] {
            let a = arc::arc_pose(s, th);
            let b = Pose2::exp(&Vector3::new(s, 0.0, th));
            assert!(pose_close(&a, &b, 1e-14), "θ = {th}: {a:?} vs {b:?}");
            let xi = Vector3::new(s, 0.3 * s - 0.2, th);
            let jr = arc::right_jacobian(&xi);
            compare_matrices("J_r", &dm(&jr), &dm(&Pose2::right_jacobian(&xi)), 1e-10).unwrap();
            // and against numerical differentiation: Exp(ξ)⁻¹ Exp(ξ + δ) ≈ Exp(J_r δ)
            let e = arc::exp(&xi);
            let num = numerical_jacobian(
                |d| local(&e, &arc::exp(&(xi + Vector3::new(d[0], d[1], d[2])))),
                3,
                1e-6,
            );
            compare_matrices("J_r numerical", &dm(&jr), &num, 1e-8).unwrap();
            let num = numerical_jacobian(
                |d| local(&arc::arc_pose(s, th), &arc::arc_pose(s + d[0], th + d[1])),
                2,
                1e-6,
            );
            compare_matrices("J_arc", &dm(&arc::arc_jacobian(s, th)), &num, 1e-8).unwrap();
        }
    }
}

#[test]
fn arc_coefficients_are_continuous_across_their_branches() {
    // the series / closed-form switches at 1e-4 (sinc) and 0.1 (C), and θ = 0
    for t in [1e-4, 2e-4, 0.1, 0.2] {
        let lo = ArcCoefficients::new(t * (1.0 - 1e-13));
        let hi = ArcCoefficients::new(t * (1.0 + 1e-13));
        for (a, b) in [(lo.a, hi.a), (lo.b, hi.b), (lo.c, hi.c), (lo.d, hi.d)] {
            // a jump would show above the change of a smooth function (|derivative| < 1)
            assert!(
                (a - b).abs() < 1e-15 + 2e-13 * t,
                "θ = {t}: {lo:?} vs {hi:?}"
            );
        }
    }
    let z = ArcCoefficients::new(0.0);
    assert_eq!((z.a, z.b, z.c, z.d), (1.0, 0.0, 0.0, 0.5));
    // against the Taylor series at small θ (truncation below 10⁻¹⁹ here)
    let t: f64 = 3e-3;
    let k = ArcCoefficients::new(t);
    let (t2, t4) = (t * t, t.powi(4));
    assert!((k.a - (1.0 - t2 / 6.0 + t4 / 120.0)).abs() < 3e-16);
    assert!((k.b - t * (0.5 - t2 / 24.0 + t4 / 720.0)).abs() < 1e-18);
    assert!((k.c - t * (1.0 / 6.0 - t2 / 120.0 + t4 / 5040.0)).abs() < 1e-18);
    assert!((k.d - (0.5 - t2 / 24.0 + t4 / 720.0)).abs() < 3e-16);
}

// ---------------------------------------------------------------------------------------------
// differential drive

#[test]
fn diff_drive_motion_is_the_exact_arc() {
    let dd = DiffDrive::try_new(diff_drive_params()).unwrap();
    for &th in &TURNS {
        let (pl, pr) = wheels_for(0.6, th);
        let (s, t) = dd.arc(pl, pr);
        assert!((s - 0.6).abs() < 1e-14 && (t - th).abs() < 1e-14);
        let want = Pose2::exp(&Vector3::new(0.6, 0.0, th));
        assert!(pose_close(&dd.delta(pl, pr), &want, 1e-14));
    }
    // right wheel faster: a left (positive) turn
    assert!(dd.delta(1.0, 2.0).theta() > 0.0);
    // both wheels backwards: negative x
    assert!(dd.delta(-1.0, -1.0).x() < 0.0);
}

#[test]
fn diff_drive_jacobians_match_numerical() {
    let params = diff_drive_params();
    let dd = DiffDrive::try_new(params).unwrap();
    for &th in &TURNS {
        for s in [0.5, -0.2, 0.0] {
            let (pl, pr) = wheels_for(s, th);
            let d0 = dd.delta(pl, pr);
            let num = numerical_jacobian(|d| local(&d0, &dd.delta(pl + d[0], pr + d[1])), 2, 1e-6);
            compare_matrices(
                &format!("wheels, s = {s}, θ = {th}"),
                &dm(&dd.jacobian_wheels(pl, pr)),
                &num,
                1e-8,
            )
            .unwrap();
            let num = numerical_jacobian(
                |d| {
                    let mut p = params;
                    p.wheel_radius_left += d[0];
                    p.wheel_radius_right += d[1];
                    p.axle_length += d[2];
                    local(&d0, &DiffDrive::try_new(p).unwrap().delta(pl, pr))
                },
                3,
                1e-6,
            );
            compare_matrices(
                &format!("params, s = {s}, θ = {th}"),
                &dm(&dd.jacobian_params(pl, pr)),
                &num,
                1e-8,
            )
            .unwrap();
        }
    }
}

#[test]
fn diff_drive_straight_line_limit_is_continuous() {
    let mut p = diff_drive_params();
    p.wheel_radius_left = p.wheel_radius_right;
    let dd = DiffDrive::try_new(p).unwrap();
    let b = p.axle_length;
    let r = p.wheel_radius_right;
    let phi = 7.0;
    // Δθ = 0 exactly, and Δθ = 1e-12
    let straight = dd.increment(phi, phi).unwrap();
    let dphi = 1e-12 * b / r;
    let bent = dd.increment(phi - 0.5 * dphi, phi + 0.5 * dphi).unwrap();
    assert_eq!(straight.delta.theta(), 0.0);
    assert!(pose_close(&straight.delta, &bent.delta, 1e-12));
    let scale = straight.covariance.amax();
    assert!((straight.covariance - bent.covariance).amax() < 1e-10 * scale);
    let (j0, j1) = (
        dd.jacobian_wheels(phi, phi),
        dd.jacobian_wheels(phi - 0.5 * dphi, phi + 0.5 * dphi),
    );
    assert!((j0 - j1).amax() < 1e-11);
    // the straight line's known Jacobian: ε_y = s/2 · dθ
    let s = r * phi;
    assert!((j0[(1, 1)] - 0.5 * s * r / b).abs() < 1e-14);
    assert!((j0[(0, 0)] - 0.5 * r).abs() < 1e-15);
}

#[test]
fn diff_drive_covariance_matches_monte_carlo() {
    let dd = DiffDrive::try_new(diff_drive_params()).unwrap();
    let mut rng = Rng::new(7);
    for (s, th) in [(0.3, 0.1), (0.5, 0.0), (0.2, 3.0), (-0.4, -1.2)] {
        let (pl, pr) = wheels_for(s, th);
        let inc = dd.increment(pl, pr).unwrap();
        let sw = dd.wheel_covariance(pl, pr);
        let (sl, sr) = (sw[(0, 0)].sqrt(), sw[(1, 1)].sqrt());
        let samples: Vec<Vector3<f64>> = (0..20_000)
            .map(|_| {
                let d = dd.delta(pl + sl * rng.normal(), pr + sr * rng.normal());
                inc.delta.between(&d).log()
            })
            .collect();
        assert_cov_close(
            &format!("diff drive s = {s}, θ = {th}"),
            &sample_covariance(&samples),
            &inc.covariance,
            0.05,
        );
    }
}

#[test]
fn diff_drive_noise_terms_and_ticks() {
    let mut p = diff_drive_params();
    let dd = DiffDrive::try_new(p).unwrap();
    // quantisation: (2π r / N)² / 12 per wheel
    let (ql, qr) = dd.quantisation_variances();
    let w = |r: f64| 2.0 * std::f64::consts::PI * r / 2048.0;
    assert!((ql - w(0.098).powi(2) / 12.0).abs() < 1e-18);
    assert!((qr - w(0.1).powi(2) / 12.0).abs() < 1e-18);
    // at rest only the quantisation remains; travel adds k·|Δs| (in m², i.e. /r² in rad²)
    let rest = dd.wheel_covariance(0.0, 0.0);
    assert!((rest[(0, 0)] - ql / 0.098f64.powi(2)).abs() < 1e-15);
    let moving = dd.wheel_covariance(-10.0, 10.0);
    assert!((moving[(1, 1)] * 0.01 - (1.5e-4 * 1.0 + qr)).abs() < 1e-15);
    assert!((moving[(0, 0)] * 0.098f64.powi(2) - (2e-4 * 0.98 + ql)).abs() < 1e-15);
    // ticks are angles
    let a = dd.increment_from_ticks(1000, 1200).unwrap();
    let k = 2.0 * std::f64::consts::PI / 2048.0;
    let b = dd.increment(1000.0 * k, 1200.0 * k).unwrap();
    assert_eq!(a, b);
    // without a floor two wheels give a rank-2 covariance, with one it is definite
    assert!(!a.is_positive_definite());
    p.floor_sigmas = [1e-4; 3];
    let inc = DiffDrive::try_new(p).unwrap().increment(1.0, 1.2).unwrap();
    assert!(inc.is_positive_definite());
    // no tick count: ticks are an error
    p.ticks_per_revolution = None;
    let dd = DiffDrive::try_new(p).unwrap();
    assert_eq!(dd.quantisation_variances(), (0.0, 0.0));
    assert!(matches!(
        dd.increment_from_ticks(1, 1),
        Err(FactorError::InvalidParameter(_))
    ));
}

// ---------------------------------------------------------------------------------------------
// twist

#[test]
fn twist_jacobians_match_numerical() {
    let m = TwistModel::try_new(TwistParams {
        sigma_dt: 0.01,
        ..TwistParams::default()
    })
    .unwrap();
    let dt = 0.5;
    let omegas: Vec<f64> = TURNS
        .iter()
        .map(|t| t / dt)
        .chain([std::f64::consts::PI / dt, -std::f64::consts::PI / dt])
        .collect();
    for &w in &omegas {
        for v in [0.8, -0.3, 0.0] {
            let d0 = m.delta(v, w, dt);
            let num = numerical_jacobian(|d| local(&d0, &m.delta(v + d[0], w + d[1], dt)), 2, 1e-6);
            compare_matrices(
                &format!("twist v = {v}, ω = {w}"),
                &dm(&m.jacobian_twist(v, w, dt)),
                &num,
                1e-8,
            )
            .unwrap();
            let num = numerical_jacobian(|d| local(&d0, &m.delta(v, w, dt + d[0])), 1, 1e-6);
            let jt = m.jacobian_dt(v, w, dt);
            compare_matrices(
                "dt",
                &DMatrix::from_column_slice(3, 1, jt.as_slice()),
                &num,
                1e-8,
            )
            .unwrap();
            assert!(pose_close(
                &d0,
                &Pose2::exp(&Vector3::new(v * dt, 0.0, w * dt)),
                1e-14
            ));
        }
    }
}

#[test]
fn twist_straight_line_limit_is_continuous() {
    let m = TwistModel::default();
    let a = m.increment(0.7, 0.0, 0.1).unwrap();
    let b = m.increment(0.7, 1e-11, 0.1).unwrap();
    assert!(pose_close(&a.delta, &b.delta, 1e-12));
    assert!((a.covariance - b.covariance).amax() < 1e-12 * a.covariance.amax());
    assert_eq!(a.delta.y(), 0.0);
    assert!((a.delta.x() - 0.07).abs() < 1e-16);
}

#[test]
fn twist_covariance_matches_monte_carlo() {
    let params = TwistParams {
        alpha_vv: 0.002,
        alpha_vw: 0.0005,
        alpha_wv: 0.0005,
        alpha_ww: 0.001,
        sigma_v0: 0.005,
        sigma_w0: 0.005,
        sigma_dt: 0.004,
        floor_sigmas: [0.0; 3],
    };
    let m = TwistModel::try_new(params).unwrap();
    let mut rng = Rng::new(11);
    for (v, w, dt) in [
        (0.5, 0.0, 0.2),
        (0.8, 0.6, 0.1),
        (0.3, 3.0, 1.0),
        (-0.4, -2.9, 1.0),
    ] {
        let inc = m.increment(v, w, dt).unwrap();
        let tc = m.twist_covariance(v, w);
        let (sv, sw) = (tc[(0, 0)].sqrt(), tc[(1, 1)].sqrt());
        let samples: Vec<Vector3<f64>> = (0..20_000)
            .map(|_| {
                let d = m.delta(
                    v + sv * rng.normal(),
                    w + sw * rng.normal(),
                    dt + params.sigma_dt * rng.normal(),
                );
                inc.delta.between(&d).log()
            })
            .collect();
        assert_cov_close(
            &format!("twist v = {v}, ω = {w}, dt = {dt}"),
            &sample_covariance(&samples),
            &inc.covariance,
            0.05,
        );
    }
    // the noise model itself
    let p = TwistParams::default();
    let c = TwistModel::default().twist_covariance(1.0, 2.0);
    assert!((c[(0, 0)] - (p.alpha_vv + 4.0 * p.alpha_vw + p.sigma_v0.powi(2))).abs() < 1e-15);
    assert!((c[(1, 1)] - (p.alpha_wv + 4.0 * p.alpha_ww + p.sigma_w0.powi(2))).abs() < 1e-15);
}

// ---------------------------------------------------------------------------------------------
// odometry poses

#[test]
fn pose_odometry_increment_and_covariance() {
    let m = PoseOdometryModel::default();
    let from = Pose2::new(10.0, -3.0, 2.5);
    let to = from.compose(&Pose2::exp(&Vector3::new(0.4, 0.0, 0.3)));
    let inc = m.increment(&from, &to).unwrap();
    assert!(pose_close(&inc.delta, &from.between(&to), 1e-14));
    assert!(inc.is_positive_definite());
    // at rest: just the floors, still definite
    let rest = m.increment(&from, &from).unwrap();
    assert!(rest.is_positive_definite());
    assert!((rest.covariance - Matrix3::from_diagonal_element(1e-8)).amax() < 1e-20);
    // grows with distance and rotation
    let far = m
        .increment(
            &from,
            &from.compose(&Pose2::exp(&Vector3::new(0.8, 0.0, 0.3))),
        )
        .unwrap();
    assert!(far.covariance[(0, 0)] > inc.covariance[(0, 0)]);
    let turn = m
        .increment(
            &from,
            &from.compose(&Pose2::exp(&Vector3::new(0.4, 0.0, 0.9))),
        )
        .unwrap();
    assert!(turn.covariance[(2, 2)] > inc.covariance[(2, 2)]);
    // the twist of a pair of readings
    let v = m.velocity(&from, &to, 0.1).unwrap();
    assert!((v - Vector3::new(4.0, 0.0, 3.0)).amax() < 1e-12);
    assert!(m.velocity(&from, &to, 0.0).is_err());
}

#[test]
fn pose_odometry_covariance_matches_monte_carlo() {
    let m = PoseOdometryModel::try_new(PoseOdometryParams {
        along_per_meter: 0.002,
        heading_per_radian: 0.004,
        ..PoseOdometryParams::default()
    })
    .unwrap();
    let mut rng = Rng::new(3);
    for xi in [
        Vector3::new(0.5, 0.0, 0.0),
        Vector3::new(0.4, 0.02, 0.5),
        Vector3::new(0.1, 0.0, 2.8),
    ] {
        let delta = Pose2::exp(&xi);
        let inc = m.increment_from_delta(&delta).unwrap();
        let s = sqrt_psd(&m.twist_covariance(&xi));
        let samples: Vec<Vector3<f64>> = (0..20_000)
            .map(|_| {
                delta
                    .between(&Pose2::exp(&(xi + gaussian3(&mut rng, &s))))
                    .log()
            })
            .collect();
        assert_cov_close(
            &format!("pose odometry ξ = {xi:?}"),
            &sample_covariance(&samples),
            &inc.covariance,
            0.05,
        );
    }
}
