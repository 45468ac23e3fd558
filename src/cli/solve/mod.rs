//! `flatsam solve`: a graph file optimised in batch, optionally from the certified global solve.

pub use super::choices::{LinearSolverChoice, OrderingChoice};
mod report;

use super::{print_json, read, stage_graph, CliError, CliResult};
use flatsam::io::{GraphFile, Outputs};
use flatsam::problem::{build_problem, pose_graph_only, Init, Problem, ProblemOptions};
use flatsam::robust::{verdicts, RobustMethod, RobustOn, Robustness};
use flatsam::solve::{
    solve_global_then_refine, solve_problem, DcsScale, GlobalStart, GncSummary, Method,
};
use flatsam_factors::Chart;
use flatsam_solvers::certify::{GlobalParams, GlobalSolution};
use flatsam_solvers::{IterationRecord, NonlinearParams, SolveReport};
pub(in crate::cli) use report::outlier_line;
use report::{print_global, print_iteration, print_report, robust_report, Report};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `flatsam solve`.
#[derive(clap::Args)]
pub struct SolveArgs {
    /// Input graph (.g2o, or TORO .graph).
    pub input: PathBuf,
    /// Write the solved graph here (g2o, or TORO for .graph; `-` for standard output),
    /// atomically.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// The optimizer: auto (Gauss-Newton's full steps on a nonmonotone rule, then
    /// Levenberg-Marquardt from the best estimate if they fail), lm, gn or dogleg.
    #[arg(long, value_enum, default_value = "auto")]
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
