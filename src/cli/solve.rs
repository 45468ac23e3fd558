//! `flatsam solve`: a graph file optimised in batch, optionally from the certified global solve.

pub use super::choices::{LinearSolverChoice, OrderingChoice};
use super::{ms, print_json, read, stage_graph, CliError, CliResult};
use flatsam::io::{GraphFile, Outputs};
use flatsam::problem::{build_problem, pose_graph_only, Init, Problem, ProblemOptions};
use flatsam::robust::{verdicts, RobustMethod, RobustOn, Robustness, Verdict};
use flatsam::solve::{
    solve_global_then_refine, solve_problem, DcsScale, GlobalStart, GncSummary, Method,
};
use flatsam_factors::Chart;
use flatsam_solvers::certify::{GlobalParams, GlobalSolution};
use flatsam_solvers::{IterationRecord, NonlinearParams, SolveReport};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Arguments of `flatsam solve`.
#[derive(clap::Args)]
pub struct SolveArgs {
    /// Input graph (.g2o, or TORO .graph).
    pub input: PathBuf,
    /// Write the solved graph here (g2o, or TORO for .graph; `-` for standard output),
    /// atomically.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "lm")]
    pub optimizer: Method,
    #[command(flatten)]
    pub robust: RobustArgs,
    #[command(flatten)]
    pub rerun: super::recording::RerunArgs,
    #[arg(long, default_value_t = 100)]
    pub max_iterations: usize,
    /// Stop when an iteration lowers the error by less than this fraction.
    #[arg(long, default_value_t = 1e-5)]
    pub rel_tol: f64,
    /// Stop when an iteration lowers the error by less than this.
    #[arg(long, default_value_t = 1e-5)]
    pub abs_tol: f64,
    /// Also stop when the quadratic model predicted the last step's decrease to within the
    /// tolerances (`NonlinearParams::model_convergence`): saves the final, confirming iteration,
    /// one factorisation, which on large graphs is most of an iteration's cost.
    #[arg(long)]
    pub model_convergence: bool,
    /// The chart of the between residual: log (Log(z⁻¹ xi⁻¹ xj) in se(2), as GTSAM) or g2o
    /// ((x, y, wrapped θ) of the error pose, as g2o).
    #[arg(long, value_enum, default_value = "log")]
    pub chart: Chart,
    /// Initial estimate: best (the chordal estimate, unless the file's vertices are a better
    /// start and already explain the measurements; see `Init::Best`), auto (the file's vertices
    /// if it has any, else the spanning tree), vertices, tree, chordal or lago (pose graphs).
    #[arg(long, value_enum, default_value = "best")]
    pub init: Init,
    /// Elimination ordering: auto (AMD, or on graphs of 20,000 variables or more whichever of AMD
    /// and nested dissection factorises in fewer flops), amd, nd (METIS nested dissection) or
    /// natural (key order).
    #[arg(long, value_enum, default_value = "auto")]
    pub ordering: OrderingChoice,
    /// Linear solver: auto (sparse Cholesky, or on graphs of 600,000 unknowns or more conjugate
    /// gradients preconditioned by smoothed-aggregation multigrid), cholesky or multigrid.
    #[arg(long, value_enum, default_value = "auto")]
    pub linear_solver: LinearSolverChoice,
    /// Skip lines with unknown tags instead of failing.
    #[arg(long)]
    pub skip_unknown: bool,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No per-iteration progress on stderr.
    #[arg(short, long)]
    pub quiet: bool,
    /// Global solve first (Riemannian staircase on the relaxation from the chordal initialisation,
    /// or from --init when given; certified), then refine in the full cost.
    #[arg(long)]
    pub global: bool,
}

/// The choice of a robust method, shared by `solve` and `slam`.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct RobustArgs {
    /// Doubt the edges of --robust-on, for graphs that may hold wrong loop closures: an
    /// M-estimator kernel, max-mixture, graduated non-convexity (gnc: truncated least squares,
    /// gnc-gm: Geman-McClure) or switchable constraints. The edges judged outliers are listed;
    /// the errors reported are the robust cost.
    #[arg(long, value_enum)]
    pub robust: Option<RobustMethod>,
    /// The edges --robust doubts: loops (pose edges between non-consecutive ids) or all.
    #[arg(long, value_enum, default_value = "loops")]
    pub robust_on: RobustOn,
    /// The method's width: a kernel's in whitened units (default 1; dcs: Φ, by default read off
    /// the graph, max(1, c̄² · χ²/dof) from a first solve at Φ = 1);
    /// gnc's family-wise inlier probability (0.99), or from 1 up its χ² threshold c̄²;
    /// max-mixture's null weight (0.01); switchable's switch prior σ (1/c̄).
    #[arg(long)]
    pub robust_width: Option<f64>,
}

impl RobustArgs {
    /// The robustness chosen, if any.
    pub fn robustness(&self) -> Result<Option<Robustness>, CliError> {
        let Some(m) = self.robust else {
            if self.robust_width.is_some() {
                return Err(CliError::input("--robust-width needs --robust"));
            }
            return Ok(None);
        };
        Robustness::new(m, self.robust_on, self.robust_width)
            .map(Some)
            .ok_or_else(|| {
                CliError::input(format!(
                    "--robust-width {} is out of range for {}",
                    self.robust_width.unwrap_or(f64::NAN),
                    m.as_str()
                ))
            })
    }
}

/// What `solve --json` prints.
#[derive(serde::Serialize)]
struct Report<'a> {
    input: String,
    poses: usize,
    points: usize,
    edges: usize,
    lines: usize,
    pose_edges: usize,
    point_edges: usize,
    line_edges: usize,
    skipped: &'a std::collections::BTreeMap<String, usize>,
    components: usize,
    init: &'static str,
    fixed: Vec<String>,
    notes: &'a [String],
    optimizer: &'static str,
    chart: &'static str,
    initial_chi2: f64,
    final_chi2: f64,
    converged: bool,
    #[serde(flatten)]
    solve: &'a SolveReport,
    #[serde(serialize_with = "super::seconds")]
    load_seconds: Duration,
    #[serde(serialize_with = "super::seconds")]
    solve_seconds: Duration,
    #[serde(serialize_with = "super::seconds")]
    write_seconds: Duration,
    output: Option<String>,
    global: Option<&'a GlobalSolution>,
    #[serde(skip_serializing_if = "Option::is_none")]
    robust: Option<RobustReport<'a>>,
}

/// The robust part of `solve --json`.
#[derive(serde::Serialize)]
struct RobustReport<'a> {
    method: &'static str,
    on: &'static str,
    width: f64,
    doubted: usize,
    outliers: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    gnc: Option<GncSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    dcs_scale: Option<DcsScale>,
    /// Every doubted edge with its verdict.
    edges: &'a [Verdict],
}

fn chart_name(c: Chart) -> &'static str {
    match c {
        Chart::Log => "log",
        Chart::G2o => "g2o",
    }
}

/// Run `flatsam solve`.
pub fn run(a: SolveArgs) -> CliResult {
    let t0 = Instant::now();
    let mut outputs = Outputs::new();
    outputs.input(&a.input);
    if let Some(o) = &a.output {
        if a.json && Outputs::is_stdout(o) {
            return Err(CliError::input(
                "-o - and --json both write to standard output",
            ));
        }
        outputs.output(o)?;
    }
    let recording = a.rerun.open("flatsam solve", &mut outputs)?;
    let doc = read(&a.input, a.skip_unknown)?;
    let mut popts = ProblemOptions::default();
    popts.chart = a.chart;
    popts.init = a.init;
    popts.robust = a.robust.robustness()?;
    let problem = build_problem(&doc, &popts)?;
    let load = t0.elapsed();
    let params = nonlinear_params(&a);
    let chatty = !a.quiet && !a.json;
    if chatty {
        for n in &problem.notes {
            eprintln!("note: {n}");
        }
    }
    let t1 = Instant::now();
    let Solved {
        values,
        report,
        global,
        gnc,
        dcs_scale,
    } = optimize(&a, &doc, &problem, params, chatty)?;
    let solve_time = t1.elapsed();
    let verdicts = problem
        .robust
        .as_ref()
        .map(|_| verdicts(&problem, &doc.edges, &values, a.chart));
    let t2 = Instant::now();
    if let Some(r) = recording {
        r.record_solve(&doc, &problem.values, &values, &report, &mut outputs)?;
    }
    if let Some(out) = &a.output {
        stage_graph(&mut outputs, out, &doc, &values)?;
    }
    outputs.commit()?;
    let write_time = t2.elapsed();
    let report = Report {
        input: a.input.display().to_string(),
        poses: doc.pose_ids().len(),
        points: doc.point_ids().len(),
        lines: doc.line_ids().len(),
        edges: doc.edges.len(),
        pose_edges: doc.pose_edge_count(),
        point_edges: doc.point_edge_count(),
        line_edges: doc.line_edge_count(),
        skipped: &doc.skipped,
        components: problem.components.len(),
        init: problem.init.as_str(),
        fixed: problem.fixed.iter().map(|k| k.to_string()).collect(),
        notes: &problem.notes,
        optimizer: a.optimizer.as_str(),
        chart: chart_name(a.chart),
        initial_chi2: 2.0 * report.initial_error,
        final_chi2: 2.0 * report.final_error,
        converged: report.stop_reason.converged(),
        solve: &report,
        load_seconds: load,
        solve_seconds: solve_time,
        write_seconds: write_time,
        output: a.output.as_ref().map(|p| p.display().to_string()),
        global: global.as_ref(),
        robust: robust_report(&problem, verdicts.as_deref(), gnc, dcs_scale),
    };
    if a.json {
        print_json(&report)
    } else {
        // with the graph on standard output, the report goes to standard error
        let to_stdout = !a.output.as_deref().is_some_and(Outputs::is_stdout);
        if to_stdout {
            print_report(&mut std::io::stdout().lock(), &report, &doc, &problem)?;
        } else {
            print_report(&mut std::io::stderr().lock(), &report, &doc, &problem)?;
        }
        Ok(())
    }
}

/// The optimizer's parameters from the command line.
fn nonlinear_params(a: &SolveArgs) -> NonlinearParams {
    let mut params = NonlinearParams::default();
    params.max_iterations = a.max_iterations;
    params.relative_tolerance = a.rel_tol;
    params.absolute_tolerance = a.abs_tol;
    params.ordering = a.ordering.ordering();
    params.linear_solver = a.linear_solver.solver();
    params.model_convergence = a.model_convergence;
    params
}

/// What the solve found.
struct Solved {
    values: flatsam_factors::Values,
    report: SolveReport,
    global: Option<GlobalSolution>,
    gnc: Option<GncSummary>,
    dcs_scale: Option<DcsScale>,
}

/// The solve `a` asks for: from the certified global solve (`--global`), or by the optimizer
/// from the problem's start.
fn optimize(
    a: &SolveArgs,
    doc: &GraphFile,
    problem: &Problem,
    params: NonlinearParams,
    chatty: bool,
) -> Result<Solved, CliError> {
    let progress = |r: &IterationRecord| {
        if !a.quiet {
            print_iteration(a.optimizer, r);
        }
    };
    if !a.global {
        let s = solve_problem(problem, a.optimizer, params, progress)?;
        return Ok(Solved {
            values: s.values,
            report: s.report,
            global: None,
            gnc: s.gnc,
            dcs_scale: s.dcs,
        });
    }
    let g = pose_graph_only(doc)?;
    let start = match a.init {
        Init::Auto | Init::Best => GlobalStart::Chordal,
        _ => GlobalStart::Initial,
    };
    let run = solve_global_then_refine(
        problem,
        &g,
        start,
        &GlobalParams::default(),
        a.optimizer,
        params,
        progress,
    )?;
    if chatty {
        print_global(&run.global);
    }
    Ok(Solved {
        values: run.values,
        report: run.report,
        global: Some(run.global),
        gnc: None,
        dcs_scale: None,
    })
}

/// The robust method's part of the report, with every doubted edge's verdict.
fn robust_report<'a>(
    problem: &Problem,
    verdicts: Option<&'a [Verdict]>,
    gnc: Option<GncSummary>,
    dcs_scale: Option<DcsScale>,
) -> Option<RobustReport<'a>> {
    problem
        .robust
        .as_ref()
        .zip(verdicts)
        .map(|(r, v)| RobustReport {
            method: r.method.as_str(),
            on: match r.on {
                RobustOn::Loops => "loops",
                RobustOn::All => "all",
            },
            width: r.width(),
            doubted: v.len(),
            outliers: v.iter().filter(|v| v.outlier).count(),
            gnc,
            dcs_scale,
            edges: v,
        })
}

fn print_iteration(method: Method, r: &IterationRecord) {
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

fn print_global(sol: &GlobalSolution) {
    eprintln!(
        "global: rank {}, relaxed cost {:.10e}, {} (gap {:.3e}), {:.1} ms (verification {:.1} ms)",
        sol.rank,
        sol.certificate.relaxed_cost,
        if sol.certificate.certified {
            "certified"
        } else {
            "not certified"
        },
        sol.certificate.duality_gap,
        ms(sol.time),
        ms(sol.verify_time)
    );
}

fn print_report(
    w: &mut dyn Write,
    r: &Report,
    doc: &GraphFile,
    problem: &Problem,
) -> std::io::Result<()> {
    writeln!(w, "input       {}", r.input)?;
    writeln!(
        w,
        "graph       {} poses, {} points, {} lines, {} edges ({} pose-pose, {} pose-point, {} pose-line), {} component(s)",
        r.poses, r.points, r.lines, r.edges, r.pose_edges, r.point_edges, r.line_edges, r.components
    )?;
    for (tag, n) in &doc.skipped {
        writeln!(w, "skipped     {n} line(s) tagged {tag}")?;
    }
    writeln!(w, "init        {}", problem.init.as_str())?;
    writeln!(w, "fixed       {}", super::abbreviated(&r.fixed, 12))?;
    writeln!(w, "optimizer   {} (chart {})", r.optimizer, r.chart)?;
    let s = r.solve;
    writeln!(
        w,
        "initial     error {:.10e}   chi2 {:.10e}",
        s.initial_error, r.initial_chi2
    )?;
    writeln!(
        w,
        "final       error {:.10e}   chi2 {:.10e}",
        s.final_error, r.final_chi2
    )?;
    writeln!(w, "iterations  {} (stop: {})", s.iterations, s.stop_reason)?;
    if s.rank_deficient || !s.unconstrained.is_empty() {
        let u: Vec<String> = s.unconstrained.iter().map(|k| k.to_string()).collect();
        writeln!(
            w,
            "warning     the system is rank deficient; unconstrained variables: {}",
            if u.is_empty() {
                "(a direction spanning several variables)".to_string()
            } else {
                u.join(" ")
            }
        )?;
    }
    if let Some(it) = &s.iterative {
        writeln!(
            w,
            "linear      multigrid-preconditioned CG: {} solves, {} iterations (at most {}), {} hierarchies of levels {:?}{}",
            it.solves,
            it.iterations,
            it.max_iterations,
            it.hierarchies,
            it.levels,
            if it.unconverged > 0 {
                format!(", {} unconverged", it.unconverged)
            } else {
                String::new()
            }
        )?;
    }
    let t = &s.timings;
    writeln!(
        w,
        "time        load {:.1} ms, solve {:.1} ms (setup {:.1}, linearize {:.1}, assemble {:.1}, factorize {:.1}, solve {:.1}, evaluate {:.1}), write {:.1} ms",
        ms(r.load_seconds),
        ms(r.solve_seconds),
        ms(t.setup),
        ms(t.linearize),
        ms(t.assemble),
        ms(t.factorize),
        ms(t.solve),
        ms(t.evaluate),
        ms(r.write_seconds)
    )?;
    if let Some(rr) = &r.robust {
        print_robust(w, rr)?;
    }
    if let Some(o) = &r.output {
        writeln!(w, "wrote       {o}")?;
    }
    Ok(())
}

fn print_robust(w: &mut dyn Write, r: &RobustReport) -> std::io::Result<()> {
    write!(
        w,
        "robust      {} on {} (width {}): {} doubted edges, {} judged outliers",
        r.method, r.on, r.width, r.doubted, r.outliers
    )?;
    match &r.gnc {
        Some(g) => writeln!(
            w,
            "; {} GNC steps, {} iterations ({})",
            g.steps,
            g.inner_iterations,
            g.stop.as_str()
        )?,
        None => match &r.dcs_scale {
            Some(d) => writeln!(
                w,
                "; chi2/dof {:.3} at Phi = 1: Phi = {:.3}, from the {} start",
                d.chi2_per_dof,
                d.phi,
                d.start.as_str()
            )?,
            None => writeln!(w)?,
        },
    }
    for v in r.edges.iter().filter(|v| v.outlier) {
        write!(w, "{}", outlier_line(v))?;
        match v.switch {
            Some(s) => writeln!(w, "  switch {s:.4}")?,
            None => writeln!(w)?,
        }
    }
    Ok(())
}

/// The report line of an edge judged an outlier (without its switch), shared with `online`.
pub(super) fn outlier_line(v: &Verdict) -> String {
    format!(
        "outlier     line {}: {} -> {}  chi2 {:.4e}  weight {:.3e}",
        v.line, v.from, v.to, v.chi2, v.weight
    )
}
