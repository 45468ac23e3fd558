//! The `flatsam` binary, as a user runs it.

mod common;
use common::{data, flatsam, gtsam_error, temp_dir};

#[test]
fn solve_json_reports_both_conventions() {
    let dir = temp_dir("cli-solve");
    let out = dir.join("ring-solved.g2o");
    let input = data("ring.g2o");
    let o = flatsam(&[
        "solve",
        input.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let e = v["final_error"].as_f64().unwrap();
    let iterations = v["iterations"].as_u64().unwrap();
    assert!(
        v["iterative"].is_null(),
        "a graph of this size is factorised"
    );
    assert!(((e - gtsam_error("ring", "lm-qr")) / e).abs() < 1e-6);
    assert!((v["final_chi2"].as_f64().unwrap() - 2.0 * e).abs() < 1e-12);
    assert_eq!(v["fixed"][0], "x0");
    assert_eq!(v["poses"], 434);
    // progress lines on stderr
    assert!(String::from_utf8_lossy(&o.stderr).contains("iteration   1"));
    // the written file solves to the same error with no iteration left to do
    let o = flatsam(&[
        "solve",
        out.to_str().unwrap(),
        "--json",
        "--max-iterations",
        "0",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!((v["initial_error"].as_f64().unwrap() - e).abs() < 1e-9 * e);
    // the model's test saves the confirming iteration, not the optimum: what it leaves is
    // within the stopping rule's relative tolerance (1e-5)
    let o = flatsam(&[
        "solve",
        input.to_str().unwrap(),
        "--json",
        "--model-convergence",
    ]);
    let m: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let em = m["final_error"].as_f64().unwrap();
    assert!(((em - e) / e).abs() < 1e-5, "{em} against {e}");
    assert!(m["iterations"].as_u64().unwrap() < iterations);
    // every ordering reaches GTSAM's optimum; nested dissection's factor is another size
    for ordering in ["amd", "nd", "natural"] {
        let o = flatsam(&[
            "solve",
            input.to_str().unwrap(),
            "--json",
            "--ordering",
            ordering,
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let ei = v["final_error"].as_f64().unwrap();
        assert!(((ei - e) / e).abs() < 1e-9, "{ordering}: {ei} against {e}");
    }
    // multigrid-preconditioned conjugate gradients reach it too, and say so
    let o = flatsam(&[
        "solve",
        input.to_str().unwrap(),
        "--json",
        "--linear-solver",
        "multigrid",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ei = v["final_error"].as_f64().unwrap();
    assert!(((ei - e) / e).abs() < 1e-8, "multigrid: {ei} against {e}");
    assert!(v["iterative"]["solves"].as_u64().unwrap() >= 1);
    assert_eq!(v["iterative"]["unconverged"], 0);
    let o = flatsam(&[
        "solve",
        input.to_str().unwrap(),
        "-q",
        "--linear-solver",
        "multigrid",
    ]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("multigrid-preconditioned CG"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn g2o_chart_reproduces_g2o_chi2() {
    // On a consistent graph both charts have the same minimum.
    let input = data("intel.g2o");
    let o = flatsam(&[
        "solve",
        input.to_str().unwrap(),
        "--chart",
        "g2o",
        "--json",
        "-q",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["chart"], "g2o");
    let e = v["final_error"].as_f64().unwrap();
    assert!((e - gtsam_error("intel", "lm")).abs() < 1e-3 * e, "{e}");
}

#[test]
fn bad_input_fails_cleanly_and_writes_nothing() {
    let dir = temp_dir("cli-bad");
    let bad = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/malformed/not_positive_definite.g2o");
    let out = dir.join("out.g2o");
    let o = flatsam(&["solve", bad.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(
            "not_positive_definite.g2o:3: EDGE_SE2: information matrix is not positive definite"
        ),
        "{err}"
    );
    assert!(!out.exists());
    // an existing output is never half-overwritten: writing into a missing directory fails, and a
    // good output stays as it was when a later run fails
    std::fs::write(&out, "keep me\n").unwrap();
    let o = flatsam(&["solve", bad.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "keep me\n");
    let ring = data("ring.g2o");
    let nowhere = dir.join("no/such/dir/out.g2o");
    let o = flatsam(&[
        "solve",
        ring.to_str().unwrap(),
        "-o",
        nowhere.to_str().unwrap(),
        "-q",
    ]);
    assert!(!o.status.success());
    assert!(std::fs::read_dir(&dir).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains(".tmp-")));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn info_counts_and_convert_round_trip() {
    let input = data("CSAIL.g2o");
    let o = flatsam(&["info", input.to_str().unwrap(), "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["pose_vertices"], 0);
    assert_eq!(v["poses"], 1045);
    assert_eq!(v["pose_edges"], 1172);
    assert_eq!(v["duplicate_edges"], 1);
    assert_eq!(v["components"].as_array().unwrap().len(), 1);
    let dir = temp_dir("cli-convert");
    let toro = dir.join("csail.graph");
    let back = dir.join("csail.g2o");
    assert!(
        flatsam(&["convert", input.to_str().unwrap(), toro.to_str().unwrap()])
            .status
            .success()
    );
    assert!(std::fs::read_to_string(&toro)
        .unwrap()
        .starts_with("VERTEX2 "));
    assert!(
        flatsam(&["convert", toro.to_str().unwrap(), back.to_str().unwrap()])
            .status
            .success()
    );
    let solve = |p: &std::path::Path| {
        let o = flatsam(&["solve", p.to_str().unwrap(), "--json", "-q"]);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["final_error"].as_f64().unwrap()
    };
    let (a, b) = (solve(&input), solve(&back));
    assert!((a - b).abs() < 1e-6 * a, "{a} vs {b}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn every_command_has_help() {
    let top = flatsam(&["--help"]);
    assert!(top.status.success());
    let text = String::from_utf8_lossy(&top.stdout).into_owned();
    // every command the top-level help lists (between "Commands:" and "Options:")
    let commands: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| !l.starts_with("Options:"))
        .filter(|l| !l.starts_with("   ")) // continuation lines of a wrapped description
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .collect();
    for expected in [
        "solve",
        "online",
        "info",
        "convert",
        "certify",
        "log-info",
        "scan-odometry",
        "eval",
        "slam",
        "vocabulary",
    ] {
        assert!(
            commands.contains(&expected),
            "{expected} missing from {commands:?}"
        );
    }
    for cmd in commands {
        let o = flatsam(&[cmd, "--help"]);
        assert!(o.status.success(), "{cmd}");
        let help = String::from_utf8_lossy(&o.stdout);
        assert!(
            help.contains(&format!("Usage: flatsam {cmd}")),
            "{cmd}: {help}"
        );
    }
}

/// A square of four poses, measured exactly, plus one loop closure that is plainly wrong: the
/// robust kernel keeps the square, least squares bends it.
#[test]
fn robust_kernel_resists_a_wrong_edge() {
    let dir = temp_dir("cli-robust");
    let input = dir.join("square.g2o");
    use std::f64::consts::{FRAC_PI_2, PI};
    let info = "100 0 0 100 0 400";
    let mut text = String::new();
    for (i, (x, y, t)) in [
        (0.0, 0.0, 0.0),
        (1.0, 0.0, FRAC_PI_2),
        (1.0, 1.0, PI),
        (0.0, 1.0, -FRAC_PI_2),
    ]
    .iter()
    .enumerate()
    {
        text += &format!("VERTEX_SE2 {i} {x} {y} {t}\n");
    }
    for i in 0..3 {
        text += &format!("EDGE_SE2 {i} {} 1 0 1.5708 {info}\n", i + 1);
    }
    text += &format!("EDGE_SE2 3 0 1 0 1.5708 {info}\n");
    // the wrong one: 0 -> 2 said to be 3 m ahead
    text += &format!("EDGE_SE2 0 2 3 0 0 {info}\n");
    std::fs::write(&input, text).unwrap();
    let pose2 = |extra: &[&str]| {
        let out = dir.join("out.g2o");
        let mut args = vec![
            "solve",
            input.to_str().unwrap(),
            "-q",
            "-o",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        assert!(flatsam(&args).status.success());
        let doc = std::fs::read_to_string(&out).unwrap();
        let line = doc
            .lines()
            .find(|l| l.starts_with("VERTEX_SE2 2 "))
            .unwrap()
            .to_string();
        let f: Vec<f64> = line
            .split_whitespace()
            .skip(2)
            .map(|v| v.parse().unwrap())
            .collect();
        ((f[0] - 1.0).powi(2) + (f[1] - 1.0).powi(2)).sqrt()
    };
    let plain = pose2(&[]);
    let robust = pose2(&["--robust", "cauchy"]);
    assert!(plain > 0.3, "least squares moved pose 2 by {plain}");
    assert!(robust < 0.05, "the robust solve moved pose 2 by {robust}");
    let o = flatsam(&[
        "solve",
        input.to_str().unwrap(),
        "--robust",
        "huber",
        "--robust-width",
        "0",
    ]);
    assert!(!o.status.success());
    std::fs::remove_dir_all(dir).unwrap();
}
