//! Refined readings on simulated logs with known walls (`cargo bench --bench refine`): the
//! refined ranges' error against the truth and the raw readings', the poses' error from a
//! perturbed start, and the refined poses' NEES under their marginal covariances (3 when the
//! covariance is honest), for a sensor with independent range noise only and for one whose every
//! wall in every scan is also off by a shared 1.5 cm (as real scanners are). The real logs'
//! crispness is in `cargo bench --bench slam -- refine=5`.

#[path = "../tests/support/refine_sim.rs"]
mod refine_sim;

use flatsam::refine::{refine, RefineParams};
use flatsam_factors::testing::scan::Sensor;
use flatsam_factors::{LaserScan, Pose2};
use refine_sim::{range_rms, simulate_with};

struct Row {
    ranges: (f64, f64),
    poses: (f64, f64),
    nees: f64,
    seconds: f64,
}

#[allow(clippy::needless_range_loop)]
fn run(runs: u64, keyframes: usize, sensor: Sensor, params: &RefineParams) -> Row {
    let (mut raw2, mut ref2, mut nr) = (0.0, 0.0, 0usize);
    let (mut p0, mut p1, mut np) = (0.0, 0.0, 0usize);
    let (mut nees, mut nn) = (0.0, 0usize);
    let mut seconds = 0.0;
    for seed in 0..runs {
        let sim = simulate_with(1000 + seed, keyframes, sensor);
        let scans: Vec<&LaserScan> = sim.scans.iter().collect();
        let out = refine(&scans, &Pose2::identity(), &sim.start, &sim.edges, params)
            .expect("refinement runs");
        seconds += out.report.seconds;
        let raw: Vec<Vec<f64>> = sim.scans.iter().map(|s| s.ranges().to_vec()).collect();
        let refined = |k: usize, i: usize| out.ranges[k][i] != raw[k][i];
        let (a, n) = range_rms(&sim, &raw, refined);
        let (b, _) = range_rms(&sim, &out.ranges, refined);
        raw2 += a * a * n as f64;
        ref2 += b * b * n as f64;
        nr += n;
        let cov = out.covariances.expect("asked for");
        for k in 1..keyframes {
            p0 += (sim.start[k].t - sim.truth[k].t).norm_squared();
            p1 += (out.poses[k].t - sim.truth[k].t).norm_squared();
            np += 1;
            let e = sim.truth[k].local(&out.poses[k]);
            if let Some(info) = cov[k].try_inverse() {
                nees += (e.transpose() * info * e)[(0, 0)];
                nn += 1;
            }
        }
    }
    Row {
        ranges: ((raw2 / nr as f64).sqrt(), (ref2 / nr as f64).sqrt()),
        poses: ((p0 / np as f64).sqrt(), (p1 / np as f64).sqrt()),
        nees: nees / nn as f64,
        seconds: seconds / runs as f64,
    }
}

fn main() {
    let iterations: usize = std::env::var("REFINE_ITERATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(RefineParams::default().iterations);
    let revisits: usize = std::env::var("REFINE_REVISITS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(RefineParams::default().revisits);
    let runs = 12;
    let keyframes = 12;
    println!(
        "{runs} simulated logs of {keyframes} keyframes each in the office room; multi-scan 5, {revisits} revisits"
    );
    println!("| sensor | model | range rms raw → refined (m) | position rms start → refined (m) | pose NEES (3 if honest) | s per log |");
    println!("|---|---|---|---|---:|---:|");
    let mut plain = RefineParams {
        covariances: true,
        iterations,
        revisits,
        ..RefineParams::default()
    };
    plain.readings.noise.sigma_surface = 0.0;
    let default = RefineParams {
        covariances: true,
        iterations,
        revisits,
        ..RefineParams::default()
    };
    for (sensor_name, sensor, model_name, params) in [
        (
            "range noise only",
            Sensor::lms(),
            "no surface error",
            &plain,
        ),
        ("range noise only", Sensor::lms(), "default", &default),
        (
            "+ 1.5 cm per wall and scan",
            Sensor::lms().with_surface_error(0.015),
            "default",
            &default,
        ),
    ] {
        let r = run(runs, keyframes, sensor, params);
        println!(
            "| {sensor_name} | {model_name} | {:.4} → {:.4} ({:+.0}%) | {:.4} → {:.4} | {:.1} | {:.2} |",
            r.ranges.0,
            r.ranges.1,
            100.0 * (r.ranges.1 / r.ranges.0 - 1.0),
            r.poses.0,
            r.poses.1,
            r.nees,
            r.seconds
        );
    }
}
