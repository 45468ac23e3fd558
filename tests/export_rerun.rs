//! `--rerun FILE.rrd` (feature `rerun`): each command records to a file, which appears only when
//! the command succeeds and holds the Rerun file format; bad names are refused. What the file
//! holds is checked with the Rerun SDK's own reader by `benches/outputs/check_rrd.py`.
#![cfg(feature = "rerun")]

mod common;
use common::laser::laser;
use common::{data, flatsam, temp_dir};
use std::path::Path;

fn assert_recording(path: &Path, min_bytes: u64) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..4], b"RRF2", "the Rerun file magic");
    assert!(bytes.len() as u64 >= min_bytes, "{} bytes", bytes.len());
}

/// No temporary recording left beside the outputs.
fn no_leftovers(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.starts_with(".flatsam-rerun-"), "left behind: {name}");
    }
}

#[test]
fn every_command_records_to_a_file() {
    let dir = temp_dir("rerun-commands");
    let log = laser("aces-head.clf");
    let ring = data("ring.g2o");
    let out = |n: &str| dir.join(n).display().to_string();
    let runs: [(Vec<String>, &str, u64); 4] = [
        (
            vec![
                "slam".into(),
                log.display().to_string(),
                "-o".into(),
                out("slam.g2o"),
            ],
            "slam.rrd",
            50_000,
        ),
        (
            vec![
                "scan-odometry".into(),
                log.display().to_string(),
                "-o".into(),
                out("so.g2o"),
            ],
            "so.rrd",
            20_000,
        ),
        (
            vec!["solve".into(), ring.display().to_string()],
            "solve.rrd",
            5_000,
        ),
        (
            vec!["online".into(), ring.display().to_string()],
            "online.rrd",
            20_000,
        ),
    ];
    for (mut args, rrd, min) in runs {
        args.extend(["--rerun".into(), out(rrd), "-q".into()]);
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = flatsam(&a);
        assert!(
            o.status.success(),
            "{a:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_recording(&dir.join(rrd), min);
    }
    no_leftovers(&dir);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_failed_command_leaves_no_recording_and_bad_names_are_refused() {
    let dir = temp_dir("rerun-failed");
    let rrd = dir.join("out.rrd");
    let bad = dir.join("bad.g2o");
    std::fs::write(&bad, "EDGE_SE2 0 1 1 0 0 1 0 0 1 0\n").unwrap(); // 10 of 11 fields
    let o = flatsam(&[
        "solve",
        bad.to_str().unwrap(),
        "--rerun",
        rrd.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!rrd.exists());
    no_leftovers(&dir);
    let txt = dir.join("out.txt");
    let ring = data("ring.g2o");
    let o = flatsam(&[
        "solve",
        ring.to_str().unwrap(),
        "--rerun",
        txt.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!txt.exists());
    // Recording over the input is refused, and the input kept.
    let copy = dir.join("ring.rrd");
    std::fs::copy(&ring, &copy).unwrap();
    let o = flatsam(&[
        "solve",
        copy.to_str().unwrap(),
        "--rerun",
        copy.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(&copy).unwrap(), std::fs::read(&ring).unwrap());
    std::fs::remove_dir_all(dir).unwrap();
}
