//! Pfister's robustness protocol on real keyframe pairs: each matcher started from the pair's
//! reference displacement perturbed uniformly (translation in a disc of radius `r`, rotation in
//! `[−a, a]`); a trial converges when it ends within 1 cm and 0.5° of the pair's best-converged
//! estimate for that matcher: its result started from the reference itself.

use flatsam::factors::scan_match::{PreparedScan, ScanMatcher};
use flatsam::factors::testing::scan::Rng;
use flatsam::factors::Pose2;
use std::time::Instant;

/// A pair of prepared scans with its reference displacement (sensor frame).
pub struct RealPair {
    pub source: &'static str,
    pub reference: PreparedScan,
    pub current: PreparedScan,
    pub truth: Pose2,
}

pub struct RobustnessRow {
    pub matcher: &'static str,
    pub radius: f64,
    pub angle: f64,
    pub trials: usize,
    pub converged: usize,
    /// Over converged trials: mean translation (m) and rotation (rad) distance to the best-converged
    /// estimate.
    pub mean_translation: f64,
    pub mean_rotation: f64,
    pub mean_ms: f64,
}

pub fn within(a: &Pose2, b: &Pose2) -> bool {
    let e = a.inverse().compose(b);
    e.t.norm() <= 0.01 && e.theta().abs() <= 0.5f64.to_radians()
}

pub fn run(
    pairs: &[RealPair],
    matchers: &[(&'static str, Box<dyn ScanMatcher>)],
    radius: f64,
    angle: f64,
    per_pair: usize,
) -> Vec<RobustnessRow> {
    matchers
        .iter()
        .map(|(name, m)| {
            let mut rng = Rng::new(77);
            let (mut trials, mut ok, mut et, mut er, mut time) = (0, 0, 0.0, 0.0, 0.0);
            for p in pairs {
                let best = match m.match_scans(&p.reference, &p.current, &p.truth) {
                    Ok(r) => r.delta,
                    Err(_) => p.truth,
                };
                for _ in 0..per_pair {
                    let (dx, dy) = loop {
                        let (x, y) = (rng.symmetric(radius), rng.symmetric(radius));
                        if x * x + y * y <= radius * radius {
                            break (x, y);
                        }
                    };
                    let start = p.truth.compose(&Pose2::new(dx, dy, rng.symmetric(angle)));
                    let t = Instant::now();
                    let r = m.match_scans(&p.reference, &p.current, &start);
                    time += t.elapsed().as_secs_f64();
                    trials += 1;
                    if let Ok(r) = r {
                        if within(&best, &r.delta) {
                            ok += 1;
                            let e = best.inverse().compose(&r.delta);
                            et += e.t.norm();
                            er += e.theta().abs();
                        }
                    }
                }
            }
            let n = ok.max(1) as f64;
            RobustnessRow {
                matcher: name,
                radius,
                angle,
                trials,
                converged: ok,
                mean_translation: et / n,
                mean_rotation: er / n,
                mean_ms: 1e3 * time / trials.max(1) as f64,
            }
        })
        .collect()
}
