//! Scan matchers on simulated scans of a known room: recovery of a known displacement, the
//! consistency of their covariance, failure modes, and the factor built from a match.

use flatsam_factors::nalgebra::Vector3;
use flatsam_factors::scan_match::{
    IcpParams, MatchResult, PointToLineIcp, PreparedScan, RangeBearingNoise, ScanMatchError,
    ScanMatchFactor, ScanMatcher, SurfaceParams, Wlsm, WlsmParams,
};
use flatsam_factors::testing::check_factor_jacobians;
use flatsam_factors::testing::scan::{Rng, Room, Sensor};
use flatsam_factors::{Key, LaserScan, Pose2, Values};

fn noise() -> RangeBearingNoise {
    RangeBearingNoise::try_new(0.01, 0.1f64.to_radians()).unwrap()
}

fn prepare(scan: &LaserScan) -> PreparedScan {
    PreparedScan::try_new(scan, &noise(), &SurfaceParams::default(), 20).unwrap()
}

fn matchers() -> Vec<(&'static str, Box<dyn ScanMatcher>)> {
    vec![
        ("wlsm", Box::new(Wlsm::default())),
        (
            "wlsm-unweighted",
            Box::new(
                Wlsm::try_new(WlsmParams {
                    weighted: false,
                    ..WlsmParams::default()
                })
                .unwrap(),
            ),
        ),
        ("icp", Box::new(PointToLineIcp::default())),
    ]
}

/// Pair of scans of the office from `a` and `b`, and the true `delta = a⁻¹ b`.
fn pair(a: &Pose2, b: &Pose2, sigma_r: f64, sigma_b: f64, rng: &mut Rng) -> (LaserScan, LaserScan) {
    let room = Room::office();
    let sensor = Sensor {
        sigma_range: sigma_r,
        sigma_surface: 0.0,
        sigma_bearing: sigma_b,
        ..Sensor::lms()
    };
    (room.scan(a, &sensor, rng), room.scan(b, &sensor, rng))
}

fn error(result: &MatchResult, truth: &Pose2) -> Vector3<f64> {
    truth.inverse().compose(&result.delta).log()
}

#[test]
fn noise_free_scans_give_the_true_displacement() {
    let mut rng = Rng::new(1);
    let a = Pose2::new(-1.0, 0.5, 0.3);
    let b = Pose2::new(-0.6, 0.7, 0.45);
    let truth = a.between(&b);
    let (sa, sb) = pair(&a, &b, 0.0, 0.0, &mut rng);
    let (pa, pb) = (prepare(&sa), prepare(&sb));
    let start = truth.compose(&Pose2::new(0.15, -0.1, 0.08));
    for (name, m) in matchers() {
        let r = m.match_scans(&pa, &pb, &start).unwrap();
        let e = error(&r, &truth);
        // Point-to-point pairs of noise-free samples still disagree by the sampling (a bias of a few
        // millimetres for WLSM, more unweighted); point-to-line pairs do not.
        let tol = match name {
            "icp" => 1e-3,
            "wlsm" => 1e-2,
            _ => 2e-2,
        };
        assert!(
            e.xy().norm() < tol && e.z.abs() < tol,
            "{name}: error {e:?} after {} iterations",
            r.iterations
        );
        assert!(r.converged, "{name} did not converge");
    }
}

#[test]
fn noisy_scans_recover_a_known_displacement() {
    let mut rng = Rng::new(7);
    let a = Pose2::new(0.5, -1.0, -0.2);
    let b = a.compose(&Pose2::new(0.4, 0.05, 0.15));
    let truth = a.between(&b);
    let (sa, sb) = pair(&a, &b, 0.01, 0.1f64.to_radians(), &mut rng);
    let (pa, pb) = (prepare(&sa), prepare(&sb));
    for (name, m) in matchers() {
        let r = m.match_scans(&pa, &pb, &Pose2::identity()).unwrap();
        let e = error(&r, &truth);
        assert!(
            e.xy().norm() < 0.02 && e.z.abs() < 0.01,
            "{name}: error {e:?}"
        );
    }
}

/// Mean NEES `eᵀ Σ⁻¹ e` over independent noisy pairs (3 for a consistent covariance).
fn mean_nees(matcher: &dyn ScanMatcher, trials: usize, seed: u64) -> f64 {
    let mut rng = Rng::new(seed);
    let room = Room::office();
    let mut nees = 0.0;
    for _ in 0..trials {
        let (a, b) = room.free_pair(5.0, 3.5, 0.8, 0.3, 0.2, &mut rng);
        let truth = a.between(&b);
        let (sa, sb) = pair(&a, &b, 0.01, 0.1f64.to_radians(), &mut rng);
        let r = matcher
            .match_scans(&prepare(&sa), &prepare(&sb), &Pose2::identity())
            .unwrap();
        let e = error(&r, &truth);
        nees += e.dot(&(r.covariance.try_inverse().unwrap() * e)) / trials as f64;
    }
    nees
}

/// The closing measurement (benches/scan_match.rs) uses many more trials; these bands guard
/// regressions. Both are near consistent; WLSM only with its correspondence errors treated as
/// correlated along each surface (counted as independent, its covariance is overconfident).
#[test]
fn covariance_consistency_on_simulated_noise() {
    let icp = mean_nees(&PointToLineIcp::default(), 80, 11);
    assert!((2.0..4.5).contains(&icp), "icp: mean NEES {icp}");
    let correlated = mean_nees(&Wlsm::default(), 80, 11);
    let independent = mean_nees(
        &Wlsm::try_new(WlsmParams {
            correlated_correspondence: false,
            ..WlsmParams::default()
        })
        .unwrap(),
        80,
        11,
    );
    assert!(
        correlated < 0.8 * independent && (2.0..6.0).contains(&correlated),
        "wlsm NEES: correlated model {correlated}, independent {independent}"
    );
}

#[test]
fn a_corridor_is_reported_degenerate() {
    let room = Room::corridor();
    let mut rng = Rng::new(3);
    let a = Pose2::new(0.0, 0.0, 0.0);
    let b = Pose2::new(0.3, 0.0, 0.0);
    let sensor = Sensor {
        max_range: 8.0,
        ..Sensor::lms().noise_free()
    };
    let sa = room.scan(&a, &sensor, &mut rng);
    let sb = room.scan(&b, &sensor, &mut rng);
    let (pa, pb) = (prepare(&sa), prepare(&sb));
    let r = PointToLineIcp::default().match_scans(&pa, &pb, &Pose2::identity());
    match r {
        Err(ScanMatchError::Degenerate(_)) => {}
        Ok(r) => {
            // If the solver found a solution, the along-corridor variance must say it is unknown.
            assert!(r.covariance[(0, 0)] > 1.0, "covariance {}", r.covariance);
        }
        Err(e) => panic!("unexpected error {e}"),
    }
}

#[test]
fn too_few_points_and_bad_parameters_are_errors() {
    let scan = LaserScan::try_uniform(0.0, 0.01, vec![1.0; 5], 0.0, 10.0).unwrap();
    assert!(matches!(
        PreparedScan::try_new(&scan, &noise(), &SurfaceParams::default(), 20),
        Err(ScanMatchError::TooFewPoints { valid: 5, .. })
    ));
    assert!(RangeBearingNoise::try_new(0.0, 0.1).is_err());
    let mut p = IcpParams::default();
    p.matching.final_gate = 10.0;
    assert!(PointToLineIcp::try_new(p).is_err());
    // Scans that do not overlap: no correspondences, an error rather than a guess.
    let mut rng = Rng::new(5);
    let (sa, sb) = pair(
        &Pose2::identity(),
        &Pose2::new(0.0, 0.0, 0.3),
        0.0,
        0.0,
        &mut rng,
    );
    let (pa, pb) = (prepare(&sa), prepare(&sb));
    let far = Pose2::new(100.0, 100.0, 0.0);
    for (name, m) in matchers() {
        assert!(
            matches!(
                m.match_scans(&pa, &pb, &far),
                Err(ScanMatchError::TooFewCorrespondences { .. })
            ),
            "{name}"
        );
    }
}

#[test]
fn points_sharing_a_coordinate_do_not_trouble_the_tree() {
    // A wall seen head-on at x = 2 exactly: many points with identical x.
    let n = 200;
    let angles: Vec<f64> = (0..n).map(|i| -0.7 + 1.4 * i as f64 / n as f64).collect();
    let ranges: Vec<f64> = angles.iter().map(|a| 2.0 / a.cos()).collect();
    let scan = LaserScan::try_new(angles, ranges, 0.0, 10.0).unwrap();
    let p = prepare(&scan);
    let (k, d2) = p.nearest(&flatsam_factors::Point2::new(2.0, 0.0));
    assert!(d2 < 1e-3, "nearest {k} at {d2}");
}

#[test]
fn scan_match_factor_carries_the_match_through_the_sensor_offset() {
    let mut rng = Rng::new(9);
    let a = Pose2::new(0.2, 0.1, 0.1);
    let b = a.compose(&Pose2::new(0.3, -0.05, 0.1));
    let (sa, sb) = pair(&a, &b, 0.01, 0.001, &mut rng);
    let r = Wlsm::default()
        .match_scans(&prepare(&sa), &prepare(&sb), &Pose2::identity())
        .unwrap();
    // The same scans taken by a sensor mounted at `l` on robots at x = s · l⁻¹.
    let l = Pose2::new(0.25, -0.05, 0.2);
    let (xi, xj) = (a.compose(&l.inverse()), b.compose(&l.inverse()));
    let (ki, kj) = (Key::pose(0), Key::pose(1));
    let f = ScanMatchFactor::with_sensor_offset(ki, kj, &r, &l).unwrap();
    let robot_truth = xi.between(&xj);
    let e = robot_truth.inverse().compose(f.measured()).log();
    assert!(e.norm() < 0.02, "robot-frame measurement off by {e:?}");
    // The covariance maps like the measurement: a sensor-frame perturbation ε is Ad_L ε for the
    // robot.
    let eps = Vector3::new(1e-4, -2e-4, 3e-4);
    let moved = l
        .compose(&r.delta.compose(&Pose2::exp(&eps)))
        .compose(&l.inverse());
    let back = f.measured().inverse().compose(&moved).log();
    assert!((back - l.adjoint() * eps).norm() < 1e-9);
    let mut values = Values::new();
    values.insert(ki, xi).unwrap();
    values
        .insert(kj, xj.compose(&Pose2::new(0.01, 0.02, -0.01)))
        .unwrap();
    check_factor_jacobians(&f, &values, 1e-6).unwrap();
}

/// Mean NEES when every wall of each simulated scan is displaced by a surface error
/// `N(0, σ_s²)` along its normal, and the matcher's noise model says `model_sigma_s`.
fn mean_nees_surface(
    matcher: &dyn ScanMatcher,
    trials: usize,
    seed: u64,
    sigma_s: f64,
    model_sigma_s: f64,
) -> f64 {
    let mut rng = Rng::new(seed);
    let room = Room::office();
    let sensor = Sensor::lms().with_surface_error(sigma_s);
    let model = noise().with_surface_error(model_sigma_s).unwrap();
    let prep =
        |s: &LaserScan| PreparedScan::try_new(s, &model, &SurfaceParams::default(), 20).unwrap();
    let mut nees = 0.0;
    for _ in 0..trials {
        let (a, b) = room.free_pair(5.0, 3.5, 0.8, 0.3, 0.2, &mut rng);
        let truth = a.between(&b);
        let (sa, sb) = (
            room.scan(&a, &sensor, &mut rng),
            room.scan(&b, &sensor, &mut rng),
        );
        let r = matcher
            .match_scans(&prep(&sa), &prep(&sb), &Pose2::identity())
            .unwrap();
        let e = error(&r, &truth);
        nees += e.dot(&(r.covariance.try_inverse().unwrap() * e)) / trials as f64;
    }
    nees
}

/// The residuals tell a sensor noisier than its model: with every wall of each scan off by
/// `N(0, 0.045²)` (three times the model's σ_s), the surface runs' mean errors over their modelled
/// variances are several times larger than with none.
#[test]
fn the_residuals_tell_a_sensor_noisier_than_its_model() {
    let model = noise().with_surface_error(0.015).unwrap();
    let prep =
        |s: &LaserScan| PreparedScan::try_new(s, &model, &SurfaceParams::default(), 20).unwrap();
    let room = Room::office();
    for (name, m) in matchers().into_iter().filter(|m| m.0 != "wlsm-unweighted") {
        let mean_s2 = |sigma_s: f64| {
            let mut rng = Rng::new(5);
            let sensor = Sensor::lms().with_surface_error(sigma_s);
            let (mut s2, mut n) = (0.0, 0);
            for _ in 0..40 {
                let (a, b) = room.free_pair(5.0, 3.5, 0.8, 0.3, 0.2, &mut rng);
                let (sa, sb) = (
                    room.scan(&a, &sensor, &mut rng),
                    room.scan(&b, &sensor, &mut rng),
                );
                let r = m
                    .match_scans(&prep(&sa), &prep(&sb), &Pose2::identity())
                    .unwrap();
                if r.residual_dof > 0 {
                    s2 += r.residual_chi2 / r.residual_dof as f64;
                    n += 1;
                }
            }
            assert!(
                n >= 30,
                "{name}: {n} of 40 matches with more than three runs"
            );
            s2 / n as f64
        };
        let (clean, noisy) = (mean_s2(0.0), mean_s2(0.045));
        assert!(
            noisy > 3.0 * clean && clean < 1.0,
            "{name}: {clean} → {noisy}"
        );
    }
}

/// A surface error shared by a wall's readings does not average out: modelled, the covariance
/// stays consistent (a little confident still: pieces of one wall split by an occlusion count as
/// separate surfaces, while the simulation moves them together); left out, it is two orders of
/// magnitude too confident. (The unweighted matcher scales its covariance by its residuals and
/// has no noise model to extend.)
#[test]
fn covariance_consistency_with_surface_errors() {
    for (name, m) in matchers().into_iter().filter(|m| m.0 != "wlsm-unweighted") {
        let modelled = mean_nees_surface(m.as_ref(), 80, 13, 0.015, 0.015);
        let ignored = mean_nees_surface(m.as_ref(), 80, 13, 0.015, 0.0);
        assert!(
            (2.0..5.0).contains(&modelled) && ignored > 20.0 * modelled,
            "{name}: NEES {modelled} modelled, {ignored} ignored"
        );
    }
}
