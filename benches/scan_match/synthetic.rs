//! Consistency and speed of the matchers on simulated scans of a known room.

use flatsam::factors::scan_match::{PreparedScan, RangeBearingNoise, ScanMatcher, SurfaceParams};
use flatsam::factors::testing::scan::{Rng, Room, Sensor};
use flatsam::factors::Pose2;
use std::time::Instant;

pub struct SyntheticRow {
    pub name: &'static str,
    pub mean_nees: f64,
    pub median_nees: f64,
    pub rms_translation: f64,
    pub rms_rotation: f64,
    pub failures: usize,
    pub mean_match_ms: f64,
    pub mean_prepare_ms: f64,
}

/// `trials` pairs from random free poses of the office, displaced by up to 0.3 m / 0.2 rad, scans
/// of 181 beams over 180° with σ_r = 1 cm, σ_b = 0.1°; each matcher starts at the identity.
pub fn run(matchers: &[(&'static str, Box<dyn ScanMatcher>)], trials: usize) -> Vec<SyntheticRow> {
    let sensor = Sensor::lms();
    let noise =
        RangeBearingNoise::try_new(sensor.sigma_range, sensor.sigma_bearing).expect("valid noise");
    let surface = SurfaceParams::default();
    let room = Room::office();
    let mut rng = Rng::new(2026);
    let mut nees = vec![Vec::new(); matchers.len()];
    let mut sq = vec![(0.0, 0.0); matchers.len()];
    let mut fails = vec![0; matchers.len()];
    let mut match_time = vec![0.0; matchers.len()];
    let mut prepare_time = 0.0;
    for _ in 0..trials {
        let (a, b) = room.free_pair(5.0, 3.5, 0.8, 0.3, 0.2, &mut rng);
        let truth = a.between(&b);
        let sa = room.scan(&a, &sensor, &mut rng);
        let sbs = room.scan(&b, &sensor, &mut rng);
        let t = Instant::now();
        let pa = PreparedScan::try_new(&sa, &noise, &surface, 20).expect("room scan");
        let pb = PreparedScan::try_new(&sbs, &noise, &surface, 20).expect("room scan");
        prepare_time += t.elapsed().as_secs_f64() / 2.0;
        for (i, (_, m)) in matchers.iter().enumerate() {
            let t = Instant::now();
            let r = m.match_scans(&pa, &pb, &Pose2::identity());
            match_time[i] += t.elapsed().as_secs_f64();
            let Ok(r) = r else {
                fails[i] += 1;
                continue;
            };
            let e = truth.inverse().compose(&r.delta).log();
            let Some(info) = r.covariance.try_inverse() else {
                fails[i] += 1;
                continue;
            };
            nees[i].push(e.dot(&(info * e)));
            sq[i].0 += e.xy().norm_squared();
            sq[i].1 += e.z * e.z;
        }
    }
    matchers
        .iter()
        .enumerate()
        .map(|(i, (name, _))| {
            let v = &mut nees[i];
            v.sort_by(f64::total_cmp);
            let n = v.len().max(1) as f64;
            SyntheticRow {
                name,
                mean_nees: v.iter().sum::<f64>() / n,
                median_nees: v.get(v.len() / 2).copied().unwrap_or(f64::NAN),
                rms_translation: (sq[i].0 / n).sqrt(),
                rms_rotation: (sq[i].1 / n).sqrt(),
                failures: fails[i],
                mean_match_ms: 1e3 * match_time[i] / trials as f64,
                mean_prepare_ms: 1e3 * prepare_time / trials as f64,
            }
        })
        .collect()
}
