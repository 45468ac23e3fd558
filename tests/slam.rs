//! `slam` end to end: simulated logs with known truth (a loop around a block of offices that must
//! close, two identical rooms that must not be taken for one another), determinism, robust
//! methods over every edge, and the revisit matches (the command line: `slam_cli.rs`).

mod common;
use common::laser::{block, drive, polygon, unread_turn_log};
use flatsam::io::LaserLog;
use flatsam::keyframes::EdgeSource;
use flatsam::keys::pose_key;
use flatsam::slam::{builtin_vocabulary, run, Slam, SlamParams};
use flatsam_factors::testing::scan::Room;
use flatsam_factors::Pose2;

fn slam(log: &LaserLog) -> Slam {
    run(
        log,
        &SlamParams::default(),
        Some(builtin_vocabulary()),
        &|_| {},
    )
    .unwrap()
}

/// The final pose of keyframe `k`.
fn pose(s: &Slam, k: usize) -> Pose2 {
    *s.graph.values.get::<Pose2>(pose_key(k as u64)).unwrap()
}

/// Translation (m) and rotation (degrees) of `Log(a⁻¹ b)`.
fn error(a: &Pose2, b: &Pose2) -> (f64, f64) {
    let d = a.between(b);
    (d.x().hypot(d.y()), d.theta().abs().to_degrees())
}

/// Every closure in the final graph (accepted, not dropped by the final solve) against the
/// truth: the largest translation and rotation errors.
fn closure_errors(s: &Slam, truth: &[Pose2]) -> (f64, f64) {
    let kf = |k: usize| truth[s.front.keyframes[k].scan];
    s.closures
        .iter()
        .filter(|c| c.added && !c.pruned)
        .map(|c| {
            let t = kf(c.closure.reference).between(&kf(c.closure.current));
            error(&t, &c.closure.measured)
        })
        .fold((0.0, 0.0), |a, e| (a.0.max(e.0), a.1.max(e.1)))
}

/// Keyframe pairs at the same true place (within 0.5 m and 20°) more than 60 s apart: the error
/// of the relative pose the final estimate gives them (mean translation, mean rotation) and of
/// the one the front end's chain of sequential matches gives them.
fn revisit_errors(s: &Slam, truth: &[Pose2], stamps: &[f64]) -> ((f64, f64), (f64, f64), usize) {
    let kf = &s.front.keyframes;
    let (mut slam_sum, mut chain_sum, mut n) = ((0.0, 0.0), (0.0, 0.0), 0);
    for j in 0..kf.len() {
        for i in 0..j {
            let (ti, tj) = (truth[kf[i].scan], truth[kf[j].scan]);
            let (d, a) = error(&ti, &tj);
            if d > 0.5 || a > 20.0 || stamps[kf[j].scan] - stamps[kf[i].scan] < 60.0 {
                continue;
            }
            let t = ti.between(&tj);
            let e = error(&t, &pose(s, i).between(&pose(s, j)));
            let c = error(&t, &kf[i].pose.between(&kf[j].pose));
            slam_sum = (slam_sum.0 + e.0, slam_sum.1 + e.1);
            chain_sum = (chain_sum.0 + c.0, chain_sum.1 + c.1);
            n += 1;
        }
    }
    let m = n.max(1) as f64;
    (
        (slam_sum.0 / m, slam_sum.1 / m),
        (chain_sum.0 / m, chain_sum.1 / m),
        n,
    )
}

#[test]
fn a_loop_around_the_block_closes_and_runs_bit_for_bit() {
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
            (9.0, 0.0),
        ],
        7,
    );
    let stamps: Vec<f64> = log.scans.iter().map(|s| s.stamp).collect();
    let s = slam(&log);
    let added = s.closures.iter().filter(|c| c.added && !c.pruned).count();
    assert!(added >= 3, "{added} closures in the final graph");
    let (dt, dr) = closure_errors(&s, &truth);
    assert!(
        dt < 0.1 && dr < 1.0,
        "a closure is off by {dt:.3} m, {dr:.2}°"
    );
    let (after, chain, pairs) = revisit_errors(&s, &truth, &stamps);
    assert!(pairs > 20, "{pairs} revisits");
    assert!(
        after.0 < 0.05 && after.1 < 0.5,
        "revisits off by {:.3} m, {:.2}° after slam (chain {:.3} m, {:.2}°)",
        after.0,
        after.1,
        chain.0,
        chain.1
    );
    assert!(
        after.0 <= chain.0,
        "revisits: slam {:.3} m, the sequential chain {:.3} m",
        after.0,
        chain.0
    );
    // the same log, the same result bit for bit (the front end and the verifications run in
    // parallel, the global solves on a thread of their own)
    let again = slam(&log);
    assert_eq!(s.graph.keyframes, again.graph.keyframes);
    for k in 0..s.graph.keyframes.len() {
        let (a, b) = (pose(&s, k), pose(&again, k));
        assert_eq!(
            (a.x().to_bits(), a.y().to_bits(), a.theta().to_bits()),
            (b.x().to_bits(), b.y().to_bits(), b.theta().to_bits()),
            "keyframe {k}"
        );
    }
    assert_eq!(s.closures.len(), again.closures.len());
    assert_eq!(s.rejections, again.rejections);
    assert_eq!(s.map.to_pgm(), again.map.to_pgm());
}

/// A robust method over every edge before the final solve (`slam --robust gnc --robust-on all`)
/// judges the line observations too, which follow the pose edges in the graph's document: their
/// verdicts map back to them (this once indexed the pose edges past their end), and the map
/// stays as good.
#[test]
fn a_robust_method_over_every_edge_judges_the_line_observations_too() {
    use flatsam::robust::{RobustMethod, RobustOn, Robustness};
    let room = block();
    let (log, truth) = drive(
        &room,
        Pose2::new(-6.0, -5.0, 0.0),
        &[(9.0, -5.0), (9.0, 5.0), (-9.0, 5.0)],
        7,
    );
    let params = SlamParams {
        robust: Robustness::new(RobustMethod::Gnc, RobustOn::All, None),
        ..SlamParams::default()
    };
    let end_error = |s: &Slam| {
        let last = s.front.keyframes.len() - 1;
        let kf = |k: usize| truth[s.front.keyframes[k].scan];
        error(
            &kf(0).between(&kf(last)),
            &pose(s, 0).between(&pose(s, last)),
        )
    };
    let judged = run(&log, &params, None, &|_| {}).expect("slam with GNC over every edge");
    assert!(
        !judged.graph.line_edges.is_empty(),
        "line observations in the graph"
    );
    let plain = run(&log, &SlamParams::default(), None, &|_| {}).unwrap();
    let ((dt, dr), (pt, pr)) = (end_error(&judged), end_error(&plain));
    assert!(
        dt < pt + 0.05 && dr < pr + 0.5,
        "end off by {dt:.3} m, {dr:.2}° (without the method: {pt:.3} m, {pr:.2}°)"
    );
}

/// Two identical rooms (10 m × 8 m, a pillar, a slanted cabinet, a box on a wall), their doors
/// on a corridor.
fn twin_rooms() -> Room {
    let mut walls = Vec::new();
    for dx in [0.0, 20.0] {
        let p = |x: f64, y: f64| (x + dx, y);
        walls.extend(polygon(&[
            p(6.0, 8.0),
            p(10.0, 8.0),
            p(10.0, 0.0),
            p(0.0, 0.0),
            p(0.0, 8.0),
            p(4.0, 8.0),
        ]));
        walls.pop(); // the door
        walls.extend(polygon(&[
            p(2.0, 2.0),
            p(2.6, 2.0),
            p(2.6, 2.6),
            p(2.0, 2.6),
        ]));
        walls.extend(polygon(&[
            p(7.0, 5.0),
            p(8.0, 4.5),
            p(8.3, 5.1),
            p(7.3, 5.6),
        ]));
        walls.extend(polygon(&[
            p(9.6, 1.0),
            p(10.0, 1.0),
            p(10.0, 2.0),
            p(9.6, 2.0),
        ]));
    }
    walls.extend(polygon(&[(10.0, 8.0), (20.0, 8.0)]).into_iter().take(1));
    walls.extend(
        polygon(&[(4.0, 8.0), (4.0, 10.0), (26.0, 10.0), (26.0, 8.0)])
            .into_iter()
            .take(3),
    );
    Room { walls }
}

#[test]
fn identical_rooms_are_not_taken_for_one_another() {
    twins_kept_apart(&SlamParams::default(), "inconsistent_with_graph");
}

#[test]
fn the_joint_marginal_alone_keeps_identical_rooms_apart() {
    // the verification's prediction test off for appearance closures: the look-alikes pass
    // it, and the joint marginal of the whole graph must refuse them
    let mut params = SlamParams::default();
    params.loops.verify.max_appearance_prediction_chi2 = f64::INFINITY;
    twins_kept_apart(&params, "inconsistent_with_marginal");
}

/// Round one room, along the corridor, round its twin: the look-alike candidates are proposed
/// and refused (some for `reason`), and no closure joins the two rooms.
fn twins_kept_apart(params: &SlamParams, reason: &str) {
    let room = twin_rooms();
    // round the first room, along the corridor, round the second the same way
    let lap = [
        (1.3, 6.8),
        (1.3, 1.2),
        (8.7, 1.2),
        (8.7, 3.5),
        (5.0, 3.5),
        (5.0, 6.8),
    ];
    let mut waypoints: Vec<(f64, f64)> = lap.to_vec();
    waypoints.extend([(5.0, 9.0), (25.0, 9.0), (25.0, 6.8)]);
    waypoints.extend(lap.iter().map(|&(x, y)| (x + 20.0, y)));
    let (log, truth) = drive(
        &room,
        Pose2::new(5.0, 6.8, std::f64::consts::PI),
        &waypoints,
        11,
    );
    let s = run(&log, params, Some(builtin_vocabulary()), &|_| {}).unwrap();
    let kf = &s.front.keyframes;
    let in_second = |k: usize| truth[kf[k].scan].x() > 20.0;
    let in_first = |k: usize| truth[kf[k].scan].x() < 10.0 && truth[kf[k].scan].y() < 8.0;
    // the look-alikes were proposed (the shipped vocabulary finds them) and refused
    let look_alikes: Vec<&str> = s
        .rejections
        .iter()
        .filter(|r| in_first(r.reference) && in_second(r.current))
        .map(|r| r.reason)
        .collect();
    assert!(!look_alikes.is_empty(), "no look-alike place was proposed");
    assert!(
        look_alikes.contains(&reason),
        "none refused as {reason}: {look_alikes:?}"
    );
    let wrong: Vec<_> = s
        .closures
        .iter()
        .filter(|c| c.added && in_first(c.closure.reference) && in_second(c.closure.current))
        .map(|c| (c.closure.reference, c.closure.current))
        .collect();
    assert!(
        wrong.is_empty(),
        "closures between the twin rooms: {wrong:?}"
    );
    let (dt, dr) = closure_errors(&s, &truth);
    assert!(
        dt < 0.1 && dr < 1.0,
        "a closure is off by {dt:.3} m, {dr:.2}°"
    );
}

#[test]
fn revisit_matches_join_the_passes_the_closures_missed() {
    // the loop around the block with no loop closure at all: only the revisit matches after the
    // final solve can join the passes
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
        11,
    );
    let stamps: Vec<f64> = log.scans.iter().map(|s| s.stamp).collect();
    let mut params = SlamParams::default();
    params.loops.geometric = false;
    let with = run(&log, &params, None, &|_| {}).unwrap();
    params.revisit_matches = None;
    let without = run(&log, &params, None, &|_| {}).unwrap();
    assert!(with.closures.is_empty() && without.closures.is_empty());
    let counts = with.report.revisit_matches;
    assert!(counts.kept > 0 && counts.kept <= counts.pairs, "{counts:?}");
    assert_eq!(without.report.revisit_matches.kept, 0);
    let (a, _, pairs) = revisit_errors(&with, &truth, &stamps);
    let (b, _, _) = revisit_errors(&without, &truth, &stamps);
    eprintln!(
        "{counts:?}; {pairs} revisits off by {:.4} m, {:.3}° with the matches, {:.4} m, {:.3}° without",
        a.0, a.1, b.0, b.1
    );
    assert!(pairs > 20);
    assert!(a.0 < 0.5 * b.0, "with {:.4} m, without {:.4} m", a.0, b.0);
}

/// The odometry misses an 80° turn in place (its readings stand still through it), and the robot
/// drives on: nothing in the odometry is due, so the next keyframe would fall after the turn and
/// the travel that follows it, and that step is lost (its match dropped, the heading 78° off).
/// The scans say otherwise: where the odometry puts the scan just after the turn, the last
/// keyframe's scan explains almost none of it (3%), so it becomes a keyframe of its own; the
/// window's best match there turns 10° and explains only 36% of it, the wide search's turns 80°
/// and explains 52%, so the wide search overrules it; and the odometry's edge, which says the
/// robot stood still, is left out of that step.
#[test]
fn a_turn_the_odometry_missed_is_a_step_of_its_own() {
    let (log, truth) = unread_turn_log(80.0);
    let run_with = |params: &SlamParams| {
        let s = run(&log, params, None, &|_| {}).unwrap();
        let last = s.front.keyframes.len() - 1;
        let (first_scan, last_scan) = (s.front.keyframes[0].scan, s.front.keyframes[last].scan);
        let t = truth[first_scan].between(&truth[last_scan]);
        let (dt, dr) = error(&t, &pose(&s, 0).between(&pose(&s, last)));
        let odometry = s
            .graph
            .edges
            .iter()
            .filter(|e| e.source == EdgeSource::Odometry);
        assert_eq!(
            odometry.count() + s.front.recoveries(),
            last,
            "odometry edges"
        );
        (s.front.keyframes.len(), s.front.recoveries(), dt, dr)
    };
    let params = SlamParams::default();
    let (keyframes, recovered, dt, dr) = run_with(&params);
    assert_eq!(recovered, 1, "steps recovered");
    assert!(dt < 0.1 && dr < 1.0, "end pose off by {dt:.3} m, {dr:.2}°");
    // a score of 0 turns off both the trigger and the overrule
    let mut off = params.clone();
    if let Some(r) = off.front.search.as_mut().and_then(|s| s.recovery.as_mut()) {
        r.lost_guess_score = 0.0;
    }
    let (fewer, _, dt_off, dr_off) = run_with(&off);
    assert_eq!(
        fewer + 1,
        keyframes,
        "keyframes without the trigger, and with it"
    );
    assert!(
        dr_off > 20.0,
        "without the trigger: end pose off by {dt_off:.3} m, {dr_off:.2}°"
    );
}
