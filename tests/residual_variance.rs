//! Scan matches weighted by their residuals: a scanner noisier than the noise model says is told
//! apart from one that matches it, and its matches' covariances are scaled up, their poses kept.

mod common;

use common::laser::{laser, strict};
use flatsam::io::read_laser_log;
use flatsam::scan_odometry::{scan_odometry, ScanOdometry, ScanOdometryParams};
use flatsam_factors::odometry::DiffDriveParams;

fn run(file: &str, residual_variance: bool) -> ScanOdometry {
    let log = read_laser_log(&laser(file), &strict()).unwrap();
    // the tinySLAM robot's wheels (its test program's constants)
    let mut wheels = DiffDriveParams::symmetric(0.077, 0.33);
    wheels.ticks_per_revolution = Some(2000.0);
    let params = ScanOdometryParams {
        residual_variance,
        wheels: (!log.wheel_ticks.is_empty()).then_some(wheels),
        ..ScanOdometryParams::default()
    };
    scan_odometry(&log, &params).unwrap()
}

/// The consecutive matches' residual variance factors.
fn factors(so: &ScanOdometry) -> Vec<f64> {
    so.links
        .iter()
        .filter_map(|l| l.scan_match.as_ref().ok())
        .map(|m| m.2.residual_variance_factor())
        .collect()
}

fn share_above_one(f: &[f64]) -> f64 {
    f.iter().filter(|x| **x > 1.0).count() as f64 / f.len() as f64
}

/// The SICK LMS of ACES matches its model: its matches keep their covariances. The Hokuyo
/// URG-04LX of the tinySLAM logs (±1% of range beyond a metre) is noisier: most of its matches'
/// residuals scatter more than the model allows (measured on these excerpts: 1 of 27 ACES
/// matches, 14 of 23 tinySLAM matches).
#[test]
fn a_noisier_scanner_is_told_apart_by_its_residuals() {
    let (sick, urg) = (
        factors(&run("aces-3001-3600.clf.gz", true)),
        factors(&run("tinyslam-exp1-200.dat.gz", true)),
    );
    assert!(
        sick.len() >= 15 && urg.len() >= 15,
        "{} {}",
        sick.len(),
        urg.len()
    );
    let (a, b) = (share_above_one(&sick), share_above_one(&urg));
    assert!(a < 0.15 && b > 0.4, "{a} / {b}");
}

/// Weighted, a kept match's covariance is the model's times its factor, in the links and in the
/// matches to earlier keyframes; the measurements are the same.
#[test]
fn a_weighted_match_is_the_same_match_less_certain() {
    let (weighted, model) = (
        run("tinyslam-exp1-200.dat.gz", true),
        run("tinyslam-exp1-200.dat.gz", false),
    );
    let mut scaled = 0;
    for (a, b) in weighted.links.iter().zip(&model.links) {
        let (Ok((za, ca, r)), Ok((zb, cb, _))) = (&a.scan_match, &b.scan_match) else {
            assert_eq!(a.scan_match.is_ok(), b.scan_match.is_ok());
            continue;
        };
        assert_eq!(za, zb);
        let f = r.residual_variance_factor();
        assert!((ca - cb * f).norm() <= 1e-12 * ca.norm());
        scaled += usize::from(f > 1.0);
    }
    assert!(scaled > 5, "{scaled}");
    let extra_model: std::collections::BTreeMap<_, _> =
        model.extra.iter().map(|e| ((e.from, e.to), e)).collect();
    let mut looser = 0;
    for e in &weighted.extra {
        if let Some(m) = extra_model.get(&(e.from, e.to)) {
            if e.measured == m.measured {
                let f = e.covariance[(0, 0)] / m.covariance[(0, 0)];
                assert!(
                    f >= 1.0 - 1e-12
                        && (e.covariance - m.covariance * f).norm() <= 1e-9 * e.covariance.norm()
                );
                looser += usize::from(f > 1.0 + 1e-9);
            }
        }
    }
    assert!(looser > 0);
}
