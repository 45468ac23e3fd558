//! The global solve and certificate on MIT, the dataset where local solvers stop in a local
//! minimum (GTSAM LM 385.12 from the odometry initialisation; best known 20.60).

mod common;
use common::{data, gtsam_error};
use flatsam::io::{read_graph, ReadOptions};
use flatsam::prelude::*;
use flatsam::problem::planar_pose_graph;
use flatsam::solve::optimize;
use flatsam_solvers::certify::{solve_global, verify, CertifyParams, GlobalParams};
use std::process::Command;

#[test]
fn mit_reaches_the_certified_global_optimum() {
    let doc = read_graph(&data("MIT.g2o"), &ReadOptions::default()).unwrap();
    let mut problem = build_problem(&doc, &ProblemOptions::default()).unwrap();
    let g = planar_pose_graph(&doc).unwrap();
    let sol = solve_global(&g, &problem.values, &GlobalParams::default()).unwrap();
    assert!(
        sol.certificate.certified,
        "gap {}",
        sol.certificate.duality_gap
    );
    assert!(
        sol.rank > 1,
        "from the odometry the rank-1 problem has a local minimum to escape"
    );
    for (k, p) in sol.poses.iter_typed::<Pose2>() {
        problem.values.set(k, *p);
    }
    let (values, report) = optimize(
        &problem,
        Method::LevenbergMarquardt,
        NonlinearParams::default(),
        |_| {},
    )
    .unwrap();
    assert!(
        report.final_error < 20.6035 * (1.0 + 1e-6),
        "MIT after global + LM: {}",
        report.final_error
    );
    assert!(report.final_error < 0.1 * gtsam_error("MIT", "lm"));
    // a local solve from the odometry stays in the local minimum, and its rotations fail the certificate
    let plain = build_problem(&doc, &ProblemOptions::default()).unwrap();
    let (local, r) = optimize(
        &plain,
        Method::LevenbergMarquardt,
        NonlinearParams::default(),
        |_| {},
    )
    .unwrap();
    assert!(r.final_error > 300.0);
    let c = verify(&g, &local, &CertifyParams::default()).unwrap();
    assert!(!c.certified);
    let c = verify(&g, &values, &CertifyParams::default()).unwrap();
    assert!(c.lower_bound <= c.relaxed_cost);
}

#[test]
fn certify_command() {
    let exe = env!("CARGO_BIN_EXE_flatsam");
    let input = data("intel.g2o");
    let o = Command::new(exe)
        .args(["solve", input.to_str().unwrap(), "--global", "--json", "-q"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["global"]["certificate"]["certified"], true);
    let e = v["final_error"].as_f64().unwrap();
    assert!((e - gtsam_error("intel", "lm")).abs() < 1e-6 * e);
    let o = Command::new(exe)
        .args(["certify", input.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // intel's vertices are a good but not optimal start: not certified as they stand
    assert_eq!(v["certified"], false);
    assert!(v["lower_bound"].as_f64().unwrap() < v["relaxed_cost"].as_f64().unwrap());
}
