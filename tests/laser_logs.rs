//! Laser logs: CARMEN excerpts of the real logs, the malformed corpus, `log-info` (ROS 2 bags:
//! `ros2_logs.rs`).
//!
//! The expected counts were taken from the excerpts with grep/awk (see tests/data/README.md), the
//! MCAP fixture's values with the Python `mcap` + `mcap-ros2-support` readers, not from this parser.

mod common;
use common::laser::{close, laser, lenient, strict};
use common::{flatsam, temp_dir};
use flatsam::io::{parse_carmen, read_laser_log, IoError, LaserLog, LogOptions};
use std::f64::consts::PI;
use std::path::PathBuf;

fn sorted(log: &LaserLog) -> bool {
    log.scans.windows(2).all(|w| w[0].stamp <= w[1].stamp)
        && log.odometry.windows(2).all(|w| w[0].stamp <= w[1].stamp)
}

/// What reading a file gives, in the format of tests/malformed-logs/expected.txt.
fn outcome(path: &std::path::Path, opts: &LogOptions, prefix: &str) -> String {
    match read_laser_log(path, opts) {
        Ok(log) => {
            let a = &log.anomalies;
            format!(
                "ok scans={} odometry={} truncated={} skipped={} max_range={} invalid={}",
                log.scans.len(),
                log.odometry.len(),
                a.truncated_lines,
                a.skipped_lines,
                a.max_range_beams,
                a.invalid_beams
            )
        }
        Err(e) => e.to_string().replace(prefix, ""),
    }
}

#[test]
fn malformed_log_corpus() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/malformed-logs");
    let expected = std::fs::read_to_string(dir.join("expected.txt")).unwrap();
    let prefix = format!("{}/", dir.display());
    let mut checked = std::collections::BTreeSet::new();
    for line in expected
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let cols: Vec<&str> = line.split('\t').collect();
        assert_eq!(cols.len(), 3, "bad expectation line {line:?}");
        let path = dir.join(cols[0]);
        assert_eq!(
            outcome(&path, &strict(), &prefix),
            cols[1],
            "{} (strict)",
            cols[0]
        );
        assert_eq!(
            outcome(&path, &lenient(), &prefix),
            cols[2],
            "{} (lenient)",
            cols[0]
        );
        checked.insert(cols[0].to_string());
    }
    let files: std::collections::BTreeSet<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "expected.txt")
        .collect();
    assert_eq!(files, checked, "every file needs exactly one expectation");
    assert!(checked.len() >= 15);
}

#[test]
fn aces_excerpt() {
    let path = laser("aces-head.clf");
    let log = read_laser_log(&path, &strict()).unwrap();
    // grep -c '^FLASER' / '^ODOM'; awk count of ranges >= 49.95 (all are 50.00)
    assert_eq!(log.scans.len(), 143);
    assert_eq!(log.odometry.len(), 144);
    assert_eq!(log.other_records.get("PARAM"), Some(&4));
    assert_eq!(log.other_records.len(), 1);
    assert_eq!(log.total_beams(), 143 * 180);
    assert_eq!(log.anomalies.max_range_beams, 346);
    assert_eq!(log.valid_beams(), 143 * 180 - 346);
    assert_eq!(log.anomalies.invalid_beams, 0);
    assert_eq!(log.anomalies.scans_out_of_order, 0);
    assert!(log.has_odometry());
    assert!(sorted(&log));

    // the first scan against the raw text (line 15 of the file)
    let text = std::fs::read_to_string(&path).unwrap();
    let raw: Vec<&str> = text.lines().nth(14).unwrap().split_whitespace().collect();
    assert_eq!(raw[0], "FLASER");
    let s = &log.scans[0];
    assert_eq!(s.source_index, 15);
    let ranges: Vec<f64> = raw[2..182].iter().map(|v| v.parse().unwrap()).collect();
    assert_eq!(s.scan.ranges(), &ranges[..]);
    assert_eq!(&s.scan.ranges()[..2], &[46.56, 47.31]);
    assert_eq!(s.stamp, 70.2899); // ipc_timestamp, field n+9
    assert_eq!(raw[188], "70.289900");
    let odom = s.odom.unwrap();
    assert_eq!((odom.x(), odom.y()), (-0.000602, 0.012727));
    assert_eq!(raw[187], "-1.570796");
    assert!(close(odom.theta(), raw[187].parse().unwrap(), 1e-12));
    assert!(close(s.laser_offset.x(), 0.0, 1e-12) && close(s.laser_offset.theta(), 0.0, 1e-12));
    // 180 beams: -90° by 1°, the last at 89°
    assert!(close(s.scan.angles()[0], -PI / 2.0, 1e-15));
    assert!(close(s.scan.angles()[179], PI / 2.0 - PI / 180.0, 1e-12));
    assert!(close(
        log.field_of_view().unwrap(),
        179f64.to_radians(),
        1e-12
    ));
    assert!(close(
        log.angular_resolution().unwrap(),
        1f64.to_radians(),
        1e-12
    ));
    // the two 50.00 beams of this scan are "no return"
    assert_eq!(ranges.iter().filter(|&&r| r == 50.0).count(), 2);
    assert_eq!(s.scan.valid_count(), 178);
    assert!(s.scan.range_max() <= 50.0 && s.scan.range_max() > 49.91);
    // the first ODOM line (line 14)
    let o = &log.odometry[0];
    assert_eq!((o.source_index, o.stamp), (14, 70.179699));
    assert_eq!(o.velocity, Some((0.0, 0.0)));
}

#[test]
fn intel_gzip_excerpt() {
    let log = read_laser_log(&laser("intel-head.clf.gz"), &strict()).unwrap();
    assert_eq!(log.scans.len(), 64);
    assert_eq!(log.odometry.len(), 125);
    assert_eq!(log.other_records.get("PARAM"), Some(&2));
    // the FLASER at line 90 is stamped before the one before it; 12 ODOM lines likewise
    assert_eq!(log.anomalies.scans_out_of_order, 1);
    assert_eq!(log.anomalies.odometry_out_of_order, 12);
    assert_eq!(log.anomalies.max_range_beams, 888); // all 81.83
    assert!(sorted(&log));
    let late = log.scans.iter().position(|s| s.source_index == 90).unwrap();
    assert_eq!(log.scans[late].stamp, 976052862.222313);
    assert!(log.scans[late + 1].stamp == 976052862.22818);

    // gzip is found by its magic bytes, whatever the name
    let dir = temp_dir("gzip-magic");
    let renamed = dir.join("intel.clf");
    std::fs::copy(laser("intel-head.clf.gz"), &renamed).unwrap();
    let again = read_laser_log(&renamed, &strict()).unwrap();
    assert_eq!(again.scans, log.scans);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn mit_csail_excerpt_has_361_beams_over_180_degrees() {
    let log = read_laser_log(&laser("mit-csail-head.clf"), &strict()).unwrap();
    assert_eq!(log.scans.len(), 5);
    assert!(log.odometry.is_empty());
    assert!(log.has_odometry());
    assert_eq!(log.scans_with_odometry(), 5);
    let s = &log.scans[0].scan;
    assert_eq!(s.len(), 361);
    assert!(close(s.field_of_view(), PI, 1e-12));
    assert!(close(s.angles()[180], 0.0, 1e-12));
    assert_eq!(log.anomalies.max_range_beams, 375); // the 81.91 readings
                                                    // line 4: ... 576.536523 0.106594 -2.255213 576.536523 0.106594 -2.255213 1134864629.895182 b21 0.086295
    let first = &log.scans[0];
    assert_eq!(first.source_index, 4);
    assert_eq!(first.stamp, 1134864629.895182);
    let o = first.odom.unwrap();
    assert_eq!((o.x(), o.y()), (576.536523, 0.106594));
    assert_eq!(s.ranges()[0], 1.40);
}

#[test]
fn corrected_log_excerpt() {
    // orebro-corrected: 181 beams, all FLASER stamped 0, NEFF lines, ODOM stamps out of order
    let log = read_laser_log(&laser("orebro-corrected-head.log"), &strict()).unwrap();
    assert_eq!(log.scans.len(), 13);
    assert_eq!(log.odometry.len(), 15);
    assert_eq!(log.other_records.get("NEFF"), Some(&12));
    assert_eq!(log.anomalies.duplicate_scan_stamps, 12);
    assert_eq!(log.anomalies.odometry_out_of_order, 6);
    assert_eq!(log.duration(), 0.0);
    assert_eq!(log.scans[0].scan.len(), 181);
    assert!(close(log.field_of_view().unwrap(), PI, 1e-12));
    // equal stamps keep file order
    assert!(log
        .scans
        .windows(2)
        .all(|w| w[0].source_index < w[1].source_index));
}

const ODOM: &str = "ODOM 0 0 0 0 0 0";
fn flaser(stamp: f64) -> String {
    format!("FLASER 4 1 2 3 80.5 0 0 0 0 0 0 {stamp} host {stamp}")
}

#[test]
fn out_of_order_records_are_counted_and_sorted() {
    let stamps = [1.0, 3.0, 2.0, 2.0, 5.0];
    let mut text: String = stamps.iter().map(|&t| flaser(t) + "\n").collect();
    for t in [0.5, 0.25, 0.75] {
        text += &format!("{ODOM} {t} host {t}\n");
    }
    let log = parse_carmen(&text, "mem", &strict()).unwrap();
    let a = &log.anomalies;
    assert_eq!(a.scans_out_of_order, 1); // 3 -> 2
    assert_eq!(a.duplicate_scan_stamps, 1); // 2 -> 2
    assert_eq!(a.odometry_out_of_order, 1); // 0.5 -> 0.25
    assert_eq!(a.max_range_beams, 5);
    let got: Vec<(f64, usize)> = log
        .scans
        .iter()
        .map(|s| (s.stamp, s.source_index))
        .collect();
    assert_eq!(got, vec![(1.0, 1), (2.0, 3), (2.0, 4), (3.0, 2), (5.0, 5)]);
    let odo: Vec<f64> = log.odometry.iter().map(|o| o.stamp).collect();
    assert_eq!(odo, vec![0.25, 0.5, 0.75]);
    assert!(close(log.duration(), 4.0, 0.0));
    assert!(close(log.scan_rate(), 1.0, 1e-15));
    // FLASER with an even count: π/n; odd: π/(n-1)
    assert!(close(
        log.scans[0].scan.angles()[3],
        -PI / 2.0 + 3.0 * PI / 4.0,
        1e-15
    ));
}

#[test]
fn truncated_last_line_and_cut_tag_are_counted() {
    let whole = format!("{}\n{ODOM} 0.5 host 0.5\n", flaser(1.0));
    for cut in ["FLASER 4 1 2", "FLA", "ODOM 0 0 0 0 0 0 7.5 ho"] {
        let log = parse_carmen(&(whole.clone() + cut), "mem", &strict()).unwrap();
        assert_eq!(log.anomalies.truncated_lines, 1, "{cut}");
        assert_eq!((log.scans.len(), log.odometry.len()), (1, 1));
        assert!(log.other_records.is_empty());
    }
    // the same line *with* its newline is an error
    let e = parse_carmen(&(whole + "FLASER 4 1 2\n"), "mem", &strict()).unwrap_err();
    assert!(matches!(e, IoError::Parse { line: 3, .. }), "{e}");
}

#[test]
fn robotlaser_records() {
    // robot at (1, 2) facing +y, laser 0.1 m ahead of it: offset (0.1, 0, 0)
    let rl = "ROBOTLASER1 0 -1.0 2.0 0.5 20.0 0.01 0 5 1 2 25 nan 3 0 \
              1 2.1 1.5707963267948966 1 2 1.5707963267948966 0.3 0.1 0 0 0 12.5 host 12.6";
    let raw = "RAWLASER1 0 -1.0 2.0 0.5 20.0 0.01 0 5 1 2 25 nan 3 0 12.5 host 12.6";
    let text = format!("{raw}\n{rl}\n{raw}\n");
    let log = parse_carmen(&text, "mem", &strict()).unwrap();
    assert_eq!(log.scans.len(), 1);
    assert_eq!(log.other_records.get("RAWLASER1"), Some(&2));
    let s = &log.scans[0];
    assert_eq!((s.stamp, s.source_index), (12.5, 2));
    assert_eq!(s.scan.angles(), &[-1.0, -0.5, 0.0, 0.5, 1.0]);
    assert_eq!(s.scan.range_max(), 20.0);
    assert_eq!(log.anomalies.max_range_beams, 1);
    assert_eq!(log.anomalies.invalid_beams, 1);
    let o = s.laser_offset;
    assert!(close(o.x(), 0.1, 1e-12) && close(o.y(), 0.0, 1e-12) && close(o.theta(), 0.0, 1e-12));
    assert_eq!(s.odom.unwrap().x(), 1.0);
    // RAWLASER1 alone is read, without odometry
    let log = parse_carmen(&format!("{raw}\n"), "mem", &strict()).unwrap();
    assert_eq!(log.scans.len(), 1);
    assert!(log.scans[0].odom.is_none() && !log.has_odometry());
}

#[test]
fn no_input_panics() {
    // every prefix of a valid log, and some garbage, reads or fails cleanly
    let text = format!("{}\n{ODOM} 0.5 host 0.5\n", flaser(1.0));
    for k in 0..=text.len() {
        let _ = parse_carmen(&text[..k], "mem", &strict());
        let _ = parse_carmen(&text[..k], "mem", &lenient());
    }
    for junk in [
        "FLASER",
        "FLASER x",
        "ODOM",
        "ROBOTLASER1 0 0 0 0 -1 0 0 0 0 0",
        "\u{0}\u{1}",
    ] {
        let _ = parse_carmen(junk, "mem", &strict());
        let _ = parse_carmen(&format!("{junk}\n"), "mem", &lenient());
    }
}

#[test]
fn log_info_cli() {
    let aces = laser("aces-head.clf");
    let o = flatsam(&["log-info", aces.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["scans"], 143);
    assert_eq!(v["total_beams"], 143 * 180);
    assert_eq!(v["valid_beams"], 143 * 180 - 346);
    assert_eq!(v["anomalies"]["max_range_beams"], 346);
    assert_eq!(v["odometry_records"], 144);
    assert_eq!(v["has_odometry"], true);
    assert!((v["field_of_view_deg"].as_f64().unwrap() - 179.0).abs() < 1e-9);
    let o = flatsam(&["log-info", aces.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("scans            143"), "{text}");
    assert!(text.contains("179.00 deg, resolution 1.000 deg"), "{text}");
    // bad input: the IoError, exit code 2
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/malformed-logs");
    let bad = dir.join("nan_pose.clf");
    let o = flatsam(&["log-info", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("nan_pose.clf:2: FLASER: laser pose x is NaN"),
        "{err}"
    );
    let o = flatsam(&["log-info", bad.to_str().unwrap(), "--lenient", "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["anomalies"]["skipped_lines"], 1);
    let o = flatsam(&["log-info", "/nonexistent/x.clf"]);
    assert_eq!(o.status.code(), Some(2));
}

/// The raw whitespace-separated numbers of line `n` (1-based) of a bundled excerpt.
fn raw_line(name: &str, n: usize) -> Vec<f64> {
    let text = std::fs::read_to_string(laser(name)).unwrap();
    let line = text.lines().nth(n - 1).unwrap();
    line.split_whitespace()
        .filter_map(|t| t.parse::<f64>().ok())
        .collect()
}

#[test]
fn dpslam_excerpt() {
    let log = read_laser_log(&laser("dpslam-head.log"), &strict()).unwrap();
    // grep -c: 10 Odometry and 10 Laser lines, 181 readings each
    assert_eq!(log.scans.len(), 10);
    assert_eq!(log.odometry.len(), 10);
    assert!(log.synthetic_stamps);
    let s = &log.scans[0];
    assert_eq!(s.scan.len(), 181);
    assert!(close(s.scan.angles()[0], -PI / 2.0, 1e-12));
    assert!(close(s.scan.angles()[180], PI / 2.0, 1e-12));
    let laser_line = raw_line("dpslam-head.log", 2);
    assert_eq!(laser_line[0], 181.0);
    assert!(close(s.scan.ranges()[0], laser_line[1], 1e-12));
    assert!(close(s.scan.ranges()[180], laser_line[181], 1e-12));
    // each scan carries the Odometry line before it
    let odo = raw_line("dpslam-head.log", 1);
    let p = s.odom.unwrap();
    assert!(close(p.x(), odo[0], 1e-12) && close(p.y(), odo[1], 1e-12));
    assert!(close(p.theta(), odo[2], 1e-12));
    assert!(sorted(&log));
}

#[test]
fn tinyslam_excerpt() {
    let log = read_laser_log(&laser("tinyslam-exp1-head.dat"), &strict()).unwrap();
    assert_eq!(log.scans.len(), 5);
    assert_eq!(log.wheel_ticks.len(), 5);
    assert!(log.odometry.is_empty() && !log.synthetic_stamps);
    let raw = raw_line("tinyslam-exp1-head.dat", 1);
    assert_eq!(raw.len(), 24 + 683);
    let s = &log.scans[0];
    assert!(close(s.stamp, raw[0] * 1e-6, 1e-9));
    assert_eq!(s.scan.len(), 683);
    // 683 steps of 360°/1024, centred
    assert!(close(
        s.scan.field_of_view(),
        682.0 * 2.0 * PI / 1024.0,
        1e-12
    ));
    assert!(close(s.scan.angles()[341], 0.0, 1e-12));
    for k in [0usize, 100, 341, 682] {
        assert!(close(s.scan.ranges()[k], raw[24 + k] * 1e-3, 1e-12));
        // millimetre zeros are "no return"
        assert_eq!(s.scan.is_valid(k), raw[24 + k] > 20.0, "beam {k}");
    }
    let t = &log.wheel_ticks[0];
    assert_eq!((t.left as f64, t.right as f64), (raw[2], raw[3]));
    // without the robot's geometry, scan odometry asks for it
    let e = flatsam::scan_odometry::scan_odometry(
        &log,
        &flatsam::scan_odometry::ScanOdometryParams::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("wheel radius"), "{e}");
    // a malformed range is file:line
    let text = std::fs::read_to_string(laser("tinyslam-exp1-head.dat")).unwrap();
    let bad: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| if i == 2 { l.replacen(" 0 ", " x ", 1) } else { l.to_string() } + "\n")
        .collect();
    let dir = temp_dir("tinyslam-bad");
    let p = dir.join("bad.dat");
    std::fs::write(&p, bad).unwrap();
    let msg = match read_laser_log(&p, &strict()) {
        Ok(_) => panic!("a malformed line was accepted"),
        Err(e) => e.to_string(),
    };
    assert!(msg.contains("bad.dat:3:"), "{msg}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn written_carmen_reads_back_as_written() {
    use flatsam::io::{write_carmen, CarmenScan};
    use flatsam_factors::{LaserScan, Pose2};
    // a FLASER-like scan (180 beams, 180°, no return at 81.91) and a ROS-like one
    let flaser = LaserScan::try_uniform(
        -PI / 2.0,
        PI / 180.0,
        (0..180)
            .map(|i| if i == 7 { 81.91 } else { 1.0 + 0.01 * i as f64 })
            .collect(),
        0.0,
        49.95,
    )
    .unwrap();
    let ros = LaserScan::try_uniform(-2.0, 0.01, vec![3.25; 401], 0.05, 30.0).unwrap();
    let scans = [
        (12.5, &flaser, Pose2::new(1.0, 2.0, 0.3), Pose2::identity()),
        (
            13.25,
            &ros,
            Pose2::new(-4.0, 0.5, -2.9),
            Pose2::new(0.1, 0.0, 0.02),
        ),
    ];
    let mut text = Vec::new();
    write_carmen(
        &mut text,
        "test",
        scans.iter().map(|(t, s, p, l)| CarmenScan {
            stamp: *t,
            scan: s,
            robot: *p,
            laser_offset: *l,
        }),
    )
    .unwrap();
    let log = parse_carmen(
        std::str::from_utf8(&text).unwrap(),
        "written.clf",
        &strict(),
    )
    .unwrap();
    assert_eq!(log.scans.len(), 2);
    for (got, (t, s, p, l)) in log.scans.iter().zip(&scans) {
        assert!((got.stamp - t).abs() < 1e-9);
        assert_eq!(got.scan.len(), s.len());
        for i in 0..s.len() {
            assert!(
                (got.scan.angles()[i] - s.angles()[i]).abs() < 1e-8,
                "beam {i}"
            );
            assert_eq!(got.scan.is_valid(i), s.is_valid(i), "beam {i}");
            if s.is_valid(i) {
                assert!((got.scan.ranges()[i] - s.ranges()[i]).abs() < 1e-5);
            }
        }
        let odom = got.odom.unwrap();
        assert!(odom.local(p).norm() < 1e-5, "{odom:?} vs {p:?}");
        assert!(got.laser_offset.local(l).norm() < 1e-5);
    }
    // a scan whose bearings are not evenly spaced cannot be written as CARMEN
    let uneven = LaserScan::try_new(vec![0.0, 0.1, 0.3], vec![1.0; 3], 0.0, 10.0).unwrap();
    let e = write_carmen(
        &mut Vec::new(),
        "test",
        [CarmenScan {
            stamp: 0.0,
            scan: &uneven,
            robot: Pose2::identity(),
            laser_offset: Pose2::identity(),
        }],
    )
    .unwrap_err();
    assert!(e.to_string().contains("evenly spaced"), "{e}");
}
