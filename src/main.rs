//! The `flatsam` command line.

use clap::{Parser, Subcommand, ValueEnum};
use flatsam::io::{
    read_graph, write_atomically, write_g2o, write_toro, EdgeKind, Format, GraphFile, ReadOptions,
};
use flatsam::problem::{
    build_problem, first_pose, planar_pose_graph, Init, Problem, ProblemOptions,
};
use flatsam::solve::{optimize, Method};
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::Chart;
use flatsam_factors::Pose2;
use flatsam_solvers::certify::{
    chordal_initialization, solve_global, verify, Certificate, CertifyParams, GlobalParams,
    GlobalSolution,
};
use flatsam_solvers::{NonlinearParams, SolveReport};
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "flatsam",
    version,
    about = "Planar (SE(2)) factor-graph optimisation for laser SLAM"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Optimise a g2o or TORO pose graph and report the error before and after.
    Solve(SolveArgs),
    /// Describe a graph file: counts, components, odd edges, ill-conditioned information.
    Info(InfoArgs),
    /// Convert between g2o and TORO (the format follows each file's extension: .graph is TORO).
    Convert(ConvertArgs),
    /// Tell whether a pose-graph solution is the global optimum of the relaxed cost.
    Certify(CertifyArgs),
}

#[derive(Clone, Copy, ValueEnum)]
enum OptimizerArg {
    Lm,
    Gn,
    Dogleg,
}

#[derive(Clone, Copy, ValueEnum)]
enum ChartArg {
    /// Log(z⁻¹ xi⁻¹ xj) in se(2), as GTSAM.
    Log,
    /// (x, y, wrapped θ) of the error pose, as g2o.
    G2o,
}

#[derive(Clone, Copy, ValueEnum)]
enum InitArg {
    /// The file's vertices if it has any, else the spanning tree.
    Auto,
    Vertices,
    Tree,
    /// Chordal relaxation (pose graphs).
    Chordal,
    /// LAGO (pose graphs).
    Lago,
}

#[derive(clap::Args)]
struct SolveArgs {
    /// Input graph (.g2o, or TORO .graph).
    input: PathBuf,
    /// Write the solved graph here (g2o, or TORO for .graph), atomically.
    #[arg(short, long)]
    output: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "lm")]
    optimizer: OptimizerArg,
    #[arg(long, default_value_t = 100)]
    max_iterations: usize,
    /// Stop when an iteration lowers the error by less than this fraction.
    #[arg(long, default_value_t = 1e-5)]
    rel_tol: f64,
    /// Stop when an iteration lowers the error by less than this.
    #[arg(long, default_value_t = 1e-5)]
    abs_tol: f64,
    /// The chart of the between residual.
    #[arg(long, value_enum, default_value = "log")]
    chart: ChartArg,
    /// Initial estimate.
    #[arg(long, value_enum, default_value = "auto")]
    init: InitArg,
    /// Skip lines with unknown tags instead of failing.
    #[arg(long)]
    skip_unknown: bool,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// No per-iteration progress on stderr.
    #[arg(short, long)]
    quiet: bool,
    /// Global solve first (Riemannian staircase on the relaxation from the chordal initialisation,
    /// or from --init when given; certified), then refine in the full cost.
    #[arg(long)]
    global: bool,
    /// Replay the graph online, pose by pose, through a fixed-lag window and a global pose graph.
    #[arg(long)]
    online: bool,
    /// With --online: the window's lag, in poses.
    #[arg(long, default_value_t = 100, requires = "online")]
    window: usize,
    /// With --online: re-solve the global graph at most every N poses (when a loop closure is pending).
    #[arg(long, default_value_t = 100, requires = "online")]
    global_every: usize,
    /// With --online: at most this many iterations per update (the optimizer is --optimizer:
    /// lm or gn).
    #[arg(long, default_value_t = 3, requires = "online")]
    window_iterations: usize,
}

fn solve_online(a: &SolveArgs, doc: &GraphFile, problem: &Problem, chart: Chart) -> CliResult {
    let mut opts = flatsam::online::OnlineOptions::default();
    opts.window = a.window;
    opts.global_every = a.global_every;
    opts.iterations = a.window_iterations;
    opts.optimizer = match a.optimizer {
        OptimizerArg::Lm => flatsam_solvers::WindowOptimizer::LevenbergMarquardt,
        OptimizerArg::Gn => flatsam_solvers::WindowOptimizer::GaussNewton,
        OptimizerArg::Dogleg => return Err("--online takes --optimizer lm or gn".into()),
    };
    opts.chart = chart;
    let run = flatsam::online::replay(doc, problem, &opts)?;
    if let Some(out) = &a.output {
        write_graph(out, doc, &run.estimate)?;
    }
    let r = &run.report;
    if a.json {
        let lat = |l: &flatsam::online::Latency| json!({"count": l.count, "mean": l.mean, "p50": l.p50, "p99": l.p99, "max": l.max, "total": l.total});
        let p = &r.max_prior;
        println!(
            "{}",
            json!({
                "input": a.input.display().to_string(), "mode": "online", "window": r.window,
                "poses": r.poses, "edges": r.edges, "latency_seconds": lat(&r.latency),
                "loop_closures_window": r.loop_closures_window, "loop_closures_global": r.loop_closures_global,
                "late_point_edges": r.late_point_edges, "global_solve_seconds": lat(&r.global),
                "final_error": r.final_error, "marginalized": r.marginalized,
                "max_prior": {"variables": p.variables, "dimension": p.dimension, "nonzeros": p.nonzeros, "fill": p.fill, "dense": p.dense},
                "dense_updates": r.dense_updates, "total_seconds": r.total_seconds,
                "output": a.output.as_ref().map(|p| p.display().to_string()),
            })
        );
    } else {
        println!("input       {}", a.input.display());
        for l in r.lines() {
            println!("{l}");
        }
        if let Some(o) = &a.output {
            println!("wrote       {}", o.display());
        }
    }
    Ok(())
}

#[derive(clap::Args)]
struct CertifyArgs {
    /// The pose graph.
    input: PathBuf,
    /// A solution to verify (a g2o file with the vertices); default: the input's own vertices.
    solution: Option<PathBuf>,
    /// Certified when the duality gap is at most this fraction of the relaxed cost.
    #[arg(long, default_value_t = 1e-6)]
    gap_tol: f64,
    #[arg(long)]
    skip_unknown: bool,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct InfoArgs {
    input: PathBuf,
    #[arg(long)]
    skip_unknown: bool,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct ConvertArgs {
    input: PathBuf,
    output: PathBuf,
    #[arg(long)]
    skip_unknown: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Solve(a) => solve(a),
        Command::Info(a) => info(a),
        Command::Convert(a) => convert(a),
        Command::Certify(a) => certify(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

type CliResult = Result<(), Box<dyn std::error::Error>>;

fn read(path: &Path, skip_unknown: bool) -> Result<GraphFile, flatsam::io::IoError> {
    let mut opts = ReadOptions::default();
    opts.skip_unknown = skip_unknown;
    read_graph(path, &opts)
}

fn write_graph(
    path: &Path,
    doc: &GraphFile,
    values: &flatsam_factors::Values,
) -> Result<(), flatsam::io::IoError> {
    match Format::from_path(path) {
        Format::G2o => write_atomically(path, |w| write_g2o(w, doc, values)),
        Format::Toro => write_atomically(path, |w| write_toro(w, doc, values)),
    }
}

fn secs(d: std::time::Duration) -> f64 {
    d.as_secs_f64()
}

fn solve(a: SolveArgs) -> CliResult {
    let t0 = Instant::now();
    let doc = read(&a.input, a.skip_unknown)?;
    let mut popts = ProblemOptions::default();
    popts.chart = match a.chart {
        ChartArg::Log => Chart::Log,
        ChartArg::G2o => Chart::G2o,
    };
    popts.init = match a.init {
        InitArg::Auto => Init::Auto,
        InitArg::Vertices => Init::Vertices,
        InitArg::Tree => Init::Tree,
        InitArg::Chordal => Init::Chordal,
        InitArg::Lago => Init::Lago,
    };
    let problem = build_problem(&doc, &popts)?;
    let load = t0.elapsed();
    if a.online {
        return solve_online(&a, &doc, &problem, popts.chart);
    }
    let method = match a.optimizer {
        OptimizerArg::Lm => Method::LevenbergMarquardt,
        OptimizerArg::Gn => Method::GaussNewton,
        OptimizerArg::Dogleg => Method::Dogleg,
    };
    let mut params = NonlinearParams::default();
    params.max_iterations = a.max_iterations;
    params.relative_tolerance = a.rel_tol;
    params.absolute_tolerance = a.abs_tol;
    if !a.quiet && !a.json {
        for n in &problem.notes {
            eprintln!("note: {n}");
        }
    }
    let t1 = Instant::now();
    let mut problem = problem;
    let global = if a.global {
        let g = pose_only_graph(&doc)?;
        // the staircase starts from the chordal initialisation unless told otherwise
        let start = match a.init {
            InitArg::Auto => chordal_initialization(&g, &first_pose(&doc, &g))?,
            _ => problem.values.clone(),
        };
        let sol = solve_global(&g, &start, &GlobalParams::default())?;
        for (k, p) in sol.poses.iter_typed::<Pose2>() {
            problem.values.set(k, *p);
        }
        if !a.quiet && !a.json {
            eprintln!(
                "global: rank {}, relaxed cost {:.10e}, {} (gap {:.3e}), {:.1} ms (verification {:.1} ms)",
                sol.rank,
                sol.certificate.relaxed_cost,
                if sol.certificate.certified { "certified" } else { "not certified" },
                sol.certificate.duality_gap,
                sol.time.as_secs_f64() * 1e3,
                sol.verify_time.as_secs_f64() * 1e3
            );
        }
        Some(sol)
    } else {
        None
    };
    let quiet = a.quiet;
    let (values, report) = optimize(&problem, method, params, |r| {
        if !quiet {
            eprintln!(
                "iteration {:3}  error {:.10e}  {} {:.3e}  steps {}",
                r.iteration,
                r.error,
                match method {
                    Method::LevenbergMarquardt => "lambda",
                    Method::Dogleg => "radius",
                    Method::GaussNewton => "-",
                },
                r.parameter,
                r.inner_steps
            );
        }
    })?;
    let solve_time = t1.elapsed();
    let t2 = Instant::now();
    if let Some(out) = &a.output {
        write_graph(out, &doc, &values)?;
    }
    let write_time = t2.elapsed();
    let chart = match a.chart {
        ChartArg::Log => "log",
        ChartArg::G2o => "g2o",
    };
    if a.json {
        let t = &report.timings;
        let out = json!({
            "input": a.input.display().to_string(),
            "poses": doc.pose_ids().len(),
            "points": doc.point_ids().len(),
            "edges": doc.edges.len(),
            "pose_edges": doc.pose_edge_count(),
            "point_edges": doc.point_edge_count(),
            "skipped": doc.skipped,
            "components": problem.components.len(),
            "init": problem.init.as_str(),
            "fixed": problem.fixed.iter().map(|k| k.to_string()).collect::<Vec<_>>(),
            "notes": problem.notes,
            "optimizer": method.as_str(),
            "chart": chart,
            "initial_error": report.initial_error,
            "initial_chi2": 2.0 * report.initial_error,
            "final_error": report.final_error,
            "final_chi2": 2.0 * report.final_error,
            "iterations": report.iterations,
            "errors": report.errors,
            "stop_reason": report.stop_reason.as_str(),
            "converged": report.stop_reason.converged(),
            "rank_deficient": report.rank_deficient,
            "unconstrained": report.unconstrained.iter().map(|k| k.to_string()).collect::<Vec<_>>(),
            "variables": report.variables,
            "dimension": report.dimension,
            "hessian_nnz": report.hessian_nnz,
            "factor_nnz": report.factor_nnz,
            "load_seconds": secs(load),
            "solve_seconds": secs(solve_time),
            "write_seconds": secs(write_time),
            "timings": {
                "setup": secs(t.setup),
                "linearize": secs(t.linearize),
                "assemble": secs(t.assemble),
                "factorize": secs(t.factorize),
                "solve": secs(t.solve),
                "evaluate": secs(t.evaluate),
            },
            "output": a.output.as_ref().map(|p| p.display().to_string()),
            "global": global.as_ref().map(global_json),
        });
        println!("{out}");
    } else {
        print_report(
            &a, &doc, &problem, method, chart, &report, load, solve_time, write_time,
        );
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn print_report(
    a: &SolveArgs,
    doc: &GraphFile,
    problem: &Problem,
    method: Method,
    chart: &str,
    r: &SolveReport,
    load: std::time::Duration,
    solve: std::time::Duration,
    write: std::time::Duration,
) {
    println!("input       {}", a.input.display());
    println!(
        "graph       {} poses, {} points, {} edges ({} pose-pose, {} pose-point), {} component(s)",
        doc.pose_ids().len(),
        doc.point_ids().len(),
        doc.edges.len(),
        doc.pose_edge_count(),
        doc.point_edge_count(),
        problem.components.len()
    );
    for (tag, n) in &doc.skipped {
        println!("skipped     {n} line(s) tagged {tag}");
    }
    println!("init        {}", problem.init.as_str());
    let fixed: Vec<String> = problem.fixed.iter().map(|k| k.to_string()).collect();
    println!("fixed       {}", fixed.join(" "));
    println!("optimizer   {} (chart {chart})", method.as_str());
    println!(
        "initial     error {:.10e}   chi2 {:.10e}",
        r.initial_error,
        2.0 * r.initial_error
    );
    println!(
        "final       error {:.10e}   chi2 {:.10e}",
        r.final_error,
        2.0 * r.final_error
    );
    println!("iterations  {} (stop: {})", r.iterations, r.stop_reason);
    if r.rank_deficient || !r.unconstrained.is_empty() {
        let u: Vec<String> = r.unconstrained.iter().map(|k| k.to_string()).collect();
        println!(
            "warning     the system is rank deficient; unconstrained variables: {}",
            if u.is_empty() {
                "(a direction spanning several variables)".to_string()
            } else {
                u.join(" ")
            }
        );
    }
    let t = &r.timings;
    println!(
        "time        load {:.1} ms, solve {:.1} ms (setup {:.1}, linearize {:.1}, assemble {:.1}, factorize {:.1}, solve {:.1}, evaluate {:.1}), write {:.1} ms",
        load.as_secs_f64() * 1e3,
        solve.as_secs_f64() * 1e3,
        t.setup.as_secs_f64() * 1e3,
        t.linearize.as_secs_f64() * 1e3,
        t.assemble.as_secs_f64() * 1e3,
        t.factorize.as_secs_f64() * 1e3,
        t.solve.as_secs_f64() * 1e3,
        t.evaluate.as_secs_f64() * 1e3,
        write.as_secs_f64() * 1e3
    );
    if let Some(o) = &a.output {
        println!("wrote       {}", o.display());
    }
}

fn info(a: InfoArgs) -> CliResult {
    let doc = read(&a.input, a.skip_unknown)?;
    let problem = build_problem(&doc, &ProblemOptions::default())?;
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
            EdgeKind::Point { information, .. } => {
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
    if a.json {
        println!(
            "{}",
            json!({
                "input": a.input.display().to_string(),
                "pose_vertices": doc.poses.len(),
                "point_vertices": doc.points.len(),
                "poses": doc.pose_ids().len(),
                "points": doc.point_ids().len(),
                "pose_edges": doc.pose_edge_count(),
                "point_edges": doc.point_edge_count(),
                "fixed": doc.fixed,
                "skipped": doc.skipped,
                "components": problem.components.iter().map(|c| json!({"poses": c.poses, "points": c.points, "anchors": c.anchors})).collect::<Vec<_>>(),
                "backward_edges": backward,
                "duplicate_edges": duplicates,
                "ill_conditioned": ill.len(),
                "worst_condition": worst.map(|w| json!({"line": w.0, "condition": w.1})),
            })
        );
        return Ok(());
    }
    println!("input            {}", a.input.display());
    println!(
        "vertices         {} VERTEX_SE2, {} VERTEX_XY",
        doc.poses.len(),
        doc.points.len()
    );
    println!(
        "poses / points   {} / {}",
        doc.pose_ids().len(),
        doc.point_ids().len()
    );
    println!(
        "edges            {} EDGE_SE2, {} EDGE_SE2_XY",
        doc.pose_edge_count(),
        doc.point_edge_count()
    );
    if !doc.fixed.is_empty() {
        println!("fixed            {:?}", doc.fixed);
    }
    for (tag, n) in &doc.skipped {
        println!("skipped          {n} line(s) tagged {tag}");
    }
    println!("components       {}", problem.components.len());
    for (i, c) in problem.components.iter().enumerate().take(10) {
        println!("  {}: {} poses, {} points", i + 1, c.poses, c.points);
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
    Ok(())
}

fn certificate_json(c: &Certificate) -> serde_json::Value {
    json!({
        "certified": c.certified,
        "relaxed_cost": c.relaxed_cost,
        "dual_value": c.dual_value,
        "lower_bound": c.lower_bound,
        "duality_gap": c.duality_gap,
        "relative_gap": c.duality_gap / c.relaxed_cost.abs().max(f64::MIN_POSITIVE),
        "min_eigenvalue": c.min_eigenvalue,
        "rank": c.rank,
        "seconds": c.time.as_secs_f64(),
    })
}

fn global_json(g: &GlobalSolution) -> serde_json::Value {
    json!({
        "rank": g.rank,
        "costs": g.costs,
        "iterations": g.iterations,
        "seconds": g.time.as_secs_f64(),
        "verify_seconds": g.verify_time.as_secs_f64(),
        "certificate": certificate_json(&g.certificate),
    })
}

/// The planar pose graph for certification: point landmarks are not part of the relaxation.
fn pose_only_graph(
    doc: &GraphFile,
) -> Result<flatsam_solvers::certify::PlanarPoseGraph, Box<dyn std::error::Error>> {
    if doc.point_edge_count() > 0 {
        return Err(format!(
            "{}: certification covers pose graphs only; this graph has {} pose-point edges",
            doc.name,
            doc.point_edge_count()
        )
        .into());
    }
    Ok(planar_pose_graph(doc)?)
}

fn certify(a: CertifyArgs) -> CliResult {
    let doc = read(&a.input, a.skip_unknown)?;
    let g = pose_only_graph(&doc)?;
    let t0 = Instant::now();
    let candidate = match &a.solution {
        Some(p) => {
            let sol = read(p, a.skip_unknown)?;
            let mut v = flatsam_factors::Values::new();
            for k in g.keys() {
                let pose = sol.poses.get(&k.index()).ok_or_else(|| {
                    format!(
                        "{}: no vertex for pose {} of {}",
                        p.display(),
                        k.index(),
                        a.input.display()
                    )
                })?;
                v.set(*k, *pose);
            }
            v
        }
        None => build_problem(&doc, &ProblemOptions::default())?.values,
    };
    let mut params = CertifyParams::default();
    params.relative_gap_tolerance = a.gap_tol;
    let c = verify(&g, &candidate, &params)?;
    let elapsed = t0.elapsed();
    if a.json {
        let mut j = certificate_json(&c);
        j["input"] = json!(a.input.display().to_string());
        j["solution"] = json!(a.solution.as_ref().map(|p| p.display().to_string()));
        j["poses"] = json!(g.len());
        j["edges"] = json!(g.edges().len());
        j["total_seconds"] = json!(elapsed.as_secs_f64());
        println!("{j}");
        return Ok(());
    }
    println!(
        "input          {} ({} poses, {} edges)",
        a.input.display(),
        g.len(),
        g.edges().len()
    );
    if let Some(p) = &a.solution {
        println!("solution       {}", p.display());
    }
    println!(
        "relaxed cost   {:.10e} (translations optimal for the candidate's rotations)",
        c.relaxed_cost
    );
    println!("lower bound    {:.10e}", c.lower_bound);
    println!(
        "duality gap    {:.3e} (relative {:.3e})",
        c.duality_gap,
        c.duality_gap / c.relaxed_cost.abs().max(f64::MIN_POSITIVE)
    );
    println!(
        "min eigenvalue {:.3e} of the certificate matrix",
        c.min_eigenvalue
    );
    if c.certified {
        println!("result         certified: globally optimal for the relaxed cost");
    } else {
        println!("result         not certified");
        if let Some(ev) = &c.eigenvector {
            let mut idx: Vec<usize> = (0..ev.len()).collect();
            idx.sort_by(|&i, &j| ev[j].norm().total_cmp(&ev[i].norm()));
            let top: Vec<String> = idx
                .iter()
                .take(5)
                .map(|&i| format!("{} ({:.2})", g.keys()[i], ev[i].norm()))
                .collect();
            println!(
                "               the negative-curvature direction moves mostly {}",
                top.join(", ")
            );
        }
    }
    println!("time           {:.1} ms", elapsed.as_secs_f64() * 1e3);
    Ok(())
}

fn condition(m: &Matrix3<f64>) -> f64 {
    let ev = m.symmetric_eigenvalues();
    ev.max() / ev.min()
}

fn convert(a: ConvertArgs) -> CliResult {
    let doc = read(&a.input, a.skip_unknown)?;
    let problem = build_problem(&doc, &ProblemOptions::default())?;
    write_graph(&a.output, &doc, &problem.values)?;
    eprintln!(
        "wrote {} ({} poses, {} edges)",
        a.output.display(),
        doc.pose_ids().len(),
        doc.edges.len()
    );
    Ok(())
}
