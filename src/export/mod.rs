//! What a mapping run shows to other tools: a [`Scene`] (a pose per scan in the map and in the
//! odometry frame, the keyframe graph with its edges by source, the occupancy grid), and its
//! writers: ROS 2 MCAP for Foxglove and `ros2 bag` (module `mcap`, feature `mcap`), and Rerun
//! recordings (module `rerun`, feature `rerun`).
//!
//! Frames follow ROS's REP 105: `map` (the SLAM estimate) → `odom` (the wheel odometry, which
//! drifts) → `base_link` (the robot) → `laser` (the scanner, fixed on the robot). At each scan,
//! `map → odom` is the correction `T_map←base · T_odom←base⁻¹`, so that chaining the two gives the
//! estimated pose while `odom → base_link` stays the odometry as logged.

#[cfg(feature = "mcap")]
pub mod mcap;
#[cfg(feature = "rerun")]
pub mod rerun;

use crate::io::LaserLog;
use crate::keyframes::{EdgeSource, KeyframeGraph};
use crate::map::{MapParams, OccupancyGrid};
use crate::render::{EdgeClass, Picture};
use crate::scan_odometry::ScanOdometry;
use crate::slam::Slam;
use flatsam_factors::{Point2, Pose2};
use std::borrow::Cow;
use std::collections::BTreeMap;

/// A scan at its estimated pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScenePose {
    /// Index of the scan in the log.
    pub scan: usize,
    /// Its time (s).
    pub stamp: f64,
    /// The robot (`base_link`) in the map.
    pub pose: Pose2,
    /// The robot in the odometry frame, as the log's odometry has it.
    pub odometry: Pose2,
}

impl ScenePose {
    /// `map → odom`: the transform that carries the odometry onto the estimate.
    pub fn map_to_odom(&self) -> Pose2 {
        self.pose.compose(&self.odometry.inverse())
    }
}

/// A mapping run as the outputs show it.
#[derive(Clone, Debug)]
pub struct Scene<'a> {
    /// The log the run read (its scans and the laser's mounting).
    pub log: &'a LaserLog,
    /// Scans at their poses, in time order.
    pub scans: Vec<ScenePose>,
    /// Keyframes: stamp and final pose, in time order.
    pub keyframes: Vec<(f64, Pose2)>,
    /// Edges between keyframes (indices into `keyframes`), by what measured them.
    pub edges: Vec<(usize, usize, EdgeSource)>,
    /// The occupancy grid.
    pub grid: Cow<'a, OccupancyGrid>,
    /// Line landmarks as segments (world frame), when the run mapped lines.
    pub lines: Vec<[Point2; 2]>,
}

impl<'a> Scene<'a> {
    /// `slam`'s result: every scan from the first keyframe on, the final keyframe graph and map.
    pub fn of_slam(log: &'a LaserLog, slam: &'a Slam) -> Scene<'a> {
        let first = slam.front.keyframes.first().map_or(0, |k| k.scan);
        let scans = slam
            .trajectory
            .iter()
            .enumerate()
            .map(|(k, (stamp, pose))| ScenePose {
                scan: first + k,
                stamp: *stamp,
                pose: *pose,
                odometry: slam.front.odometry[first + k],
            })
            .collect();
        let (keyframes, edges) = graph_parts(&slam.graph);
        Scene {
            log,
            scans,
            keyframes,
            edges,
            grid: Cow::Borrowed(&slam.map),
            lines: slam.graph.line_segments().into_values().collect(),
        }
    }

    /// `scan-odometry`'s result: the keyframes' scans at the chained poses, and a grid of them.
    pub fn of_scan_odometry(
        log: &'a LaserLog,
        so: &ScanOdometry,
        graph: &KeyframeGraph,
        map: &MapParams,
    ) -> Scene<'a> {
        let (keyframes, edges) = graph_parts(graph);
        let scans: Vec<ScenePose> = so
            .keyframes
            .iter()
            .zip(&keyframes)
            .map(|(kf, (_, pose))| ScenePose {
                scan: kf.scan,
                stamp: kf.stamp,
                pose: *pose,
                odometry: kf.odometry,
            })
            .collect();
        let grid = OccupancyGrid::build(
            scans.iter().map(|s| {
                let scan = &log.scans[s.scan];
                (s.pose.compose(&scan.laser_offset), &scan.scan)
            }),
            map,
        );
        Scene {
            log,
            scans,
            keyframes,
            edges,
            grid: Cow::Owned(grid),
            lines: Vec::new(),
        }
    }
}

impl Scene<'_> {
    /// The keyframe graph over the grid, for [`crate::render`]: loop closures as closures, the
    /// odometry and the scan matches between keyframes close in sequence as sequential edges.
    pub fn picture(&self) -> Picture<'_> {
        let poses = (0u64..)
            .zip(self.keyframes.iter().map(|(_, p)| *p))
            .collect();
        let edges = self
            .edges
            .iter()
            .map(|&(i, j, source)| {
                let class = match source {
                    EdgeSource::LoopClosure => EdgeClass::LoopClosure,
                    EdgeSource::Odometry | EdgeSource::ScanMatch => EdgeClass::Sequential,
                };
                (i as u64, j as u64, class)
            })
            .collect();
        Picture {
            poses,
            points: BTreeMap::new(),
            lines: (0u64..).zip(self.lines.iter().copied()).collect(),
            edges,
            grid: Some(&self.grid),
        }
    }
}

type GraphParts = (Vec<(f64, Pose2)>, Vec<(usize, usize, EdgeSource)>);

/// The keyframes' stamps and poses, and the edges by keyframe index (a keyframe without a value,
/// and its edges, are left out).
fn graph_parts(g: &KeyframeGraph) -> GraphParts {
    let mut index = BTreeMap::new();
    let mut keyframes = Vec::with_capacity(g.keyframes.len());
    for (key, t) in &g.keyframes {
        if let Ok(p) = g.values.get::<Pose2>(*key) {
            index.insert(*key, keyframes.len());
            keyframes.push((*t, *p));
        }
    }
    let edges = g
        .edges
        .iter()
        .filter_map(|e| Some((*index.get(&e.i)?, *index.get(&e.j)?, e.source)))
        .collect();
    (keyframes, edges)
}
