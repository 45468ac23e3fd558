//! `flatsam online`: a graph file replayed pose by pose through the fixed-lag window.

use super::{print_json, read, stage_graph, CliResult};
use flatsam::io::Outputs;
use flatsam::judge::{judge_from, needs_whole_graph, Judged};
use flatsam::online::{replay_with, OnlineOptions, OnlineReport};
use flatsam::problem::{build_problem, ProblemOptions};
use flatsam::render::Picture;
use flatsam::robust::{RobustMethod, Robustness, Verdict};
use flatsam::solve::GncSummary;
use flatsam_factors::Chart;
use flatsam_solvers::WindowOptimizer;
use std::path::{Path, PathBuf};

/// Arguments of `flatsam online`.
#[derive(clap::Args)]
pub struct OnlineArgs {
    /// Input graph (.g2o, or TORO .graph).
    pub input: PathBuf,
    /// Write the whole estimated trajectory here (g2o, or TORO for .graph; `-` for standard
    /// output), atomically.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// The window's lag, in poses.
    #[arg(long, default_value_t = 100)]
    pub window: usize,
    /// Re-solve the global graph at most every N poses (when a loop closure is pending).
    #[arg(long, default_value_t = 100)]
    pub global_every: usize,
    /// Solve the global graph on a background thread while the updates go on.
    #[arg(long)]
    pub global_thread: bool,
    /// At most this many iterations per update.
    #[arg(long, default_value_t = 3)]
    pub window_iterations: usize,
    /// The optimizer of each update: lm or gn.
    #[arg(long, value_enum, default_value = "lm")]
    pub optimizer: WindowOptimizer,
    /// The chart of the between residual (log or g2o).
    #[arg(long, value_enum, default_value = "log")]
    pub chart: Chart,
    /// Write every update's latency here (tab-separated: pose id, wall-clock and CPU seconds,
    /// iterations), atomically.
    #[arg(long)]
    pub latencies: Option<PathBuf>,
    /// Skip lines with unknown tags instead of failing.
    #[arg(long)]
    pub skip_unknown: bool,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// A kernel on the doubted edges in the window and its global solves (dcs, max-mixture,
    /// huber, cauchy, tukey, geman-mcclure); gnc, gnc-gm and switchable need the whole graph at
    /// once: the window holds dcs, and the method runs over the whole graph from the replay's
    /// estimate, its verdicts listed.
    #[command(flatten)]
    pub robust: super::solve::RobustArgs,
    /// No progress on stderr.
    #[arg(short, long)]
    pub quiet: bool,
    #[command(flatten)]
    pub rerun: super::recording::RerunArgs,
}

/// What `online --json` prints.
#[derive(serde::Serialize)]
struct Report<'a> {
    input: String,
    mode: &'static str,
    #[serde(flatten)]
    report: &'a OnlineReport,
    output: Option<String>,
    /// The whole-graph method after the replay (gnc, gnc-gm, switchable).
    #[serde(skip_serializing_if = "Option::is_none")]
    robust: Option<WholeGraph<'a>>,
}

/// What the whole-graph method did after the replay.
#[derive(serde::Serialize)]
struct WholeGraph<'a> {
    method: &'static str,
    doubted: usize,
    outliers: usize,
    iterations: usize,
    final_error: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    gnc: Option<GncSummary>,
    seconds: f64,
    /// Every doubted edge with its verdict.
    edges: &'a [Verdict],
}

impl<'a> WholeGraph<'a> {
    fn of(a: &OnlineArgs, j: &'a Judged) -> Self {
        WholeGraph {
            method: a.robust.robust.map_or("", |m| m.as_str()),
            doubted: j.verdicts.len(),
            outliers: j.verdicts.iter().filter(|v| v.outlier).count(),
            iterations: j.report.iterations,
            final_error: j.report.final_error,
            gnc: j.gnc,
            seconds: j.seconds,
            edges: &j.verdicts,
        }
    }
    fn lines(&self) -> Vec<String> {
        let mut l = vec![format!(
            "robust      {} over the whole graph from the replay's estimate: {} doubted edges, \
             {} judged outliers, error {:.10e} ({} iterations, {:.3} s)",
            self.method,
            self.doubted,
            self.outliers,
            self.final_error,
            self.iterations,
            self.seconds
        )];
        l.extend(
            self.edges
                .iter()
                .filter(|v| v.outlier)
                .map(super::solve::outlier_line),
        );
        l
    }
}

/// The replay's options from the command line.
fn online_options(a: &OnlineArgs) -> OnlineOptions {
    let mut opts = OnlineOptions::default();
    opts.window = a.window;
    opts.global_every = a.global_every;
    opts.global_thread = a.global_thread;
    opts.iterations = a.window_iterations;
    opts.optimizer = a.optimizer;
    opts.chart = a.chart;
    opts
}

/// Stage the per-pose update latencies at `path` as a tab-separated table.
fn stage_latencies(outputs: &mut Outputs, path: &Path, r: &OnlineReport) -> CliResult {
    outputs.stage(path, |w| {
        writeln!(w, "# pose\twall_seconds\tcpu_seconds\titerations")?;
        for u in &r.updates {
            let (wall, cpu) = (u.wall.as_secs_f64(), u.cpu.as_secs_f64());
            writeln!(w, "{}\t{wall:.9}\t{cpu:.9}\t{}", u.pose, u.iterations)?;
        }
        Ok(())
    })?;
    Ok(())
}

/// Run `flatsam online`.
pub fn run(a: OnlineArgs) -> CliResult {
    let mut outputs = Outputs::new();
    outputs.input(&a.input);
    for o in [&a.output, &a.latencies].into_iter().flatten() {
        outputs.output(o)?;
    }
    let recording = a.rerun.open("flatsam online", &mut outputs)?;
    let doc = read(&a.input, a.skip_unknown)?;
    let mut popts = ProblemOptions::default();
    popts.chart = a.chart;
    // the methods that need the whole graph run after the replay; the window holds DCS
    let chosen = a.robust.robustness()?;
    let whole = chosen.clone().filter(|r| needs_whole_graph(r.method));
    popts.robust = match &whole {
        Some(r) => Robustness::new(RobustMethod::Dcs, r.on, None),
        None => chosen,
    };
    let problem = build_problem(&doc, &popts)?;
    let opts = online_options(&a);
    let bar = super::progress_bar(
        a.quiet,
        "replay [{bar:40}] {pos}/{len} poses, {elapsed} (eta {eta})",
    );
    let mut logged: CliResult = Ok(());
    let run = replay_with(&doc, &problem, &opts, &mut |s| {
        if let Some(b) = &bar {
            b.set_length(s.total as u64);
            b.set_position(s.done as u64);
        }
        if let (Some(r), Ok(())) = (&recording, &logged) {
            logged = r.window(s.window, s.done);
        }
    })?;
    logged?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let judged = match whole {
        Some(robust) => Some(judge_from(&doc, robust, a.chart, &run.estimate)?),
        None => None,
    };
    let estimate = judged.as_ref().map_or(&run.estimate, |j| &j.values);
    let r = &run.report;
    if let Some(out) = &a.output {
        stage_graph(&mut outputs, out, &doc, estimate)?;
    }
    if let Some(r) = recording {
        r.picture(
            &Picture::of_values(&doc, estimate),
            doc.pose_ids().len() as i64,
        )?;
        r.finish(&mut outputs)?;
    }
    if let Some(path) = &a.latencies {
        stage_latencies(&mut outputs, path, r)?;
    }
    outputs.commit()?;
    if a.json {
        return print_json(&Report {
            input: a.input.display().to_string(),
            mode: "online",
            report: r,
            output: a.output.as_ref().map(|p| p.display().to_string()),
            robust: judged.as_ref().map(|j| WholeGraph::of(&a, j)),
        });
    }
    let mut text: Vec<String> = vec![format!("input       {}", a.input.display())];
    text.extend(r.lines());
    if let Some(j) = &judged {
        text.extend(WholeGraph::of(&a, j).lines());
    }
    if let Some(o) = &a.output {
        text.push(format!("wrote       {}", o.display()));
    }
    let graph_on_stdout = a.output.as_deref().is_some_and(Outputs::is_stdout);
    for l in text {
        if graph_on_stdout {
            eprintln!("{l}");
        } else {
            println!("{l}");
        }
    }
    Ok(())
}
