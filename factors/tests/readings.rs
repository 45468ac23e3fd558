//! The readings plugin: its variables' laws, its factors' Jacobians against numerical
//! differentiation, the conic-beam model against its closed form, and the association on
//! simulated scans of a known room.

use flatsam_factors::nalgebra::{Vector2, Vector3};
use flatsam_factors::readings::{
    associate, reading_on_surface, readings, BeamModel, BeamRange, ReadingsParams, SurfaceBias,
    SurfaceFactor,
};
use flatsam_factors::testing::scan::{Rng, Room, Sensor};
use flatsam_factors::testing::{check_factor_jacobians, check_variable_laws};
use flatsam_factors::{Key, NoiseModel, Point2, Pose2, Values};

#[test]
fn range_and_bias_follow_the_retraction_laws() {
    check_variable_laws(&BeamRange(3.2), &[0.05], 1e-12).unwrap();
    check_variable_laws(&SurfaceBias(-0.01), &[0.002], 1e-12).unwrap();
}

#[test]
fn the_surface_factor_has_the_jacobians_of_its_residual() {
    let mut rng = Rng::new(3);
    let room = Room::office();
    let scan = room.scan(&Pose2::new(0.0, 0.0, 0.0), &Sensor::lms(), &mut rng);
    // a sensor mounted off the robot's origin and turned
    let laser = Pose2::new(0.12, -0.03, 0.05);
    let reading = readings(&scan, &laser)[40];
    for trial in 0..20 {
        let xa = Pose2::new(rng.symmetric(3.0), rng.symmetric(3.0), rng.symmetric(3.1));
        let xb = xa.compose(&Pose2::new(
            rng.symmetric(0.5),
            rng.symmetric(0.5),
            rng.symmetric(0.4),
        ));
        let point = Point2::new(rng.symmetric(4.0), rng.symmetric(4.0));
        let a = rng.symmetric(3.1);
        let normal = Vector2::new(a.cos(), a.sin());
        let keys = [Key::pose(0), Key::symbol('r', 0), Key::pose(1)];
        let bias_key = Key::symbol('b', 0);
        // with and without the other scan's bias
        let bias = (trial % 2 == 0).then_some(bias_key);
        let noise = NoiseModel::isotropic(1, 0.02).unwrap();
        let f = SurfaceFactor::try_new(keys, bias, &reading, point, normal, noise).unwrap();
        let mut v = Values::new();
        v.insert(keys[0], xa).unwrap();
        v.insert(keys[1], BeamRange(reading.range + rng.symmetric(0.1)))
            .unwrap();
        v.insert(keys[2], xb).unwrap();
        let beta = rng.symmetric(0.02);
        v.insert(bias_key, SurfaceBias(beta)).unwrap();
        check_factor_jacobians(&f, &v, 1e-6).unwrap_or_else(|e| panic!("trial {trial}: {e}"));
        // the residual is the signed distance from the line moved by the bias, by construction
        let r = v.get::<BeamRange>(keys[1]).unwrap().0;
        let q = xb.transform_to(&xa.transform_from(&reading.point_at(r)));
        let b = if bias.is_some() { beta } else { 0.0 };
        assert!((f.distance_at(&v).unwrap() - normal.dot(&(q - point)) + b).abs() < 1e-12);
    }
    // a zero normal is refused, not divided by
    let keys = [Key::pose(0), Key::symbol('r', 0), Key::pose(1)];
    assert!(SurfaceFactor::try_new(
        keys,
        None,
        &reading,
        Point2::zeros(),
        Vector2::zeros(),
        NoiseModel::isotropic(1, 0.02).unwrap()
    )
    .is_err());
}

#[test]
fn a_reading_on_a_surface_has_the_jacobians_of_its_residual() {
    let scan = Room::office().scan(&Pose2::identity(), &Sensor::lms(), &mut Rng::new(1));
    let reading = readings(&scan, &Pose2::identity())[10];
    let keys = [Key::symbol('r', 0), Key::symbol('b', 0)];
    let f = reading_on_surface(keys, &reading, 0.01, std::f64::consts::FRAC_PI_6, 0.1).unwrap();
    let mut v = Values::new();
    v.insert(Key::symbol('r', 0), BeamRange(reading.range - 0.02))
        .unwrap();
    v.insert(Key::symbol('b', 0), SurfaceBias(0.005)).unwrap();
    check_factor_jacobians(&f, &v, 1e-7).unwrap();
    // ½ ((r + β / sin α − z) / σ)², at 30° the bias counts twice along the beam
    use flatsam_factors::Factor;
    let e = f.error(&v).unwrap();
    assert!((e - 0.5 * ((-0.02f64 + 2.0 * 0.005) / 0.01).powi(2)).abs() < 1e-12);
}

#[test]
fn the_conic_beam_widens_with_range_and_grazing_incidence() {
    let m = BeamModel::default();
    // head-on: the footprint spans no depth, only the range noise is left
    assert!((m.variance(10.0, std::f64::consts::FRAC_PI_2) - m.sigma_range.powi(2)).abs() < 1e-15);
    // at 45°: the depth spread equals the footprint's width, w = 2 r tan(β/2)
    let r = 8.0;
    let w = 2.0 * r * (0.5 * m.aperture).tan();
    let want = m.sigma_range.powi(2) + w * w / 12.0;
    assert!((m.variance(r, std::f64::consts::FRAC_PI_4) - want).abs() < 1e-15);
    // monotone in range and in grazing, clamped below the smallest incidence
    assert!(m.sigma(20.0, 0.3) > m.sigma(5.0, 0.3));
    assert!(m.sigma(5.0, 0.2) > m.sigma(5.0, 0.6));
    assert_eq!(m.sigma(5.0, 1e-6), m.sigma(5.0, m.min_incidence));
    assert!(BeamModel {
        sigma_range: 0.0,
        ..m
    }
    .validate()
    .is_err());
}

#[test]
fn readings_of_one_room_find_its_walls_in_another_scan() {
    let room = Room::office();
    let sensor = Sensor::lms().noise_free();
    let params = ReadingsParams::default();
    let mut rng = Rng::new(5);
    let xa = Pose2::new(-1.0, 0.0, 0.3);
    let xb = xa.compose(&Pose2::new(0.4, 0.1, 0.1));
    let a = params
        .surfaces(&room.scan(&xa, &sensor, &mut rng), &Pose2::identity())
        .unwrap();
    let b = params
        .surfaces(&room.scan(&xb, &sensor, &mut rng), &Pose2::identity())
        .unwrap();
    let ranges: Vec<f64> = a.readings.iter().map(|r| r.range).collect();
    let m = associate(&a, &ranges, &xa, &b, &xb, &params);
    assert!(
        m.len() > a.readings.len() / 2,
        "{} of {}",
        m.len(),
        a.readings.len()
    );
    let mut on_line = 0;
    for s in &m {
        // at the true poses a noise-free reading lies on the other scan's line, but where the
        // fit reaches round a corner
        let p = xa.transform_from(&a.readings[s.reading].point_at(ranges[s.reading]));
        let q = xb.transform_to(&p);
        let d = s.normal.dot(&(q - s.point));
        on_line += usize::from(d.abs() < 2e-3);
        assert!(d.abs() < params.max_distance);
        assert!(s.sigma > 0.0 && s.sigma.is_finite());
        if d.abs() >= 2e-3 {
            continue;
        }
        // and the surface is one of the room's walls: the world normal is one of theirs
        let n = xb.r.rotate(&s.normal);
        let on_wall = room.walls.iter().any(|(u, v)| {
            let t = (v - u).normalize();
            n.dot(&t).abs() < 0.05 && (p - u).dot(&Vector2::new(-t.y, t.x)).abs() < 5e-3
        });
        assert!(on_wall, "reading {} matched to no wall", s.reading);
    }
    assert!(
        on_line as f64 > 0.9 * m.len() as f64,
        "{on_line} of {} on their line",
        m.len()
    );
    // moved 0.5 m away, nothing lies within the gate
    let far = xa
        .compose(&Pose2::new(0.0, 0.0, 0.0))
        .retract(&Vector3::new(0.5, 0.5, 0.0));
    let moved = associate(&a, &ranges, &far, &b, &xb, &params);
    assert!(moved.len() < m.len() / 5, "{} still matched", moved.len());
}
