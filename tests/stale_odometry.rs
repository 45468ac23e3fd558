//! Stale odometry on real data: 21 scans of the raw MIT-CSAIL log (1572–1592), over which the
//! odometry stalls for 0.85 s (scans 1580–1583 repeat 1579's reading bit for bit) while the
//! robot turns in place, then jumps by 85.5° in one scan.

mod common;
use common::data;
use flatsam::io::{read_laser_log, LogOptions};
use flatsam::scan_odometry::{scan_odometry, Link, ScanOdometry};
use flatsam::slam::SlamParams;

fn run(bridge: bool) -> ScanOdometry {
    let log = read_laser_log(
        &data("laser/mit-csail-1572-1592.clf"),
        &LogOptions::default(),
    )
    .unwrap();
    assert_eq!(log.scans.len(), 21);
    let mut params = SlamParams::default().front;
    params.bridge_stale_odometry = bridge;
    scan_odometry(&log, &params).unwrap()
}

/// The links whose two keyframes both lie in the stall (excerpt scans 7 to 12: the last fresh
/// reading before it to the first after).
fn in_stall(s: &ScanOdometry) -> Vec<&Link> {
    s.links
        .iter()
        .enumerate()
        .filter(|(k, _)| s.keyframes[*k].scan >= 7 && s.keyframes[k + 1].scan <= 12)
        .map(|(_, l)| l)
        .collect()
}

#[test]
fn a_stalled_odometry_is_bridged_and_the_scans_kept() {
    // read as it is, the odometry says the robot stood still while its scans turned: the
    // matches of the still steps disagree with it beyond any doubt and are dropped
    let held = run(false);
    let dropped = in_stall(&held)
        .iter()
        .filter(|l| l.odometry.delta.theta().abs() < 1e-9 && l.scan_match.is_err())
        .count();
    assert!(dropped >= 2, "{dropped} still steps dropped");
    // bridged, the odometry turns with the scans: each match within 5° of it, and kept
    let bridged = run(true);
    let stalled = in_stall(&bridged);
    assert!(!stalled.is_empty());
    for l in &stalled {
        let (z, _, _) = l.scan_match.as_ref().expect("kept");
        let (turn, odometry) = (
            z.theta().to_degrees(),
            l.odometry.delta.theta().to_degrees(),
        );
        assert!(turn > 20.0, "the scans turn {turn:.1}°");
        assert!(
            (turn - odometry).abs() < 5.0,
            "{turn:.1}° against {odometry:.1}°"
        );
    }
}
