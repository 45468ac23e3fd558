//! End to end on bundled real datasets, against GTSAM 4.3.0's results.

mod common;
use common::{data, gtsam_error, temp_dir};
use flatsam::io::{parse_graph, read_graph, write_atomically, write_g2o, write_toro, ReadOptions};
use flatsam::prelude::*;
use flatsam::solve::optimize;
use flatsam_solvers::{GaussNewton, GaussNewtonParams, Optimizer};

fn solve(name: &str, method: Method) -> (GraphFile, Problem, Values, SolveReport) {
    let doc = read_graph(&data(name), &ReadOptions::default()).unwrap();
    let problem = build_problem(&doc, &ProblemOptions::default()).unwrap();
    let (values, report) = optimize(&problem, method, NonlinearParams::default(), |_| {}).unwrap();
    (doc, problem, values, report)
}

fn assert_rel(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        ((got - want) / want).abs() <= tol,
        "{what}: {got} vs reference {want}"
    );
}

#[test]
fn intel_matches_gtsam() {
    let (_, _, _, r) = solve("intel.g2o", Method::LevenbergMarquardt);
    assert_rel(r.final_error, gtsam_error("intel", "lm"), 1e-6, "intel lm");
    assert!(r.stop_reason.converged());
    let (_, _, _, r) = solve("intel.g2o", Method::GaussNewton);
    assert_rel(r.final_error, gtsam_error("intel", "gn"), 1e-6, "intel gn");
    let (_, _, _, r) = solve("intel.g2o", Method::Auto);
    assert_rel(
        r.final_error,
        gtsam_error("intel", "lm"),
        1e-6,
        "intel auto",
    );
    let (_, _, _, r) = solve("intel.g2o", Method::Dogleg);
    assert_rel(
        r.final_error,
        gtsam_error("intel", "dogleg"),
        1e-6,
        "intel dogleg",
    );
}

#[test]
fn ring_matches_gtsam() {
    let (_, _, _, r) = solve("ring.g2o", Method::LevenbergMarquardt);
    assert_rel(r.final_error, gtsam_error("ring", "lm-qr"), 1e-6, "ring lm");
}

#[test]
fn vertexless_csail_initialises_from_a_spanning_tree() {
    let (doc, problem, _, r) = solve("CSAIL.g2o", Method::LevenbergMarquardt);
    assert!(doc.poses.is_empty());
    assert_eq!(problem.init, Init::Tree);
    assert_rel(r.final_error, gtsam_error("CSAIL", "lm"), 1e-6, "CSAIL lm");
    // the tree grows along the sequential edges before any loop closure (which may be wrong):
    // on CSAIL, whose odometry chain is connected, it is that chain, the start GTSAM's
    // reference used
    let text = std::fs::read_to_string(data("gtsam-4.3.0.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["datasets"]["CSAIL"]["init"], "odometry_chain");
    let chain = v["datasets"]["CSAIL"]["initial_error"].as_f64().unwrap();
    assert_rel(r.initial_error, chain, 1e-6, "CSAIL initial error");
}

#[test]
fn mit_no_worse_than_gtsam_lm() {
    let (_, _, _, r) = solve("MIT.g2o", Method::LevenbergMarquardt);
    let gtsam = gtsam_error("MIT", "lm");
    assert!(
        r.final_error <= gtsam * (1.0 + 1e-6),
        "MIT: {} vs GTSAM LM {gtsam}",
        r.final_error
    );
    // Gauss-Newton on MIT: GTSAM throws ("indeterminate linear system"). From the file's
    // vertices the first full step raises the error (3.5e9 to more); a monotone Gauss-Newton
    // stops there with the start, the default one walks on through it and reaches LM's minimum.
    // From LM's solution it refines that minimum within LM's stopping tolerance (relative
    // decrease 1e-5) and no further: the system there is well posed.
    let (_, problem, lm_values, lm) = solve("MIT.g2o", Method::LevenbergMarquardt);
    let (_, _, _, gn) = solve("MIT.g2o", Method::GaussNewton);
    assert!(gn.stop_reason.converged(), "{}", gn.stop_reason);
    assert_rel(gn.final_error, gtsam, 1e-6, "MIT GN, walking uphill");
    assert!(gn.errors[1] > gn.errors[0], "the first step goes uphill");
    let mut monotone = GaussNewtonParams::default();
    monotone.max_uphill = 0;
    monotone.common.fixed = problem.fixed.clone();
    let mut o = GaussNewton::new(&problem.graph, problem.values.clone(), monotone).unwrap();
    let m = o.optimize().unwrap();
    assert_eq!(m.stop_reason, StopReason::ErrorIncreased);
    assert_eq!(m.final_error, m.initial_error);
    let (_, gn) = flatsam::solve::optimize_graph(
        &problem.graph,
        &lm_values,
        &problem.fixed,
        Method::GaussNewton,
        NonlinearParams::default(),
        |_| {},
    )
    .unwrap();
    assert!(gn.stop_reason.converged(), "{}", gn.stop_reason);
    assert!(
        gn.final_error <= lm.final_error && gn.final_error >= lm.final_error * (1.0 - 1e-5),
        "MIT: GN from LM's {} to {}",
        lm.final_error,
        gn.final_error
    );
}

#[test]
fn default_method_takes_gauss_newton_steps_and_recovers_by_levenberg_marquardt() {
    // from the chordal start MIT's first full step goes uphill (43.4 to 272.9) and the next
    // reaches the minimum: Levenberg-Marquardt refuses that step, and its damping then takes
    // it three times the iterations to the same minimum
    let doc = read_graph(&data("MIT.g2o"), &ReadOptions::default()).unwrap();
    let mut opts = ProblemOptions::default();
    opts.init = Init::Best;
    let problem = build_problem(&doc, &opts).unwrap();
    assert_eq!(problem.init, Init::Chordal);
    let run = |m| {
        optimize(&problem, m, NonlinearParams::default(), |_| {})
            .unwrap()
            .1
    };
    let (lm, auto) = (run(Method::LevenbergMarquardt), run(Method::Auto));
    assert!(auto.stop_reason.converged(), "{}", auto.stop_reason);
    assert!(
        auto.errors[1] > auto.errors[0],
        "the first step goes uphill"
    );
    assert_rel(
        auto.final_error,
        lm.final_error,
        1e-6,
        "MIT: auto against lm",
    );
    assert!(
        2 * auto.iterations <= lm.iterations,
        "auto {} iterations, lm {}",
        auto.iterations,
        lm.iterations
    );
    // with no step up allowed, that first step fails the walk at once: Levenberg-Marquardt
    // takes over from the start and goes as it goes alone
    let mut p = flatsam_solvers::HybridParams::default();
    p.max_uphill = 0;
    p.common.fixed = problem.fixed.clone();
    let mut o = flatsam_solvers::Hybrid::new(&problem.graph, problem.values.clone(), p).unwrap();
    let first = o.iterate().unwrap();
    assert!(o.is_damped() && first.stop.is_none());
    assert_eq!(first.error, auto.errors[0], "the start restored");
    let h = o.optimize().unwrap();
    assert!(h.stop_reason.converged(), "{}", h.stop_reason);
    assert!(
        h.errors[1..].windows(2).all(|w| w[1] <= w[0]),
        "monotone once damped"
    );
    assert_rel(
        h.final_error,
        lm.final_error,
        1e-6,
        "MIT: damped from the start",
    );
}

#[test]
fn dogleg_reaches_the_minimum_from_a_poor_start() {
    // ring from its vertices (a dead-reckoned chain): the scaled region opened to the first
    // Gauss-Newton step reaches Levenberg-Marquardt's minimum; the plain unit region (GTSAM's)
    // creeps along its boundary and stops far above it
    let (_, problem, _, lm) = solve("ring.g2o", Method::LevenbergMarquardt);
    assert_eq!(problem.init, Init::Vertices);
    let run = |p: flatsam_solvers::DoglegParams| {
        let mut o =
            flatsam_solvers::Dogleg::new(&problem.graph, problem.values.clone(), p).unwrap();
        o.optimize().unwrap()
    };
    let mut p = flatsam_solvers::DoglegParams::default();
    p.common.fixed = problem.fixed.clone();
    let scaled = run(p.clone());
    assert!(scaled.stop_reason.converged(), "{}", scaled.stop_reason);
    assert_rel(scaled.final_error, lm.final_error, 1e-6, "ring dogleg");
    p.scaled = false;
    p.radius_initial = 1.0;
    let plain = run(p);
    assert!(
        plain.final_error > 2.0 * lm.final_error,
        "the plain region reached {} (lm {})",
        plain.final_error,
        lm.final_error
    );
}

#[test]
fn pose_landmark_graph() {
    let (doc, _, values, r) = solve("simulation-pose-landmark.g2o", Method::LevenbergMarquardt);
    assert!(doc.point_edge_count() > 0);
    assert!(r.stop_reason.converged());
    // GTSAM 4.3.0's result on this graph (benches/gtsam/compare.py; tests/data/README.md)
    let text = std::fs::read_to_string(data("gtsam-4.3.0-landmarks.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let gtsam = v["datasets"]["simulation-pose-landmark"]["lm"]["final_error"]
        .as_f64()
        .unwrap();
    assert_rel(r.final_error, gtsam, 1e-6, "pose-landmark lm");
    // Gauss-Newton and dogleg reach the same minimum
    for m in [Method::GaussNewton, Method::Dogleg, Method::Auto] {
        let (_, _, _, other) = solve("simulation-pose-landmark.g2o", m);
        assert_rel(other.final_error, r.final_error, 1e-6, m.as_str());
    }
    // the optimum's gradient vanishes: no single landmark can be moved to lower the error
    let problem = build_problem(&doc, &ProblemOptions::default()).unwrap();
    let base = problem.graph.error(&values).unwrap();
    for (k, _) in values.iter_typed::<Point2>().take(5) {
        for d in [[1e-4, 0.0], [0.0, -1e-4]] {
            let mut v = values.clone();
            v.retract_key(k, &d).unwrap();
            assert!(problem.graph.error(&v).unwrap() >= base - 1e-9);
        }
    }
}

#[test]
fn g2o_write_then_read_round_trip() {
    let (doc, problem, values, _) = solve("intel.g2o", Method::LevenbergMarquardt);
    let dir = temp_dir("roundtrip");
    let out = dir.join("intel-solved.g2o");
    write_atomically(&out, |w| write_g2o(w, &doc, &values)).unwrap();
    let back = read_graph(&out, &ReadOptions::default()).unwrap();
    assert_eq!(back.edges.len(), doc.edges.len());
    for (a, b) in back.edges.iter().zip(&doc.edges) {
        assert_eq!((a.from, a.to), (b.from, b.to));
    }
    let reread = build_problem(&back, &ProblemOptions::default()).unwrap();
    let e1 = problem.graph.error(&values).unwrap();
    let e2 = reread.graph.error(&reread.values).unwrap();
    assert!((e1 - e2).abs() <= 1e-9 * e1, "{e1} vs {e2}");
    // TORO round trip keeps the information order straight
    let toro = dir.join("intel.graph");
    write_atomically(&toro, |w| write_toro(w, &doc, &values)).unwrap();
    let t = read_graph(&toro, &ReadOptions::default()).unwrap();
    let tp = build_problem(&t, &ProblemOptions::default()).unwrap();
    let e3 = tp.graph.error(&tp.values).unwrap();
    assert!((e1 - e3).abs() <= 1e-9 * e1, "{e1} vs {e3}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn toro_file_converges() {
    let (doc, _, _, r) = solve("CSAIL_carlone.graph", Method::LevenbergMarquardt);
    assert_eq!(doc.poses.len(), 1045);
    assert!(r.stop_reason.converged(), "{}", r.stop_reason);
    assert!(r.final_error < r.initial_error);
}

#[test]
fn gauge_rule_anchors_each_component() {
    // two chains that share nothing, no FIX: each gets its first pose held
    let text = "EDGE_SE2 0 1 1 0 0.1 10 0 0 10 0 10\nEDGE_SE2 1 2 1 0 0.1 10 0 0 10 0 10\n\
                EDGE_SE2 0 2 2.1 0.2 0.2 10 0 0 10 0 10\n\
                EDGE_SE2 10 11 0 1 0 10 0 0 10 0 10\nEDGE_SE2 11 12 0 1 0 10 0 0 10 0 10\n\
                EDGE_SE2 10 12 0.1 2.1 0 10 0 0 10 0 10\n";
    let doc = parse_graph(text, "two.g2o", &ReadOptions::default()).unwrap();
    let problem = build_problem(&doc, &ProblemOptions::default()).unwrap();
    assert_eq!(problem.components.len(), 2);
    let fixed: Vec<Key> = problem.fixed.iter().copied().collect();
    assert_eq!(fixed, vec![Key::pose(0), Key::pose(10)]);
    assert!(problem
        .notes
        .iter()
        .any(|n| n.contains("2 disconnected components")));
    let (values, report) = optimize(
        &problem,
        Method::GaussNewton,
        NonlinearParams::default(),
        |_| {},
    )
    .unwrap();
    assert!(
        !report.rank_deficient,
        "the gauge rule leaves nothing singular"
    );
    assert_eq!(
        *values.get::<Pose2>(Key::pose(10)).unwrap(),
        *problem.values.get::<Pose2>(Key::pose(10)).unwrap()
    );
    // with FIX, that vertex anchors its component instead
    let doc = parse_graph(
        &format!("{text}FIX 2\n"),
        "fix.g2o",
        &ReadOptions::default(),
    )
    .unwrap();
    let problem = build_problem(&doc, &ProblemOptions::default()).unwrap();
    let fixed: Vec<Key> = problem.fixed.iter().copied().collect();
    assert_eq!(fixed, vec![Key::pose(2), Key::pose(10)]);
}

#[test]
fn unconstrained_landmark_is_reported() {
    // landmark 5 is declared but never observed
    let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_XY 4 2 1\nVERTEX_XY 5 3 3\n\
                EDGE_SE2 0 1 1 0 0 10 0 0 10 0 10\nEDGE_SE2_XY 0 4 2 1 10 0 10\nEDGE_SE2_XY 1 4 1 1 10 0 10\n";
    let doc = parse_graph(text, "lm.g2o", &ReadOptions::default()).unwrap();
    let problem = build_problem(&doc, &ProblemOptions::default()).unwrap();
    let (_, report) = optimize(
        &problem,
        Method::LevenbergMarquardt,
        NonlinearParams::default(),
        |_| {},
    )
    .unwrap();
    assert_eq!(report.unconstrained, vec![Key::landmark(5)]);
    assert!(report.final_error < 1e-12);
}

#[test]
fn backward_and_duplicate_edges_are_kept() {
    let text = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 1 0 -1 0 0 10 0 0 10 0 10\n\
                EDGE_SE2 0 1 1.1 0 0 10 0 0 10 0 10\nEDGE_SE2 0 1 1.1 0 0 10 0 0 10 0 10\n";
    let doc = parse_graph(text, "b.g2o", &ReadOptions::default()).unwrap();
    let problem = build_problem(&doc, &ProblemOptions::default()).unwrap();
    assert_eq!(problem.graph.len(), 3);
    let (values, _) = optimize(
        &problem,
        Method::GaussNewton,
        NonlinearParams::default(),
        |_| {},
    )
    .unwrap();
    // weighted mean of 1.0 (once) and 1.1 (twice)
    let x1 = values.get::<Pose2>(Key::pose(1)).unwrap().x();
    assert!((x1 - 3.2 / 3.0).abs() < 1e-9, "{x1}");
}

/// `Init::Best`: on MIT (dead-reckoned vertices, far from consistent) it starts from the chordal
/// estimate and reaches the global optimum's neighbourhood where the vertices lead LM to a worse
/// minimum; on MIT's own solution written out as vertices, it keeps them.
#[test]
fn the_best_start_is_chordal_for_a_chain_and_the_vertices_for_a_solution() {
    let doc = read_graph(&data("MIT.g2o"), &ReadOptions::default()).unwrap();
    let opts = |init| {
        let mut o = ProblemOptions::default();
        o.init = init;
        o
    };
    let best = build_problem(&doc, &opts(Init::Best)).unwrap();
    assert_eq!(best.init, Init::Chordal);
    assert!(best.notes.iter().any(|n| n.contains("init best: chordal")));
    let run = |p: &Problem| {
        optimize(
            p,
            Method::LevenbergMarquardt,
            NonlinearParams::default(),
            |_| {},
        )
        .unwrap()
    };
    let (solution, from_best) = run(&best);
    // the start's elimination order is kept for the solve, and changes nothing: it is the order
    // AMD gives the pose graph (MIT is too small for nested dissection)
    let order = best.ordering.as_ref().expect("the chordal start's order");
    assert_eq!(order.len(), best.values.len() - best.fixed.len());
    let mut amd = NonlinearParams::default();
    amd.ordering = flatsam_solvers::Ordering::Amd;
    let amd = optimize(&best, Method::LevenbergMarquardt, amd, |_| {})
        .unwrap()
        .1;
    assert_eq!(amd.final_error, from_best.final_error);
    let (_, from_vertices) = run(&build_problem(&doc, &opts(Init::Vertices)).unwrap());
    // the global optimum is 20.60 (the certified solve); LM from the vertices stops at 385.1
    assert!(from_best.final_error < 21.0, "{}", from_best.final_error);
    assert!(
        from_vertices.final_error > 300.0,
        "{}",
        from_vertices.final_error
    );

    // the solution as the file's vertices: consistent, lower than chordal's error, kept
    let mut solved = doc.clone();
    for (id, p) in solved.poses.iter_mut() {
        *p = *solution.get::<Pose2>(flatsam::keys::pose_key(*id)).unwrap();
    }
    let again = build_problem(&solved, &opts(Init::Best)).unwrap();
    assert_eq!(again.init, Init::Vertices, "{:?}", again.notes);
    // a robust solve never starts from the chordal estimate, which trusts every closure
    let mut robust = opts(Init::Best);
    robust.robust = flatsam::robust::Robustness::new(
        flatsam::robust::RobustMethod::Dcs,
        flatsam::robust::RobustOn::Loops,
        None,
    );
    assert_ne!(build_problem(&doc, &robust).unwrap().init, Init::Chordal);
}

/// Intel with every edge twice (5,024 edges) takes the chordal start that `Init::Best`
/// computes on a second thread while the factors are built: the same values, bit for bit, and
/// the same elimination order as `Init::Chordal` computing it alone.
#[test]
fn the_best_start_computed_alongside_the_factors_is_the_chordal_start() {
    let mut doc = read_graph(&data("intel.g2o"), &ReadOptions::default()).unwrap();
    let again = doc.edges.clone();
    doc.edges.extend(again);
    assert!(doc.edges.len() >= flatsam::problem::PARALLEL_START_MIN_EDGES);
    let opts = |init| {
        let mut o = ProblemOptions::default();
        o.init = init;
        o
    };
    let best = build_problem(&doc, &opts(Init::Best)).unwrap();
    let chordal = build_problem(&doc, &opts(Init::Chordal)).unwrap();
    assert_eq!(best.init, Init::Chordal);
    assert_eq!(best.ordering, chordal.ordering);
    assert_eq!(best.values.len(), chordal.values.len());
    for (k, p) in chordal.values.iter_typed::<Pose2>() {
        let q = best.values.get::<Pose2>(k).unwrap();
        assert_eq!(
            (q.x().to_bits(), q.y().to_bits(), q.theta().to_bits()),
            (p.x().to_bits(), p.y().to_bits(), p.theta().to_bits()),
            "{k}"
        );
    }
}
