//! Simulated keyframes for the refinement's tests and benchmark: a loop in the office room with
//! its true poses, noisy scans, odometry edges and a perturbed start.

#![allow(dead_code)]

use flatsam::keyframes::{EdgeSource, PoseEdge};
use flatsam::keys::pose_key;
use flatsam_factors::nalgebra::{Matrix3, Vector3};
use flatsam_factors::testing::scan::{Room, Sensor};
use flatsam_factors::testing::Rng;
use flatsam_factors::{LaserScan, Point2, Pose2};

/// A simulated run.
pub struct Sim {
    pub truth: Vec<Pose2>,
    pub start: Vec<Pose2>,
    pub scans: Vec<LaserScan>,
    pub edges: Vec<PoseEdge>,
    pub room: Room,
}

/// Keyframes along a loop in the office, 0.25 m and 5° apart; odometry edges with
/// σ = (2 cm, 2 cm, 0.5°) and their draws; the start is the truth off by about that much.
pub fn simulate(seed: u64, n: usize) -> Sim {
    simulate_with(seed, n, Sensor::lms())
}

pub fn simulate_with(seed: u64, n: usize, sensor: Sensor) -> Sim {
    let room = Room::office();
    let mut rng = Rng::new(seed);
    let truth: Vec<Pose2> = (0..n)
        .map(|k| {
            let a = k as f64 * 0.09;
            Pose2::new(-1.0 + 2.5 * a.cos(), -1.0 + 1.8 * a.sin(), a + 1.57)
        })
        .collect();
    let scans = truth
        .iter()
        .map(|p| room.scan(p, &sensor, &mut rng))
        .collect();
    let sig = Vector3::new(0.02, 0.02, 0.5f64.to_radians());
    let cov = Matrix3::from_diagonal(&sig.component_mul(&sig));
    let mut edges = Vec::new();
    for k in 1..n {
        let d = truth[k - 1].between(&truth[k]);
        let noise = Vector3::new(
            sig.x * rng.normal(),
            sig.y * rng.normal(),
            sig.z * rng.normal(),
        );
        edges.push(PoseEdge {
            i: pose_key(k as u64 - 1),
            j: pose_key(k as u64),
            measured: d.retract(&noise),
            covariance: cov,
            source: EdgeSource::Odometry,
        });
    }
    let start = perturbed(&truth, Vector3::new(0.02, 0.02, 0.005), &mut rng);
    Sim {
        truth,
        start,
        scans,
        edges,
        room,
    }
}

/// The noise-free range of beam `i` of keyframe `k`, where the wall is continuous there (the
/// ranges 0.3° to either side within 5 cm: no corner or edge, where a bearing error alone moves the
/// reading by metres).
pub fn true_range(sim: &Sim, k: usize, i: usize) -> Option<f64> {
    let p = &sim.truth[k];
    let a = p.theta() + sim.scans[k].angles()[i];
    let t = sim.room.cast(&p.t, a)?;
    let d = 0.3f64.to_radians();
    let smooth = [a - d, a + d]
        .iter()
        .all(|&b| sim.room.cast(&p.t, b).is_some_and(|u| (u - t).abs() < 0.05));
    smooth.then_some(t)
}

/// RMS of `ranges` against the truth over the readings `which(k, i)` picks.
pub fn range_rms(
    sim: &Sim,
    ranges: &[Vec<f64>],
    which: impl Fn(usize, usize) -> bool,
) -> (f64, usize) {
    let (mut s, mut n) = (0.0, 0);
    for (k, (scan, r)) in sim.scans.iter().zip(ranges).enumerate() {
        for i in (0..scan.len()).filter(|&i| scan.is_valid(i) && which(k, i)) {
            if let Some(t) = true_range(sim, k, i) {
                s += (r[i] - t).powi(2);
                n += 1;
            }
        }
    }
    ((s / n as f64).sqrt(), n)
}

/// A hall 2 m wide from x = −2 m to 16 m with door niches (0.6 m wide, 0.3 m deep) every 3 m on
/// alternate sides, so a scan pins the position along it.
pub fn hall() -> Room {
    let p = Point2::new;
    let mut walls = Vec::new();
    let mut side = |y: f64, out: f64, niches: &[f64]| {
        let mut x0 = -2.0;
        for &x in niches {
            walls.push((p(x0, y), p(x, y)));
            walls.push((p(x, y), p(x, y + out)));
            walls.push((p(x, y + out), p(x + 0.6, y + out)));
            walls.push((p(x + 0.6, y + out), p(x + 0.6, y)));
            x0 = x + 0.6;
        }
        walls.push((p(x0, y), p(16.0, y)));
    };
    side(1.0, 0.3, &[1.0, 4.0, 7.0, 10.0, 13.0]);
    side(-1.0, -0.3, &[2.5, 5.5, 8.5, 11.5]);
    walls.push((p(-2.0, -1.0), p(-2.0, 1.0)));
    walls.push((p(16.0, -1.0), p(16.0, 1.0)));
    Room { walls }
}

/// The hall driven twice from x = 0 to 9.5 m, keyframes 0.5 m apart, with a sensor that sees
/// 6 m: keyframes `n..2n` revisit `0..n` (n = 20), each 3 cm and 2° off its first visit, and the
/// end of one pass sees nothing of the start of the next. Odometry within each pass (2 cm, 0.5°);
/// between the passes a link known only to 1 m and 30°. The second pass starts 10 cm and 1° off
/// and drifts: its `j`-th keyframe is off by a further `j` × (5 mm, 2 mm, 0.1°).
pub fn two_passes(seed: u64) -> Sim {
    let n = 20;
    let room = hall();
    let sensor = Sensor {
        max_range: 6.0,
        ..Sensor::lms()
    };
    let mut rng = Rng::new(seed);
    let offset = Pose2::new(0.03, 0.0, 2f64.to_radians());
    let first: Vec<Pose2> = (0..n)
        .map(|k| Pose2::new(0.5 * k as f64, 0.1 * (0.7 * k as f64).sin(), 0.0))
        .collect();
    let mut truth = first.clone();
    truth.extend(first.iter().map(|p| p.compose(&offset)));
    let scans: Vec<LaserScan> = truth
        .iter()
        .map(|p| room.scan(p, &sensor, &mut rng))
        .collect();
    let edge = |i: usize, j: usize, sig: Vector3<f64>, rng: &mut Rng| {
        let noise = Vector3::new(
            sig.x * rng.normal(),
            sig.y * rng.normal(),
            sig.z * rng.normal(),
        );
        PoseEdge {
            i: pose_key(i as u64),
            j: pose_key(j as u64),
            measured: truth[i].between(&truth[j]).retract(&noise),
            covariance: Matrix3::from_diagonal(&sig.component_mul(&sig)),
            source: EdgeSource::Odometry,
        }
    };
    let odo = Vector3::new(0.02, 0.02, 0.5f64.to_radians());
    let mut edges = Vec::new();
    for k in (1..2 * n).filter(|&k| k != n) {
        edges.push(edge(k - 1, k, odo, &mut rng));
    }
    let link = Vector3::new(1.0, 1.0, 30f64.to_radians());
    edges.push(edge(n - 1, n, link, &mut rng));
    let mut start = perturbed(&first, Vector3::new(0.01, 0.01, 0.003), &mut rng);
    for j in 0..n {
        let drift = Vector3::new(0.1, 0.0, 1f64.to_radians())
            + Vector3::new(0.005, 0.002, 0.1f64.to_radians()) * j as f64;
        start.push(truth[n + j].retract(&drift));
    }
    Sim {
        truth,
        start,
        scans,
        edges,
        room,
    }
}

/// `truth` with each pose but the first off by a draw of σ = `sigma` (x, y, θ).
fn perturbed(truth: &[Pose2], sigma: Vector3<f64>, rng: &mut Rng) -> Vec<Pose2> {
    truth
        .iter()
        .enumerate()
        .map(|(k, p)| {
            if k == 0 {
                *p
            } else {
                let d = Vector3::new(rng.normal(), rng.normal(), rng.normal());
                p.retract(&sigma.component_mul(&d))
            }
        })
        .collect()
}
