//! Rerun recordings (feature `rerun`): a [`Scene`] over the log's time, a solve over its
//! iterations, an online replay over its poses.
//!
//! Entities (a 3D view of the plane `z = 0`, metres):
//!
//! | entity | what | time |
//! |---|---|---|
//! | `world/map` | the occupancy grid (`GridMap`, ROS values, RViz colours) | static |
//! | `world/trajectory` | the pose of every scan, as one line | static |
//! | `world/keyframes` | the keyframes | static |
//! | `world/edges/odometry`, `…/scan_match`, `…/loop_closure` | the keyframe graph's edges, each source its colour | static |
//! | `world/robot` | the robot's pose (`Transform3D`) | `stamp`, each scan |
//! | `world/robot/laser` | the laser's mounting | static |
//! | `world/robot/laser/scan` | the scan's returns, in the laser's frame | `stamp`, each scan |
//! | `solve/error` | the error after each iteration (`Scalars`) | `iteration` |
//! | `world/graph/…` | a graph (poses, its edges by class, landmarks) | `iteration` 0 and last |
//! | `world/window/poses`, `…/landmarks` | the window's contents | `pose` |
//!
//! Recordings go to a file (`.rrd`, no viewer needed) or to a running viewer (`rerun+http://…`).

use super::Scene;
use crate::keyframes::EdgeSource;
use crate::render::{EdgeClass, Picture};
use flatsam_factors::{Point2, Pose2};
use flatsam_solvers::window::Window;
use rerun::RecordingStream;

/// Where a recording goes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RerunTarget {
    /// An `.rrd` file.
    File(std::path::PathBuf),
    /// A running viewer's gRPC address (`rerun+http://127.0.0.1:9876/proxy`).
    Viewer(String),
}

impl RerunTarget {
    /// A viewer address when `s` is a URL (`rerun+http://…`, `http://…`), a file otherwise.
    pub fn parse(s: &str) -> RerunTarget {
        if s.starts_with("rerun+http") || s.starts_with("http://") || s.starts_with("https://") {
            RerunTarget::Viewer(s.to_string())
        } else {
            RerunTarget::File(s.into())
        }
    }
}

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RerunError {
    /// The recording could not be opened.
    #[error("rerun: {0}")]
    Open(#[from] rerun::RecordingStreamError),
    /// Data could not be flushed to its sink.
    #[error("rerun: flush: {0}")]
    Flush(String),
}

/// Open a recording for application `app`.
pub fn open(target: &RerunTarget, app: &'static str) -> Result<RecordingStream, RerunError> {
    let b = rerun::RecordingStreamBuilder::new(app);
    Ok(match target {
        RerunTarget::File(p) => b.save(p)?,
        RerunTarget::Viewer(url) => b.connect_grpc_opts(url.clone())?,
    })
}

/// Wait until everything logged is written.
pub fn finish(rec: &RecordingStream) -> Result<(), RerunError> {
    rec.flush_blocking()
        .map_err(|e| RerunError::Flush(e.to_string()))
}

fn p3(x: f64, y: f64) -> [f32; 3] {
    [x as f32, y as f32, 0.0]
}

/// Line segments as two-point strips.
fn segments<'a>(lines: impl Iterator<Item = &'a [Point2; 2]>) -> Vec<[[f32; 3]; 2]> {
    lines.map(|[a, b]| [p3(a.x, a.y), p3(b.x, b.y)]).collect()
}

fn transform(p: &Pose2) -> rerun::Transform3D {
    rerun::Transform3D::from_translation_rotation(
        p3(p.x(), p.y()),
        rerun::RotationAxisAngle::new(
            [0.0, 0.0, 1.0],
            rerun::Angle::from_radians(p.theta() as f32),
        ),
    )
}

const ODOMETRY: [u8; 4] = [120, 120, 120, 255];
const SCAN_MATCH: [u8; 4] = [70, 110, 190, 255];
const CLOSURE: [u8; 4] = [215, 50, 40, 255];
const LANDMARK: [u8; 4] = [60, 160, 80, 255];
const LINE: [u8; 4] = [230, 130, 20, 255];

fn source_colour(s: EdgeSource) -> [u8; 4] {
    match s {
        EdgeSource::Odometry => ODOMETRY,
        EdgeSource::ScanMatch => SCAN_MATCH,
        EdgeSource::LoopClosure => CLOSURE,
    }
}

/// Log a mapping run: the map and graph as static data, the robot and its scans over the log's
/// time, and the final solve's errors.
pub fn log_scene(
    rec: &RecordingStream,
    scene: &Scene<'_>,
    errors: &[f64],
) -> Result<(), RerunError> {
    rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
    log_grid(rec, scene)?;
    let trajectory: Vec<[f32; 3]> = scene
        .scans
        .iter()
        .map(|s| p3(s.pose.x(), s.pose.y()))
        .collect();
    rec.log_static(
        "world/trajectory",
        &rerun::LineStrips3D::new([trajectory]).with_colors([[20, 40, 110, 255]]),
    )?;
    let keyframes: Vec<[f32; 3]> = scene
        .keyframes
        .iter()
        .map(|(_, p)| p3(p.x(), p.y()))
        .collect();
    rec.log_static(
        "world/keyframes",
        &rerun::Points3D::new(keyframes.iter().copied()).with_radii([0.04]),
    )?;
    for source in [
        EdgeSource::Odometry,
        EdgeSource::ScanMatch,
        EdgeSource::LoopClosure,
    ] {
        let strips: Vec<[[f32; 3]; 2]> = scene
            .edges
            .iter()
            .filter(|e| e.2 == source)
            .map(|&(i, j, _)| [keyframes[i], keyframes[j]])
            .collect();
        rec.log_static(
            format!("world/edges/{}", source.as_str()),
            &rerun::LineStrips3D::new(strips).with_colors([source_colour(source)]),
        )?;
    }
    if !scene.lines.is_empty() {
        rec.log_static(
            "world/lines",
            &rerun::LineStrips3D::new(segments(scene.lines.iter()))
                .with_colors([LINE])
                .with_radii([0.04]),
        )?;
    }
    if let Some(first) = scene.scans.first() {
        let offset = scene.log.scans[first.scan].laser_offset;
        rec.log_static("world/robot/laser", &transform(&offset))?;
    }
    for s in &scene.scans {
        rec.set_timestamp_secs_since_epoch("stamp", s.stamp);
        rec.log("world/robot", &transform(&s.pose))?;
        let scan = &scene.log.scans[s.scan].scan;
        let points = scan.valid_points().into_iter().map(|(_, q)| p3(q.x, q.y));
        rec.log(
            "world/robot/laser/scan",
            &rerun::Points3D::new(points)
                .with_radii([0.02])
                .with_colors([[230, 120, 20, 255]]),
        )?;
    }
    rec.reset_time();
    log_errors(rec, errors)
}

fn log_grid(rec: &RecordingStream, scene: &Scene<'_>) -> Result<(), RerunError> {
    let g = &scene.grid;
    let (w, h) = g.size();
    // ROS's values (−1 unknown as 255), in image order: rows from the top, the lower-left
    // corner at the grid's origin.
    let ros = g.occupancy_percent();
    let cells: Vec<u8> = (0..h)
        .rev()
        .flat_map(|row| ros[row * w..(row + 1) * w].iter().map(|v| *v as u8))
        .collect();
    let format = rerun::components::ImageFormat::from_color_model(
        [w as u32, h as u32],
        rerun::ColorModel::L,
        rerun::ChannelDatatype::U8,
    );
    let o = g.origin();
    rec.log_static(
        "world/map",
        &rerun::GridMap::new(cells, format, g.resolution() as f32)
            .with_translation(p3(o.x, o.y))
            .with_colormap(rerun::components::Colormap::RvizMap),
    )?;
    Ok(())
}

/// The error after each iteration (iteration 0 is the start) on the `iteration` timeline.
pub fn log_errors(rec: &RecordingStream, errors: &[f64]) -> Result<(), RerunError> {
    for (i, e) in errors.iter().enumerate() {
        rec.set_time_sequence("iteration", i as i64);
        rec.log("solve/error", &rerun::Scalars::single(*e))?;
    }
    rec.reset_time();
    Ok(())
}

/// A graph at iteration `iteration`: poses, edges by class, landmarks.
pub fn log_picture(
    rec: &RecordingStream,
    picture: &Picture<'_>,
    iteration: i64,
) -> Result<(), RerunError> {
    rec.set_time_sequence("iteration", iteration);
    let at = |id: &u64| picture.position(*id).map(|(x, y)| p3(x, y));
    let poses: Vec<[f32; 3]> = picture.poses.values().map(|p| p3(p.x(), p.y())).collect();
    rec.log(
        "world/graph/poses",
        &rerun::Points3D::new(poses).with_radii([0.05]),
    )?;
    for (class, name, colour) in [
        (EdgeClass::Sequential, "sequential", SCAN_MATCH),
        (EdgeClass::LoopClosure, "loop_closure", CLOSURE),
        (EdgeClass::Landmark, "landmark", LANDMARK),
    ] {
        let strips: Vec<[[f32; 3]; 2]> = picture
            .edges
            .iter()
            .filter(|e| e.2 == class)
            .filter_map(|(a, b, _)| Some([at(a)?, at(b)?]))
            .collect();
        rec.log(
            format!("world/graph/edges/{name}"),
            &rerun::LineStrips3D::new(strips).with_colors([colour]),
        )?;
    }
    rec.log(
        "world/graph/lines",
        &rerun::LineStrips3D::new(segments(picture.lines.values())).with_colors([LINE]),
    )?;
    let points: Vec<[f32; 3]> = picture.points.values().map(|p| p3(p.x, p.y)).collect();
    rec.log(
        "world/graph/landmarks",
        &rerun::Points3D::new(points)
            .with_colors([LANDMARK])
            .with_radii([0.05]),
    )?;
    rec.reset_time();
    Ok(())
}

/// The window's poses and landmarks after the update of the `done`-th pose.
pub fn log_window(rec: &RecordingStream, window: &Window, done: usize) -> Result<(), RerunError> {
    rec.set_time_sequence("pose", done as i64);
    let poses: Vec<[f32; 3]> = window
        .active_states()
        .filter_map(|k| window.value::<Pose2>(k).ok())
        .map(|p| p3(p.x(), p.y()))
        .collect();
    rec.log(
        "world/window/poses",
        &rerun::Points3D::new(poses)
            .with_radii([0.05])
            .with_colors([SCAN_MATCH]),
    )?;
    let landmarks: Vec<[f32; 3]> = window
        .active_landmarks()
        .filter_map(|k| window.value::<Point2>(k).ok())
        .map(|p| p3(p.x, p.y))
        .collect();
    rec.log(
        "world/window/landmarks",
        &rerun::Points3D::new(landmarks)
            .with_radii([0.05])
            .with_colors([LANDMARK]),
    )?;
    rec.reset_time();
    Ok(())
}
