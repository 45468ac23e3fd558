//! `flatsam slam`'s report as text, a line per subject.

use super::Paths;
use flatsam::slam::SlamReport;

/// The report as text on stdout.
pub(super) fn print_text(r: &SlamReport, paths: &Paths) {
    print_front(r);
    print_loops(r);
    print_graph(r);
    print_extras(r);
    print_time(r, paths);
}

/// The log and the sequential matching.
fn print_front(r: &SlamReport) {
    println!(
        "log         {} scans over {:.1} s; {} keyframes",
        r.scans, r.duration_seconds, r.keyframes
    );
    println!(
        "matching    {} sequential matches used, {} dropped, {} kept against a slipping odometry, {} found where it lost the step; odometry covariance scaled by {:.2} (translation), {:.2} (rotation), plus {:.3} m and {:.2}° per radian turned; odometry read {:+.3} s from the scans' stamps",
        r.matches_used, r.matches_dropped, r.odometry_slips, r.lost_steps_recovered, r.odometry_calibration.translation, r.odometry_calibration.rotation, r.odometry_calibration.translation_per_turn, r.odometry_calibration.rotation_per_turn.to_degrees(), r.odometry_time_offset
    );
}

/// The loop closures and the revisit matches.
fn print_loops(r: &SlamReport) {
    let l = &r.loops;
    for (name, s) in [
        ("geometric", &l.geometric),
        ("appearance", &l.appearance),
        ("both", &l.both),
    ] {
        println!(
            "closures    {name:<10} {} candidates, {} verified, {} closures, {} accepted",
            s.candidates, s.verified, s.closures, s.accepted
        );
    }
    let rejected: Vec<String> = l.rejected.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!("rejected    {}", rejected.join(", "));
    println!(
        "loop time   candidates {:.2} s, fields {:.2} s, verification {:.2} s, consistency {:.2} s",
        l.candidate_seconds, l.grid_seconds, l.verify_seconds, l.consistency_seconds
    );
    println!(
        "revisits    {} overlapping pairs without an edge after the final solve, {} matched and solved again",
        r.revisit_matches.pairs, r.revisit_matches.kept
    );
}

/// The final graph and its χ² per edge class.
fn print_graph(r: &SlamReport) {
    println!(
        "graph       {} closures; final error {:.4e} after {} iterations; {} global solves; \
         dropped by the final solve: {} scan-match and {} closure edges",
        r.closures,
        r.final_error,
        r.final_iterations,
        r.global_solves,
        r.pruned.scan_match,
        r.pruned.loop_closure
    );
    for (name, c) in [
        ("odometry", &r.chi2_odometry),
        ("scan match", &r.chi2_scan_match),
        ("closure", &r.chi2_loop_closure),
    ] {
        println!(
            "chi2        {name:<11} {} edges: mean {:.2}, median {:.2}, {} above 16.27",
            c.edges, c.mean, c.median, c.above_999
        );
    }
}

/// Lines, the multi-scan window and the refinement, when on.
fn print_extras(r: &SlamReport) {
    if let Some(l) = &r.lines {
        let c = &l.counts;
        println!(
            "lines       {} landmarks, {} observations of {} segments ({}); {} merged, {} tentative forgotten, refused {} by overlap and {} by confidence, {} dropped by the final solve; chi2 mean {:.2}, median {:.2}",
            l.landmarks, l.observations, l.segments, l.extractor, c.merged, c.expired,
            c.refused_overlap, c.refused_confidence, r.pruned.lines, l.chi2_mean, l.chi2_median
        );
    }
    if let Some(m) = &r.multi_scan {
        println!(
            "multi-scan  {}-keyframe window: {} readings, {} surface factors; {} pairwise matches to the map alone, {} pairs overlapping too little",
            m.keyframes, m.readings, m.surface_factors, m.global_only_matches, m.weak_pairs
        );
    }
    if let Some(f) = &r.refine {
        let g = &f.refine;
        println!(
            "refine      {} readings of {}-scan windows and {} revisit pairs in {} rounds ({} iterations, {:.2} s): {} surface factors replace {} matches and {} closures beside {} pose edges; ranges moved {:.4} m rms (max {:.3}); {} surface biases; chi2 mean: surface {:.2}, range prior {:.2}, bias {:.2}, pose edge {:.2}",
            g.readings, g.multi_scan, g.revisit_pairs, g.rounds, g.iterations, g.seconds,
            g.surface_factors, g.replaced_matches, g.replaced_closures, g.pose_edges, g.rms_range_change, g.max_range_change, g.biases,
            g.chi2_surface, g.chi2_prior, g.chi2_bias, g.chi2_pose_edge
        );
        println!(
            "crispness   wall thickness {:.4} m -> {:.4} m rms, median {:.4} m -> {:.4} m ({} -> {} wall points); grid entropy {:.0} -> {:.0} bits over {} -> {} cells",
            f.before.walls.rms, f.after.walls.rms, f.before.walls.median, f.after.walls.median,
            f.before.walls.on_walls, f.after.walls.on_walls,
            f.before.entropy_bits, f.after.entropy_bits, f.before.observed_cells, f.after.observed_cells
        );
    }
}

/// The time per stage and what was written.
fn print_time(r: &SlamReport, paths: &Paths) {
    let s = &r.seconds;
    let speed = r
        .real_time_factor
        .map_or("the log has no timestamps".to_string(), |f| {
            format!("{f:.0}x real time")
        });
    println!(
        "time        front end {:.2} s, describe {:.2} s, window {:.2} s, lines {:.2} s, loops {:.2} s, global wait {:.2} s, final {:.2} s, map {:.2} s; total {:.2} s ({speed})",
        s.front_end, s.describe, s.window, s.lines, s.loop_closure, s.global_wait, s.final_solve, s.map, s.total
    );
    println!(
        "wrote       {} and beside it .stamps .traj .online.traj .closures .pgm .yaml .png .view.png{}",
        paths.graph.display(),
        if paths.refined.is_some() {
            " .refined.clf"
        } else {
            ""
        }
    );
}
