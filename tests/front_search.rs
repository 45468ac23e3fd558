//! The global search behind consecutive matches on two real scans: the log rebuilt from
//! MIT-CSAIL's corrected log, a scan a metre, where the search's pose is right and a refinement
//! with the matcher's wide first gate leaves it.

mod common;
use common::data;
use flatsam::io::{read_laser_log, LogOptions};
use flatsam::scan_odometry::{match_with_search, FrontSearchParams, ScanOdometryParams};
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::scan_match::PreparedScan;
use flatsam_factors::Pose2;

/// The step between the two scans in the corrected log (its poses of them).
fn corrected_step() -> Pose2 {
    Pose2::new(1.131, -0.006, -0.41f64.to_radians())
}

/// `(metres, degrees)` between `a` and `b`.
fn apart(a: &Pose2, b: &Pose2) -> (f64, f64) {
    let d = a.between(b);
    (d.t.norm(), d.theta().to_degrees().abs())
}

#[test]
fn the_near_refinement_keeps_a_right_search_pose() {
    let log = read_laser_log(
        &data("laser/csail-rebuilt-231-232.clf"),
        &LogOptions::default(),
    )
    .unwrap();
    assert_eq!(log.scans.len(), 2);
    let p = ScanOdometryParams::default();
    let prepared: Vec<PreparedScan> = log
        .scans
        .iter()
        .map(|s| PreparedScan::try_new(&s.scan, &p.sensor_noise, &p.surface, p.min_points))
        .collect::<Result<_, _>>()
        .unwrap();
    // the odometry's step, 5.1° off the corrected log's, and its covariance as `slam`
    // calibrates it on this log (standard deviations 0.110 m, 0.068 m, 5.31°)
    let odom = |k: usize| log.scans[k].odom.unwrap();
    let guess = odom(0).between(&odom(1));
    assert!((apart(&guess, &corrected_step()).1 - 5.1).abs() < 0.1);
    let cov = Matrix3::from_diagonal(
        &[
            0.110f64.powi(2),
            0.068f64.powi(2),
            5.31f64.to_radians().powi(2),
        ]
        .into(),
    );
    let matcher = p.matcher.build();
    let run = |near_refinement| {
        let params = FrontSearchParams {
            near_refinement,
            ..FrontSearchParams::default()
        };
        let m = match_with_search(
            matcher.as_ref(),
            &params,
            &prepared[0],
            &prepared[1],
            &guess,
            &cov,
        );
        m.unwrap().result.delta
    };
    // without it, both refinements leave: the one from the guess and the one from the search's
    // pose (the wide first gate pairs points with the wrong walls) end 0.5 m and 30° away
    let (t, r) = apart(&run(false), &corrected_step());
    assert!(t > 0.3 && r > 20.0, "{t} m {r}°");
    // with it, the search's pose refined from the final gate is kept
    let (t, r) = apart(&run(true), &corrected_step());
    assert!(t < 0.05 && r < 2.0, "{t} m {r}°");
}
