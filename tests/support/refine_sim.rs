//! Simulated keyframes for the refinement's tests and benchmark: a loop in the office room with
//! its true poses, noisy scans, odometry edges and a perturbed start.

#![allow(dead_code)]

use flatsam::keyframes::{EdgeSource, PoseEdge};
use flatsam::keys::pose_key;
use flatsam_factors::nalgebra::{Matrix3, Vector3};
use flatsam_factors::testing::scan::{Room, Sensor};
use flatsam_factors::testing::Rng;
use flatsam_factors::{LaserScan, Pose2};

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
    let start = truth
        .iter()
        .enumerate()
        .map(|(k, p)| {
            if k == 0 {
                *p
            } else {
                p.retract(&Vector3::new(
                    0.02 * rng.normal(),
                    0.02 * rng.normal(),
                    0.005 * rng.normal(),
                ))
            }
        })
        .collect();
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
