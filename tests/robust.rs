//! False loop closures: every robust method on a small simulated graph with known outliers (the
//! outliers found, the right closures kept, the trajectory where the clean solve puts it), the
//! clean graph left as the plain solve leaves it, the tree initialisation kept off the loops,
//! and the switch factor's Jacobians through the public testing module from outside the crates.

use flatsam::io::{parse_graph, GraphFile, ReadOptions};
use flatsam::prelude::*;
use flatsam::robust::{verdicts, RobustMethod, RobustOn, Robustness, Verdict};
use flatsam::solve::{solve_problem, DcsScale};
use flatsam_factors::pose_point::pose_point;
use flatsam_factors::testing::{check_factor_jacobians, rng::Rng};
use flatsam_factors::{switch, Switchable};

const LAP: usize = 40;
const LAPS: usize = 4;

/// Four laps of a 10 m square, 40 poses a lap, noisy odometry (heading σ `sr` a step) and a
/// closure from every fourth pose of laps 2–4 to the same place on lap 1 (g2o text, no
/// vertices: the estimate starts at the odometry), plus `outliers` wrong closures between
/// random poses with random measurements.
fn laps(outliers: usize, seed: u64, sr: f64) -> (String, usize) {
    laps_with_noise(outliers, seed, sr, 1.0)
}

/// [`laps`] whose measurements' noise is `noise` times the σ their information states
/// (below 1: pessimistic covariances, as the classic simulated graphs have).
fn laps_with_noise(outliers: usize, seed: u64, sr: f64, noise: f64) -> (String, usize) {
    let mut rng = Rng::new(seed);
    let truth: Vec<Pose2> = (0..LAP * LAPS)
        .map(|k| {
            let s = (k % LAP) as f64 * 40.0 / LAP as f64; // arc length along the square
            let side = (s / 10.0).floor();
            let t = s - 10.0 * side;
            let (x, y) = match side as i32 {
                0 => (t, 0.0),
                1 => (10.0, t),
                2 => (10.0 - t, 10.0),
                _ => (0.0, 10.0 - t),
            };
            Pose2::new(x, y, side * std::f64::consts::FRAC_PI_2)
        })
        .collect();
    let st = 0.05;
    let info = format!(
        "{} 0 0 {} 0 {}",
        1.0 / (st * st),
        1.0 / (st * st),
        1.0 / (sr * sr)
    );
    let mut text = String::new();
    let edge = |i: usize, j: usize, z: Pose2, text: &mut String| {
        text.push_str(&format!(
            "EDGE_SE2 {i} {j} {} {} {} {info}\n",
            z.x(),
            z.y(),
            z.theta()
        ));
    };
    let noisy = |z: Pose2, rng: &mut Rng| {
        Pose2::new(
            z.x() + noise * st * rng.normal(),
            z.y() + noise * st * rng.normal(),
            z.theta() + noise * sr * rng.normal(),
        )
    };
    for k in 1..truth.len() {
        let z = noisy(truth[k - 1].between(&truth[k]), &mut rng);
        edge(k - 1, k, z, &mut text);
    }
    let mut closures = 0;
    for k in LAP..truth.len() {
        if k % 4 == 0 {
            let i = k % LAP;
            let z = noisy(truth[i].between(&truth[k]), &mut rng);
            edge(i, k, z, &mut text);
            closures += 1;
        }
    }
    let mut added = 0;
    while added < outliers {
        let (i, j) = (rng.below(truth.len()), rng.below(truth.len()));
        if i.abs_diff(j) <= 1 {
            continue;
        }
        let z = Pose2::new(rng.symmetric(8.0), rng.symmetric(8.0), rng.symmetric(3.1));
        edge(i, j, z, &mut text);
        added += 1;
    }
    (text, closures)
}

fn doc(text: &str) -> GraphFile {
    parse_graph(text, "laps.g2o", &ReadOptions::default()).unwrap()
}

/// Solve `doc` with `robust`; the estimate and the verdicts.
fn solve(doc: &GraphFile, robust: Option<Robustness>) -> (Values, f64, Vec<Verdict>) {
    let mut opts = ProblemOptions::default();
    opts.robust = robust;
    let problem = build_problem(doc, &opts).unwrap();
    let s = solve_problem(
        &problem,
        Method::LevenbergMarquardt,
        NonlinearParams::default(),
        |_| {},
    )
    .unwrap();
    let v = verdicts(&problem, &doc.edges, &s.values, Chart::Log);
    (s.values, s.report.final_error, v)
}

/// The largest position difference between two estimates of the same poses.
fn max_distance(a: &Values, b: &Values) -> f64 {
    a.iter_typed::<Pose2>()
        .map(|(k, p)| {
            let q = b.get::<Pose2>(k).unwrap();
            (p.x() - q.x()).hypot(p.y() - q.y())
        })
        .fold(0.0, f64::max)
}

/// Each method and whether it starts from the odometry: GNC needs no start near the answer (the
/// odometry drifts the laps metres apart); switchable constraints, max-mixtures and DCS are
/// local, and start from the clean solve's estimate (as an online front end's would be), given
/// as the file's vertices.
const METHODS: [(RobustMethod, bool); 5] = [
    (RobustMethod::Gnc, true),
    (RobustMethod::GncGm, true),
    (RobustMethod::Switchable, false),
    (RobustMethod::MaxMixture, false),
    (RobustMethod::Dcs, false),
];

/// `text` with vertices at `values` first, unless `from_odometry`.
fn start(text: &str, values: &Values, from_odometry: bool) -> GraphFile {
    if from_odometry {
        return doc(text);
    }
    let mut v = String::new();
    for (k, p) in values.iter_typed::<Pose2>() {
        v.push_str(&format!(
            "VERTEX_SE2 {} {} {} {}\n",
            k.index(),
            p.x(),
            p.y(),
            p.theta()
        ));
    }
    doc(&(v + text))
}

/// With 30 wrong closures among 30 right ones every method finds all of them and keeps the
/// right ones, and the trajectory is the clean solve's to a few millimetres; the plain solve is
/// metres off.
#[test]
fn every_method_rejects_the_wrong_closures() {
    let (clean_text, closures) = laps(0, 7, 0.01);
    let (clean, _, _) = solve(&doc(&clean_text), None);
    let (text, _) = laps(30, 7, 0.01);
    for (m, from_odometry) in METHODS {
        let corrupted = start(&text, &clean, from_odometry);
        let (plain, _, _) = solve(&corrupted, None);
        assert!(max_distance(&plain, &clean) > 1.0);
        let r = Robustness::new(m, RobustOn::Loops, None).unwrap();
        let (v, _, verdicts) = solve(&corrupted, Some(r));
        assert_eq!(verdicts.len(), closures + 30, "{m:?}");
        let wrong = verdicts[closures..].iter().filter(|v| v.outlier).count();
        let right = verdicts[..closures].iter().filter(|v| v.outlier).count();
        assert_eq!((wrong, right), (30, 0), "{m:?}");
        let d = max_distance(&v, &clean);
        assert!(d < 0.02, "{m:?}: {d} m from the clean solve");
    }
}

/// On the clean graph nothing is rejected and GNC with TLS ends at the plain solve's error.
#[test]
fn clean_graphs_are_left_as_the_plain_solve_leaves_them() {
    let (text, _) = laps(0, 11, 0.01);
    let (plain, plain_error, _) = solve(&doc(&text), None);
    for (m, from_odometry) in METHODS {
        let d = start(&text, &plain, from_odometry);
        let r = Robustness::new(m, RobustOn::Loops, None).unwrap();
        let (v, error, verdicts) = solve(&d, Some(r));
        let bad: Vec<_> = verdicts.iter().filter(|v| v.outlier).collect();
        assert!(bad.is_empty(), "{m:?} {bad:?}");
        if m == RobustMethod::Gnc {
            assert!((error - plain_error).abs() <= 1e-6 * plain_error);
            assert!(max_distance(&v, &plain) < 1e-4);
        }
    }
}

/// `dcs` without a width reads the covariances' scale off its `Φ = 1` solution: honest laps
/// are solved again at `Φ = c̄²`, laps whose noise is a tenth of the stated σ (χ² a hundredth
/// of its expectation) keep `Φ = 1` (`c̄²/100` is below it). Either way the wrong closures are
/// found, the right ones kept, and the trajectory is the clean solve's, where the other fixed
/// width is not; on the clean pessimistic laps no closure is
/// down-weighted (their χ² are below 1) and the error is the plain solve's.
#[test]
fn dcs_reads_its_width_off_the_covariances() {
    for (noise, honest) in [(1.0, true), (0.1, false)] {
        let (clean_text, closures) = laps_with_noise(0, 7, 0.01, noise);
        let (clean, clean_error, _) = solve(&doc(&clean_text), None);
        let (text, _) = laps_with_noise(30, 7, 0.01, noise);
        let run = |text: &str| {
            let d = start(text, &clean, false);
            let mut opts = ProblemOptions::default();
            opts.robust = Robustness::new(RobustMethod::Dcs, RobustOn::Loops, None);
            let problem = build_problem(&d, &opts).unwrap();
            let p = NonlinearParams::default();
            let s = solve_problem(&problem, Method::LevenbergMarquardt, p, |_| {}).unwrap();
            let v = verdicts(&problem, &d.edges, &s.values, Chart::Log);
            let width = problem.robust.as_ref().unwrap().width();
            (s, v, width)
        };
        let (s, v, width) = run(&text);
        let DcsScale {
            chi2_per_dof, phi, ..
        } = s.dcs.unwrap();
        assert_eq!(phi, width);
        if honest {
            // χ²/dof near 1: Φ = c̄² (above 1, the scale is not used to widen it)
            assert!(chi2_per_dof > 0.5, "{chi2_per_dof}");
            assert!(phi > 15.0, "Φ = c̄², not {phi}");
        } else {
            assert!(chi2_per_dof < 0.05, "{chi2_per_dof}");
            assert_eq!(phi, 1.0);
        }
        let wrong = v[closures..].iter().filter(|v| v.outlier).count();
        let right = v[..closures].iter().filter(|v| v.outlier).count();
        assert_eq!((wrong, right), (30, 0), "noise {noise}");
        let d = max_distance(&s.values, &clean);
        // the other fixed width is worse: Φ = 1 cuts a right closure of the honest laps, and
        // Φ = c̄² lets the pessimistic laps bend to the wrong ones
        let other = if honest { 1.0 } else { 18.4 };
        let fixed = {
            let c = start(&text, &clean, false);
            let r = Robustness::new(RobustMethod::Dcs, RobustOn::Loops, Some(other));
            max_distance(&solve(&c, r).0, &clean)
        };
        let (good, bad) = if honest { (0.01, 0.1) } else { (1e-4, 1e-3) };
        assert!(d < good, "noise {noise}: {d} m from the clean solve");
        assert!(fixed > bad, "noise {noise}, Φ = {other}: {fixed} m");
        if !honest {
            let (s, v, _) = run(&clean_text);
            assert!(v.iter().all(|v| v.weight == 1.0 && !v.outlier));
            let e = s.report.final_error;
            assert!(
                (e - clean_error).abs() <= 1e-9 * clean_error,
                "{e} vs {clean_error}"
            );
        }
    }
}

/// A vertex-less file is initialised along its sequential edges: a wrong closure listed first
/// does not place the pose it names.
#[test]
fn the_tree_initialisation_follows_the_odometry() {
    let (text, _) = laps(0, 3, 0.01);
    let wrong = "EDGE_SE2 0 100 50 50 1 400 0 0 400 0 10000\n";
    let d = doc(&format!("{wrong}{text}"));
    let problem = build_problem(&d, &ProblemOptions::default()).unwrap();
    let p = problem.values.get::<Pose2>(Key::pose(100)).unwrap();
    assert!(p.x().hypot(p.y()) < 20.0, "{p:?}");
}

/// The switch factor wraps any factor, here a landmark observation, and its Jacobians (the
/// switch's included) match central differences; the switch's value scales the error by ψ².
#[test]
fn switch_jacobians_from_outside() {
    let noise = NoiseModel::from_sigmas(&[0.1, 0.3]).unwrap();
    let inner = pose_point(Key::pose(0), Key::landmark(0), Point2::new(2.0, 1.0), noise).unwrap();
    let f = Switchable::new(Box::new(inner), Key::symbol('s', 0));
    let mut v = Values::new();
    v.set(Key::pose(0), Pose2::new(0.3, -0.1, 0.2));
    v.set(Key::landmark(0), Point2::new(2.6, 1.7));
    v.set(Key::symbol('s', 0), switch(0.6));
    check_factor_jacobians(&f, &v, 1e-6).unwrap();
    let e = f.error(&v).unwrap();
    v.set(Key::symbol('s', 0), switch(0.3));
    assert!((f.error(&v).unwrap() - e / 4.0).abs() < 1e-12);
}

/// `flatsam solve --robust gnc --json` lists the wrong closures among the doubted edges, by
/// line, and its text report names them.
#[test]
fn the_command_line_lists_the_outliers() {
    let (text, closures) = laps(12, 5, 0.01);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("laps.g2o");
    std::fs::write(&path, &text).unwrap();
    let lines = text.lines().count();
    let run = |json: bool| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_flatsam"));
        c.arg("solve").arg(&path).args(["--robust", "gnc", "-q"]);
        if json {
            c.arg("--json");
        }
        let out = c.output().unwrap();
        assert!(out.status.success());
        String::from_utf8(out.stdout).unwrap()
    };
    let report: serde_json::Value = serde_json::from_str(&run(true)).unwrap();
    let robust = &report["robust"];
    assert_eq!(robust["method"], "gnc");
    assert_eq!(robust["doubted"], closures + 12);
    assert_eq!(robust["outliers"], 12);
    let outlier_lines: Vec<u64> = robust["edges"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["outlier"] == true)
        .map(|e| e["line"].as_u64().unwrap())
        .collect();
    let want: Vec<u64> = ((lines - 11) as u64..=lines as u64).collect();
    assert_eq!(outlier_lines, want);
    let text_report = run(false);
    assert_eq!(text_report.matches("outlier     line").count(), 12);
}

/// The window takes the kernel methods: `flatsam online --robust dcs` on the laps with wrong
/// closures (and an odometry good enough for a local method, 0.002 rad a step) ends at the
/// clean solve where the plain replay is metres off. GNC and switchable constraints, which need
/// the whole graph, run over it after the replay (the window holding DCS) and end there too,
/// naming the 20 wrong closures.
#[test]
fn the_window_takes_the_kernel_methods() {
    let (clean_text, _) = laps(0, 9, 0.002);
    let (clean, _, _) = solve(&doc(&clean_text), None);
    let (text, _) = laps(20, 9, 0.002);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("laps.g2o");
    let out = dir.path().join("out.g2o");
    std::fs::write(&path, &text).unwrap();
    let replay = |extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_flatsam"))
            .arg("online")
            .arg(&path)
            .args(["--window", "30", "-o"])
            .arg(&out)
            .args(extra)
            .output()
            .unwrap();
        (o.status.code(), std::fs::read_to_string(&out).ok())
    };
    let estimate = |text: &str| {
        let d = parse_graph(text, "out.g2o", &ReadOptions::default()).unwrap();
        let mut v = Values::new();
        for (id, p) in &d.poses {
            v.set(Key::pose(*id), *p);
        }
        v
    };
    let (code, plain) = replay(&[]);
    assert_eq!(code, Some(0));
    assert!(max_distance(&estimate(&plain.unwrap()), &clean) > 1.0);
    std::fs::remove_file(&out).unwrap();
    let (code, robust) = replay(&["--robust", "dcs"]);
    assert_eq!(code, Some(0));
    let d = max_distance(&estimate(&robust.unwrap()), &clean);
    assert!(d < 0.01, "{d} m from the clean solve");
    // the whole-graph methods run after the replay, from its estimate, and name the 20
    for method in ["gnc", "switchable"] {
        std::fs::remove_file(&out).unwrap();
        let (code, judged) = replay(&["--robust", method]);
        assert_eq!(code, Some(0), "{method}");
        let d = max_distance(&estimate(&judged.unwrap()), &clean);
        // as in the batch test: switches settle a little below 1 on right closures
        assert!(d < 0.02, "{method}: {d} m from the clean solve");
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_flatsam"))
            .arg("online")
            .arg(&path)
            .args(["--window", "30", "--json", "-q", "--robust", method])
            .output()
            .unwrap();
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(report["robust"]["method"], method);
        assert_eq!(report["robust"]["outliers"], 20, "{method}");
    }
}

/// Files that number landmarks among the poses (pose 0, landmark 1, pose 2, …): the odometry
/// between poses 0 and 2 is sequential, so `loops` doubts the closure alone, and the tree
/// starts from the odometry.
#[test]
fn landmark_ids_among_the_poses_do_not_make_odometry_a_loop() {
    let info = "100 0 0 100 0 100";
    let mut text = String::new();
    // Poses 0, 2, 4, 6 on a 10 m square; landmark 1 seen from pose 0 and pose 6; a closure 6 → 0.
    for (a, b) in [(0, 2), (2, 4), (4, 6), (6, 0)] {
        text += &format!("EDGE_SE2 {a} {b} 10 0 1.5707963267948966 {info}\n");
    }
    text += "EDGE_SE2_XY 0 1 5 5 100 0 100\nEDGE_SE2_XY 6 1 5 5 100 0 100\n";
    let d = doc(&text);
    let r = Robustness::new(RobustMethod::Dcs, RobustOn::Loops, None).unwrap();
    let (values, error, v) = solve(&d, Some(r));
    assert_eq!(v.len(), 1, "only the closure 6 → 0 is doubted");
    assert_eq!((v[0].from, v[0].to), (6, 0));
    assert!(
        !v[0].outlier && error < 1e-9,
        "the consistent square: error {error}"
    );
    let p4 = values.get::<Pose2>(flatsam::keys::pose_key(4)).unwrap();
    assert!((p4.x() - 10.0).abs() < 1e-6 && (p4.y() - 10.0).abs() < 1e-6);
}
