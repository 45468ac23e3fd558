//! A [`Scene`] as a ROS 2 bag in MCAP, which Foxglove opens and `ros2 bag` plays.
//!
//! | topic | type | when |
//! |---|---|---|
//! | `/scan` | `sensor_msgs/msg/LaserScan` (frame `laser`) | each scan, as logged |
//! | `/tf` | `tf2_msgs/msg/TFMessage`: `map → odom`, `odom → base_link` | each scan |
//! | `/tf_static` | `tf2_msgs/msg/TFMessage`: `base_link → laser` | once, at the first scan |
//! | `/trajectory` | `nav_msgs/msg/Path` (frame `map`): every scan's pose | once, at the last scan |
//! | `/keyframes` | `nav_msgs/msg/Path` (frame `map`): the keyframes | once, at the last scan |
//! | `/map` | `nav_msgs/msg/OccupancyGrid` (frame `map`) | once, at the last scan |
//!
//! Messages are CDR (little-endian, with the encapsulation header); each schema record holds the
//! type's full `ros2msg` definition, nested types included, so readers need no ROS install.
//! Log and publish times are the scans' stamps in nanoseconds.

use super::Scene;
use crate::io::ros2_msg::{self as msg, RosMessage};
use flatsam_factors::Pose2;
use std::collections::BTreeMap;
use std::io::{Cursor, Seek, Write};

/// What was written.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct McapSummary {
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// The file's size (bytes).
    pub bytes: u64,
}

/// Why a bag could not be written.
#[derive(Debug, thiserror::Error)]
pub enum McapError {
    /// The scene has no scan to stamp the messages with.
    #[error("nothing to write: the run has no scans")]
    Empty,
    /// A message did not encode.
    #[error("CDR encoding of {topic}: {message}")]
    Encode {
        /// The topic.
        topic: String,
        /// The encoder's message.
        message: String,
    },
    /// The MCAP writer failed.
    #[error("MCAP: {0}")]
    Mcap(#[from] ::mcap::McapError),
}

/// The frame names.
pub const MAP: &str = "map";
/// See [`MAP`].
pub const ODOM: &str = "odom";
/// See [`MAP`].
pub const BASE: &str = "base_link";
/// See [`MAP`].
pub const LASER: &str = "laser";

/// The scene as MCAP bytes.
pub fn to_mcap(scene: &Scene<'_>) -> Result<(Vec<u8>, McapSummary), McapError> {
    let mut out = Cursor::new(Vec::new());
    let summary = write_mcap(scene, &mut out)?;
    Ok((out.into_inner(), summary))
}

/// Write the scene as an MCAP bag to `w`.
pub fn write_mcap<W: Write + Seek>(scene: &Scene<'_>, w: W) -> Result<McapSummary, McapError> {
    let (first, last) = match (scene.scans.first(), scene.scans.last()) {
        (Some(f), Some(l)) => (f.stamp, l.stamp),
        _ => return Err(McapError::Empty),
    };
    let mut bag = Bag::new(w)?;
    let offset = scene.log.scans[scene.scans[0].scan].laser_offset;
    bag.put("/tf_static", first, &tf(&[(BASE, LASER, offset)], first))?;
    for s in &scene.scans {
        let logged = &scene.log.scans[s.scan];
        bag.put("/scan", s.stamp, &laser_scan(&logged.scan, s.stamp))?;
        let t = [(MAP, ODOM, s.map_to_odom()), (ODOM, BASE, s.odometry)];
        bag.put("/tf", s.stamp, &tf(&t, s.stamp))?;
    }
    let dense: Vec<(f64, Pose2)> = scene.scans.iter().map(|s| (s.stamp, s.pose)).collect();
    bag.put("/trajectory", last, &path(&dense, last))?;
    bag.put("/keyframes", last, &path(&scene.keyframes, last))?;
    bag.put("/map", last, &occupancy_grid(&scene.grid, last))?;
    bag.finish()
}

/// An MCAP writer with a channel per topic, made on first use.
struct Bag<W: Write + Seek> {
    w: ::mcap::Writer<W>,
    channels: BTreeMap<&'static str, u16>,
    counts: BTreeMap<String, u64>,
    sequence: u32,
}

impl<W: Write + Seek> Bag<W> {
    fn new(w: W) -> Result<Self, McapError> {
        let w = ::mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("flatsam ", env!("CARGO_PKG_VERSION")))
            .create(w)?;
        Ok(Bag {
            w,
            channels: BTreeMap::new(),
            counts: BTreeMap::new(),
            sequence: 0,
        })
    }

    fn put<M: RosMessage>(
        &mut self,
        topic: &'static str,
        stamp: f64,
        m: &M,
    ) -> Result<(), McapError> {
        let channel = match self.channels.get(topic) {
            Some(c) => *c,
            None => {
                let schema = self
                    .w
                    .add_schema(M::NAME, "ros2msg", M::definition().as_bytes())?;
                let c = self.w.add_channel(schema, topic, "cdr", &BTreeMap::new())?;
                self.channels.insert(topic, c);
                c
            }
        };
        let data = crate::io::ros2::encode(m).map_err(|message| McapError::Encode {
            topic: topic.to_string(),
            message,
        })?;
        self.sequence += 1;
        let t = msg::Time::from_seconds(stamp).nanoseconds();
        let header = ::mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: t,
            publish_time: t,
        };
        self.w.write_to_known_channel(&header, &data)?;
        *self.counts.entry(topic.to_string()).or_default() += 1;
        Ok(())
    }

    fn finish(mut self) -> Result<McapSummary, McapError> {
        self.w.finish()?;
        let mut inner = self.w.into_inner();
        let bytes = inner.stream_position().map_err(::mcap::McapError::from)?;
        Ok(McapSummary {
            messages: self.counts,
            bytes,
        })
    }
}

fn header(frame: &str, stamp: f64) -> msg::Header {
    msg::Header {
        stamp: msg::Time::from_seconds(stamp),
        frame_id: msg::RosString(frame.to_string()),
    }
}

fn pose(p: &Pose2) -> msg::Pose {
    msg::Pose {
        position: msg::Point {
            x: p.x(),
            y: p.y(),
            z: 0.0,
        },
        orientation: msg::Quaternion::from_yaw(p.theta()),
    }
}

fn tf(transforms: &[(&str, &str, Pose2)], stamp: f64) -> msg::TfMessage {
    msg::TfMessage {
        transforms: transforms
            .iter()
            .map(|(parent, child, p)| msg::TransformStamped {
                header: header(parent, stamp),
                child_frame_id: msg::RosString(child.to_string()),
                transform: msg::Transform {
                    translation: msg::Point {
                        x: p.x(),
                        y: p.y(),
                        z: 0.0,
                    },
                    rotation: msg::Quaternion::from_yaw(p.theta()),
                },
            })
            .collect(),
    }
}

/// A scan as logged: its bearings spread evenly from the first to the last (`LaserScan` has no
/// other layout), its ranges as they were read.
fn laser_scan(scan: &flatsam_factors::LaserScan, stamp: f64) -> msg::LaserScan {
    let a = scan.angles();
    let (min, max) = (
        a.first().copied().unwrap_or(0.0),
        a.last().copied().unwrap_or(0.0),
    );
    let increment = if a.len() > 1 {
        (max - min) / (a.len() - 1) as f64
    } else {
        0.0
    };
    msg::LaserScan {
        header: header(LASER, stamp),
        angle_min: min as f32,
        angle_max: max as f32,
        angle_increment: increment as f32,
        time_increment: 0.0,
        scan_time: 0.0,
        range_min: scan.range_min() as f32,
        range_max: scan.range_max() as f32,
        ranges: scan.ranges().iter().map(|r| *r as f32).collect(),
        intensities: Vec::new(),
    }
}

fn path(poses: &[(f64, Pose2)], stamp: f64) -> msg::Path {
    msg::Path {
        header: header(MAP, stamp),
        poses: poses
            .iter()
            .map(|(t, p)| msg::PoseStamped {
                header: header(MAP, *t),
                pose: pose(p),
            })
            .collect(),
    }
}

fn occupancy_grid(g: &crate::map::OccupancyGrid, stamp: f64) -> msg::OccupancyGrid {
    let (w, h) = g.size();
    let o = g.origin();
    msg::OccupancyGrid {
        header: header(MAP, stamp),
        info: msg::MapMetaData {
            map_load_time: msg::Time::from_seconds(stamp),
            resolution: g.resolution() as f32,
            width: w as u32,
            height: h as u32,
            origin: pose(&Pose2::new(o.x, o.y, 0.0)),
        },
        data: g.occupancy_percent(),
    }
}
