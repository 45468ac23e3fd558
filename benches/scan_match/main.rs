//! Scan-matcher measurements: covariance consistency and speed on simulated scans, and Pfister's
//! robustness protocol on real keyframe pairs of the ACES and Intel logs (when the workplace's
//! `../shared/data/laser` is present).
//!
//! `cargo bench --bench scan_match [-- PAIRS_PER_LOG PERTURBATIONS_PER_PAIR SYNTHETIC_TRIALS]`

mod robustness;
mod synthetic;

use flatsam::factors::scan_match::{
    PointToLineIcp, PreparedScan, RangeBearingNoise, ScanMatcher, SurfaceParams, Wlsm, WlsmParams,
};
use flatsam::io::{read_laser_log, LogOptions};
use flatsam::scan_odometry::{scan_odometry, MatcherKind, ScanOdometryParams};
use robustness::RealPair;
use std::path::Path;

fn matchers() -> Vec<(&'static str, Box<dyn ScanMatcher>)> {
    vec![
        ("WLSM weighted", Box::new(Wlsm::default())),
        (
            "WLSM unweighted",
            Box::new(
                Wlsm::try_new(WlsmParams {
                    weighted: false,
                    ..WlsmParams::default()
                })
                .expect("valid parameters"),
            ),
        ),
        ("point-to-line ICP", Box::new(PointToLineIcp::default())),
    ]
}

/// Consecutive keyframe pairs of a log, with ICP's displacement from the odometry guess as the
/// reference around which starts are drawn (pairs where it fails are skipped).
fn real_pairs(path: &Path, source: &'static str, max_pairs: usize) -> (Vec<RealPair>, usize) {
    let log = match read_laser_log(path, &LogOptions::default()) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("skipping {}: {e}", path.display());
            return (Vec::new(), 0);
        }
    };
    let params = ScanOdometryParams {
        matcher: MatcherKind::Icp,
        extra_neighbors: 0,
        ..ScanOdometryParams::default()
    };
    let so = scan_odometry(&log, &params).expect("scan odometry on a real log");
    let noise = RangeBearingNoise::default();
    let surface = SurfaceParams::default();
    let icp = PointToLineIcp::default();
    let n = so.links.len();
    let stride = (n / max_pairs.max(1)).max(1);
    let mut out = Vec::new();
    let mut disagreeing = 0;
    for k in (1..=n).step_by(stride) {
        let (a, b) = (&so.keyframes[k - 1], &so.keyframes[k]);
        let (sa, sb) = (&log.scans[a.scan], &log.scans[b.scan]);
        let l = sa.laser_offset;
        let guess = l
            .inverse()
            .compose(&a.odometry.between(&b.odometry))
            .compose(&l);
        let (Ok(pa), Ok(pb)) = (
            PreparedScan::try_new(&sa.scan, &noise, &surface, 30),
            PreparedScan::try_new(&sb.scan, &noise, &surface, 30),
        ) else {
            continue;
        };
        let Ok(ri) = icp.match_scans(&pa, &pb, &guess) else {
            disagreeing += 1;
            continue;
        };
        out.push(RealPair {
            source,
            reference: pa,
            current: pb,
            truth: ri.delta,
        });
        if out.len() >= max_pairs {
            break;
        }
    }
    (out, disagreeing)
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let pairs_per_log = args.first().copied().unwrap_or(250);
    let per_pair = args.get(1).copied().unwrap_or(4);
    let synthetic_trials = args.get(2).copied().unwrap_or(1000);

    println!(
        "## Simulated scans ({synthetic_trials} pairs, 181 beams / 180°, σ_r 1 cm, σ_b 0.1°)\n"
    );
    println!("| matcher | mean NEES | median NEES | rms translation (mm) | rms rotation (mrad) | failures | match ms | prepare ms (one scan) |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    for r in synthetic::run(&matchers(), synthetic_trials) {
        println!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.3} | {} | {:.3} | {:.3} |",
            r.name,
            r.mean_nees,
            r.median_nees,
            1e3 * r.rms_translation,
            1e3 * r.rms_rotation,
            r.failures,
            r.mean_match_ms,
            r.mean_prepare_ms
        );
    }

    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/laser");
    if !data.exists() {
        println!(
            "\n(no {}: the real-log protocol is skipped)",
            data.display()
        );
        return;
    }
    let mut pairs = Vec::new();
    for (file, name) in [("aces.clf", "ACES"), ("intel.clf.gz", "Intel")] {
        let (p, dropped) = real_pairs(&data.join(file), name, pairs_per_log);
        println!(
            "\n{name}: {} keyframe pairs ({dropped} skipped: ICP fails from the odometry)",
            p.len()
        );
        pairs.extend(p);
    }
    let sources: std::collections::BTreeSet<&str> = pairs.iter().map(|p| p.source).collect();
    println!(
        "\n## Robustness on {} real pairs from {:?}, {per_pair} perturbations each\n",
        pairs.len(),
        sources
    );
    println!("| matcher | initial error | trials | converged | rate | mean error (mm / mrad) | mean ms |");
    println!("|---|---|---:|---:|---:|---|---:|");
    for (radius, angle) in [(0.3, 0.3), (0.6, 0.6)] {
        for r in robustness::run(&pairs, &matchers(), radius, angle, per_pair) {
            println!(
                "| {} | {:.1} m / {:.1} rad | {} | {} | {:.1}% | {:.2} / {:.2} | {:.3} |",
                r.matcher,
                r.radius,
                r.angle,
                r.trials,
                r.converged,
                100.0 * r.converged as f64 / r.trials.max(1) as f64,
                1e3 * r.mean_translation,
                1e3 * r.mean_rotation,
                r.mean_ms
            );
        }
    }
}
