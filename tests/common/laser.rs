//! A simulated laser log with known ground truth.

use flatsam::io::{LaserLog, LogOptions, StampedScan};
use flatsam_factors::testing::scan::{Rng, Room, Sensor};
use flatsam_factors::Pose2;
use std::path::PathBuf;

/// A bundled excerpt in `tests/data/laser/`.
pub fn laser(name: &str) -> PathBuf {
    super::data("laser").join(name)
}
pub fn strict() -> LogOptions {
    LogOptions::default()
}
pub fn lenient() -> LogOptions {
    LogOptions { lenient: true }
}
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// A robot driving a loop through the office at 10 Hz, with drifting odometry (a heading bias and
/// noise) and laser scans of the room.
pub fn simulated_log() -> (LaserLog, Vec<Pose2>) {
    let room = Room::office();
    let sensor = Sensor::lms();
    let mut rng = Rng::new(42);
    let mut truth = Pose2::new(-4.0, -2.5, 0.0);
    let mut odom = truth;
    let mut log = LaserLog {
        source: "simulated".into(),
        ..LaserLog::default()
    };
    let mut poses = Vec::new();
    for k in 0..400 {
        // 0.5 m/s forward, turning left by 1.6 rad three times: three sides of a rounded
        // rectangle inside the room.
        let w = if k >= 100 && k % 100 < 32 { 0.05 } else { 0.0 };
        let step = Pose2::new(0.05, 0.0, w);
        truth = truth.compose(&step);
        let noisy = Pose2::new(
            step.x() * (1.0 + 0.05 * rng.normal()),
            0.002 * rng.normal(),
            step.theta() + 0.004 + 0.004 * rng.normal(),
        );
        odom = odom.compose(&noisy);
        log.scans.push(StampedScan {
            stamp: 0.1 * k as f64,
            scan: room.scan(&truth, &sensor, &mut rng),
            odom: Some(odom),
            laser_offset: Pose2::identity(),
            source_index: k + 1,
        });
        poses.push(truth);
    }
    (log, poses)
}
