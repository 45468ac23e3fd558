//! A line extractor written outside the crates, plugged into `slam`: the extension point of the
//! line plugin. This one cuts the readings at gaps and halves each run until every half fits one
//! line (`fit_line`) within 3 cm.

mod common;
use common::laser::simulated_log;
use flatsam::slam::lines::{ExtractorChoice, LineParams};
use flatsam::slam::{run, SlamParams};
use flatsam_factors::lines::{fit_line, position_along, LineExtractor, LineSegment};
use flatsam_factors::scan_match::RangeBearingNoise;
use flatsam_factors::{LaserScan, Point2};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

struct Halving {
    calls: AtomicUsize,
}

/// Fit `run`, or halve it until the halves fit.
fn halve(run: &[(Point2, f64, f64)], noise: &RangeBearingNoise, out: &mut Vec<LineSegment>) {
    if run.len() < 10 {
        return;
    }
    let p: Vec<Point2> = run.iter().map(|r| r.0).collect();
    let c: Vec<_> = run
        .iter()
        .map(|r| noise.point_covariance(r.1, r.2))
        .collect();
    match fit_line(&p, &c, noise.sigma_surface.powi(2)) {
        Some(f) if f.max_distance <= 0.03 => {
            let mut e = [p[0], p[p.len() - 1]].map(|q| position_along(&f.line, &q));
            e.sort_by(f64::total_cmp);
            out.push(LineSegment {
                line: f.line,
                covariance: f.covariance,
                extent: e,
                end_sigma: [0.05, 0.05],
                points: p.len(),
            });
        }
        _ => {
            let m = run.len() / 2;
            halve(&run[..m], noise, out);
            halve(&run[m..], noise, out);
        }
    }
}

impl LineExtractor for Halving {
    fn name(&self) -> &str {
        "halving"
    }
    fn extract(&self, scan: &LaserScan) -> Vec<LineSegment> {
        self.calls.fetch_add(1, Ordering::Relaxed);
        let noise = RangeBearingNoise::default();
        let pts: Vec<(Point2, f64, f64)> = (0..scan.len())
            .filter(|&i| scan.is_valid(i))
            .map(|i| (scan.point(i), scan.ranges()[i], scan.angles()[i]))
            .collect();
        let mut out = Vec::new();
        let mut start = 0;
        for i in 1..=pts.len() {
            if i < pts.len() && (pts[i].0 - pts[i - 1].0).norm() < 0.3 {
                continue;
            }
            halve(&pts[start..i], &noise, &mut out);
            start = i;
        }
        out
    }
}

#[test]
fn slam_maps_lines_with_an_extractor_from_outside() {
    let (log, _) = simulated_log();
    let x = Arc::new(Halving {
        calls: AtomicUsize::new(0),
    });
    let params = SlamParams {
        lines: Some(LineParams {
            extractor: ExtractorChoice::Custom(x.clone()),
            ..LineParams::default()
        }),
        ..SlamParams::default()
    };
    let s = run(&log, &params, None, &|_| {}).unwrap();
    let report = s.report.lines.as_ref().unwrap();
    assert_eq!(report.extractor, "halving");
    // called once per keyframe, and its segments became landmarks with their observations
    assert_eq!(x.calls.load(Ordering::Relaxed), s.front.keyframes.len());
    assert!(report.segments > 0 && report.landmarks > 0, "{report:?}");
    assert_eq!(report.observations, s.graph.line_edges.len());
    assert!(s.graph.line_edges.len() >= report.landmarks * 3);
}
