//! `slam` with the window's multi-scan odometry (`--online-multi-scan N`): the readings stay in
//! the window, the pairwise matches they replace go to the map alone, the online estimate's steps
//! are closer to the truth than with pairwise matches on a simulated drive, and runs are bit for
//! bit.

mod common;
use common::laser::{block, drive};
use flatsam::io::LaserLog;
use flatsam::keyframes::EdgeSource;
use flatsam::slam::multiscan::MultiScanParams;
use flatsam::slam::{run, Slam, SlamParams};
use flatsam_factors::Pose2;

fn slam(log: &LaserLog, multi: bool) -> Slam {
    let p = SlamParams {
        multi_scan: multi.then(MultiScanParams::default),
        ..Default::default()
    };
    run(log, &p, None, &|_| {}).unwrap()
}

/// Mean translation (m) and rotation (degrees) error of the online estimate's steps between
/// consecutive keyframes, against the truth.
fn online_step_error(s: &Slam, truth: &[Pose2]) -> (f64, f64) {
    let kf = &s.front.keyframes;
    let (mut t, mut r) = (0.0, 0.0);
    for k in 1..kf.len() {
        let want = truth[kf[k - 1].scan].between(&truth[kf[k].scan]);
        let got = s.online[k - 1].1.between(&s.online[k].1);
        let d = want.between(&got);
        t += d.x().hypot(d.y());
        r += d.theta().abs().to_degrees();
    }
    let n = (kf.len() - 1) as f64;
    (t / n, r / n)
}

#[test]
fn the_window_aligns_scans_jointly_and_keeps_the_readings_to_itself() {
    let (log, truth) = drive(
        &block(),
        Pose2::new(-6.0, -5.0, 0.0),
        &[(9.0, -5.0), (9.0, 5.0), (-9.0, 5.0), (-9.0, -5.0)],
        11,
    );
    let pairwise = slam(&log, false);
    let multi = slam(&log, true);
    let report = multi.report.multi_scan.clone().expect("multi-scan on");
    assert!(pairwise.report.multi_scan.is_none());
    assert_eq!(report.keyframes, 5);
    let n = multi.front.keyframes.len();
    assert!(
        report.readings > 50 * n && report.surface_factors > report.readings,
        "{report:?} over {n} keyframes"
    );
    // the pairwise matches between keyframes fewer than 5 apart reached the map, most of them
    // through the global graph alone (the pairs whose readings aligned them)
    let near = multi
        .graph
        .edges
        .iter()
        .filter(|e| e.source == EdgeSource::ScanMatch)
        .filter(|e| e.i.index().abs_diff(e.j.index()) < 5)
        .count();
    let pruned = multi.report.pruned.scan_match;
    assert!(near > n / 2, "{near} near matches");
    assert!(
        2 * report.global_only_matches >= near && report.global_only_matches <= near + pruned,
        "{} given to the global graph alone, {near} in the final graph, {pruned} pruned",
        report.global_only_matches
    );
    // no reading in the map
    assert_eq!(multi.graph.values.len(), pairwise.graph.values.len());
    // the online estimate: the window's steps closer to the truth in translation than with
    // pairwise matches (0.0037 against 0.0066 m when written), and not much off in rotation
    // (0.059° against 0.050°)
    let (tp, rp) = online_step_error(&pairwise, &truth);
    let (tm, rm) = online_step_error(&multi, &truth);
    assert!(
        tm < 0.8 * tp && rm < 1.5 * rp && rm < 0.1,
        "online steps: multi-scan {tm:.4} m {rm:.3}°, pairwise {tp:.4} m {rp:.3}°"
    );
    // bit for bit
    let again = slam(&log, true);
    assert_eq!(multi.online.len(), again.online.len());
    for (a, b) in multi.online.iter().zip(&again.online) {
        assert_eq!(
            (a.1.x().to_bits(), a.1.y().to_bits(), a.1.theta().to_bits()),
            (b.1.x().to_bits(), b.1.y().to_bits(), b.1.theta().to_bits())
        );
    }
    assert_eq!(multi.map.to_pgm(), again.map.to_pgm());
}

#[test]
fn a_multi_scan_longer_than_the_window_is_refused() {
    let (log, _) = drive(&block(), Pose2::new(-6.0, -5.0, 0.0), &[(-3.0, -5.0)], 3);
    let mut p = SlamParams::default();
    p.multi_scan = Some(MultiScanParams {
        keyframes: p.window + 1,
        ..Default::default()
    });
    let e = run(&log, &p, None, &|_| {}).err().expect("refused");
    assert!(e.to_string().contains("multi-scan"), "{e}");
}

#[test]
fn online_multi_scan_from_the_command_line() {
    use common::laser::intel_excerpt;
    use common::{flatsam, temp_dir};
    let dir = temp_dir("slam-multiscan");
    let log = dir.join("intel-600.clf");
    intel_excerpt(600, &log);
    let out = dir.join("intel.g2o");
    let run = |extra: &[&str]| {
        let mut args = vec!["slam", log.to_str().unwrap(), "-o", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--json", "-q"]);
        let o = flatsam(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let report = run(&["--online-multi-scan", "3"]);
    let m = &report["multi_scan"];
    assert_eq!(m["keyframes"].as_u64(), Some(3));
    assert!(m["readings"].as_u64().unwrap() > 5_000, "{m}");
    // the online estimate: a pose per keyframe, in stamp order
    let online = common::numeric_rows(&out.with_extension("online.traj"));
    assert_eq!(online.len() as u64, report["keyframes"].as_u64().unwrap());
    assert!(online.windows(2).all(|w| w[0][0] < w[1][0]));
    assert!(report["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .any(|p| p.as_str().unwrap().ends_with(".online.traj")));
    // without the flag the report has none, and a window longer than the lag is refused
    assert!(run(&[])["multi_scan"].is_null());
    let o = flatsam(&[
        "slam",
        log.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--online-multi-scan",
        "31",
        "-q",
    ]);
    assert!(!o.status.success());
}
