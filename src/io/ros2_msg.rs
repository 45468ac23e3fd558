//! Serde mirrors of the ROS 2 messages flatsam reads and writes, field for field (CDR is
//! positional), and their definitions as MCAP schema records carry them (`ros2msg`: the
//! message's fields, then each nested type's after a line of `=` and `MSG: package/Type`).
#![allow(missing_docs)] // field for field the ROS 2 message definitions

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

/// A ROS string. Decoded through a byte sequence (same wire layout: `u32` length counting the
/// terminating NUL, then the bytes), so a corrupt length cannot make the decoder allocate it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RosString(pub String);

impl Serialize for RosString {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.0)
    }
}
impl<'de> Deserialize<'de> for RosString {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut bytes = Vec::<u8>::deserialize(d)?;
        if bytes.last() == Some(&0) {
            bytes.pop();
        }
        String::from_utf8(bytes)
            .map(RosString)
            .map_err(|_| serde::de::Error::custom("string is not UTF-8"))
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: RosString,
}

/// `sensor_msgs/msg/LaserScan`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LaserScan {
    pub header: Header,
    pub angle_min: f32,
    pub angle_max: f32,
    pub angle_increment: f32,
    pub time_increment: f32,
    pub scan_time: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: Vec<f32>,
    pub intensities: Vec<f32>,
}

/// `geometry_msgs/msg/Point` (also `Vector3`'s layout).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}
/// `geometry_msgs/msg/Vector3`.
pub type Vector3 = Point;

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}
impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}
impl Quaternion {
    /// Rotation about z by `yaw`.
    pub fn from_yaw(yaw: f64) -> Self {
        let (s, c) = (yaw / 2.0).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
    /// The yaw (rotation about z) of the ZYX Euler angles.
    pub fn yaw(&self) -> f64 {
        let (x, y, z, w) = (self.x, self.y, self.z, self.w);
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// A row-major 6×6 covariance (`float64[36]`: a fixed array, no length on the wire).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Covariance([0.0; 36])
    }
}
impl Serialize for Covariance {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}
impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Covariance, A::Error> {
                let mut out = [0.0; 36];
                for (i, v) in out.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(out))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: RosString,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: RosString,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// `nav_msgs/msg/Path`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub header: Header,
    pub poses: Vec<PoseStamped>,
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetaData {
    pub map_load_time: Time,
    pub resolution: f32,
    pub width: u32,
    pub height: u32,
    pub origin: Pose,
}

/// `nav_msgs/msg/OccupancyGrid`: cells row by row from the origin (`+x` along a row, rows
/// towards `+y`), occupancy 0–100, −1 unknown.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    pub header: Header,
    pub info: MapMetaData,
    pub data: Vec<i8>,
}

/// The definitions of the types above, as `ros2msg` text.
mod definitions {
    pub const TIME: &str = "int32 sec\nuint32 nanosec\n";
    pub const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
    pub const LASER_SCAN: &str = "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\n\
        float32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\nfloat32 range_min\n\
        float32 range_max\nfloat32[] ranges\nfloat32[] intensities\n";
    pub const VECTOR3: &str = "float64 x\nfloat64 y\nfloat64 z\n";
    pub const POINT: &str = VECTOR3;
    pub const QUATERNION: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
    pub const POSE: &str = "Point position\nQuaternion orientation\n";
    pub const TRANSFORM: &str = "Vector3 translation\nQuaternion rotation\n";
    pub const TRANSFORM_STAMPED: &str =
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n";
    pub const TF_MESSAGE: &str = "geometry_msgs/TransformStamped[] transforms\n";
    pub const POSE_STAMPED: &str = "std_msgs/Header header\nPose pose\n";
    pub const PATH: &str = "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n";
    pub const MAP_META_DATA: &str = "builtin_interfaces/Time map_load_time\nfloat32 resolution\n\
        uint32 width\nuint32 height\ngeometry_msgs/Pose origin\n";
    pub const OCCUPANCY_GRID: &str = "std_msgs/Header header\nMapMetaData info\nint8[] data\n";
}

/// A message type flatsam writes: its schema name and full `ros2msg` definition.
pub trait RosMessage: Serialize {
    /// The schema name, e.g. `sensor_msgs/msg/LaserScan`.
    const NAME: &'static str;
    /// The definition and, after it, every nested type's (each once).
    fn definition() -> String;
}

/// The main definition followed by the nested ones, in `ros2msg`'s layout.
fn concatenated(main: &str, nested: &[(&str, &str)]) -> String {
    let mut s = main.to_string();
    for (name, def) in nested {
        s.push_str(&"=".repeat(80));
        s.push_str("\nMSG: ");
        s.push_str(name);
        s.push('\n');
        s.push_str(def);
    }
    s
}

use definitions as d;
const N_HEADER: (&str, &str) = ("std_msgs/Header", d::HEADER);
const N_TIME: (&str, &str) = ("builtin_interfaces/Time", d::TIME);
const N_POSE: (&str, &str) = ("geometry_msgs/Pose", d::POSE);
const N_POINT: (&str, &str) = ("geometry_msgs/Point", d::POINT);
const N_QUATERNION: (&str, &str) = ("geometry_msgs/Quaternion", d::QUATERNION);

impl RosMessage for LaserScan {
    const NAME: &'static str = "sensor_msgs/msg/LaserScan";
    fn definition() -> String {
        concatenated(d::LASER_SCAN, &[N_HEADER, N_TIME])
    }
}

impl RosMessage for TfMessage {
    const NAME: &'static str = "tf2_msgs/msg/TFMessage";
    fn definition() -> String {
        concatenated(
            d::TF_MESSAGE,
            &[
                ("geometry_msgs/TransformStamped", d::TRANSFORM_STAMPED),
                N_HEADER,
                N_TIME,
                ("geometry_msgs/Transform", d::TRANSFORM),
                ("geometry_msgs/Vector3", d::VECTOR3),
                N_QUATERNION,
            ],
        )
    }
}

impl RosMessage for Path {
    const NAME: &'static str = "nav_msgs/msg/Path";
    fn definition() -> String {
        concatenated(
            d::PATH,
            &[
                N_HEADER,
                N_TIME,
                ("geometry_msgs/PoseStamped", d::POSE_STAMPED),
                N_POSE,
                N_POINT,
                N_QUATERNION,
            ],
        )
    }
}

impl RosMessage for OccupancyGrid {
    const NAME: &'static str = "nav_msgs/msg/OccupancyGrid";
    fn definition() -> String {
        concatenated(
            d::OCCUPANCY_GRID,
            &[
                N_HEADER,
                N_TIME,
                ("nav_msgs/MapMetaData", d::MAP_META_DATA),
                N_POSE,
                N_POINT,
                N_QUATERNION,
            ],
        )
    }
}

impl Time {
    /// The stamp of `seconds` (negative stamps clamp to 0, as ROS times are non-negative).
    pub fn from_seconds(seconds: f64) -> Time {
        let s = seconds.max(0.0);
        let mut sec = s.floor();
        let mut nanosec = ((s - sec) * 1e9).round();
        if nanosec >= 1e9 {
            sec += 1.0;
            nanosec = 0.0;
        }
        Time {
            sec: sec.min(i32::MAX as f64) as i32,
            nanosec: nanosec as u32,
        }
    }
    /// Nanoseconds since the epoch (an MCAP log time).
    pub fn nanoseconds(&self) -> u64 {
        self.sec.max(0) as u64 * 1_000_000_000 + self.nanosec as u64
    }
}
