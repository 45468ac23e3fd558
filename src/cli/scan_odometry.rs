//! `flatsam scan-odometry`: a laser log into a keyframe pose graph.

use super::{print_json, stage_graph, CliResult};
use flatsam::eval::read_relations;
use flatsam::export::Scene;
use flatsam::io::Outputs;
use flatsam::map::MapParams;
use flatsam::scan_odometry::{
    scan_odometry_with, CountedMatcher, MatcherKind, ScanOdometry, ScanOdometryParams,
};
use flatsam_factors::odometry::{DiffDriveParams, KeyframeSelector};
use flatsam_factors::scan_match::RangeBearingNoise;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `flatsam scan-odometry`.
#[derive(clap::Args)]
pub struct ScanOdometryArgs {
    /// The log (CARMEN .clf/.log, optionally gzipped, ROS 2 .mcap, DP-SLAM, tinySLAM).
    pub log: PathBuf,
    /// Write the keyframe graph here (g2o), atomically.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Write the keyframe stamps here (default: the output with the extension .stamps).
    #[arg(long)]
    pub stamps: Option<PathBuf>,
    /// The scan matcher: wlsm (Pfister's weighted scan matching) or icp (point-to-line ICP).
    #[arg(long, value_enum, default_value = "wlsm")]
    pub matcher: MatcherKind,
    /// A new keyframe after this much travel (metres) ...
    #[arg(long, default_value_t = 0.5)]
    pub keyframe_distance: f64,
    /// ... or this much turning (radians).
    #[arg(long, default_value_t = 0.5)]
    pub keyframe_rotation: f64,
    /// Make the scans at these stamps keyframes too: a relations file (`t1 t2 ...` per line),
    /// so an evaluation finds a pose at each relation's ends.
    #[arg(long)]
    pub keyframes_at: Option<PathBuf>,
    /// Laser range noise (metres).
    #[arg(long, default_value_t = 0.01)]
    pub sigma_range: f64,
    /// Laser bearing noise (degrees).
    #[arg(long, default_value_t = 0.1)]
    pub sigma_bearing_deg: f64,
    /// Drop matches whose squared Mahalanobis distance from the odometry exceeds this.
    #[arg(long, default_value_t = 100.0)]
    pub max_disagreement: f64,
    /// Read the odometry stream at the scans' own stamps, without estimating the offset between
    /// the odometry's clock and the laser's from the matches.
    #[arg(long)]
    pub no_time_offset: bool,
    /// Also match each keyframe against this many keyframes before the previous one.
    #[arg(long, default_value_t = 10)]
    pub extra_neighbors: usize,
    /// The wheels, for logs of encoder counts.
    #[command(flatten)]
    pub wheels: WheelArgs,
    /// Skip malformed log records instead of failing.
    #[arg(long)]
    pub lenient: bool,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress on stderr.
    #[arg(short, long)]
    pub quiet: bool,
    /// Also write the keyframes as a ROS 2 bag (MCAP: their scans, tf, the keyframe path, an
    /// occupancy grid of them) for Foxglove and `ros2 bag`.
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
    #[command(flatten)]
    pub rerun: super::recording::RerunArgs,
}

/// The wheels of a robot whose log records encoder counts instead of odometry poses (tinySLAM).
#[derive(clap::Args)]
pub struct WheelArgs {
    /// For logs with wheel encoder counts instead of odometry poses (tinySLAM): the wheel radius
    /// (metres), ...
    #[arg(long, requires_all = ["axle_length", "ticks_per_rev"])]
    pub wheel_radius: Option<f64>,
    /// ... the axle length (metres) ...
    #[arg(long)]
    pub axle_length: Option<f64>,
    /// ... and the encoder ticks per wheel revolution.
    #[arg(long)]
    pub ticks_per_rev: Option<f64>,
}

impl WheelArgs {
    /// The differential-drive model, when the three values are given.
    pub fn params(&self) -> Option<DiffDriveParams> {
        let (r, b, n) = (self.wheel_radius?, self.axle_length?, self.ticks_per_rev?);
        let mut w = DiffDriveParams::symmetric(r, b);
        w.ticks_per_revolution = Some(n);
        Some(w)
    }
}

/// What `scan-odometry --json` prints.
#[derive(serde::Serialize)]
struct Report {
    log: String,
    duration_seconds: f64,
    keyframes: usize,
    sparse_scans: usize,
    matcher: String,
    matches_used: usize,
    matches_failed: usize,
    matches_rejected: usize,
    extra_matches_used: usize,
    extra_matches_dropped: usize,
    seconds: Seconds,
    real_time_factor: Option<f64>,
    output: String,
    stamps: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    mcap: Option<super::McapReport>,
}

#[derive(serde::Serialize)]
struct Seconds {
    read: f64,
    process: f64,
    prepare: f64,
    #[serde(rename = "match")]
    matching: f64,
    total: f64,
    mean_match_ms: f64,
}

fn front_params(a: &ScanOdometryArgs) -> CliResult<ScanOdometryParams> {
    let mut params = ScanOdometryParams {
        matcher: a.matcher,
        keyframes: KeyframeSelector::new(a.keyframe_distance, a.keyframe_rotation, None)?,
        sensor_noise: RangeBearingNoise::try_new(a.sigma_range, a.sigma_bearing_deg.to_radians())?,
        max_disagreement: a.max_disagreement,
        extra_neighbors: a.extra_neighbors,
        estimate_time_offset: !a.no_time_offset,
        ..ScanOdometryParams::default()
    };
    params.wheels = a.wheels.params();
    if let Some(rel) = &a.keyframes_at {
        params.forced_stamps = read_relations(rel)?
            .iter()
            .flat_map(|r| [r.t1, r.t2])
            .collect();
    }
    Ok(params)
}

/// Scan odometry, counting its matches on a terminal unless `quiet`.
fn match_with_progress(
    log: &flatsam::io::LaserLog,
    params: &ScanOdometryParams,
    quiet: bool,
) -> CliResult<ScanOdometry> {
    let bar = super::progress_bar(quiet, "{spinner} {msg} ({elapsed})");
    let on_match = |n: usize| {
        if let Some(b) = &bar {
            b.set_message(format!("scan matches made: {n}"));
        }
    };
    let matcher = params.matcher.build();
    let counted = CountedMatcher::new(matcher.as_ref(), &on_match);
    let so = scan_odometry_with(log, params, &counted, params.matcher.name())?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    Ok(so)
}

/// Run `flatsam scan-odometry`.
pub fn run(a: ScanOdometryArgs) -> CliResult {
    let t0 = Instant::now();
    let stamps = a
        .stamps
        .clone()
        .unwrap_or_else(|| a.output.with_extension("stamps"));
    let mut outputs = Outputs::new();
    outputs.input(&a.log);
    if let Some(r) = &a.keyframes_at {
        outputs.input(r);
    }
    outputs.output(&a.output)?;
    outputs.output(&stamps)?;
    if let Some(p) = &a.mcap {
        super::check_mcap_output(p)?;
        outputs.output(p)?;
    }
    let recording = a.rerun.open("flatsam scan-odometry", &mut outputs)?;
    let params = front_params(&a)?;
    let log = super::read_log(&a.log, a.lenient, a.quiet)?;
    let read_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let so = match_with_progress(&log, &params, a.quiet)?;
    let process_seconds = t1.elapsed().as_secs_f64();
    let graph = so.pose_graph();
    let doc = graph.document(&a.output.display().to_string());
    outputs.stage(&stamps, |w| w.write_all(graph.stamps_text().as_bytes()))?;
    stage_graph(&mut outputs, &a.output, &doc, graph.values())?;
    let scene = (a.mcap.is_some() || recording.is_some())
        .then(|| Scene::of_scan_odometry(&log, &so, &graph, &MapParams::default()));
    let mcap = match (&a.mcap, &scene) {
        (Some(p), Some(scene)) => Some(super::stage_mcap(&mut outputs, p, scene)?),
        _ => None,
    };
    if let (Some(r), Some(scene)) = (recording, &scene) {
        r.record_scene(scene, &[], &mut outputs)?;
    }
    outputs.commit()?;
    let total = t0.elapsed().as_secs_f64();
    let duration = log.duration();
    let report = Report {
        log: log.source.clone(),
        duration_seconds: duration,
        keyframes: so.keyframes.len(),
        sparse_scans: so.sparse_scans,
        matcher: so.matcher.clone(),
        matches_used: so.used_matches(),
        matches_failed: so.failed_matches(),
        matches_rejected: so.rejected_matches(),
        extra_matches_used: so.extra.len(),
        extra_matches_dropped: so.extra_dropped,
        seconds: Seconds {
            read: read_seconds,
            process: process_seconds,
            prepare: so.prepare_seconds,
            matching: so.match_seconds,
            total,
            mean_match_ms: 1e3 * so.match_seconds / so.links.len().max(1) as f64,
        },
        real_time_factor: (!log.synthetic_stamps).then(|| duration / total),
        output: a.output.display().to_string(),
        stamps: stamps.display().to_string(),
        mcap,
    };
    if a.json {
        return print_json(&report);
    }
    print_text(&report, &so, log.scans.len());
    if let (Some(p), Some(m)) = (&a.mcap, &report.mcap) {
        println!("wrote {} ({})", p.display(), m.describe());
    }
    Ok(())
}

fn print_text(r: &Report, so: &ScanOdometry, scans: usize) {
    println!(
        "log: {} ({scans} scans over {:.1} s)",
        r.log, r.duration_seconds
    );
    println!(
        "keyframes: {} ({} scans too sparse to use)",
        r.keyframes, r.sparse_scans
    );
    println!(
        "matcher: {}; matches used {}, failed {}, rejected against odometry {}",
        so.matcher, r.matches_used, r.matches_failed, r.matches_rejected
    );
    println!(
        "matches to earlier keyframes: used {}, dropped {}",
        r.extra_matches_used, r.extra_matches_dropped
    );
    let speed = match r.real_time_factor {
        None => "the log has no timestamps".to_string(),
        Some(f) => format!("{f:.0}x real time"),
    };
    let s = &r.seconds;
    println!(
        "time: read {:.2} s, prepare {:.2} s, match {:.2} s, total {:.2} s ({speed})",
        s.read, s.prepare, s.matching, s.total
    );
    println!("wrote {} and {}", r.output, r.stamps);
}
