//! `flatsam eval`: the relations metric of Kümmerle et al. on a time-stamped trajectory.

use super::{print_json, read, CliError, CliResult};
use flatsam::eval::{
    evaluate, read_relations, read_stamps, read_trajectory, trajectory_from_graph, ErrorStats,
    Trajectory,
};
use flatsam::reference::{
    arbitrate, closure_scores, Arbitration, ClosureCheck, ClosureScores, PairErrors, Reference,
    RevisitsByHeading, SourceScores, SpanErrors, AGREEMENT_RADIUS,
};
use flatsam_factors::loop_closure::CandidateSource;
use std::path::{Path, PathBuf};

/// Arguments of `flatsam eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// The trajectory: `t x y theta` text, or a .g2o file (with --stamps).
    pub trajectory: PathBuf,
    /// Relations to score against: `t1 t2 x y z roll pitch yaw` per line.
    pub relations: Option<PathBuf>,
    /// A reference trajectory to score against: a corrected CARMEN log of the raw log (given
    /// with --log), linked to it by scan content.
    #[arg(long, requires = "log")]
    pub reference: Option<PathBuf>,
    /// The raw log the trajectory was made from (to link --reference to it).
    #[arg(long, requires = "reference")]
    pub log: Option<PathBuf>,
    /// With --reference: the loop closures of `flatsam slam` (by default the `.closures` file
    /// beside the trajectory, .g2o or .traj, when there is one), scored for precision and recall.
    #[arg(long, requires = "reference")]
    pub closures: Option<PathBuf>,
    /// For a .g2o trajectory: `<vertex id> <timestamp>` per line (default: the trajectory with the
    /// extension .stamps, if it exists).
    #[arg(long)]
    pub stamps: Option<PathBuf>,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

/// Run `flatsam eval`.
pub fn run(a: EvalArgs) -> CliResult {
    evaluate_trajectory(&a)
}

fn is_g2o(p: &Path) -> bool {
    p.extension().is_some_and(|e| e.eq_ignore_ascii_case("g2o"))
}

/// The stamps of a .g2o trajectory: --stamps, or the trajectory's `.stamps` beside it.
fn stamps_path(a: &EvalArgs) -> CliResult<PathBuf> {
    match &a.stamps {
        Some(s) => Ok(s.clone()),
        None => {
            let s = a.trajectory.with_extension("stamps");
            if !s.exists() {
                return Err(CliError::input(format!(
                    "a .g2o trajectory needs vertex stamps: pass --stamps FILE (`<vertex id> <timestamp>` per line); {} does not exist",
                    s.display()
                )));
            }
            Ok(s)
        }
    }
}

fn load_trajectory(a: &EvalArgs) -> CliResult<Trajectory> {
    if !is_g2o(&a.trajectory) {
        if let (Some(s), None) = (&a.stamps, &a.closures) {
            return Err(CliError::input(format!(
                "--stamps {} applies to .g2o trajectories (or to --closures) only; {} is read as `t x y theta` text",
                s.display(),
                a.trajectory.display()
            )));
        }
        return Ok(read_trajectory(&a.trajectory)?);
    }
    let stamps = stamps_path(a)?;
    let doc = read(&a.trajectory, true)?;
    let table = read_stamps(&stamps)?;
    Ok(trajectory_from_graph(
        &doc,
        &table,
        &stamps.display().to_string(),
    )?)
}

/// The relations part of `eval --json`.
#[derive(serde::Serialize)]
struct RelationsReport<'a> {
    relations_file: String,
    relations: usize,
    used: usize,
    exact: usize,
    interpolated: usize,
    skipped: usize,
    translation_m: &'a ErrorStats,
    rotation_deg: &'a ErrorStats,
}

/// The reference part of `eval --json`.
#[derive(serde::Serialize)]
struct ReferenceReport {
    reference_file: String,
    /// Corrected scans linked to the raw log, and not.
    linked: usize,
    unlinked: usize,
    spans: Vec<SpanErrors>,
    revisits: PairErrors,
    revisits_by_heading: RevisitsByHeading,
    closures: Option<ClosureScores>,
    /// The same closures at the looser tolerances of a place recognised (0.5 m, 5°).
    places: Option<ClosureScores>,
    /// The closures outside the tolerances, arbitrated by their scans.
    arbitration: Option<Arbitration>,
    /// The consecutive keyframe pairs outside the tolerances, arbitrated alike.
    sequential_arbitration: Option<Arbitration>,
}

/// What `eval --json` prints.
#[derive(serde::Serialize)]
struct Report<'a> {
    trajectory: String,
    poses: usize,
    #[serde(flatten)]
    relations: Option<RelationsReport<'a>>,
    reference: Option<ReferenceReport>,
}

/// A closure is right within 0.2 m and 1° (Hess et al.'s test of a metric constraint) ...
const HESS_TOLERANCE: (f64, f64) = (0.2, 1.0);
/// ... and a place is recognised within 0.5 m and 5°, beyond any corrected log's own error.
const PLACE_TOLERANCE: (f64, f64) = (0.5, 5.0);

/// Spans (seconds) of the reference errors.
const SPANS: [f64; 5] = [1.0, 5.0, 20.0, 60.0, 300.0];

fn reference_report(a: &EvalArgs, trajectory: &Trajectory) -> CliResult<Option<ReferenceReport>> {
    let (Some(rp), Some(lp)) = (&a.reference, &a.log) else {
        return Ok(None);
    };
    let raw = super::read_log(lp, true, a.quiet)?;
    let corrected = super::read_log(rp, true, a.quiet)?;
    let reference = Reference::link(&raw, &corrected);
    if reference.samples.is_empty() {
        return Err(CliError::input(format!(
            "no scan of {} is a scan of {}: not its corrected log?",
            rp.display(),
            lp.display()
        )));
    }
    // `slam` writes the closures and the stamps beside both of its trajectories
    let closures_file = a.closures.clone().or_else(|| {
        let c = a.trajectory.with_extension("closures");
        let stamped = is_g2o(&a.trajectory) || a.trajectory.with_extension("stamps").exists();
        (stamped && c.exists()).then_some(c)
    });
    let dense = a.trajectory.with_extension("traj");
    if is_g2o(&a.trajectory) && dense.exists() && !a.quiet {
        eprintln!(
            "note: {} holds keyframes only, and the reference is read between them by interpolation; {} beside it holds a pose per scan",
            a.trajectory.display(),
            dense.display()
        );
    }
    let closures = match closures_file {
        Some(path) => {
            let stamps = read_stamps(&stamps_path(a)?)?;
            let mut by_vertex: Vec<(u64, f64)> =
                stamps.iter().map(|(&k, &(t, _))| (k, t)).collect();
            by_vertex.sort_by_key(|x| x.0);
            let stamp_of = |k: u64| stamps.get(&k).map(|x| x.0);
            let checks = read_closures(&path, &stamp_of)?;
            let keyframe_stamps: Vec<f64> = by_vertex.iter().map(|x| x.1).collect();
            let score = |tolerance| {
                closure_scores(
                    &reference,
                    trajectory,
                    &keyframe_stamps,
                    &checks,
                    tolerance,
                    30.0,
                    1.0,
                )
            };
            Some((score(HESS_TOLERANCE), score(PLACE_TOLERANCE)))
        }
        None => None,
    };
    let (closures, places) = closures.unzip();
    let arbitration = closures.as_ref().map(|c| arbitrate(&raw, &c.wrong));
    let sequential_arbitration = closures
        .as_ref()
        .map(|c| arbitrate(&raw, &c.sequential_wrong));
    Ok(Some(ReferenceReport {
        arbitration,
        sequential_arbitration,
        reference_file: rp.display().to_string(),
        linked: reference.samples.len(),
        unlinked: reference.unlinked,
        spans: reference.span_errors(trajectory, &SPANS),
        revisits: reference.revisit_errors(trajectory, 30.0, 1.0),
        revisits_by_heading: reference.revisit_errors_by_heading(trajectory, 30.0, 1.0),
        closures,
        places,
    }))
}

/// The closures of a `.closures` file (`reference current source in_graph score chi2 x y θ`).
fn read_closures(
    path: &Path,
    stamp_of: &dyn Fn(u64) -> Option<f64>,
) -> CliResult<Vec<ClosureCheck>> {
    let text = std::fs::read_to_string(path).map_err(|source| flatsam::io::IoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t: Vec<&str> = line.split_ascii_whitespace().collect();
        if t.is_empty() || t[0].starts_with('#') {
            continue;
        }
        let bad = |m: &str| CliError::input(format!("{}:{}: {m}", path.display(), i + 1));
        if t.len() != 9 {
            return Err(bad(
                "expected 9 fields: reference current source in_graph score chi2 x y theta",
            ));
        }
        let id = |s: &str| {
            s.parse::<u64>()
                .map_err(|_| bad("a keyframe id is not an integer"))
        };
        let num = |s: &str| {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad("a field is not a finite number"))
        };
        let (r, c) = (id(t[0])?, id(t[1])?);
        let (Some(ts_r), Some(ts_c)) = (stamp_of(r), stamp_of(c)) else {
            return Err(bad("a keyframe of the closure has no stamp"));
        };
        out.push(ClosureCheck {
            reference_stamp: ts_r,
            current_stamp: ts_c,
            measured: flatsam_factors::Pose2::new(num(t[6])?, num(t[7])?, num(t[8])?),
            in_graph: t[3] == "1",
            source: Some(
                CandidateSource::from_name(t[2]).ok_or_else(|| {
                    bad("a closure's source is not geometric, appearance or both")
                })?,
            ),
        });
    }
    Ok(out)
}

fn evaluate_trajectory(a: &EvalArgs) -> CliResult {
    if a.relations.is_none() && a.reference.is_none() {
        return Err(CliError::input(
            "nothing to score against: give a relations file, or --reference CORRECTED --log RAW",
        ));
    }
    let trajectory = load_trajectory(a)?;
    let relations = match &a.relations {
        Some(p) => Some((p, read_relations(p)?)),
        None => None,
    };
    let scored = relations
        .as_ref()
        .map(|(_, rel)| evaluate(&trajectory, rel));
    if let (Some((_, rel)), Some(r)) = (&relations, &scored) {
        if r.used == 0 {
            return Err(CliError::input(format!(
                "none of the {} relations falls inside the trajectory's time span ({} poses)",
                rel.len(),
                trajectory.len()
            )));
        }
    }
    let reference = reference_report(a, &trajectory)?;
    let report = Report {
        trajectory: a.trajectory.display().to_string(),
        poses: trajectory.len(),
        relations: relations
            .as_ref()
            .zip(scored.as_ref())
            .map(|((p, rel), r)| RelationsReport {
                relations_file: p.display().to_string(),
                relations: rel.len(),
                used: r.used,
                exact: r.exact,
                interpolated: r.interpolated,
                skipped: r.skipped,
                translation_m: &r.translation,
                rotation_deg: &r.rotation_deg,
            }),
        reference,
    };
    if a.json {
        return print_json(&report);
    }
    print_text(&report);
    Ok(())
}

fn print_text(r: &Report) {
    println!("trajectory   {} ({} poses)", r.trajectory, r.poses);
    if let Some(rel) = &r.relations {
        let (t, q) = (rel.translation_m, rel.rotation_deg);
        println!("relations    {} ({})", rel.relations, rel.relations_file);
        println!(
            "used         {} ({} exact, {} interpolated), {} skipped (outside the trajectory)",
            rel.used, rel.exact, rel.interpolated, rel.skipped
        );
        println!(
            "translation  mean {:.4} m, std {:.4} m, max {:.4} m, mean square {:.5} m²",
            t.mean, t.std, t.max, t.mean_squared
        );
        println!(
            "rotation     mean {:.4} deg, std {:.4} deg, max {:.4} deg, mean square {:.4} deg²",
            q.mean, q.std, q.max, q.mean_squared
        );
    }
    if let Some(f) = &r.reference {
        print_reference(f);
    }
}

/// The scores against a reference trajectory.
fn print_reference(f: &ReferenceReport) {
    println!(
        "reference    {} ({} scans linked, {} not)",
        f.reference_file, f.linked, f.unlinked
    );
    for s in &f.spans {
        println!(
            "span {:>5.0} s {:>5} pairs: translation mean {:.4} m (max {:.3}), rotation mean {:.3} deg",
            s.span, s.errors.pairs, s.errors.translation.mean, s.errors.translation.max, s.errors.rotation_deg.mean
        );
    }
    let v = &f.revisits;
    println!(
        "revisits     {} pairs (> 30 s apart, within 1 m): translation mean {:.4} m (max {:.3}), rotation mean {:.3} deg",
        v.pairs, v.translation.mean, v.translation.max, v.rotation_deg.mean
    );
    let h = &f.revisits_by_heading;
    let part = |what: &str, e: &PairErrors| match e.pairs {
        0 => format!("{what} none"),
        n => format!("{what} {n} pairs {:.4} m", e.translation.mean),
    };
    println!(
        "             by heading: {}, {}, {}",
        part("the same way (within 60°)", &h.same_way),
        part("across", &h.across),
        part("opposite (beyond 120°)", &h.opposite)
    );
    print_closures(f);
}

/// The closures' scores and the arbitration of those outside the tolerances.
fn print_closures(f: &ReferenceReport) {
    if let Some(c) = &f.closures {
        println!(
            "closures     precision {:.1}% ({} of {} within 0.2 m and 1°), recall {:.1}% ({} of {} revisiting keyframes closed)",
            100.0 * c.precision, c.correct, c.judged, 100.0 * c.recall, c.revisits_closed, c.revisits
        );
        println!(
            "             rotation error mean {:+.3} deg, mean absolute {:.3} deg; {} outside, {} in rotation alone",
            c.mean_rotation_error_deg, c.mean_abs_rotation_error_deg, c.wrong.len(), c.wrong_in_rotation_only
        );
        println!(
            "             the same test on the map's relative poses: {:.1}% of the closures' pairs, {:.1}% of {} consecutive keyframe pairs",
            100.0 * c.estimate_precision, 100.0 * c.sequential_precision, c.sequential_judged
        );
        print_by_source(c, |t| (t.correct, t.judged));
        println!(
            "             against the final map (Hess et al.'s test after optimisation, no reference): {:.1}% ({} of {})",
            100.0 * c.map_precision, c.map_correct, c.map_judged
        );
        print_by_source(c, |t| (t.map_correct, t.map_judged));
    }
    if let Some(p) = &f.places {
        println!(
            "             places recognised (within 0.5 m and 5° of the reference): {:.1}% ({} of {})",
            100.0 * p.precision, p.correct, p.judged
        );
        print_by_source(p, |t| (t.correct, t.judged));
    }
    for (what, arbitration) in [
        ("closures outside", &f.arbitration),
        ("consecutive pairs outside", &f.sequential_arbitration),
    ] {
        if let Some(a) = arbitration.filter(|a| a.judged > 0) {
            println!(
                "             the scans of the {} {what}: {} agree better at the estimate's pose, {} at the reference's (points within {:.0} cm of the other scan: {:.1}% vs {:.1}%)",
                a.judged, a.measurement_favoured, a.reference_favoured, 100.0 * AGREEMENT_RADIUS, 100.0 * a.mean_measurement_agreement, 100.0 * a.mean_reference_agreement
            );
        }
    }
}

/// One line of a closure test per source of the candidates, `tally` picking its counts (right,
/// judged); the sources with no closure left out.
fn print_by_source(c: &ClosureScores, tally: impl Fn(&SourceScores) -> (usize, usize)) {
    let parts: Vec<String> = c
        .by_source
        .iter()
        .filter_map(|t| {
            let (right, judged) = tally(t);
            (judged > 0).then(|| {
                format!(
                    "{} {:.1}% ({right} of {judged})",
                    t.source,
                    100.0 * right as f64 / judged as f64
                )
            })
        })
        .collect();
    if !parts.is_empty() {
        println!("               by source: {}", parts.join(", "));
    }
}
