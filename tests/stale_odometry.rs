//! Stale odometry on real data, from the raw MIT-CSAIL log: 21 scans (1572–1592) over which the
//! odometry stalls for 0.85 s (scans 1580–1583 repeat 1579's reading bit for bit) while the
//! robot turns in place, then jumps by 85.5° in one scan; and 13 scans (1593–1605) over which
//! its position stalls at 1600 (it repeats 1599's while the heading is read) as the robot drives
//! at 1.2 m/s, then jumps 0.66 m in 0.21 s.

mod common;
use common::data;
use flatsam::io::{read_laser_log, LogOptions};
use flatsam::scan_odometry::{scan_odometry, Link, ScanOdometry};
use flatsam::slam::SlamParams;

fn run(bridge: bool) -> ScanOdometry {
    run_on("laser/mit-csail-1572-1592.clf", 21, bridge)
}

fn run_on(file: &str, scans: usize, bridge: bool) -> ScanOdometry {
    let log = read_laser_log(&data(file), &LogOptions::default()).unwrap();
    assert_eq!(log.scans.len(), scans);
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

#[test]
fn a_stalled_position_is_bridged_and_the_scans_kept() {
    let run = |bridge| run_on("laser/mit-csail-1593-1605.clf", 13, bridge);
    // the links between the last fresh position before the stall (excerpt scan 6) and the first
    // after it (8)
    let stall = |s: &ScanOdometry| -> Vec<Link> {
        (0..s.links.len())
            .filter(|&k| s.keyframes[k].scan >= 6 && s.keyframes[k + 1].scan <= 8)
            .map(|k| s.links[k].clone())
            .collect()
    };
    // held, the odometry says the robot stood still, then jumped 0.66 m: the still step's match
    // disagrees with it and is dropped (measured d² 251), the jump's is kept only as a slip
    let held = stall(&run(false));
    assert!(
        held.iter()
            .any(|l| l.odometry.delta.t.norm() < 1e-9 && l.scan_match.is_err()),
        "{held:?}"
    );
    assert!(held.iter().all(|l| l.scan_match.is_err() || l.slip));
    // bridged, every link over the stall agrees with the odometry and is kept as it is (measured:
    // one link, the match 0.45 m against the odometry's 0.64 m)
    let bridged = stall(&run(true));
    assert!(!bridged.is_empty());
    for l in &bridged {
        assert!(l.scan_match.is_ok() && !l.slip, "{l:?}");
    }
}
