//! `flatsam slam` from the command line: a bundled excerpt against its corrected log, broken
//! logs that must fail cleanly and write nothing, and the refined readings.

mod common;
use common::laser::{intel_excerpt, laser};
use common::{flatsam, temp_dir};
use std::path::Path;

fn outputs(stem: &Path) -> Vec<std::path::PathBuf> {
    [
        "g2o",
        "stamps",
        "traj",
        "online.traj",
        "closures",
        "pgm",
        "yaml",
        "png",
        "view.png",
    ]
    .iter()
    .map(|e| stem.with_extension(e))
    .collect()
}

#[test]
fn slam_command_on_a_bundled_excerpt_against_the_corrected_log() {
    let dir = temp_dir("slam-intel");
    let log = dir.join("intel-2500.clf");
    intel_excerpt(2500, &log);
    let out = dir.join("intel.g2o");
    let o = flatsam(&[
        "slam",
        log.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--json",
        "-q",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let keyframes = report["keyframes"].as_u64().unwrap();
    assert!(keyframes > 200, "{keyframes} keyframes");
    for p in outputs(&out) {
        assert!(p.is_file(), "{} missing", p.display());
    }
    // the graph reads back with a vertex per keyframe; a stamp per vertex
    let g = flatsam::io::read_graph(&out, &flatsam::io::ReadOptions::default()).unwrap();
    assert_eq!(g.poses.len() as u64, keyframes);
    let stamps = std::fs::read_to_string(out.with_extension("stamps")).unwrap();
    assert_eq!(
        stamps.lines().filter(|l| !l.starts_with('#')).count() as u64,
        keyframes
    );
    // one `t x y θ` per scan from the first keyframe on, in time order
    let traj = std::fs::read_to_string(out.with_extension("traj")).unwrap();
    let t: Vec<f64> = traj
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let f: Vec<f64> = l.split_whitespace().map(|v| v.parse().unwrap()).collect();
            assert_eq!(f.len(), 4, "{l}");
            f[0]
        })
        .collect();
    assert!(
        t.len() > 2000 && t.windows(2).all(|w| w[0] < w[1]),
        "{} poses",
        t.len()
    );
    // the map: a PGM the YAML names, with a resolution and an origin; a PNG
    let pgm = std::fs::read(out.with_extension("pgm")).unwrap();
    assert!(pgm.starts_with(b"P5"));
    let yaml = std::fs::read_to_string(out.with_extension("yaml")).unwrap();
    for key in ["image: intel.pgm", "resolution:", "origin:"] {
        assert!(yaml.contains(key), "{yaml}");
    }
    assert!(std::fs::read(out.with_extension("png"))
        .unwrap()
        .starts_with(b"\x89PNG"));
    // the view: the grid a pixel per cell, with the graph drawn over it
    let (w, h) = common::pgm_size(&pgm);
    let view = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(out.with_extension("view.png")).unwrap(),
    ))
    .read_info()
    .unwrap();
    assert_eq!(
        (view.info().width as usize, view.info().height as usize),
        (w, h)
    );
    // against the corrected log (a SLAM result of its own: good to a few centimetres at revisits),
    // where the sequential chain alone is off by metres
    let reference = laser("intel-corrected-head.log.gz");
    let o = flatsam(&[
        "eval",
        out.with_extension("traj").to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
        "--log",
        log.to_str().unwrap(),
        "--closures",
        out.with_extension("closures").to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let r = &e["reference"];
    let revisits = &r["revisits"];
    let (dt, dr) = (
        revisits["translation"]["mean"].as_f64().unwrap(),
        revisits["rotation_deg"]["mean"].as_f64().unwrap(),
    );
    assert!(revisits["pairs"].as_u64().unwrap() > 50, "{revisits}");
    assert!(dt < 0.1 && dr < 1.5, "revisits off by {dt:.3} m, {dr:.2}°");
    let c = &r["closures"];
    let (precision, recall) = (
        c["precision"].as_f64().unwrap(),
        c["recall"].as_f64().unwrap(),
    );
    assert!(precision > 0.85 && recall > 0.8, "{c}");
}

#[test]
fn broken_logs_are_clear_errors_and_write_nothing() {
    let dir = temp_dir("slam-broken");
    let cases: [(&str, &[u8], &str); 3] = [
        ("empty.clf", b"", "no laser scans"),
        ("garbage.clf", b"FLASER 3 1.0 2.0\n", "garbage.clf:1"),
        (
            "odometry-only.clf",
            b"ODOM 0 0 0 0 0 0 1.0 host 1.0\nODOM 0.1 0 0 0 0 0 1.1 host 1.1\n",
            "no scans",
        ),
    ];
    for (name, text, expected) in cases {
        let log = dir.join(name);
        std::fs::write(&log, text).unwrap();
        let out = dir.join(format!("{name}.g2o"));
        let o = flatsam(&[
            "slam",
            log.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "-q",
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert!(err.to_lowercase().contains(expected), "{name}: {err}");
        for p in outputs(&out) {
            assert!(!p.exists(), "{name}: {} was written", p.display());
        }
    }
    // standard output cannot hold seven files; a missing directory fails before anything is read
    let log = laser("aces-head.clf");
    let o = flatsam(&["slam", log.to_str().unwrap(), "-o", "-"]);
    assert_eq!(o.status.code(), Some(2));
    let out = dir.join("missing").join("map.g2o");
    let o = flatsam(&[
        "slam",
        log.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(!o.status.success());
    assert!(!dir.join("missing").exists());
}

#[test]
fn refined_readings_from_the_command_line() {
    let dir = temp_dir("slam-refine");
    let log = dir.join("intel-900.clf");
    intel_excerpt(900, &log);
    let out = dir.join("intel.g2o");
    let o = flatsam(&[
        "slam",
        log.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--refine-readings",
        "--multi-scan",
        "4",
        "--json",
        "-q",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let r = &report["refine"];
    assert_eq!(r["multi_scan"].as_u64(), Some(4));
    assert!(r["readings"].as_u64().unwrap() > 10_000, "{r}");
    // the refined log: one record per keyframe, its pose the graph's vertex, its ranges the
    // measured ones moved by at most the association gate
    let refined = out.with_extension("refined.clf");
    let back = flatsam::io::read_laser_log(&refined, &Default::default()).unwrap();
    let raw = flatsam::io::read_laser_log(&log, &Default::default()).unwrap();
    let g = flatsam::io::read_graph(&out, &flatsam::io::ReadOptions::default()).unwrap();
    assert_eq!(back.scans.len(), g.poses.len());
    assert_eq!(
        back.scans.len() as u64,
        report["keyframes"].as_u64().unwrap()
    );
    let (mut moved, mut total) = (0usize, 0usize);
    for (k, s) in back.scans.iter().enumerate() {
        let v = &g.poses[&(k as u64)];
        assert!(s.odom.unwrap().local(v).norm() < 1e-5, "keyframe {k}");
        let original = raw
            .scans
            .iter()
            .find(|r| (r.stamp - s.stamp).abs() < 1e-6)
            .expect("a keyframe's scan");
        for i in (0..s.scan.len()).filter(|&i| original.scan.is_valid(i)) {
            let d = (s.scan.ranges()[i] - original.scan.ranges()[i]).abs();
            assert!(d < 1.0, "keyframe {k} beam {i} moved {d}");
            moved += usize::from(d > 1e-4);
            total += 1;
        }
    }
    assert!(moved > total / 4, "{moved} of {total} readings refined");
    // the walls are thinner in the refined map than in the map of the final solve
    let (before, after) = (
        r["before"]["walls"]["rms"].as_f64().unwrap(),
        r["after"]["walls"]["rms"].as_f64().unwrap(),
    );
    assert!(after < before, "wall thickness {before} -> {after}");
}
