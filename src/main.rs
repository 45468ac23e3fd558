//! The `flatsam` command line: argument definitions here, one module per command in `cli/`.

pub(crate) use clap::{Parser, Subcommand, ValueEnum};
pub(crate) use flatsam::io::{
    read_graph, write_atomically, write_g2o, write_toro, EdgeKind, Format, GraphFile, ReadOptions,
};
pub(crate) use flatsam::problem::{
    build_problem, first_pose, planar_pose_graph, Init, Problem, ProblemOptions,
};
pub(crate) use flatsam::solve::{optimize, Method};
pub(crate) use flatsam_factors::nalgebra::Matrix3;
pub(crate) use flatsam_factors::Chart;
pub(crate) use flatsam_factors::Pose2;
pub(crate) use flatsam_factors::RobustKernel;
pub(crate) use flatsam_solvers::certify::{
    chordal_initialization, solve_global, verify, Certificate, CertifyParams, GlobalParams,
    GlobalSolution,
};
pub(crate) use flatsam_solvers::{NonlinearParams, SolveReport};
pub(crate) use serde_json::json;
pub(crate) use std::collections::BTreeMap;
pub(crate) use std::path::{Path, PathBuf};
pub(crate) use std::process::ExitCode;
pub(crate) use std::time::Instant;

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
    /// Describe a laser log (CARMEN .clf/.log, optionally gzipped, or ROS 2 .mcap): scans, beams,
    /// odometry, anomalies.
    LogInfo(LogInfoArgs),
    /// Turn a laser log into a pose graph of keyframes with odometry and scan-match edges.
    ScanOdometry(ScanOdometryArgs),
    /// Score a time-stamped trajectory against relations (Kümmerle et al. 2009 metric).
    Eval(EvalArgs),
}

#[derive(Clone, Copy, ValueEnum)]
enum OptimizerArg {
    Lm,
    Gn,
    Dogleg,
}

#[derive(Clone, Copy, ValueEnum)]
enum RobustArg {
    Huber,
    Cauchy,
    Tukey,
    GemanMcclure,
    Dcs,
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
    /// A robust kernel on every edge, for graphs that may hold wrong measurements (the errors
    /// reported are then the robust loss).
    #[arg(long, value_enum)]
    robust: Option<RobustArg>,
    /// The kernel's width, in whitened residual units (standard deviations).
    #[arg(long, default_value_t = 1.0)]
    robust_width: f64,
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
    /// With --online: solve the global graph on a background thread while the updates go on.
    #[arg(long, requires = "online")]
    global_thread: bool,
    /// With --online: at most this many iterations per update (the optimizer is --optimizer:
    /// lm or gn).
    #[arg(long, default_value_t = 3, requires = "online")]
    window_iterations: usize,
    /// With --online: write every update's latency here (tab-separated: pose id, wall-clock and
    /// CPU seconds, iterations), atomically.
    #[arg(long, requires = "online")]
    latencies: Option<PathBuf>,
}

mod cli;
pub(crate) use cli::certify::certify;
pub(crate) use cli::eval::eval;
pub(crate) use cli::info::{convert, info};
pub(crate) use cli::log_info::log_info;
pub(crate) use cli::scan_odometry::scan_odometry;
pub(crate) use cli::solve::solve;

#[derive(clap::Args)]
struct LogInfoArgs {
    /// The log: CARMEN text (.clf, .log, optionally .gz) or a ROS 2 MCAP bag (.mcap).
    log: PathBuf,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    json: bool,
    /// Skip malformed records (counted) instead of failing.
    #[arg(long)]
    lenient: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum MatcherArg {
    /// Pfister's weighted scan matching.
    Wlsm,
    /// Point-to-line ICP.
    Icp,
}

#[derive(clap::Args)]
struct ScanOdometryArgs {
    /// The log (CARMEN .clf/.log, optionally gzipped, or ROS 2 .mcap).
    log: PathBuf,
    /// Write the keyframe graph here (g2o), atomically.
    #[arg(short, long)]
    output: PathBuf,
    /// Write the keyframe stamps here (default: the output with the extension .stamps).
    #[arg(long)]
    stamps: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = MatcherArg::Wlsm)]
    matcher: MatcherArg,
    /// A new keyframe after this much travel (metres) ...
    #[arg(long, default_value_t = 0.5)]
    keyframe_distance: f64,
    /// ... or this much turning (radians).
    #[arg(long, default_value_t = 0.5)]
    keyframe_rotation: f64,
    /// Make the scans at these stamps keyframes too: a relations file (`t1 t2 ...` per line),
    /// so an evaluation finds a pose at each relation's ends.
    #[arg(long)]
    keyframes_at: Option<PathBuf>,
    /// Laser range noise (metres) and bearing noise (degrees).
    #[arg(long, default_value_t = 0.01)]
    sigma_range: f64,
    #[arg(long, default_value_t = 0.1)]
    sigma_bearing_deg: f64,
    /// Drop matches whose squared Mahalanobis distance from the odometry exceeds this.
    #[arg(long, default_value_t = 100.0)]
    max_disagreement: f64,
    /// Also match each keyframe against this many keyframes before the previous one.
    #[arg(long, default_value_t = 10)]
    extra_neighbors: usize,
    /// For logs with wheel encoder counts instead of odometry poses (tinySLAM): the wheel radius
    /// (metres), the axle length (metres) and the encoder ticks per wheel revolution.
    #[arg(long, requires_all = ["axle_length", "ticks_per_rev"])]
    wheel_radius: Option<f64>,
    #[arg(long)]
    axle_length: Option<f64>,
    #[arg(long)]
    ticks_per_rev: Option<f64>,
    /// Skip malformed log records instead of failing.
    #[arg(long)]
    lenient: bool,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct EvalArgs {
    /// The trajectory: `t x y theta` text, or a .g2o file (with --stamps).
    trajectory: PathBuf,
    /// The relations: `t1 t2 x y z roll pitch yaw` per line.
    relations: PathBuf,
    /// For a .g2o trajectory: `<vertex id> <timestamp>` per line (default: the trajectory with the
    /// extension .stamps, if it exists).
    #[arg(long)]
    stamps: Option<PathBuf>,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    json: bool,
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
        // these two print their own errors and exit with code 2 on bad input
        Command::LogInfo(a) => return log_info(a),
        Command::Eval(a) => return eval(a),
        Command::ScanOdometry(a) => scan_odometry(a),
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
