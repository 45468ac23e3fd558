//! Scan odometry end to end: a simulated log with known ground truth, and the CLI on a bundled
//! excerpt of a real log.

mod common;
use common::data;
use common::laser::simulated_log;
use flatsam::eval::{evaluate, Relation, Trajectory};
use flatsam::io::{read_graph, LaserLog, ReadOptions, StampedOdometry};
use flatsam::scan_odometry::{scan_odometry, MatcherKind, ScanOdometryParams};
use flatsam_factors::Pose2;

use std::process::Command;

fn relations(stamps: &[f64], truth: &[Pose2]) -> Vec<Relation> {
    (1..stamps.len())
        .map(|k| Relation {
            t1: stamps[0],
            t2: stamps[k],
            delta: truth[0].between(&truth[k]),
            line: k,
        })
        .collect()
}

#[test]
fn scan_odometry_beats_the_odometry_on_a_simulated_log() {
    let (log, truth) = simulated_log();
    for matcher in [MatcherKind::Wlsm, MatcherKind::Icp] {
        let params = ScanOdometryParams {
            matcher,
            ..ScanOdometryParams::default()
        };
        let so = scan_odometry(&log, &params).unwrap();
        // 20 m of travel: at most one keyframe per 0.5 m of path or 0.5 rad of turning.
        assert!(
            (25..=46).contains(&so.keyframes.len()),
            "{} keyframes",
            so.keyframes.len()
        );
        assert_eq!(so.failed_matches(), 0);
        let stamps: Vec<f64> = so.keyframes.iter().map(|k| k.stamp).collect();
        let kf_truth: Vec<Pose2> = so.keyframes.iter().map(|k| truth[k.scan]).collect();
        let rel = relations(&stamps, &kf_truth);
        let score = |poses: Vec<Pose2>| {
            let t = Trajectory::new(stamps.iter().copied().zip(poses).collect());
            evaluate(&t, &rel)
        };
        let odo = score(so.keyframes.iter().map(|k| k.odometry).collect());
        let scan = score(so.keyframes.iter().map(|k| k.pose).collect());
        assert_eq!(scan.used, rel.len());
        // The odometry's heading bias (0.004 rad per step) drifts it by metres; the matches keep the
        // trajectory within centimetres of the truth.
        assert!(
            odo.translation.mean > 1.0,
            "odometry {}",
            odo.translation.mean
        );
        assert!(
            scan.translation.mean < 0.1 && scan.rotation_deg.max < 1.0,
            "{}: scan odometry {} m, {} deg",
            matcher.name(),
            scan.translation.mean,
            scan.rotation_deg.max
        );
        // Each keyframe is also matched against up to ten earlier ones.
        assert!(
            so.extra.len() > 4 * so.links.len() / 2,
            "{}",
            so.extra.len()
        );
        // The graph has one odometry and one scan-match edge per consecutive pair, plus the
        // matches to earlier keyframes.
        let g = so.pose_graph();
        assert_eq!(g.keyframes.len(), so.keyframes.len());
        assert_eq!(
            g.edges.len(),
            so.links.len() + so.used_matches() + so.extra.len()
        );
        assert_eq!(g.factor_graph(|_| None, None).unwrap().len(), g.edges.len());
        assert_eq!(g.document("simulated").poses.len(), so.keyframes.len());
    }
}

#[test]
fn a_log_without_odometry_or_scans_is_an_error() {
    let (mut log, _) = simulated_log();
    for s in &mut log.scans {
        s.odom = None;
    }
    let e = scan_odometry(&log, &ScanOdometryParams::default()).unwrap_err();
    assert!(e.to_string().contains("no odometry"), "{e}");
    let empty = LaserLog::default();
    assert!(scan_odometry(&empty, &ScanOdometryParams::default()).is_err());
}

#[test]
fn cli_writes_a_graph_that_solve_and_eval_take() {
    let dir = std::env::temp_dir().join(format!("flatsam-so-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("aces.g2o");
    let bin = env!("CARGO_BIN_EXE_flatsam");
    let o = Command::new(bin)
        .args(["scan-odometry", "--json", "--matcher", "icp", "-o"])
        .arg(&out)
        .arg(data("laser/aces-head.clf"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let keyframes = report["keyframes"].as_u64().unwrap() as usize;
    assert!(keyframes > 2);
    let doc = read_graph(&out, &ReadOptions::default()).unwrap();
    assert_eq!(doc.poses.len(), keyframes);
    let stamps = std::fs::read_to_string(out.with_extension("stamps")).unwrap();
    assert_eq!(
        stamps.lines().filter(|l| !l.starts_with('#')).count(),
        keyframes
    );
    // The graph solves.
    let solved = dir.join("solved.g2o");
    let s = Command::new(bin)
        .args(["solve", "-q"])
        .arg(&out)
        .arg("-o")
        .arg(&solved)
        .status()
        .unwrap();
    assert!(s.success());
    // A missing log fails without leaving an output behind.
    let missing = dir.join("missing.g2o");
    let o = Command::new(bin)
        .args(["scan-odometry", "-o"])
        .arg(&missing)
        .arg(dir.join("no-such.clf"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(!missing.exists() && !missing.with_extension("stamps").exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// Encoder counts instead of odometry poses: equal counts on both wheels are a straight line of
/// `Δticks · 2π r / N` per step.
#[test]
fn wheel_encoder_counts_become_odometry() {
    use flatsam::io::WheelTicks;
    use flatsam_factors::odometry::DiffDriveParams;
    let (mut log, _) = simulated_log();
    for (k, s) in log.scans.iter_mut().enumerate() {
        s.odom = None;
        log.wheel_ticks.push(WheelTicks {
            stamp: s.stamp,
            left: 100 * k as i64,
            right: 100 * k as i64,
            source_index: k + 1,
        });
    }
    let mut wheels = DiffDriveParams::symmetric(0.05, 0.3);
    wheels.ticks_per_revolution = Some(1000.0);
    let params = ScanOdometryParams {
        wheels: Some(wheels),
        extra_neighbors: 0,
        ..ScanOdometryParams::default()
    };
    let so = scan_odometry(&log, &params).unwrap();
    let per_step = 100.0 * 2.0 * std::f64::consts::PI * 0.05 / 1000.0;
    for kf in &so.keyframes {
        let o = kf.odometry;
        assert!(
            (o.x() - per_step * kf.scan as f64).abs() < 1e-9,
            "{o:?} at scan {}",
            kf.scan
        );
        assert!(o.y().abs() < 1e-12 && o.theta().abs() < 1e-12);
    }
}

/// A guess 20–24° and up to 0.4 m (in x and y) off, and a local matcher of narrow basin (WLSM
/// without its rotation histogram, with a tight correspondence gate): from the guess alone it
/// lands in another basin most of the time; with the global search behind it (a window of 3σ of
/// the guess's covariance), the match is found from nearly every such guess.
#[test]
fn the_global_search_rescues_matches_from_a_wrong_basin() {
    use flatsam::scan_odometry::{match_with_search, FrontSearchParams};
    use flatsam_factors::nalgebra::Matrix3;
    use flatsam_factors::scan_match::{PreparedScan, RangeBearingNoise, SurfaceParams};
    use flatsam_factors::testing::scan::{Room, Sensor};
    use flatsam_factors::testing::Rng;

    let room = Room::office();
    let sensor = Sensor::lms();
    use flatsam_factors::scan_match::{Wlsm, WlsmParams};
    let mut wp = WlsmParams::default();
    wp.matching.rotation_search = 0.0;
    wp.matching.initial_gate = 0.25;
    let matcher: Box<dyn flatsam_factors::scan_match::ScanMatcher> =
        Box::new(Wlsm::try_new(wp).expect("valid parameters"));
    let noise = RangeBearingNoise::default();
    let surface = SurfaceParams::default();
    let cov = Matrix3::from_diagonal(&flatsam_factors::nalgebra::Vector3::new(
        0.15f64.powi(2),
        0.15f64.powi(2),
        0.15f64.powi(2),
    ));
    let search = FrontSearchParams::default();
    let mut rng = Rng::new(7);
    let trials = 40;
    let (mut local_ok, mut search_ok) = (0, 0);
    for _ in 0..trials {
        let (a, b) = room.free_pair(4.0, 2.5, 0.8, 0.3, 0.4, &mut rng);
        let truth = a.between(&b);
        let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        let err_r = sign * (20.0 + 4.0 * rng.uniform()).to_radians();
        let err_t = (rng.symmetric(0.4), rng.symmetric(0.4));
        let guess = Pose2::new(
            truth.x() + err_t.0,
            truth.y() + err_t.1,
            truth.theta() + err_r,
        );
        let prep = |p: &Pose2, rng: &mut Rng| {
            PreparedScan::try_new(&room.scan(p, &sensor, rng), &noise, &surface, 30)
                .expect("a dense scan")
        };
        let (ra, rb) = (prep(&a, &mut rng), prep(&b, &mut rng));
        let close = |z: &Pose2| {
            let e = truth.between(z);
            e.t.norm() < 0.02 && e.theta().abs() < 0.5f64.to_radians()
        };
        if matcher
            .match_scans(&ra, &rb, &guess)
            .is_ok_and(|m| close(&m.delta))
        {
            local_ok += 1;
        }
        if match_with_search(matcher.as_ref(), &search, &ra, &rb, &guess, &cov)
            .is_ok_and(|m| close(&m.result.delta))
        {
            search_ok += 1;
        }
    }
    assert!(
        search_ok >= trials * 95 / 100,
        "with the search: {search_ok} of {trials}"
    );
    assert!(
        local_ok + 8 <= search_ok,
        "the local matcher alone: {local_ok} of {trials} (with the search {search_ok})"
    );
}

/// CARMEN's `FLASER` carries the last odometry the logger received, not the pose at the scan's
/// stamp. Here the `ODOM` stream runs between the scans (at `t + 0.05`, the true odometry there)
/// and each scan carries the record before it, 0.05 s stale: the odometry at the scans is the
/// stream interpolated at their stamps. With stamps out of order, the stream's timing cannot be
/// trusted and the scans' own poses are kept.
#[test]
fn the_odometry_at_a_scan_is_the_stream_at_its_stamp_not_the_stale_record() {
    let (mut log, _) = simulated_log();
    let truth: Vec<Pose2> = log.scans.iter().map(|s| s.odom.unwrap()).collect();
    let n = truth.len();
    log.odometry = (0..n - 1)
        .map(|k| StampedOdometry {
            stamp: log.scans[k].stamp + 0.05,
            pose: truth[k].interpolate(&truth[k + 1], 0.5),
            velocity: None,
            source_index: k,
        })
        .collect();
    for k in 1..n {
        log.scans[k].odom = Some(log.odometry[k - 1].pose);
    }
    let params = ScanOdometryParams::default();
    let so = scan_odometry(&log, &params).unwrap();
    // interior scans: interpolated between two midpoints, the true pose up to the odometry's
    // step-to-step noise; the stale records lag by half a step, 2.5 cm at 0.5 m/s
    let mean = |f: &dyn Fn(usize) -> f64| (1..n - 1).map(f).sum::<f64>() / (n - 2) as f64;
    let ours = mean(&|k| truth[k].between(&so.odometry[k]).t.norm());
    let stale = mean(&|k| truth[k].between(&log.scans[k].odom.unwrap()).t.norm());
    assert!(
        ours < 0.05 * stale && stale > 0.02,
        "{ours} against {stale}"
    );
    for (k, (t, o)) in truth
        .iter()
        .zip(&so.odometry)
        .enumerate()
        .take(n - 1)
        .skip(1)
    {
        let e = t.between(o).t.norm();
        assert!(e < 5e-3, "scan {k}: {e}");
    }

    log.anomalies.odometry_out_of_order = 1;
    let so = scan_odometry(&log, &params).unwrap();
    for k in 1..n {
        assert_eq!(so.odometry[k], log.scans[k].odom.unwrap(), "scan {k}");
    }
}

/// An odometry stream stamped 0.1 s late (its record stamped `t` is the pose at `t − 0.1`): the
/// offset is found from the scan matches, and the odometry at each scan is read at its stamp
/// plus that offset.
#[test]
fn a_late_odometry_clock_is_found_and_corrected() {
    let (mut log, _) = simulated_log();
    let truth: Vec<Pose2> = log.scans.iter().map(|s| s.odom.unwrap()).collect();
    let n = truth.len();
    log.odometry = (0..n)
        .map(|k| StampedOdometry {
            stamp: log.scans[k].stamp + 0.1,
            pose: truth[k],
            velocity: None,
            source_index: k,
        })
        .collect();
    // the records' own poses are what the logger had then: the stream's last record
    for k in 0..n {
        log.scans[k].odom = Some(truth[k.saturating_sub(1)]);
    }
    let so = scan_odometry(&log, &ScanOdometryParams::default()).unwrap();
    assert!(
        (so.odometry_time_offset - 0.1).abs() <= 0.011,
        "{}",
        so.odometry_time_offset
    );
    for (k, (t, o)) in truth.iter().zip(&so.odometry).enumerate().take(n - 2) {
        let e = t.between(o).t.norm();
        assert!(e < 5e-3, "scan {k}: {e}");
    }
    // without the estimate, the stream read at the scans' own stamps lags by one step
    let params = ScanOdometryParams {
        estimate_time_offset: false,
        ..ScanOdometryParams::default()
    };
    let so = scan_odometry(&log, &params).unwrap();
    assert_eq!(so.odometry_time_offset, 0.0);
    let lag = truth[200].between(&so.odometry[200]).t.norm();
    assert!(lag > 0.04, "{lag}");
}

/// Every odometry pose from scan `k0` on turned by `degrees` about the one before: the odometry
/// turns where the robot did not (a slip), or misses a turn the robot made.
fn turn_odometry_at(log: &mut LaserLog, k0: usize, degrees: f64) {
    let pivot = log.scans[k0 - 1]
        .odom
        .expect("the simulated scans carry odometry");
    let turn = pivot
        .compose(&Pose2::new(0.0, 0.0, degrees.to_radians()))
        .compose(&pivot.inverse());
    let t0 = log.scans[k0].stamp;
    for s in &mut log.scans[k0..] {
        s.odom = s.odom.map(|o| turn.compose(&o));
    }
    for o in log.odometry.iter_mut().filter(|o| o.stamp >= t0) {
        o.pose = turn.compose(&o.pose);
    }
}

/// The heading error (degrees) of the motion from the first keyframe to the last.
fn heading_error(so: &flatsam::scan_odometry::ScanOdometry, truth: &[Pose2]) -> f64 {
    let (first, last) = (&so.keyframes[0], so.keyframes.last().unwrap());
    let estimated = first.pose.between(&last.pose);
    let true_motion = truth[first.scan].between(&truth[last.scan]);
    true_motion.between(&estimated).theta().abs().to_degrees()
}

/// A lost step: the odometry misses an 80° turn (a gap in its record), far beyond the global
/// search's window (at most 25°). Neither the guess nor the window's best pose fits the scan, so
/// the wide search runs, finds the turn, and the trajectory keeps its heading; without it the
/// step is lost.
#[test]
fn a_turn_the_odometry_missed_is_found_by_the_wide_search() {
    use flatsam::scan_odometry::FrontSearchParams;
    let (mut log, truth) = simulated_log();
    turn_odometry_at(&mut log, 150, -80.0);
    let params = ScanOdometryParams {
        search: Some(FrontSearchParams::default()),
        ..ScanOdometryParams::default()
    };
    let so = scan_odometry(&log, &params).unwrap();
    let found = heading_error(&so, &truth);
    assert_eq!(so.recoveries(), 1, "steps recovered");
    assert!(found < 1.0, "heading error with the step found: {found}°");
    let without = ScanOdometryParams {
        search: Some(FrontSearchParams {
            recovery: None,
            ..FrontSearchParams::default()
        }),
        ..params
    };
    let so = scan_odometry(&log, &without).unwrap();
    let lost = heading_error(&so, &truth);
    assert_eq!(so.recoveries(), 0);
    assert!(lost > 50.0, "heading error with the step lost: {lost}°");
}

/// A wheel slip: the odometry turns 12° in one step where the robot did not. The consecutive
/// match that says so disagrees with the odometry far beyond `max_disagreement`; the global
/// search finds the scans fit it much better than the odometry's own pose, so it is kept (a
/// slip), and the trajectory keeps its heading. Without that evidence the match is dropped and
/// the trajectory takes the slip.
#[test]
fn a_slipping_odometry_is_overruled_by_the_scans() {
    use flatsam::scan_odometry::FrontSearchParams;
    use flatsam_factors::odometry::PoseOdometryParams;
    let (mut log, truth) = simulated_log();
    // the slip, at the 150th scan
    turn_odometry_at(&mut log, 150, 12.0);
    let heading_error = |params: &ScanOdometryParams| {
        let so = scan_odometry(&log, params).unwrap();
        (
            so.slips(),
            so.rejected_matches(),
            heading_error(&so, &truth),
        )
    };
    // the search on, as `slam` runs it, and an odometry trusted in heading (σ 0.6° a metre and
    // 1.3° a radian), which makes a 12° turn in one step far outside it
    let params = ScanOdometryParams {
        search: Some(FrontSearchParams::default()),
        odometry: PoseOdometryParams {
            heading_per_meter: 1e-4,
            heading_per_radian: 5e-4,
            ..PoseOdometryParams::default()
        },
        ..ScanOdometryParams::default()
    };
    let (slips, rejected, kept) = heading_error(&params);
    assert_eq!((slips, rejected), (1, 0), "slips, rejected matches");
    assert!(kept < 1.0, "heading error with the slip overruled: {kept}°");
    let never = ScanOdometryParams {
        slip_evidence: f64::INFINITY,
        ..params
    };
    let (slips, rejected, dropped) = heading_error(&never);
    assert_eq!((slips, rejected), (0, 1), "slips, rejected matches");
    assert!(
        dropped > 10.0,
        "heading error with the match dropped: {dropped}°"
    );
}

/// The keyframe trigger of a lost guess (`RecoveryParams::lost_guess_score`) tells a motion the
/// odometry missed from a scan that explains little anywhere. In one log, the odometry misses an
/// 80° turn in place at scan 64, and scan 34 is replaced by a scan of another building. Where the
/// odometry puts them, the last keyframe's scan explains almost none of either. The turned scan
/// fits well somewhere in the lost step's window, so it becomes a keyframe. The foreign one fits
/// nowhere, so it does not, and the scans around it keep their keyframes.
#[test]
fn a_missed_turn_makes_a_keyframe_and_a_foreign_scan_does_not() {
    use common::laser::{block, unread_turn_log};
    use flatsam::scan_odometry::FrontSearchParams;
    use flatsam_factors::testing::scan::{Rng, Sensor};
    let (mut log, _) = unread_turn_log(80.0);
    let elsewhere = block().scan(&Pose2::new(5.0, 5.0, 0.3), &Sensor::lms(), &mut Rng::new(3));
    log.scans[34].scan = elsewhere;
    let chosen = |params: &ScanOdometryParams| -> Vec<usize> {
        let so = scan_odometry(&log, params).unwrap();
        so.keyframes.iter().map(|k| k.scan).collect()
    };
    let params = ScanOdometryParams {
        search: Some(FrontSearchParams::default()),
        ..ScanOdometryParams::default()
    };
    let with = chosen(&params);
    assert!(
        with.contains(&64),
        "the turned scan is a keyframe: {with:?}"
    );
    assert!(!with.contains(&34), "the foreign scan is not: {with:?}");
    // without the trigger, neither is
    let mut off = params.clone();
    if let Some(r) = off.search.as_mut().and_then(|s| s.recovery.as_mut()) {
        r.lost_guess_score = 0.0;
    }
    let without = chosen(&off);
    assert!(
        !without.contains(&64) && !without.contains(&34),
        "{without:?}"
    );
    assert_eq!(with.len(), without.len() + 1);
}
