//! `flatsam info` and `flatsam convert`.

use super::{print_json, read, stage_graph, CliResult};
use flatsam::io::{EdgeKind, GraphFile, Outputs};
use flatsam::problem::{build_problem, Component, ProblemOptions};
use flatsam_factors::nalgebra::Matrix3;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `flatsam info`.
#[derive(clap::Args)]
pub struct InfoArgs {
    /// The graph file (g2o, or TORO .graph).
    pub input: PathBuf,
    /// Skip lines with unknown tags instead of failing.
    #[arg(long)]
    pub skip_unknown: bool,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `flatsam convert`.
#[derive(clap::Args)]
pub struct ConvertArgs {
    /// The graph to read.
    pub input: PathBuf,
    /// The graph to write (TORO for .graph / .toro, g2o otherwise; `-` for standard output, g2o).
    pub output: PathBuf,
    /// Skip lines with unknown tags instead of failing.
    #[arg(long)]
    pub skip_unknown: bool,
}

/// What `info --json` prints.
#[derive(serde::Serialize)]
struct Report<'a> {
    input: String,
    pose_vertices: usize,
    point_vertices: usize,
    poses: usize,
    points: usize,
    line_vertices: usize,
    lines: usize,
    pose_edges: usize,
    point_edges: usize,
    line_edges: usize,
    fixed: &'a std::collections::BTreeSet<u64>,
    skipped: &'a BTreeMap<String, usize>,
    components: &'a [Component],
    backward_edges: usize,
    duplicate_edges: usize,
    ill_conditioned: usize,
    worst_condition: Option<Worst>,
}

/// The worst-conditioned information matrix.
#[derive(serde::Serialize)]
struct Worst {
    line: usize,
    condition: f64,
}

/// Run `flatsam info`.
pub fn run(a: InfoArgs) -> CliResult {
    let doc = read(&a.input, a.skip_unknown)?;
    let problem = build_problem(&doc, &ProblemOptions::default())?;
    let checks = edge_checks(&doc);
    let EdgeChecks {
        backward,
        duplicates,
        ill,
        worst,
    } = &checks;
    if a.json {
        return print_json(&Report {
            input: a.input.display().to_string(),
            pose_vertices: doc.poses.len(),
            point_vertices: doc.points.len(),
            poses: doc.pose_ids().len(),
            points: doc.point_ids().len(),
            line_vertices: doc.lines.len(),
            lines: doc.line_ids().len(),
            pose_edges: doc.pose_edge_count(),
            point_edges: doc.point_edge_count(),
            line_edges: doc.line_edge_count(),
            fixed: &doc.fixed,
            skipped: &doc.skipped,
            components: &problem.components,
            backward_edges: *backward,
            duplicate_edges: *duplicates,
            ill_conditioned: ill.len(),
            worst_condition: worst.map(|(line, condition)| Worst { line, condition }),
        });
    }
    print_text(&a, &doc, &problem.components, &checks);
    Ok(())
}

/// The edges' checks: how many run backward, repeat a pair, or carry an ill-conditioned
/// information matrix (and the worst of those).
struct EdgeChecks {
    backward: usize,
    duplicates: usize,
    ill: Vec<(usize, f64)>,
    worst: Option<(usize, f64)>,
}

fn edge_checks(doc: &GraphFile) -> EdgeChecks {
    let mut backward = 0;
    let mut pairs: BTreeMap<(u64, u64, bool), usize> = BTreeMap::new();
    let mut ill = Vec::new();
    for e in &doc.edges {
        if e.from > e.to {
            backward += 1;
        }
        let is_pose = matches!(e.kind, EdgeKind::Pose { .. });
        *pairs
            .entry((e.from.min(e.to), e.from.max(e.to), is_pose))
            .or_default() += 1;
        let cond = match &e.kind {
            EdgeKind::Pose { information, .. } => condition(information),
            EdgeKind::Point { information, .. } | EdgeKind::Line { information, .. } => {
                let ev = information.symmetric_eigenvalues();
                ev.max() / ev.min()
            }
        };
        if cond > 1e6 {
            ill.push((e.line, cond));
        }
    }
    let duplicates: usize = pairs.values().filter(|&&n| n > 1).map(|n| n - 1).sum();
    let worst = ill
        .iter()
        .cloned()
        .fold(None, |acc: Option<(usize, f64)>, x| match acc {
            Some(a) if a.1 >= x.1 => Some(a),
            _ => Some(x),
        });
    EdgeChecks {
        backward,
        duplicates,
        ill,
        worst,
    }
}

/// The text report.
fn print_text(a: &InfoArgs, doc: &GraphFile, components: &[Component], checks: &EdgeChecks) {
    let EdgeChecks {
        backward,
        duplicates,
        ill,
        worst,
    } = checks;
    println!("input            {}", a.input.display());
    println!(
        "vertices         {} VERTEX_SE2, {} VERTEX_XY, {} VERTEX_LINE2D",
        doc.poses.len(),
        doc.points.len(),
        doc.lines.len()
    );
    println!(
        "poses / points / lines  {} / {} / {}",
        doc.pose_ids().len(),
        doc.point_ids().len(),
        doc.line_ids().len()
    );
    println!(
        "edges            {} EDGE_SE2, {} EDGE_SE2_XY, {} EDGE_SE2_LINE2D",
        doc.pose_edge_count(),
        doc.point_edge_count(),
        doc.line_edge_count()
    );
    if !doc.fixed.is_empty() {
        let ids: Vec<String> = doc.fixed.iter().map(|id| id.to_string()).collect();
        println!("fixed            {}", super::abbreviated(&ids, 12));
    }
    for (tag, n) in &doc.skipped {
        println!("skipped          {n} line(s) tagged {tag}");
    }
    println!("components       {}", components.len());
    for (i, c) in components.iter().enumerate().take(10) {
        println!(
            "  {}: {} poses, {} points, {} lines",
            i + 1,
            c.poses,
            c.points,
            c.lines
        );
    }
    println!("backward edges   {backward} (from > to)");
    println!("duplicate edges  {duplicates}");
    match worst {
        Some((line, c)) => println!(
            "ill-conditioned  {} information matrices with condition > 1e6 (worst {:.3e} at line {line})",
            ill.len(),
            c
        ),
        None => println!("ill-conditioned  0 information matrices with condition > 1e6"),
    }
}

fn condition(m: &Matrix3<f64>) -> f64 {
    let ev = m.symmetric_eigenvalues();
    ev.max() / ev.min()
}

/// Run `flatsam convert`.
pub fn convert(a: ConvertArgs) -> CliResult {
    let mut outputs = Outputs::new();
    outputs.input(&a.input);
    outputs.output(&a.output)?;
    let doc = read(&a.input, a.skip_unknown)?;
    let problem = build_problem(&doc, &ProblemOptions::default())?;
    stage_graph(&mut outputs, &a.output, &doc, &problem.values)?;
    outputs.commit()?;
    eprintln!(
        "wrote {} ({} poses, {} edges)",
        a.output.display(),
        doc.pose_ids().len(),
        doc.edges.len()
    );
    Ok(())
}
