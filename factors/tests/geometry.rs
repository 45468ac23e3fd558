//! Lie laws and analytic Jacobians of the geometry types, checked numerically through the public
//! `testing` module.

use flatsam_factors::nalgebra::{DMatrix, Vector2, Vector3};
use flatsam_factors::testing::{
    check_group_jacobian, check_lie_group_laws, check_variable_laws, compare_matrices,
    numerical_jacobian,
};
use flatsam_factors::{wrap_angle, Line2, Point2, Pose2, Rot2, Variable};
use std::f64::consts::PI;

fn poses() -> Vec<Pose2> {
    vec![
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(1.0, -2.0, 0.3),
        Pose2::new(-3.5, 0.7, -2.9),
        Pose2::new(10.0, 4.0, PI - 1e-3),
        Pose2::new(0.2, 0.1, 1e-9),
    ]
}

fn dm<const R: usize, const C: usize>(
    m: &flatsam_factors::nalgebra::SMatrix<f64, R, C>,
) -> DMatrix<f64> {
    DMatrix::from_column_slice(R, C, m.as_slice())
}

#[test]
fn group_laws() {
    check_lie_group_laws(&poses(), &[0.3, -0.2, 1.1], 1e-12).unwrap();
    let rots: Vec<Rot2> = [0.0, 0.5, -3.0, 3.1]
        .iter()
        .map(|a| Rot2::from_angle(*a))
        .collect();
    check_lie_group_laws(&rots, &[0.7], 1e-12).unwrap();
    let pts = vec![Point2::new(1.0, 2.0), Point2::new(-3.0, 0.5)];
    check_lie_group_laws(&pts, &[0.1, 0.2], 1e-12).unwrap();
}

#[test]
fn exp_log_near_zero_and_pi() {
    for w in [0.0, 1e-12, 1e-7, 1e-4, 0.5, PI - 1e-6, -PI + 1e-6] {
        let v = Vector3::new(0.3, -0.4, w);
        let back = Pose2::exp(&v).log();
        assert!((back - v).amax() < 1e-10, "w = {w}: {back}");
    }
}

#[test]
fn pose_jacobians() {
    let ps = poses();
    for a in &ps {
        for b in &ps {
            let (_, ja, jb) = a.compose_with_jacobians(b);
            check_group_jacobian("compose/a", |x: &Pose2| x.compose(b), a, &dm(&ja), 1e-6).unwrap();
            check_group_jacobian("compose/b", |x: &Pose2| a.compose(x), b, &dm(&jb), 1e-6).unwrap();
            let (_, ja, jb) = a.between_with_jacobians(b);
            check_group_jacobian("between/a", |x: &Pose2| x.between(b), a, &dm(&ja), 1e-6).unwrap();
            check_group_jacobian("between/b", |x: &Pose2| a.between(x), b, &dm(&jb), 1e-6).unwrap();
        }
        let (_, ji) = a.inverse_with_jacobian();
        check_group_jacobian("inverse", |x: &Pose2| x.inverse(), a, &dm(&ji), 1e-6).unwrap();
    }
}

#[test]
fn right_jacobian_and_inverse() {
    for v in [
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(1.0, -0.5, 0.8),
        Vector3::new(-2.0, 3.0, -2.5),
        Vector3::new(0.3, 0.2, 1e-7),
    ] {
        let jr = Pose2::right_jacobian(&v);
        // Exp(v + d) ≈ Exp(v) Exp(Jr d)
        let x = Pose2::exp(&v);
        let num = numerical_jacobian(
            |d| {
                let p = Pose2::exp(&(v + Vector3::new(d[0], d[1], d[2])));
                let l = x.between(&p).log();
                flatsam_factors::nalgebra::DVector::from_column_slice(l.as_slice())
            },
            3,
            1e-6,
        );
        compare_matrices("Jr", &dm(&jr), &num, 1e-6).unwrap();
        let prod = jr * Pose2::right_jacobian_inverse(&v);
        assert!((prod - flatsam_factors::nalgebra::Matrix3::identity()).amax() < 1e-10);
    }
}

#[test]
fn point_actions() {
    let p = Point2::new(2.0, -1.5);
    for x in poses() {
        let (_, jx, jp) = x.transform_from_with_jacobians(&p);
        let num = numerical_jacobian(
            |d| {
                let q = Variable::retract(&x, d).transform_from(&p);
                flatsam_factors::nalgebra::DVector::from_column_slice(q.as_slice())
            },
            3,
            1e-6,
        );
        compare_matrices("transform_from/pose", &dm(&jx), &num, 1e-6).unwrap();
        compare_matrices("transform_from/point", &dm(&jp), &dm(&x.r.matrix()), 1e-12).unwrap();
        let (_, jx, jp) = x.transform_to_with_jacobians(&p);
        let num = numerical_jacobian(
            |d| {
                let q = Variable::retract(&x, d).transform_to(&p);
                flatsam_factors::nalgebra::DVector::from_column_slice(q.as_slice())
            },
            3,
            1e-6,
        );
        compare_matrices("transform_to/pose", &dm(&jx), &num, 1e-6).unwrap();
        let num = numerical_jacobian(
            |d| {
                let q = x.transform_to(&(p + Vector2::new(d[0], d[1])));
                flatsam_factors::nalgebra::DVector::from_column_slice(q.as_slice())
            },
            2,
            1e-6,
        );
        compare_matrices("transform_to/point", &dm(&jp), &num, 1e-6).unwrap();
        // round trip
        assert!((x.transform_to(&x.transform_from(&p)) - p).amax() < 1e-12);
    }
}

#[test]
fn rot2_actions() {
    let r = Rot2::from_angle(0.8);
    let p = Point2::new(1.0, 2.0);
    let (_, jr, _) = r.rotate_with_jacobians(&p);
    let num = numerical_jacobian(
        |d| {
            flatsam_factors::nalgebra::DVector::from_column_slice(
                r.retract(d[0]).rotate(&p).as_slice(),
            )
        },
        1,
        1e-6,
    );
    compare_matrices("rotate", &dm(&jr), &num, 1e-6).unwrap();
    let (_, jr, _) = r.unrotate_with_jacobians(&p);
    let num = numerical_jacobian(
        |d| {
            flatsam_factors::nalgebra::DVector::from_column_slice(
                r.retract(d[0]).unrotate(&p).as_slice(),
            )
        },
        1,
        1e-6,
    );
    compare_matrices("unrotate", &dm(&jr), &num, 1e-6).unwrap();
    assert!((r.between(&Rot2::from_angle(-2.0)).angle() - wrap_angle(-2.8)).abs() < 1e-12);
}

#[test]
fn variable_laws() {
    for x in poses() {
        check_variable_laws(&x, &[0.1, -0.2, 0.3], 1e-9).unwrap();
    }
    check_variable_laws(&Point2::new(1.0, 2.0), &[0.5, -0.5], 1e-12).unwrap();
    check_variable_laws(&Rot2::from_angle(3.0), &[0.2], 1e-12).unwrap();
    check_variable_laws(&Line2::new(0.4, 2.0), &[0.1, 0.3], 1e-12).unwrap();
    // anchored far from the foot point, and a step that flips the canonical form
    let far = Line2::new(0.4, 2.0).anchored_at(&Point2::new(-150.0, 320.0));
    check_variable_laws(&far, &[0.1, 0.3], 1e-9).unwrap();
    check_variable_laws(&Line2::new(0.4, 0.1), &[0.2, -0.3], 1e-12).unwrap();
}

#[test]
fn an_anchored_line_turns_about_its_anchor() {
    let l = Line2::new(1.1, 40.0).anchored_at(&Point2::new(200.0, -80.0));
    let a = l.anchor_point();
    assert!(l.signed_distance(&a).abs() < 1e-9);
    // a pure turn keeps the anchor on the line; a pure shift moves every point by the same
    let turned = l.retract(&flatsam_factors::nalgebra::Vector2::new(0.3, 0.0));
    assert!(turned.signed_distance(&a).abs() < 1e-9);
    // (turned about a far anchor, the line may pass the origin: its canonical form then flips)
    let da = wrap_angle(turned.alpha() - 1.4).abs();
    assert!(da < 1e-12 || (da - PI).abs() < 1e-12, "{turned:?}");
    let shifted = l.retract(&flatsam_factors::nalgebra::Vector2::new(0.0, 0.25));
    assert!((shifted.signed_distance(&a) + 0.25).abs() < 1e-9);
    assert!((shifted.rho() - 40.25).abs() < 1e-9);
    // the tangent Jacobian of (α, ρ) against the numerical one
    let num = numerical_jacobian(
        |d| {
            let m = l.retract(&flatsam_factors::nalgebra::Vector2::new(d[0], d[1]));
            flatsam_factors::nalgebra::DVector::from_column_slice(&[m.alpha(), m.rho()])
        },
        2,
        1e-7,
    );
    compare_matrices("retract", &dm(&l.retract_jacobian()), &num, 1e-5).unwrap();
    // frames carry the anchor to the same point
    for x in poses() {
        let local = l.transform_to(&x);
        assert!((local.anchor_point() - x.transform_to(&a)).norm() < 1e-9);
    }
}

#[test]
fn line_canonical_form_and_frames() {
    let l = Line2::new(0.5, -2.0);
    assert!(l.rho() >= 0.0);
    assert!((l.alpha() - wrap_angle(0.5 + PI)).abs() < 1e-12);
    let l = Line2::through(&Point2::new(0.0, 1.0), &Point2::new(1.0, 1.0)).unwrap();
    assert!((l.rho() - 1.0).abs() < 1e-12 && (l.alpha() - PI / 2.0).abs() < 1e-12);
    assert!(Line2::through(&Point2::new(1.0, 1.0), &Point2::new(1.0, 1.0)).is_none());
    // a point on the line stays on it in any frame
    let line = Line2::new(0.7, 3.0);
    let on = line.project(&Point2::new(5.0, -1.0));
    assert!(line.signed_distance(&on).abs() < 1e-12);
    for x in poses() {
        let local = line.transform_to(&x);
        assert!(local.signed_distance(&x.transform_to(&on)).abs() < 1e-9);
        let back = local.transform_from(&x);
        assert!(back.local(&line).amax() < 1e-9, "{back:?} vs {line:?}");
        // Jacobians of the raw transform
        let (_, jp, jl) = line.transform_to_raw(&x);
        let num = numerical_jacobian(
            |d| {
                let (v, _, _) = line.transform_to_raw(&Variable::retract(&x, d));
                flatsam_factors::nalgebra::DVector::from_column_slice(v.as_slice())
            },
            3,
            1e-6,
        );
        compare_matrices("line/pose", &dm(&jp), &num, 1e-6).unwrap();
        let num = numerical_jacobian(
            |d| {
                let moved = Line2::new(line.alpha() + d[0], line.rho() + d[1]);
                let (v, _, _) = moved.transform_to_raw(&x);
                flatsam_factors::nalgebra::DVector::from_column_slice(v.as_slice())
            },
            2,
            1e-6,
        );
        compare_matrices("line/line", &dm(&jl), &num, 1e-6).unwrap();
    }
}
