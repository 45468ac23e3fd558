//! `flatsam slam` on the raw logs of `../shared/data/laser` that a corrected log goes with (ACES,
//! Intel, MIT-CSAIL), scored against the corrected poses (spans, revisits, loop-closure precision
//! and recall) and, for ACES, the Kümmerle relations; with the χ² of each edge class after the
//! final solve and the speed.
//!
//! `cargo bench --bench slam [-- [aces|intel|mit|derived|NAME* ...] [key=value ...]]`: the logs
//! to run (default the three raw logs; `derived`: the eleven logs rebuilt from the corrected logs
//! by [`raw_from_corrected`] and read back through a CARMEN file, as the command line maps
//! them; `NAME*` one of them, e.g. `fhw*`; a log stamped by index then runs at one second a
//! scan, so its real-time factor means nothing) and parameter overrides for
//! studies (`score`, `ambiguity`, `overlap`, `prediction`, `appearance_prediction`, `appearance_marginal`, `candidates`, `extra`, `keyframe`, `lost_keyframe` (`RecoveryParams::lost_guess_score`; 0: off), `near=1` (`FrontSearchParams::near_refinement`), `doubt` (`LoopParams::doubt_chi2`), `bridge=0` (`ScanOdometryParams::bridge_stale_odometry`), `appearance=0`, `geometric=0`, `lines=0`: no line landmarks,
//! `refine=N`: refined readings over `N`-keyframe windows, with the walls' thickness and the grid's
//! entropy before and after); the defaults are what
//! `flatsam slam` runs. `SLAM_BENCH_COUNTS=1` also prints the loop counts as JSON;
//! `SLAM_BENCH_REJECTIONS=1` the verified candidates by outcome, with how far the online
//! estimate's prediction of each pair was from the reference;
//! `SLAM_BENCH_MAPS=DIR` writes each map to `DIR/<log>.png` (a rebuilt log's to
//! `DIR/<log>-rebuilt.png`).
//!
//! One run of a log is one draw: the closures found early decide the drift the later candidates'
//! windows must cover, so a small change anywhere can move a log across a cliff. With the
//! defaults, `surface=0.0147` (the surface error 2% below its default) leaves the rebuilt
//! Acapulco log with 7 closures instead of 19 (revisits 0.12 → 0.98 m: its first revisit
//! predicted 5–10° off, outside the verification's window) and the rebuilt Intel log at 0.25 m
//! instead of 0.05 m; with `near=1 doubt=11.34` the two hold at 0.10 and 0.04 m, and the rebuilt
//! Freiburg campus log moves instead (0.09, 0.42, 0.13 m at `surface=` 0.0147, 0.0150, 0.0153).
//! Judge a change to the front end or
//! the closures by runs under a few such perturbations, not by one.

use flatsam::corrected::raw_from_corrected;
use flatsam::eval::{evaluate, read_relations};
use flatsam::io::{read_laser_log, write_carmen, CarmenScan, LaserLog, LogOptions};
use flatsam::reference::{arbitrate, closure_scores, ClosureCheck, Reference};
use flatsam::slam::{run, Slam, SlamParams};
use flatsam::trajectory::Trajectory;
use flatsam_factors::odometry::KeyframeSelector;
use std::path::Path;

/// `log` written as a CARMEN log and read back, as `flatsam slam` reads the file the
/// `raw_from_corrected` example writes: the printed odometry differs from the rebuilt one in its
/// last digits, and on these sparse logs that can change the map, so the bench maps what a user
/// of the command line maps.
fn through_carmen(log: &LaserLog, opts: &LogOptions) -> LaserLog {
    let scans = log.scans.iter().map(CarmenScan::recorded);
    let file = tempfile::Builder::new()
        .suffix(".clf")
        .tempfile()
        .expect("a temporary file");
    let mut w = std::io::BufWriter::new(file.as_file());
    write_carmen(&mut w, "rebuilt", scans).expect("written");
    std::io::Write::flush(&mut w).expect("written");
    drop(w);
    read_laser_log(file.path(), opts).expect("read back")
}

const LOGS: [(&str, &str, &str); 3] = [
    ("aces", "aces.clf", "aces-corrected.log.gz"),
    ("intel", "intel.clf.gz", "intel-corrected.log.gz"),
    ("mit", "mit-csail.clf", "csail-corrected.log.gz"),
];

/// The corrected logs, mapped from the raw logs rebuilt from them ([`raw_from_corrected`]; their
/// scans are the corrected logs' subsets, about one per keyframe). Eight have no raw log here; ACES,
/// CSAIL and Intel are there to compare with their full raw logs. Örebro's is left out: it holds
/// no wheel odometry between its scans (219 of 236 increments missing).
const DERIVED: [&str; 11] = [
    "acapulco",
    "aces",
    "belgioioso",
    "csail",
    "edmonton",
    "fhw",
    "freiburg-101",
    "freiburg-campus",
    "infinite-corridor",
    "intel",
    "seattle",
];

fn overrides(params: &mut SlamParams, appearance: &mut bool, args: &[String]) {
    for a in args {
        let Some((k, v)) = a.split_once('=') else {
            continue;
        };
        let f: f64 = v.parse().expect("a number");
        let l = &mut params.loops;
        match k {
            "score" => l.verify.min_score = f,
            "ambiguity" => l.verify.ambiguity = f,
            "overlap" => l.verify.min_overlap = f,
            "prediction" => l.verify.max_prediction_chi2 = f,
            "appearance_prediction" => l.verify.max_appearance_prediction_chi2 = f,
            "appearance_marginal" => l.max_appearance_marginal_chi2 = f,
            "candidates" => l.max_candidates = f as usize,
            "min_angle" => l.verify.min_window.1 = f.to_radians(),
            "min_linear" => l.verify.min_window.0 = f,
            "max_linear" => l.verify.max_window.0 = f,
            "max_angle" => l.verify.max_window.1 = f.to_radians(),
            "max_distance" => l.gate.max_distance = f,
            "window_iterations" => params.window_iterations = f as usize,
            "window" => params.window = f as usize,
            "sigmas" => l.verify.window_sigmas = f,
            "gate" => l.gate.chi2 = f,
            "separation" => l.candidate_separation = f as usize,
            "min_window" => l.verify.min_window = (f, (10.0 * f).to_radians().min(0.35)),
            "extra" => params.front.extra_neighbors = f as usize,
            "prune" => params.prune_weight = f,
            "revisit_matches" => match &mut params.revisit_matches {
                Some(o) if f > 0.0 => o.per_keyframe = f as usize,
                _ => params.revisit_matches = None,
            },
            "local_map" => params.front.dense_local_map = f as usize,
            "refine_map" => params.loops.refine_local_map = f as usize,
            "disagreement" => params.front.max_disagreement = f,
            "extra_disagreement" => params.front.max_extra_disagreement = f,
            "doubt" => l.doubt_chi2 = f,
            "bridge" => params.front.bridge_stale_odometry = f != 0.0,
            "near" => {
                if let Some(s) = params.front.search.as_mut() {
                    s.near_refinement = f != 0.0
                }
            }
            "lost_keyframe" => {
                if let Some(r) = params
                    .front
                    .search
                    .as_mut()
                    .and_then(|s| s.recovery.as_mut())
                {
                    r.lost_guess_score = f
                }
            }
            "surface" => {
                params.front.sensor_noise = params
                    .front
                    .sensor_noise
                    .with_surface_error(f)
                    .expect("surface error")
            }
            "keyframe" => {
                params.front.keyframes = KeyframeSelector::new(f, f, None).expect("keyframe")
            }
            "search" => {
                if f == 0.0 {
                    params.front.search = None
                }
            }
            "search_min_angle" => {
                if let Some(s) = &mut params.front.search {
                    s.min_window.1 = f.to_radians()
                }
            }
            "search_max_angle" => {
                if let Some(s) = &mut params.front.search {
                    s.max_window.1 = f.to_radians()
                }
            }
            "appearance" => *appearance = f != 0.0,
            "geometric" => l.geometric = f != 0.0,
            "lines" => {
                params.lines = (f != 0.0).then(flatsam::slam::lines::LineParams::default);
            }
            "refine" => {
                params.refine = (f >= 2.0).then(|| flatsam::refine::RefineParams {
                    multi_scan: f as usize,
                    ..Default::default()
                });
            }
            other => panic!("unknown parameter {other}"),
        }
    }
}

fn closures(slam: &Slam) -> Vec<ClosureCheck> {
    let stamp = |k: usize| slam.front.keyframes[k].stamp;
    slam.closures
        .iter()
        .map(|c| ClosureCheck {
            reference_stamp: stamp(c.closure.reference),
            current_stamp: stamp(c.closure.current),
            measured: c.closure.measured,
            in_graph: c.added && !c.pruned,
            source: Some(c.closure.source),
        })
        .collect()
}

/// Hess et al.'s test after the optimisation: all closures in the graph, then per source.
fn against_map(s: &flatsam::reference::ClosureScores) -> String {
    let share = |right: usize, judged: usize| match judged {
        0 => "–".to_string(),
        _ => format!(
            "{:.1}% ({right} of {judged})",
            100.0 * right as f64 / judged as f64
        ),
    };
    let sources: Vec<String> = s
        .by_source
        .iter()
        .map(|t| share(t.map_correct, t.map_judged))
        .collect();
    format!(
        "{}; {}",
        share(s.map_correct, s.map_judged),
        sources.join(" / ")
    )
}

/// The verified candidates of `slam` by outcome (each rejection's reason, and the closures), and
/// of those whose keyframes the reference puts within 3 m of each other, how far the online
/// estimate's prediction of their relative pose (laser frames) was from the reference's: what
/// tells a closure missed for want of a window wide enough from one missed by the matcher.
fn print_rejections(
    name: &str,
    raw: &LaserLog,
    reference: &Reference,
    trajectory: &Trajectory,
    slam: &Slam,
) {
    use std::collections::BTreeMap;
    let kf = &slam.front.keyframes;
    // the reference's laser pose of keyframe k (the nearest sample within a second)
    let truth = |k: usize| reference.pose_at(trajectory, kf[k].stamp, 1.0);
    let laser = |k: usize| {
        slam.online[k]
            .1
            .compose(&raw.scans[kf[k].scan].laser_offset)
    };
    // per outcome: (true distance, prediction's translation error, its heading error in degrees)
    let mut rows: BTreeMap<&str, Vec<(f64, f64, f64)>> = BTreeMap::new();
    let pairs = slam
        .rejections
        .iter()
        .map(|r| (r.reason, r.reference, r.current));
    let closures = slam
        .closures
        .iter()
        .map(|c| ("closure", c.closure.reference, c.closure.current));
    for (outcome, r, c) in pairs.chain(closures) {
        let (Some(tr), Some(tc)) = (truth(r), truth(c)) else {
            continue;
        };
        let t = tr.between(&tc);
        let d = t.inverse().compose(&laser(r).between(&laser(c)));
        rows.entry(outcome).or_default().push((
            t.t.norm(),
            d.t.norm(),
            d.theta().abs().to_degrees(),
        ));
    }
    for (outcome, v) in &rows {
        let near: Vec<_> = v.iter().filter(|x| x.0 < 3.0).collect();
        let count = |f: &dyn Fn(&(f64, f64, f64)) -> bool| near.iter().filter(|x| f(x)).count();
        println!(
            "{name} {outcome}: {} ({} within 3 m by the reference; predicted off by > 5° {}, > 10° {}, > 20° {}; by > 0.5 m {}, > 1 m {}, > 2 m {})",
            v.len(),
            near.len(),
            count(&|x| x.2 > 5.0),
            count(&|x| x.2 > 10.0),
            count(&|x| x.2 > 20.0),
            count(&|x| x.1 > 0.5),
            count(&|x| x.1 > 1.0),
            count(&|x| x.1 > 2.0),
        );
    }
}

fn main() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/laser");
    if !data.exists() {
        eprintln!("{} is missing: nothing to measure", data.display());
        return;
    }
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let chosen: Vec<&str> = args
        .iter()
        .filter(|a| !a.contains('='))
        .map(String::as_str)
        .collect();
    let mut params = SlamParams::default();
    let mut appearance = true;
    overrides(&mut params, &mut appearance, &args);
    let voc = flatsam::slam::builtin_vocabulary();
    println!("| log | keyframes | closures geo / app / both | relations (m, deg) | span 1 s / 20 s / 300 s (m) | revisits (m, deg) | precision 0.2 m 1° | of those outside, the scans agree better at the estimate / at the reference: closures; consecutive keyframes | same test on the map: closures' pairs / consecutive keyframes | precision 0.5 m 5° | against the final map: all; geometric / appearance / both | recall | χ² scan match / closure (mean, median) | time (s) | × real time |");
    println!("|---|---:|---|---|---|---|---:|---|---|---:|---|---:|---|---:|---:|");
    let opts = LogOptions { lenient: true };
    let read_corrected = |file: &str| {
        read_laser_log(&data.join("corrected").join(file), &opts).expect("corrected log")
    };
    // the raw logs, then (with `derived`, or by name with a `*`) the logs rebuilt from the
    // corrected logs
    let mut logs: Vec<(String, LaserLog, LaserLog)> = Vec::new();
    let derived = chosen.contains(&"derived");
    for (name, raw_file, corrected_file) in LOGS {
        if (chosen.is_empty() && !derived) || chosen.contains(&name) {
            let raw = read_laser_log(&data.join(raw_file), &opts).expect("raw log");
            logs.push((name.into(), raw, read_corrected(corrected_file)));
        }
    }
    for name in DERIVED {
        let starred = format!("{name}*");
        if derived || chosen.contains(&starred.as_str()) {
            let corrected = read_corrected(&format!("{name}-corrected.log.gz"));
            let raw = through_carmen(&raw_from_corrected(&corrected).log, &opts);
            logs.push((starred, raw, corrected));
        }
    }
    for (name, raw, corrected) in &logs {
        let name = name.as_str();
        let slam = run(raw, &params, appearance.then(|| voc.clone()), &|_| {}).expect("slam runs");
        let trajectory = Trajectory::new(slam.trajectory.clone());
        let reference = Reference::link(raw, corrected);
        let relations = if name == "aces" {
            let rel = read_relations(&data.join("../relations/aces.relations")).expect("relations");
            let r = evaluate(&trajectory, &rel);
            format!("{:.4}, {:.3}", r.translation.mean, r.rotation_deg.mean)
        } else {
            "-".into()
        };
        let spans = reference.span_errors(&trajectory, &[1.0, 20.0, 300.0]);
        let revisits = reference.revisit_errors(&trajectory, 30.0, 1.0);
        let stamps: Vec<f64> = slam.front.keyframes.iter().map(|k| k.stamp).collect();
        let checks = closures(&slam);
        let strict = closure_scores(
            &reference,
            &trajectory,
            &stamps,
            &checks,
            (0.2, 1.0),
            30.0,
            1.0,
        );
        let loose = closure_scores(
            &reference,
            &trajectory,
            &stamps,
            &checks,
            (0.5, 5.0),
            30.0,
            1.0,
        );
        let arbitration = arbitrate(raw, &strict.wrong);
        let sequential = arbitrate(raw, &strict.sequential_wrong);
        let r = &slam.report;
        let l = &r.loops;
        println!(
            "| {name} | {} | {} / {} / {} | {relations} | {:.3} / {:.3} / {:.3} | {:.3}, {:.2} | {:.1}% ({} of {}) | {} / {}; {} / {} | {:.1}% / {:.1}% | {:.1}% | {} | {:.1}% ({} of {}) | {:.2}, {:.2} / {:.2}, {:.2} | {:.1} | {:.0} |",
            r.keyframes,
            l.geometric.accepted,
            l.appearance.accepted,
            l.both.accepted,
            spans[0].errors.translation.mean,
            spans[1].errors.translation.mean,
            spans[2].errors.translation.mean,
            revisits.translation.mean,
            revisits.rotation_deg.mean,
            100.0 * strict.precision,
            strict.correct,
            strict.judged,
            arbitration.measurement_favoured,
            arbitration.reference_favoured,
            sequential.measurement_favoured,
            sequential.reference_favoured,
            100.0 * strict.estimate_precision,
            100.0 * strict.sequential_precision,
            100.0 * loose.precision,
            against_map(&strict),
            100.0 * strict.recall,
            strict.revisits_closed,
            strict.revisits,
            r.chi2_scan_match.mean,
            r.chi2_scan_match.median,
            r.chi2_loop_closure.mean,
            r.chi2_loop_closure.median,
            r.seconds.total,
            r.real_time_factor.unwrap_or(0.0),
        );
        if let Some(f) = &r.refine {
            println!(
                "|   refined | {} readings, {} biases, {} surface factors, {:.1} s | wall thickness {:.4} → {:.4} m ({:+.1}%) | entropy {:.0} → {:.0} bits ({:+.1}%) | χ² surface {:.2}, prior {:.2}, bias {:.2}, pose edge {:.2} |",
                f.refine.readings,
                f.refine.biases,
                f.refine.surface_factors,
                f.refine.seconds,
                f.before.walls.rms,
                f.after.walls.rms,
                100.0 * (f.after.walls.rms / f.before.walls.rms - 1.0),
                f.before.entropy_bits,
                f.after.entropy_bits,
                100.0 * (f.after.entropy_bits / f.before.entropy_bits - 1.0),
                f.refine.chi2_surface,
                f.refine.chi2_prior,
                f.refine.chi2_bias,
                f.refine.chi2_pose_edge,
            );
        }
        if std::env::var_os("SLAM_BENCH_REJECTIONS").is_some() {
            print_rejections(name, raw, &reference, &trajectory, &slam);
        }
        if std::env::var_os("SLAM_BENCH_COUNTS").is_some() {
            println!("{}", serde_json::to_string(&r.loops).expect("counts"));
        }
        if let Some(dir) = std::env::var_os("SLAM_BENCH_MAPS") {
            let png = slam.map.to_png().expect("the map as PNG");
            let file = format!("{}.png", name.replace('*', "-rebuilt"));
            std::fs::write(Path::new(&dir).join(file), png).expect("map written");
        }
    }
}
