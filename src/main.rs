//! The `flatsam` command line: one module per command in `cli/`, each with its arguments beside
//! its handler.
//!
//! Exit codes (one policy for every command): 0 on success; 2 when the input or the arguments are
//! at fault (a file that cannot be read or parsed, an invalid option value, an output that would
//! overwrite an input or is not a regular file — clap's usage errors are 2 as well); 1 when the
//! work itself fails (a numerical failure, an output that cannot be written).

mod cli;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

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
    Solve(cli::solve::SolveArgs),
    /// Replay a graph pose by pose through the fixed-lag window and its global pose graph.
    Online(cli::online::OnlineArgs),
    /// Describe a graph file: counts, components, odd edges, ill-conditioned information.
    Info(cli::info::InfoArgs),
    /// Convert between g2o and TORO (the format follows each file's extension: .graph is TORO).
    Convert(cli::info::ConvertArgs),
    /// Tell whether a pose-graph solution is the global optimum of the relaxed cost.
    Certify(cli::certify::CertifyArgs),
    /// Describe a laser log (CARMEN .clf/.log, optionally gzipped, ROS 2 .mcap, DP-SLAM,
    /// tinySLAM): scans, beams, odometry, anomalies.
    LogInfo(cli::log_info::LogInfoArgs),
    /// Turn a laser log into a pose graph of keyframes with odometry and scan-match edges.
    ScanOdometry(cli::scan_odometry::ScanOdometryArgs),
    /// Score a time-stamped trajectory against relations (Kümmerle et al. 2009 metric).
    Eval(cli::eval::EvalArgs),
    /// Map a laser log: keyframes, scan matching, loop closure, the window and its global graph;
    /// writes the keyframe graph, its trajectory, the closures and an occupancy grid.
    Slam(cli::slam::SlamArgs),
    /// Draw one graph, or two side by side, as a PNG or SVG image (poses, sequential edges, loop
    /// closures, landmarks, a scale bar).
    Render(cli::render::RenderArgs),
    /// Train a vocabulary of scan descriptors (for loop closure by appearance) on laser logs.
    Vocabulary(cli::vocabulary::VocabularyArgs),
}

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Solve(a) => cli::solve::run(a),
        Command::Online(a) => cli::online::run(a),
        Command::Info(a) => cli::info::run(a),
        Command::Convert(a) => cli::info::convert(a),
        Command::Certify(a) => cli::certify::run(a),
        Command::LogInfo(a) => cli::log_info::run(a),
        Command::ScanOdometry(a) => cli::scan_odometry::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Slam(a) => cli::slam::run_slam(a),
        Command::Render(a) => cli::render::run(a),
        Command::Vocabulary(a) => cli::vocabulary::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
