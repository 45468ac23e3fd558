//! From a raw laser log to an optimised keyframe trajectory, through the library: read the log,
//! pick keyframes, match their scans (with covariances), build the pose graph and solve it.
//!
//! `cargo run --release --example scan_odometry -- ../shared/data/laser/aces.clf icp`
//! (default: the bundled ACES excerpt and WLSM)

use flatsam::io::{read_laser_log, LogOptions};
use flatsam::prelude::*;
use flatsam::scan_odometry::{scan_odometry, MatcherKind, ScanOdometryParams};
use flatsam::solve::optimize_graph;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .unwrap_or_else(|| "tests/data/laser/aces-head.clf".into());
    let matcher = match args.next().as_deref() {
        Some("icp") => MatcherKind::Icp,
        _ => MatcherKind::Wlsm,
    };
    let log = read_laser_log(path.as_ref(), &LogOptions::default())?;
    println!(
        "{path}: {} scans over {:.1} s, odometry {}",
        log.scans.len(),
        log.duration(),
        if log.has_odometry() { "yes" } else { "no" }
    );
    let params = ScanOdometryParams {
        matcher,
        ..ScanOdometryParams::default()
    };
    let so = scan_odometry(&log, &params)?;
    println!(
        "{} keyframes; {} consecutive matches used ({} failed, {} contradicted the odometry), {} to earlier keyframes",
        so.keyframes.len(),
        so.used_matches(),
        so.failed_matches(),
        so.rejected_matches(),
        so.extra.len()
    );
    // One consecutive match, as a factor would see it.
    if let Some((k, link)) = so
        .links
        .iter()
        .enumerate()
        .find(|(_, l)| l.scan_match.is_ok())
    {
        if let Ok((z, cov, r)) = &link.scan_match {
            println!(
                "match {k}->{}: ({:.3} m, {:.3} m, {:.2}°), σ = ({:.1} mm, {:.1} mm, {:.2}°), {} pairs, {} iterations",
                k + 1,
                z.x(),
                z.y(),
                z.theta().to_degrees(),
                1e3 * cov[(0, 0)].sqrt(),
                1e3 * cov[(1, 1)].sqrt(),
                cov[(2, 2)].sqrt().to_degrees(),
                r.correspondences,
                r.iterations
            );
        }
    }
    // The keyframe graph (odometry and scan-match factors), built and solved directly, the
    // first keyframe held fixed.
    let kg = so.pose_graph();
    let graph = kg.factor_graph(|_| None, None)?;
    let fixed = [Key::pose(0)].into_iter().collect();
    let (values, report) = optimize_graph(
        &graph,
        kg.values(),
        &fixed,
        Method::LevenbergMarquardt,
        NonlinearParams::default(),
        |_| {},
    )?;
    let last = Key::pose((so.keyframes.len() - 1) as u64);
    let end: &Pose2 = values.get(last)?;
    println!(
        "graph: {} edges, error {:.3} -> {:.3}; last keyframe at ({:.3}, {:.3}, {:.1}°), odometry said ({:.3}, {:.3}, {:.1}°)",
        kg.edges.len(),
        report.initial_error,
        report.final_error,
        end.x(),
        end.y(),
        end.theta().to_degrees(),
        so.keyframes.last().map_or(0.0, |k| k.odometry.x()),
        so.keyframes.last().map_or(0.0, |k| k.odometry.y()),
        so.keyframes
            .last()
            .map_or(0.0, |k| k.odometry.theta().to_degrees())
    );
    Ok(())
}
