//! `flatsam slam`: a raw laser log into a map.

mod text;

use super::{print_json, stage_graph, CliResult};
use flatsam::export::Scene;
use flatsam::io::LaserLog;
use flatsam::io::Outputs;
use flatsam::render::{render, ImageFormat, RenderError, RenderParams};
use flatsam::scan_odometry::MatcherKind;
use flatsam::slam::lines::{ExtractorChoice, LineParams};
use flatsam::slam::{run, Progress, Slam, SlamParams, SlamReport};
use flatsam_factors::loop_closure::Vocabulary;
use flatsam_factors::odometry::KeyframeSelector;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use text::print_text;

/// Arguments of `flatsam slam`.
#[derive(clap::Args)]
pub struct SlamArgs {
    /// The log (CARMEN .clf/.log, optionally gzipped, ROS 2 .mcap, DP-SLAM, tinySLAM).
    pub log: PathBuf,
    /// The keyframe graph (g2o). Beside it, with the same stem: `.stamps` (vertex stamps),
    /// `.traj` (`t x y θ`, a pose per scan), `.online.traj` (each keyframe's pose as the window
    /// estimated it when it was the newest), `.closures` (the loop closures), `.pgm` + `.yaml` (the
    /// occupancy grid for ROS map_server), `.png` (the grid as an image) and `.view.png` (the
    /// grid with the keyframes, their sequential edges and the loop closures drawn over it).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The scan matcher: wlsm or icp.
    #[arg(long, value_enum, default_value = "wlsm")]
    pub matcher: MatcherKind,
    /// A vocabulary for candidates from appearance (default: the one flatsam ships).
    #[arg(long)]
    pub vocabulary: Option<PathBuf>,
    /// No candidates from appearance.
    #[arg(long)]
    pub no_appearance: bool,
    /// No candidates from geometry.
    #[arg(long)]
    pub no_geometric: bool,
    /// A new keyframe after this much travel (metres) ...
    #[arg(long, default_value_t = 0.5)]
    pub keyframe_distance: f64,
    /// ... or this much turning (radians).
    #[arg(long, default_value_t = 0.5)]
    pub keyframe_rotation: f64,
    /// The wheels, for logs of encoder counts.
    #[command(flatten)]
    pub wheels: super::scan_odometry::WheelArgs,
    /// Read the odometry stream at the scans' own stamps, without estimating the offset between
    /// the odometry's clock and the laser's from the matches.
    #[arg(long)]
    pub no_time_offset: bool,
    /// Skip malformed log records instead of failing.
    #[arg(long)]
    pub lenient: bool,
    /// Before the final solve, judge the closures and the matches to earlier keyframes by a
    /// robust method over the whole graph, and drop those it finds wrong.
    #[command(flatten)]
    pub robust: super::solve::RobustArgs,
    /// Also write the run as a ROS 2 bag (MCAP: scans, tf, trajectory, keyframes, map) for
    /// Foxglove and `ros2 bag`.
    #[arg(long, value_name = "OUT.mcap")]
    pub mcap: Option<PathBuf>,
    #[command(flatten)]
    pub rerun: super::recording::RerunArgs,
    /// Landmarks beside the pose edges: `lines` extracts line segments from each keyframe's
    /// scan and maps them as line landmarks (written in the graph as `VERTEX_LINE2D` /
    /// `EDGE_SE2_LINE2D`, drawn in the `.view.png`); `none` makes a pose graph only.
    #[arg(long, value_enum, default_value = "lines")]
    pub landmarks: Landmarks,
    /// The line extractor, with `--landmarks lines`.
    #[arg(long, value_enum, default_value = "split-and-merge")]
    pub line_extractor: LineExtractorArg,
    /// After the final solve, refine the keyframes' readings and poses jointly (each reading's
    /// range a variable under the conic-beam sensor model, tied to the surfaces the neighbouring
    /// keyframes see), and write the refined keyframe scans beside the output as a CARMEN log
    /// (`.refined.clf`, ROBOTLASER1 records with the refined poses). The map is drawn from them.
    #[arg(long)]
    pub refine_readings: bool,
    /// With `--refine-readings`: align each keyframe jointly with the N − 1 before and after it.
    #[arg(long, value_name = "N", default_value_t = 5, value_parser = clap::value_parser!(u64).range(2..=50))]
    pub multi_scan: u64,
    /// With `--refine-readings`: also align each keyframe with this many revisits, the keyframes
    /// of other passes whose scans overlap its own most (0: the neighbours in sequence alone).
    #[arg(long, value_name = "N", default_value_t = 4, value_parser = clap::value_parser!(u64).range(0..=50))]
    pub revisits: u64,
    /// After the final solve, match each keyframe with up to N keyframes of other passes whose
    /// scans overlap its own most where no edge joins them yet, and solve again (0: not).
    #[arg(long, value_name = "N", default_value_t = 4, value_parser = clap::value_parser!(u64).range(0..=50))]
    pub revisit_matches: u64,
    /// Multi-scan odometry in the window: align each new keyframe's scan jointly with the N − 1
    /// before it, its readings refined online (range variables tied to the surfaces the other
    /// scans see, marginalised once aligned); the pairwise matches between them go to the map
    /// alone. 0: pairwise matches in the window too.
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=30))]
    pub online_multi_scan: u64,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

/// Landmarks `slam` maps beside the poses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Landmarks {
    /// None: a pose graph.
    None,
    /// Line segments.
    Lines,
}

/// The line extractors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LineExtractorArg {
    /// Split-and-merge.
    SplitAndMerge,
    /// Incremental line tracking.
    Incremental,
}

/// The output paths.
struct Paths {
    graph: PathBuf,
    stamps: PathBuf,
    trajectory: PathBuf,
    online: PathBuf,
    closures: PathBuf,
    pgm: PathBuf,
    yaml: PathBuf,
    png: PathBuf,
    view: PathBuf,
    refined: Option<PathBuf>,
}

impl Paths {
    fn of(output: &Path, refined: bool) -> Paths {
        Paths {
            graph: output.to_path_buf(),
            stamps: output.with_extension("stamps"),
            trajectory: output.with_extension("traj"),
            online: output.with_extension("online.traj"),
            closures: output.with_extension("closures"),
            pgm: output.with_extension("pgm"),
            yaml: output.with_extension("yaml"),
            png: output.with_extension("png"),
            view: output.with_extension("view.png"),
            refined: refined.then(|| output.with_extension("refined.clf")),
        }
    }
    fn all(&self) -> Vec<&PathBuf> {
        let mut v = vec![
            &self.graph,
            &self.stamps,
            &self.trajectory,
            &self.online,
            &self.closures,
            &self.pgm,
            &self.yaml,
            &self.png,
            &self.view,
        ];
        v.extend(self.refined.as_ref());
        v
    }
}

/// What `slam --json` prints.
#[derive(serde::Serialize)]
struct Report<'a> {
    log: String,
    #[serde(flatten)]
    report: &'a SlamReport,
    outputs: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    mcap: Option<super::McapReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rerun: Option<super::recording::RecordingReport>,
}

fn vocabulary(a: &SlamArgs) -> CliResult<Option<Arc<Vocabulary>>> {
    if a.no_appearance {
        return Ok(None);
    }
    let voc = match &a.vocabulary {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| flatsam::io::IoError::Io {
                path: p.clone(),
                source,
            })?;
            Arc::new(
                Vocabulary::from_text(&text, &p.display().to_string())
                    .map_err(|e| super::CliError::input(e.to_string()))?,
            )
        }
        None => flatsam::slam::builtin_vocabulary(),
    };
    Ok(Some(voc))
}

fn slam_params(a: &SlamArgs) -> CliResult<SlamParams> {
    let mut params = SlamParams::default();
    params.front.matcher = a.matcher;
    params.front.keyframes = KeyframeSelector::new(a.keyframe_distance, a.keyframe_rotation, None)?;
    params.loops.geometric = !a.no_geometric;
    params.front.wheels = a.wheels.params();
    params.front.estimate_time_offset = !a.no_time_offset;
    params.robust = a.robust.robustness()?;
    params.lines = (a.landmarks == Landmarks::Lines).then(|| LineParams {
        extractor: match a.line_extractor {
            LineExtractorArg::SplitAndMerge => ExtractorChoice::SplitAndMerge,
            LineExtractorArg::Incremental => ExtractorChoice::Incremental,
        },
        ..LineParams::default()
    });
    match &mut params.revisit_matches {
        Some(o) if a.revisit_matches > 0 => o.per_keyframe = a.revisit_matches as usize,
        _ => params.revisit_matches = None,
    }
    params.refine = a.refine_readings.then(|| flatsam::refine::RefineParams {
        multi_scan: a.multi_scan as usize,
        revisits: a.revisits as usize,
        ..Default::default()
    });
    params.multi_scan =
        (a.online_multi_scan > 0).then(|| flatsam::slam::multiscan::MultiScanParams {
            keyframes: a.online_multi_scan as usize,
            ..Default::default()
        });
    Ok(params)
}

/// The pipeline, with its progress on a terminal unless `quiet`.
fn map_with_progress(
    log: &LaserLog,
    params: &SlamParams,
    voc: Option<Arc<Vocabulary>>,
    quiet: bool,
) -> CliResult<Slam> {
    let bar = super::progress_bar(
        quiet,
        "{msg} [{bar:40}] {pos}/{len} keyframes, {elapsed} (eta {eta})",
    );
    if let Some(b) = &bar {
        b.set_message("front end");
    }
    let progress = |p: Progress| {
        let Some(b) = &bar else { return };
        match p {
            Progress::Matched(n) => b.set_message(format!("front end ({n} matches)")),
            Progress::FrontEnd(n) => {
                b.set_length(n as u64);
                b.set_message("mapping");
            }
            Progress::Keyframe { done, closures, .. } => {
                b.set_position(done as u64);
                b.set_message(format!("mapping ({closures} closures)"));
            }
            Progress::Finishing => b.set_message("final solve and map"),
        }
    };
    let slam = run(log, params, voc, &progress)?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    Ok(slam)
}

/// Run `flatsam slam`.
pub fn run_slam(a: SlamArgs) -> CliResult {
    let paths = Paths::of(&a.output, a.refine_readings);
    if a.output.as_os_str() == "-" {
        return Err(super::CliError::input(
            "slam writes several files beside its output: give a file name, not -",
        ));
    }
    let mut outputs = Outputs::new();
    outputs.input(&a.log);
    for p in paths.all() {
        outputs.output(p)?;
    }
    if let Some(p) = &a.mcap {
        super::check_mcap_output(p)?;
        outputs.output(p)?;
    }
    let params = slam_params(&a)?;
    let recording = a.rerun.open("flatsam slam", &mut outputs)?;
    let voc = vocabulary(&a)?;
    let log = super::read_log(&a.log, a.lenient, a.quiet)?;
    let slam = map_with_progress(&log, &params, voc, a.quiet)?;
    let scene = Scene::of_slam(&log, &slam);
    write_outputs(&mut outputs, &paths, &scene, &slam)?;
    if let (Some(p), Some(r)) = (&paths.refined, &slam.refined_scans) {
        stage_refined_log(&mut outputs, p, &log, &slam, r)?;
    }
    let mcap = match &a.mcap {
        Some(p) => Some(super::stage_mcap(&mut outputs, p, &scene)?),
        None => None,
    };
    let rerun = match recording {
        Some(r) => Some(r.record_scene(&scene, &slam.final_solve.errors, &mut outputs)?),
        None => None,
    };
    outputs.commit()?;
    let mut written: Vec<String> = paths
        .all()
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    written.extend(a.mcap.iter().map(|p| p.display().to_string()));
    let report = Report {
        log: log.source.clone(),
        report: &slam.report,
        outputs: written,
        mcap,
        rerun,
    };
    if a.json {
        return print_json(&report);
    }
    print_text(&slam.report, &paths);
    if let (Some(p), Some(m)) = (&a.mcap, &report.mcap) {
        println!("wrote       {} ({})", p.display(), m.describe());
    }
    if let (Some(p), Some(r)) = (&a.rerun.rerun, &report.rerun) {
        println!("recorded    {p} ({})", r.describe());
    }
    Ok(())
}

fn write_outputs(
    outputs: &mut Outputs,
    paths: &Paths,
    scene: &Scene<'_>,
    slam: &Slam,
) -> CliResult {
    let g = &slam.graph;
    let doc = g.document(&paths.graph.display().to_string());
    stage_graph(outputs, &paths.graph, &doc, g.values())?;
    outputs.stage(&paths.stamps, |w| w.write_all(g.stamps_text().as_bytes()))?;
    let header = "# flatsam trajectory, a pose per scan: t x y theta";
    stage_poses(outputs, &paths.trajectory, header, &slam.trajectory)?;
    let header =
        "# flatsam online estimate, a pose per keyframe when it was the newest: t x y theta";
    stage_poses(outputs, &paths.online, header, &slam.online)?;
    outputs.stage(&paths.closures, |w| {
        writeln!(
            w,
            "# flatsam loop closures: reference current source in_graph score prediction_chi2 x y theta"
        )?;
        for c in &slam.closures {
            let z = &c.closure.measured;
            writeln!(
                w,
                "{} {} {} {} {:.4} {:.3} {:.6} {:.6} {:.6}",
                c.closure.reference,
                c.closure.current,
                c.closure.source.as_str(),
                u8::from(c.added && !c.pruned),
                c.closure.score,
                c.prediction_chi2,
                z.x(),
                z.y(),
                z.theta()
            )?;
        }
        Ok(())
    })?;
    let image = paths
        .pgm
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    outputs.stage(&paths.pgm, |w| w.write_all(&slam.map.to_pgm()))?;
    outputs.stage(&paths.yaml, |w| {
        w.write_all(slam.map.yaml(&image).as_bytes())
    })?;
    let png = slam.map.to_png().map_err(|e| e.to_string())?;
    outputs.stage(&paths.png, |w| w.write_all(&png))?;
    let view = map_view(scene).map_err(|e| e.to_string())?;
    outputs.stage(&paths.view, |w| w.write_all(&view))?;
    Ok(())
}

/// Stamped poses as `t x y θ` text under a header line.
fn stage_poses(
    outputs: &mut Outputs,
    path: &Path,
    header: &str,
    poses: &[(f64, flatsam_factors::Pose2)],
) -> CliResult {
    outputs.stage(path, |w| {
        writeln!(w, "{header}")?;
        for (t, p) in poses {
            writeln!(w, "{t:.6} {:.6} {:.6} {:.6}", p.x(), p.y(), p.theta())?;
        }
        Ok(())
    })?;
    Ok(())
}

/// The refined keyframe scans with their refined poses, as a CARMEN log.
fn stage_refined_log(
    outputs: &mut Outputs,
    path: &Path,
    log: &LaserLog,
    slam: &Slam,
    refined: &[flatsam_factors::LaserScan],
) -> CliResult {
    let what = format!(
        "flatsam slam --refine-readings: the keyframes of {} with refined ranges and poses",
        log.source
    );
    let records = slam
        .front
        .keyframes
        .iter()
        .zip(refined)
        .enumerate()
        .map(|(k, (kf, scan))| {
            let s = &log.scans[kf.scan];
            flatsam::io::CarmenScan {
                stamp: s.stamp,
                scan,
                robot: slam
                    .graph
                    .values()
                    .get::<flatsam_factors::Pose2>(flatsam::keys::pose_key(k as u64))
                    .copied()
                    .unwrap_or(kf.pose),
                laser_offset: s.laser_offset,
            }
        });
    outputs.stage(path, |w| flatsam::io::write_carmen(w, &what, records))?;
    Ok(())
}

/// The grid with the keyframe graph over it, a pixel per cell (at most 2,400 pixels a side).
fn map_view(scene: &Scene<'_>) -> Result<Vec<u8>, RenderError> {
    let (w, h) = scene.grid.size();
    let shrink = (w.max(h) as f64 / 2400.0).max(1.0);
    let side = |n: usize| ((n as f64 / shrink).round() as u32).max(64);
    let params = RenderParams {
        panel: (side(w), side(h)),
        margin: 0.0,
        pose_radius: 1,
        ..RenderParams::default()
    };
    Ok(render(&[scene.picture()], &params, ImageFormat::Png)?.bytes)
}
