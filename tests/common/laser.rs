//! A simulated laser log with known ground truth.

use flatsam::io::{LaserLog, LogOptions, StampedScan};
pub use flatsam_factors::testing::scan::polygon;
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

/// A simulated run: the true path, odometry that reads each step with drift, and a scan of the
/// room at every step (10 Hz).
struct Recorder<'a> {
    room: &'a Room,
    sensor: Sensor,
    rng: Rng,
    truth: Pose2,
    odom: Pose2,
    log: LaserLog,
    poses: Vec<Pose2>,
}

impl<'a> Recorder<'a> {
    fn new(room: &'a Room, start: Pose2, seed: u64) -> Self {
        Recorder {
            room,
            sensor: Sensor::lms(),
            rng: Rng::new(seed),
            truth: start,
            odom: start,
            log: LaserLog {
                source: "simulated".into(),
                ..LaserLog::default()
            },
            poses: Vec::new(),
        }
    }
    /// Move by `step`; the odometry reads it with 5 % scale noise, 2 mm lateral noise and a
    /// heading error of `bias + N(0, sigma²)` per step; then scan.
    fn step(&mut self, step: Pose2, bias: f64, sigma: f64) {
        let rng = &mut self.rng;
        self.truth = self.truth.compose(&step);
        let noisy = Pose2::new(
            step.x() * (1.0 + 0.05 * rng.normal()),
            0.002 * rng.normal(),
            step.theta() + bias + sigma * rng.normal(),
        );
        self.odom = self.odom.compose(&noisy);
        self.scan();
    }
    /// Move by `step` without the odometry reading it (its readings stand still); then scan.
    fn unread_step(&mut self, step: Pose2) {
        self.truth = self.truth.compose(&step);
        self.scan();
    }
    fn scan(&mut self) {
        let rng = &mut self.rng;
        let k = self.poses.len();
        self.log.scans.push(StampedScan {
            stamp: 0.1 * k as f64,
            scan: self.room.scan(&self.truth, &self.sensor, rng),
            odom: Some(self.odom),
            laser_offset: Pose2::identity(),
            source_index: k + 1,
        });
        self.poses.push(self.truth);
    }
}

/// A robot driving a loop through the office at 10 Hz, with drifting odometry (a heading bias and
/// noise) and laser scans of the room.
pub fn simulated_log() -> (LaserLog, Vec<Pose2>) {
    let room = Room::office();
    let mut r = Recorder::new(&room, Pose2::new(-4.0, -2.5, 0.0), 42);
    for k in 0..400 {
        // 0.5 m/s forward, turning left by 1.6 rad three times: three sides of a rounded
        // rectangle inside the room.
        let w = if k >= 100 && k % 100 < 32 { 0.05 } else { 0.0 };
        r.step(Pose2::new(0.05, 0.0, w), 0.004, 0.004);
    }
    (r.log, r.poses)
}

/// A robot driving 3 m east through the office at 0.5 m/s, turning `degrees` in place between two
/// scans without the odometry reading the turn (its readings stand still, as where a log has a
/// gap in its odometry), then driving 3 m on: the log and the true pose of every scan.
pub fn unread_turn_log(degrees: f64) -> (LaserLog, Vec<Pose2>) {
    let room = Room::office();
    let mut r = Recorder::new(&room, Pose2::new(-4.0, -2.5, 0.0), 5);
    for k in 0..120 {
        if k == 64 {
            r.unread_step(Pose2::new(0.0, 0.0, degrees.to_radians()));
        }
        r.step(Pose2::new(0.05, 0.0, 0.0), 0.004, 0.004);
    }
    (r.log, r.poses)
}

/// Drive through `room` from `start` to each of `waypoints` in turn at 0.5 m/s (slowing down to
/// turn, at most 1 rad/s), a scan every 0.1 s, with drifting odometry (scale noise, lateral noise
/// and a heading bias of 0.02 rad/s): the log and the true pose of every scan.
pub fn drive(
    room: &Room,
    start: Pose2,
    waypoints: &[(f64, f64)],
    seed: u64,
) -> (LaserLog, Vec<Pose2>) {
    let mut r = Recorder::new(room, start, seed);
    let mut next = 0;
    while next < waypoints.len() {
        let (wx, wy) = waypoints[next];
        let t = r.truth;
        let (dx, dy) = (wx - t.x(), wy - t.y());
        if dx.hypot(dy) < 0.3 {
            next += 1;
            continue;
        }
        let (s, c) = t.theta().sin_cos();
        let bearing = (-s * dx + c * dy).atan2(c * dx + s * dy);
        let w = bearing.clamp(-0.1, 0.1);
        let v = if bearing.abs() < 0.3 { 0.05 } else { 0.01 };
        r.step(Pose2::new(v, 0.0, w), 0.002, 0.003);
    }
    (r.log, r.poses)
}

/// A block of offices with a corridor 2 m wide around it, boxes along its walls.
pub fn block() -> Room {
    let mut walls = polygon(&[(-10.0, -6.0), (10.0, -6.0), (10.0, 6.0), (-10.0, 6.0)]);
    walls.extend(polygon(&[
        (-8.0, -4.0),
        (8.0, -4.0),
        (8.0, 4.0),
        (-8.0, 4.0),
    ]));
    for (x, y) in [
        (-3.0, -5.8),
        (4.0, -4.2),
        (9.8, 1.0),
        (7.8, -2.0),
        (2.0, 4.2),
        (-5.0, 5.8),
    ] {
        walls.extend(polygon(&[
            (x - 0.25, y - 0.2),
            (x + 0.25, y - 0.2),
            (x + 0.25, y + 0.2),
            (x - 0.25, y + 0.2),
        ]));
    }
    walls.extend(polygon(&[(-9.8, -1.0), (-9.4, -0.5), (-9.8, 0.0)]));
    Room { walls }
}

/// The first `scans` laser records of the bundled Intel log (and the odometry between them), as a
/// plain CARMEN file.
pub fn intel_excerpt(scans: usize, to: &std::path::Path) {
    use std::io::{BufRead, Write};
    let file = std::fs::File::open(super::data("../../data/logs/intel.clf.gz")).unwrap();
    let lines = std::io::BufReader::new(flate2::read::GzDecoder::new(file)).lines();
    let mut out = std::io::BufWriter::new(std::fs::File::create(to).unwrap());
    let mut n = 0;
    for line in lines {
        let line = line.unwrap();
        n += usize::from(line.starts_with("FLASER"));
        if n > scans {
            break;
        }
        writeln!(out, "{line}").unwrap();
    }
}
