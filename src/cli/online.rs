//! `flatsam online`: a graph file replayed pose by pose through the fixed-lag window.

use super::{print_json, read, stage_graph, CliError, CliResult};
use flatsam::io::Outputs;
use flatsam::online::{replay_with, OnlineOptions, OnlineReport};
use flatsam::problem::{build_problem, ProblemOptions};
use flatsam::render::Picture;
use flatsam::robust::RobustMethod;
use flatsam_factors::Chart;
use flatsam_solvers::WindowOptimizer;
use std::path::PathBuf;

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
    /// huber, cauchy, tukey, geman-mcclure; gnc and switchable need the whole graph at once).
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
    popts.robust = a.robust.robustness()?;
    if let Some(r) = &popts.robust {
        if matches!(
            r.method,
            RobustMethod::Gnc | RobustMethod::GncGm | RobustMethod::Switchable
        ) {
            return Err(CliError::input(format!(
                "online takes the kernel methods (dcs, max-mixture, huber, cauchy, tukey, \
                 geman-mcclure); {} needs the whole graph at once: use solve",
                r.method.as_str()
            )));
        }
    }
    let problem = build_problem(&doc, &popts)?;
    let mut opts = OnlineOptions::default();
    opts.window = a.window;
    opts.global_every = a.global_every;
    opts.global_thread = a.global_thread;
    opts.iterations = a.window_iterations;
    opts.optimizer = a.optimizer;
    opts.chart = a.chart;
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
    let r = &run.report;
    if let Some(out) = &a.output {
        stage_graph(&mut outputs, out, &doc, &run.estimate)?;
    }
    if let Some(r) = recording {
        r.picture(
            &Picture::of_values(&doc, &run.estimate),
            doc.pose_ids().len() as i64,
        )?;
        r.finish(&mut outputs)?;
    }
    if let Some(path) = &a.latencies {
        outputs.stage(path, |w| {
            writeln!(w, "# pose\twall_seconds\tcpu_seconds\titerations")?;
            for u in &r.updates {
                let (wall, cpu) = (u.wall.as_secs_f64(), u.cpu.as_secs_f64());
                writeln!(w, "{}\t{wall:.9}\t{cpu:.9}\t{}", u.pose, u.iterations)?;
            }
            Ok(())
        })?;
    }
    outputs.commit()?;
    if a.json {
        return print_json(&Report {
            input: a.input.display().to_string(),
            mode: "online",
            report: r,
            output: a.output.as_ref().map(|p| p.display().to_string()),
        });
    }
    let mut text: Vec<String> = vec![format!("input       {}", a.input.display())];
    text.extend(r.lines());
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
