//! The relations metric: analytic trajectories, exactly perturbed ones, the files, `flatsam eval`,
//! and the published ACES raw-odometry numbers.

mod common;
use common::{data, flatsam, temp_dir};
use flatsam::eval::{
    evaluate, parse_relations, parse_stamps, parse_trajectory, read_relations, read_trajectory,
    Lookup, Relation, Trajectory,
};
use flatsam::factors::Pose2;

const R: f64 = 2.0; // radius
const W: f64 = 0.3; // rad/s

/// Constant-twist motion on a circle: x(t) = Exp(t (Rω, 0, ω)) = (R sin ωt, R(1 − cos ωt), ωt).
fn circle(t: f64) -> Pose2 {
    Pose2::new(R * (W * t).sin(), R * (1.0 - (W * t).cos()), W * t)
}

fn relation(t1: f64, t2: f64) -> Relation {
    // the displacement over Δ along the circle, written out analytically
    let d = t2 - t1;
    Relation {
        t1,
        t2,
        delta: Pose2::new(R * (W * d).sin(), R * (1.0 - (W * d).cos()), W * d),
        line: 0,
    }
}

fn sampled(stamps: &[f64], f: impl Fn(f64) -> Pose2) -> Trajectory {
    Trajectory::new(stamps.iter().map(|&t| (t, f(t))).collect())
}

#[test]
fn exact_trajectory_scores_zero() {
    let stamps: Vec<f64> = (0..40).map(|i| i as f64).collect();
    let traj = sampled(&stamps, circle);
    let rels: Vec<Relation> = (0..30)
        .map(|i| relation(i as f64, i as f64 + 7.0))
        .collect();
    let r = evaluate(&traj, &rels);
    assert_eq!((r.used, r.exact, r.interpolated, r.skipped), (30, 30, 0, 0));
    assert!(r.translation.max < 1e-12 && r.rotation_deg.max < 1e-10);
}

#[test]
fn interpolation_follows_the_se2_geodesic() {
    // poses 1 s apart; relations between instants in between: on a constant-twist path the SE(2)
    // interpolation is exact (a straight-line interpolation of x, y would not be)
    let stamps: Vec<f64> = (0..20).map(|i| i as f64).collect();
    let traj = sampled(&stamps, circle);
    let rels = vec![
        relation(0.5, 3.25),
        relation(2.0, 7.9),
        relation(10.1, 10.2),
    ];
    let r = evaluate(&traj, &rels);
    assert_eq!((r.used, r.exact, r.interpolated), (3, 0, 3));
    assert!(r.translation.max < 1e-12, "{:?}", r.translation);
    assert!(r.rotation_deg.max < 1e-10);
    match traj.pose_at(4.5) {
        Lookup::Interpolated(p) => assert!((p.x() - circle(4.5).x()).abs() < 1e-12),
        other => panic!("{other:?}"),
    }
    // within the stamp tolerance (1e-6 s) a stamp is exact; beyond it, interpolated
    assert!(matches!(traj.pose_at(3.0 + 5e-7), Lookup::Exact(_)));
    assert!(matches!(traj.pose_at(3.0 + 2e-6), Lookup::Interpolated(_)));
    assert!(matches!(traj.pose_at(-0.5), Lookup::OutOfRange));
    assert!(matches!(traj.pose_at(19.5), Lookup::OutOfRange));
    // a relation reaching outside the trajectory is skipped
    let r = evaluate(&traj, &[relation(18.0, 19.5), relation(1.0, 2.0)]);
    assert_eq!((r.used, r.skipped), (1, 1));
}

#[test]
fn perturbed_pose_gives_its_error() {
    // x_10 ← x_10 · P with P = (0.3, 0.4, 0.1): the relation (9, 10) becomes δ·P, whose
    // translation is off by R_δ (0.3, 0.4), norm 0.5, and rotation by 0.1 rad; the 9 others are exact
    let p = Pose2::new(0.3, 0.4, 0.1);
    let stamps: Vec<f64> = (0..=10).map(|i| i as f64).collect();
    let traj = sampled(&stamps, |t| {
        if t == 10.0 {
            circle(t).compose(&p)
        } else {
            circle(t)
        }
    });
    let rels: Vec<Relation> = (0..10)
        .map(|i| relation(i as f64, i as f64 + 1.0))
        .collect();
    let r = evaluate(&traj, &rels);
    assert_eq!(r.used, 10);
    let t = r.translation;
    // errors {0.5, 0 ×9}: mean 0.05, mean square 0.025, population std sqrt(0.025 − 0.0025) = 0.15
    assert!((t.mean - 0.05).abs() < 1e-12 && (t.max - 0.5).abs() < 1e-12);
    assert!((t.std - 0.15).abs() < 1e-12 && (t.mean_squared - 0.025).abs() < 1e-12);
    let d = 0.1f64.to_degrees();
    let q = r.rotation_deg;
    assert!((q.mean - d / 10.0).abs() < 1e-9 && (q.max - d).abs() < 1e-9);
    assert!((q.std - 0.3 * d).abs() < 1e-9 && (q.mean_squared - d * d / 10.0).abs() < 1e-9);
    assert_eq!(r.per_relation.last().unwrap().0, 9);
}

#[test]
fn rotation_error_is_wrapped() {
    let traj = Trajectory::new(vec![
        (0.0, Pose2::identity()),
        (1.0, Pose2::new(1.0, 0.0, -3.1)),
    ]);
    let rel = Relation {
        t1: 0.0,
        t2: 1.0,
        delta: Pose2::new(1.0, 0.0, 3.1),
        line: 1,
    };
    let r = evaluate(&traj, &[rel]);
    let want = (2.0 * std::f64::consts::PI - 6.2).to_degrees();
    assert!(
        (r.rotation_deg.max - want).abs() < 1e-9,
        "{}",
        r.rotation_deg.max
    );
}

#[test]
fn files_and_their_errors() {
    let rels = parse_relations("# t1 t2 x y z roll pitch yaw\n1 2 0.5 0 0 0 0 0.1\n", "r").unwrap();
    assert_eq!(rels.len(), 1);
    assert_eq!((rels[0].t1, rels[0].line), (1.0, 2));
    assert!((rels[0].delta.theta() - 0.1).abs() < 1e-15);
    let e = parse_relations("1 2 0.5 0 0 0 0 0.1\n1 2 0.5 0 0 0 0\n", "r.txt").unwrap_err();
    assert_eq!(
        e.to_string(),
        "r.txt:2: expected 8 fields (t1 t2 x y z roll pitch yaw), found 7"
    );
    let e = parse_relations("1 2 0.5 0 x 0 0 0.1\n", "r.txt").unwrap_err();
    assert_eq!(e.to_string(), "r.txt:1: field 5 'x' is not a finite number");
    assert_eq!(
        parse_relations("# none\n", "r.txt")
            .unwrap_err()
            .to_string(),
        "r.txt: no relations"
    );
    let e = parse_trajectory("0 0 0 0\n1 nan 0 0\n", "t.txt").unwrap_err();
    assert_eq!(
        e.to_string(),
        "t.txt:2: field 2 'nan' is not a finite number"
    );
    let e = parse_stamps("0 1.0\n1.5 2.0\n", "s").unwrap_err();
    assert_eq!(
        e.to_string(),
        "s:2: vertex id 1.5 is not a non-negative integer id"
    );
    let e = parse_stamps("0 1.0\n0 2.0\n", "s").unwrap_err();
    assert_eq!(
        e.to_string(),
        "s:2: vertex 0 stamped twice (first at line 1)"
    );
}

/// Kümmerle et al.'s ACES relations against the raw odometry (the FLASER odom fields, at the
/// FLASER ipc_timestamps the relations name): the numbers in shared/data/SOURCES.md §5.
#[test]
fn aces_raw_odometry_matches_the_published_check() {
    let traj = read_trajectory(&data("laser/aces-flaser-odometry.txt")).unwrap();
    let rels = read_relations(&data("laser/aces.relations")).unwrap();
    assert_eq!(rels.len(), 1279);
    let r = evaluate(&traj, &rels);
    assert_eq!((r.used, r.exact), (1279, 1279));
    let round = |v: f64, k: i32| (v * 10f64.powi(k)).round() / 10f64.powi(k);
    assert_eq!(round(r.translation.mean, 3), 0.549);
    assert_eq!(round(r.translation.std, 3), 2.674);
    assert_eq!(round(r.translation.max, 2), 18.90);
    assert_eq!(round(r.rotation_deg.mean, 2), 2.33);
    assert_eq!(round(r.rotation_deg.std, 2), 6.50);
}

#[test]
fn eval_cli_text_and_g2o_trajectories() {
    let dir = temp_dir("eval-cli");
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    // the perturbed circle as a text trajectory and as a g2o graph with stamps
    let p = Pose2::new(0.3, 0.4, 0.1);
    let mut text = String::from("# t x y theta\n");
    let mut g2o = String::new();
    let mut stamps = String::from("# vertex stamp\n");
    for i in 0..=10 {
        let t = 100.0 + i as f64;
        let x = if i == 10 {
            circle(i as f64).compose(&p)
        } else {
            circle(i as f64)
        };
        text += &format!("{t} {} {} {}\n", x.x(), x.y(), x.theta());
        g2o += &format!("VERTEX_SE2 {} {} {} {}\n", 5 + i, x.x(), x.y(), x.theta());
        stamps += &format!("{} {t}\n", 5 + i);
    }
    g2o += "EDGE_SE2 5 6 1 0 0 1 0 0 1 0 1\n";
    let mut rels = String::new();
    for i in 0..10 {
        let r = relation(i as f64, i as f64 + 1.0);
        rels += &format!(
            "{} {} {} {} 0 0 0 {}\n",
            100 + i,
            101 + i,
            r.delta.x(),
            r.delta.y(),
            r.delta.theta()
        );
    }
    let (traj, graph, stamp_file, rel_file) = (
        dir.join("traj.txt"),
        dir.join("est.g2o"),
        dir.join("est.stamps"),
        dir.join("rel.relations"),
    );
    std::fs::write(&traj, text).unwrap();
    std::fs::write(&graph, g2o).unwrap();
    std::fs::write(&rel_file, rels).unwrap();
    for args in [
        vec!["eval".to_string(), s(&traj), s(&rel_file), "--json".into()],
        vec!["eval".to_string(), s(&graph), s(&rel_file), "--json".into()],
    ] {
        if args[1].ends_with(".g2o") {
            // no stamps yet: a clear error, exit code 2
            let o = flatsam(&args.iter().map(|a| a.as_str()).collect::<Vec<_>>());
            assert_eq!(o.status.code(), Some(2));
            assert!(String::from_utf8_lossy(&o.stderr).contains("needs vertex stamps"));
            std::fs::write(&stamp_file, &stamps).unwrap();
        }
        let o = flatsam(&args.iter().map(|a| a.as_str()).collect::<Vec<_>>());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["used"], 10);
        assert_eq!(v["exact"], 10);
        assert!((v["translation_m"]["mean"].as_f64().unwrap() - 0.05).abs() < 1e-9);
        assert!((v["translation_m"]["std"].as_f64().unwrap() - 0.15).abs() < 1e-9);
        assert!((v["rotation_deg"]["max"].as_f64().unwrap() - 0.1f64.to_degrees()).abs() < 1e-6);
    }
    // text report
    let o = flatsam(&["eval", &s(&traj), &s(&rel_file)]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("translation  mean 0.0500 m, std 0.1500 m, max 0.5000 m"),
        "{out}"
    );
    // a stamp naming a vertex the graph does not have
    std::fs::write(&stamp_file, "99 100.0\n").unwrap();
    let o = flatsam(&["eval", &s(&graph), &s(&rel_file)]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("est.stamps:1: vertex 99 is not a VERTEX_SE2 pose"),
        "{err}"
    );
    // a malformed relations file
    std::fs::write(&rel_file, "1 2 3\n").unwrap();
    let o = flatsam(&["eval", &s(&traj), &s(&rel_file)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("rel.relations:1: expected 8 fields"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn closures_are_judged_against_the_reference_and_the_wrong_ones_listed() {
    use flatsam::reference::ClosureCheck;
    use flatsam_factors::loop_closure::CandidateSource::{Appearance, Both, Geometric};
    let stamps: Vec<f64> = (0..100).map(|k| k as f64).collect();
    let reference = circle_reference(&stamps);
    let estimate = sampled(&stamps, circle);
    let truth = |a: f64, b: f64| circle(a).between(&circle(b));
    let off =
        |p: Pose2, dx: f64, dth_deg: f64| p.compose(&Pose2::new(dx, 0.0, dth_deg.to_radians()));
    let check = |a: f64, b: f64, measured: Pose2, source| ClosureCheck {
        reference_stamp: a,
        current_stamp: b,
        measured,
        in_graph: true,
        source: Some(source),
    };
    let closures = [
        check(3.0, 50.0, truth(3.0, 50.0), Geometric),
        check(10.0, 60.0, off(truth(10.0, 60.0), 0.05, -1.5), Appearance),
        check(20.0, 70.0, off(truth(20.0, 70.0), 0.3, 0.0), Both),
        check(30.0, 80.0, off(truth(30.0, 80.0), 0.1, 0.6), Geometric),
    ];
    let s = hess_scores(&reference, &estimate, &stamps, &closures);
    assert_eq!((s.judged, s.correct), (4, 2));
    // per source: both geometric closures right, the appearance and the both one wrong; the
    // estimate is the reference, so the test against the map says the same
    let tallies: Vec<(&str, usize, usize, usize, usize)> = s
        .by_source
        .iter()
        .map(|t| (t.source, t.judged, t.correct, t.map_judged, t.map_correct))
        .collect();
    assert_eq!(
        tallies,
        [
            ("geometric", 2, 2, 2, 2),
            ("appearance", 1, 0, 1, 0),
            ("both", 1, 0, 1, 0)
        ]
    );
    assert_eq!((s.map_judged, s.map_correct), (4, 2));
    assert!((s.precision - 0.5).abs() < 1e-12);
    assert_eq!(s.wrong.len(), 2);
    assert_eq!(s.wrong_in_rotation_only, 1);
    assert_eq!(
        (s.wrong[0].reference_stamp, s.wrong[1].current_stamp),
        (10.0, 70.0)
    );
    assert!(
        (s.wrong[0].rotation_deg + 1.5).abs() < 1e-9,
        "{:?}",
        s.wrong[0]
    );
    assert!(
        (s.wrong[1].translation - 0.3).abs() < 1e-9,
        "{:?}",
        s.wrong[1]
    );
    assert!((s.mean_rotation_error_deg - (-1.5 + 0.6) / 4.0).abs() < 1e-9);
    assert!((s.mean_abs_rotation_error_deg - (1.5 + 0.6) / 4.0).abs() < 1e-9);
}

#[test]
fn the_same_test_on_the_map_tells_a_kinked_estimate_from_wrong_closures() {
    use flatsam::reference::ClosureCheck;
    let stamps: Vec<f64> = (0..100).map(|k| k as f64).collect();
    let reference = circle_reference(&stamps);
    // the estimate turns 2° too far between t = 64 and t = 65, and is exact otherwise
    let kink = |t: f64| {
        let p = circle(t);
        match t >= 65.0 {
            true => p.compose(&Pose2::new(0.0, 0.0, 2f64.to_radians())),
            false => p,
        }
    };
    let estimate = sampled(&stamps, kink);
    // the closures measure the truth: the two across the kink disagree with the map, not with
    // the reference
    let closures: Vec<ClosureCheck> = [(3.0, 50.0), (10.0, 60.0), (20.0, 70.0), (30.0, 80.0)]
        .iter()
        .map(|&(a, b)| ClosureCheck {
            reference_stamp: a,
            current_stamp: b,
            measured: circle(a).between(&circle(b)),
            in_graph: true,
            source: None,
        })
        .collect();
    let s = hess_scores(&reference, &estimate, &stamps, &closures);
    assert_eq!((s.judged, s.correct), (4, 4));
    assert!((s.estimate_precision - 0.5).abs() < 1e-12, "{s:?}");
    // against the map (Hess et al.'s own test) the two across the kink fail, though right; the
    // closures of unknown source are in no source's tally
    assert_eq!((s.map_judged, s.map_correct), (4, 2));
    assert!((s.map_precision - 0.5).abs() < 1e-12, "{s:?}");
    assert!(s.by_source.iter().all(|t| t.judged + t.map_judged == 0));
    assert_eq!(s.sequential_judged, 99);
    assert!(
        (s.sequential_precision - 98.0 / 99.0).abs() < 1e-12,
        "{s:?}"
    );
    // the one pair outside is the kink's, with the map's and the reference's relative poses
    assert_eq!(s.sequential_wrong.len(), 1);
    let w = &s.sequential_wrong[0];
    assert_eq!((w.reference_stamp, w.current_stamp), (64.0, 65.0));
    assert!((w.rotation_deg - 2.0).abs() < 1e-9, "{w:?}");
    let map = estimate
        .pose_at(64.0)
        .pose()
        .unwrap()
        .between(&estimate.pose_at(65.0).pose().unwrap());
    assert!(w.measured.between(&map).log().norm() < 1e-9, "{w:?}");
}

/// The circle sampled at `stamps` as a reference linked scan for scan.
fn circle_reference(stamps: &[f64]) -> flatsam::reference::Reference {
    flatsam::reference::Reference {
        samples: stamps
            .iter()
            .enumerate()
            .map(|(k, &t)| (k, t, circle(t)))
            .collect(),
        unlinked: 0,
    }
}

/// Closure scores at Hess et al.'s tolerances (0.2 m, 1°), revisits 30 s apart within 1 m.
fn hess_scores(
    reference: &flatsam::reference::Reference,
    estimate: &Trajectory,
    stamps: &[f64],
    closures: &[flatsam::reference::ClosureCheck],
) -> flatsam::reference::ClosureScores {
    flatsam::reference::closure_scores(reference, estimate, stamps, closures, (0.2, 1.0), 30.0, 1.0)
}

#[test]
fn revisits_are_split_by_the_passes_headings() {
    // a corridor driven east (t 0–10), back west (t 40–50) and east again (t 80–90), one sample
    // a second; the estimate is the reference but for the westward pass, 0.3 m to the side
    let pass = |t: f64| -> Pose2 {
        match t {
            t if t < 20.0 => Pose2::new(t, 0.0, 0.0),
            t if t < 60.0 => Pose2::new(50.0 - t, 0.0, std::f64::consts::PI),
            t => Pose2::new(t - 80.0, 0.0, 0.0),
        }
    };
    let stamps: Vec<f64> = (0..=10)
        .chain(40..=50)
        .chain(80..=90)
        .map(f64::from)
        .collect();
    let reference = flatsam::reference::Reference {
        samples: stamps
            .iter()
            .enumerate()
            .map(|(k, &t)| (k, t, pass(t)))
            .collect(),
        unlinked: 0,
    };
    let estimate = sampled(&stamps, |t| {
        let p = pass(t);
        match (40.0..=50.0).contains(&t) {
            true => Pose2::new(p.x(), 0.3, p.theta()),
            false => p,
        }
    });
    let all = reference.revisit_errors(&estimate, 30.0, 0.5);
    let h = reference.revisit_errors_by_heading(&estimate, 30.0, 0.5);
    // each sample of a pass has one of every other pass within 0.5 m: 11 pairs per two passes
    assert_eq!(
        (h.same_way.pairs, h.across.pairs, h.opposite.pairs),
        (11, 0, 22)
    );
    assert_eq!(all.pairs, 33);
    assert!(h.same_way.translation.mean < 1e-12, "{h:?}");
    assert!((h.opposite.translation.mean - 0.3).abs() < 1e-9, "{h:?}");
    assert!((all.translation.mean - 0.2).abs() < 1e-9, "{all:?}");
}
