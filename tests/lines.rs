//! Line landmarks end to end: g2o's line types read and written in g2o's layout, a line graph
//! solved to its truth, and `slam --landmarks lines` on a simulated world of walls.

mod common;
use common::laser::{block, drive};
use common::{flatsam, temp_dir};
use flatsam::io::{parse_graph, write_g2o, EdgeKind, ReadOptions};
use flatsam::keys::{line_key, pose_key};
use flatsam::problem::{build_problem, ProblemOptions};
use flatsam::slam::lines::LineParams;
use flatsam::slam::{run, Slam, SlamParams};
use flatsam_factors::lines::line_difference;
use flatsam_factors::testing::Rng;
use flatsam_factors::{Line2, Pose2};
use flatsam_solvers::{LevenbergMarquardt, LevenbergMarquardtParams, Optimizer};

fn parse(text: &str) -> flatsam::io::GraphFile {
    parse_graph(text, "lines.g2o", &ReadOptions::default()).unwrap()
}

#[test]
fn g2o_line_types_round_trip_in_g2os_layout() {
    let text = "\
VERTEX_SE2 0 0 0 0
VERTEX_SE2 1 1 0 0.1
VERTEX_XY 10 3 -1
VERTEX_XY 11 3 2
VERTEX_LINE2D 5 0.3 -2.0 10 11
VERTEX_LINE2D 6 1.0 3.0 -1 -1
FIX 10 11
EDGE_SE2 0 1 1 0 0.1 100 0 0 100 0 400
EDGE_SE2_LINE2D 0 5 0.25 -1.9 400 30 100
EDGE_SE2_LINE2D 1 6 0.9 2.2 300 -20 80
";
    let doc = parse(text);
    // ρ < 0 is made canonical: θ + π, −ρ, and the information's cross term flipped with it
    let l5 = doc.lines[&5];
    assert!((l5.line.rho() - 2.0).abs() < 1e-12);
    assert!((l5.line.alpha() - (0.3 - std::f64::consts::PI)).abs() < 1e-12);
    assert_eq!(l5.endpoints, [Some(10), Some(11)]);
    assert_eq!(doc.lines[&6].endpoints, [None, None]);
    let EdgeKind::Line {
        measured,
        information,
    } = &doc.edges[1].kind
    else {
        panic!("{:?}", doc.edges[1]);
    };
    assert!((measured.rho() - 1.9).abs() < 1e-12 && information[(0, 1)] == -30.0);

    // the same edge written in the other form has the same error at any estimate
    let other = text.replace(
        "EDGE_SE2_LINE2D 0 5 0.25 -1.9 400 30 100",
        &format!(
            "EDGE_SE2_LINE2D 0 5 {} 1.9 400 -30 100",
            0.25 - std::f64::consts::PI
        ),
    );
    let (a, b) = (
        build_problem(&doc, &ProblemOptions::default()).unwrap(),
        build_problem(&parse(&other), &ProblemOptions::default()).unwrap(),
    );
    let (ea, eb) = (
        a.graph.error(&a.values).unwrap(),
        b.graph.error(&b.values).unwrap(),
    );
    assert!(ea > 1.0 && (ea - eb).abs() < 1e-9 * ea, "{ea} vs {eb}");

    // written in g2o's layout and read back unchanged
    let mut out = Vec::new();
    write_g2o(&mut out, &doc, &a.values).unwrap();
    let written = String::from_utf8(out).unwrap();
    let v5 = written
        .lines()
        .find(|l| l.starts_with("VERTEX_LINE2D 5 "))
        .unwrap();
    assert!(v5.ends_with(" 10 11"), "{v5}");
    assert!(written
        .lines()
        .any(|l| l.starts_with("VERTEX_LINE2D 6 ") && l.ends_with(" -1 -1")));
    assert_eq!(written.matches("EDGE_SE2_LINE2D ").count(), 2);
    let back = parse(&written);
    assert_eq!(back.lines.len(), 2);
    for (id, v) in &doc.lines {
        assert!(line_difference(&v.line, &back.lines[id].line).norm() < 1e-12);
    }
    assert_eq!(back.edges.len(), doc.edges.len());
    for (x, y) in doc.edges.iter().zip(&back.edges) {
        assert_eq!((x.from, x.to), (y.from, y.to));
        match (&x.kind, &y.kind) {
            (EdgeKind::Line { .. }, EdgeKind::Line { .. }) => assert_eq!(x.kind, y.kind),
            (EdgeKind::Pose { measured: a, .. }, EdgeKind::Pose { measured: b, .. }) => {
                assert!(a.local(b).norm() < 1e-12)
            }
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn bad_line_records_are_errors_with_their_line() {
    let cases = [
        (
            "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2_LINE2D 0 1 0 1 1 0 1\n",
            "lines.g2o:3",
            "not a line",
        ),
        (
            "VERTEX_SE2 0 0 0 0\nVERTEX_LINE2D 2 0 1 7 -1\n",
            "lines.g2o:2",
            "end point 7",
        ),
        (
            "VERTEX_LINE2D 2 0 1 -2 -1\n",
            "lines.g2o:1",
            "neither a vertex id nor -1",
        ),
        (
            "VERTEX_SE2 0 0 0 0\nVERTEX_LINE2D 2 0 1 -1 -1\nEDGE_SE2_LINE2D 0 2 0 1 1 2 1\n",
            "lines.g2o:3",
            "positive definite",
        ),
    ];
    for (text, at, what) in cases {
        let e = parse_graph(text, "lines.g2o", &ReadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains(at) && e.contains(what), "{e}");
    }
    let doc =
        parse("VERTEX_SE2 0 0 0 0\nVERTEX_LINE2D 2 0 1 -1 -1\nEDGE_SE2_LINE2D 0 2 0 1 1 0 1\n");
    let p = build_problem(&doc, &ProblemOptions::default()).unwrap();
    assert!(flatsam::io::write_toro(&mut Vec::new(), &doc, &p.values).is_err());
}

/// A robot going around a square room twice, seeing its four walls: odometry and line
/// observations with known noise, written as g2o text with the odometry chain as the start.
fn square_room_graph(rng: &mut Rng) -> (String, Vec<Pose2>, Vec<Line2>) {
    let walls = [
        Line2::new(0.0, 5.0),
        Line2::new(std::f64::consts::FRAC_PI_2, 4.0),
        Line2::new(std::f64::consts::PI, 5.0),
        Line2::new(-std::f64::consts::FRAC_PI_2, 4.0),
    ];
    let n = 48;
    let truth: Vec<Pose2> = (0..n)
        .map(|i| {
            let a = i as f64 / 24.0 * std::f64::consts::TAU;
            Pose2::new(
                2.5 * a.cos(),
                2.0 * a.sin(),
                a + std::f64::consts::FRAC_PI_2,
            )
        })
        .collect();
    let (so, sa) = ([0.05, 0.05, 0.02], [0.01, 0.02]);
    let mut text = String::new();
    let mut chain = truth[0];
    let mut edges = String::new();
    for i in 0..n {
        if i > 0 {
            let d = truth[i - 1].between(&truth[i]);
            let z = Pose2::new(
                d.x() + so[0] * rng.normal(),
                d.y() + so[1] * rng.normal(),
                d.theta() + so[2] * rng.normal(),
            );
            chain = chain.compose(&z);
            let w = so.map(|s| 1.0 / (s * s));
            edges += &format!(
                "EDGE_SE2 {} {i} {} {} {} {} 0 0 {} 0 {}\n",
                i - 1,
                z.x(),
                z.y(),
                z.theta(),
                w[0],
                w[1],
                w[2]
            );
        }
        text += &format!(
            "VERTEX_SE2 {i} {} {} {}\n",
            chain.x(),
            chain.y(),
            chain.theta()
        );
        for (j, l) in walls.iter().enumerate() {
            let seen = l.transform_to(&truth[i]);
            let z = Line2::new(
                seen.alpha() + sa[0] * rng.normal(),
                seen.rho() + sa[1] * rng.normal(),
            );
            edges += &format!(
                "EDGE_SE2_LINE2D {i} {} {} {} {} 0 {}\n",
                100 + j,
                z.alpha(),
                z.rho(),
                1.0 / (sa[0] * sa[0]),
                1.0 / (sa[1] * sa[1])
            );
        }
    }
    // the walls' vertices where the first pose's odometry would put them, off by a little
    for (j, l) in walls.iter().enumerate() {
        text += &format!(
            "VERTEX_LINE2D {} {} {} -1 -1\n",
            100 + j,
            l.alpha() + 0.05,
            l.rho() + 0.2
        );
    }
    text += "FIX 0\n";
    (text + &edges, truth, walls.to_vec())
}

#[test]
fn a_line_graph_solves_to_its_truth_and_solve_reads_and_writes_it() {
    let mut rng = Rng::new(11);
    let (text, truth, walls) = square_room_graph(&mut rng);
    let doc = parse(&text);
    let p = build_problem(&doc, &ProblemOptions::default()).unwrap();
    let pose_err = |v: &flatsam_factors::Values| {
        (0..truth.len())
            .map(|i| {
                let x = v.get::<Pose2>(pose_key(i as u64)).unwrap();
                (x.t - truth[i].t).norm()
            })
            .fold(0.0, f64::max)
    };
    let before = pose_err(&p.values);
    let mut lp = LevenbergMarquardtParams::default();
    lp.common.fixed = p.fixed.clone();
    let mut lm = LevenbergMarquardt::new(&p.graph, p.values.clone(), lp).unwrap();
    let report = lm.optimize().unwrap();
    let solved = lm.into_values();
    let after = pose_err(&solved);
    assert!(
        before > 0.3 && after < 0.08,
        "worst pose error {before:.3} -> {after:.3} m"
    );
    for (j, w) in walls.iter().enumerate() {
        let l = solved.get::<Line2>(line_key(100 + j as u64)).unwrap();
        let d = line_difference(w, l);
        assert!(d.x.abs() < 0.01 && d.y.abs() < 0.03, "wall {j}: {d}");
    }
    // χ² per edge near its dimension: 2 × error over (residuals − unknowns)
    let dof = (truth.len() - 1) * 3 + truth.len() * 4 * 2 - (truth.len() - 1) * 3 - 4 * 2;
    let per = 2.0 * report.final_error / dof as f64;
    assert!(
        (per - 1.0).abs() < 0.25,
        "chi2 per degree of freedom {per:.3}"
    );

    // the command reads them and writes them back
    let dir = temp_dir("lines-solve");
    let (input, output) = (dir.join("room.g2o"), dir.join("room-solved.g2o"));
    std::fs::write(&input, &text).unwrap();
    let out = flatsam(&[
        "solve",
        input.to_str().unwrap(),
        "-o",
        output.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let back = parse(&std::fs::read_to_string(&output).unwrap());
    assert_eq!(
        (back.lines.len(), back.line_edge_count()),
        (4, truth.len() * 4)
    );
    for (j, w) in walls.iter().enumerate() {
        let d = line_difference(w, &back.lines[&(100 + j as u64)].line);
        assert!(
            d.x.abs() < 0.01 && d.y.abs() < 0.03,
            "wall {j} as written: {d}"
        );
    }
}

fn slam(log: &flatsam::io::LaserLog, lines: bool) -> Slam {
    let params = SlamParams {
        lines: lines.then(LineParams::default),
        ..SlamParams::default()
    };
    run(log, &params, None, &|_| {}).unwrap()
}

/// Keyframe errors against the truth: (mean, max) of translation (m) and rotation (degrees).
fn keyframe_errors(s: &Slam, truth: &[Pose2]) -> ((f64, f64), (f64, f64)) {
    let n = s.front.keyframes.len();
    let (mut t, mut r) = ((0.0, 0.0f64), (0.0, 0.0f64));
    for (k, kf) in s.front.keyframes.iter().enumerate() {
        let x = s.graph.values.get::<Pose2>(pose_key(k as u64)).unwrap();
        let d = truth[kf.scan].between(x);
        let (dt, dr) = (d.x().hypot(d.y()), d.theta().abs().to_degrees());
        t = (t.0 + dt / n as f64, t.1.max(dt));
        r = (r.0 + dr / n as f64, r.1.max(dr));
    }
    (t, r)
}

#[test]
fn slam_with_lines_maps_the_walls_of_a_simulated_world() {
    let room = block();
    let (log, truth) = drive(
        &room,
        Pose2::new(-6.0, -5.0, 0.0),
        &[
            (9.0, -5.0),
            (9.0, 5.0),
            (-9.0, 5.0),
            (-9.0, -5.0),
            (9.0, -5.0),
        ],
        5,
    );
    let with = slam(&log, true);
    let without = slam(&log, false);
    let (t, r) = keyframe_errors(&with, &truth);
    let (t0, r0) = keyframe_errors(&without, &truth);
    let report = with.report.lines.as_ref().unwrap();
    eprintln!("with lines: {t:?} m, {r:?} deg; without: {t0:?} m, {r0:?} deg; {report:?}");
    assert!(
        t.1 < 0.07 && r.1 < 0.5,
        "worst keyframe {:.3} m, {:.2}°",
        t.1,
        r.1
    );
    assert!(
        t.0 <= t0.0 * 1.1 + 0.002,
        "mean {:.4} m with lines, {:.4} m without",
        t.0,
        t0.0
    );
    assert!(
        report.landmarks >= 10 && report.observations > 5 * report.landmarks,
        "{report:?}"
    );
    // every landmark lies on a wall: both its ends within 8 cm of one (the poses are off by up
    // to 6 cm), its middle within the wall's extent, and within 1° of it when it is a metre long
    // or more
    let segments = with.graph.line_segments();
    assert_eq!(segments.len(), report.landmarks);
    for (key, [a, b]) in &segments {
        let mid = (a + b) / 2.0;
        let l = with.graph.values.get::<Line2>(*key).unwrap();
        let long = (b - a).norm() >= 1.0;
        let on_wall = room.walls.iter().any(|(p, q)| {
            let w = Line2::through(p, q).unwrap();
            let within = (mid - p).dot(&(q - p)) > -0.2 && (mid - q).dot(&(p - q)) > -0.2;
            let ends = w.signed_distance(a).abs() < 0.08 && w.signed_distance(b).abs() < 0.08;
            let angle = !long || line_difference(&w, l).x.abs() < 1f64.to_radians();
            within && ends && angle
        });
        assert!(
            on_wall,
            "landmark {key} from {a:?} to {b:?} ({:.2} m long) is on no wall",
            (b - a).norm()
        );
    }
    // the covariances are not overconfident (the simulated sensor has no surface error, which
    // they allow for, so χ² per edge lies below its dimension here; on real logs it is near 2)
    assert!(report.chi2_mean < 2.0, "{report:?}");
}
