//! ROS 2 bags in MCAP storage (feature `mcap`).
//!
//! Messages are read in file order from every channel whose schema is `sensor_msgs/msg/LaserScan`
//! or `nav_msgs/msg/Odometry` (message encoding `cdr`); messages of other schemas are counted per
//! schema name in [`LaserLog::other_records`]. The CDR payloads are decoded by the `cdr` crate into
//! the serde mirrors of the ROS 2 messages in [`msg`].
//!
//! - **Stamp**: the header stamp (`sec + nanosec·10⁻⁹`), or the MCAP log time when the header
//!   stamp is zero.
//! - **LaserScan**: beams at `angle_min + i·angle_increment` with the message's `range_min` /
//!   `range_max`. Per REP 117, `+inf` is "no return" (counted with the max-range beams), NaN and
//!   `-inf` are invalid beams. No sensor offset is read (tf is not interpreted): `laser_offset` is
//!   the identity and `odom` is `None`.
//! - **Odometry**: `(x, y)` of the pose, the yaw of its quaternion, and `(linear.x, angular.z)` of
//!   the twist.
//! - **Numbering**: [`StampedScan::source_index`] and the `line` of errors are the 1-based message
//!   number in file order, over all messages of the file.
//!
//! Errors: a file that is not MCAP is [`IoError::Invalid`]; a LaserScan / Odometry message that
//! does not decode, or holds non-finite or inconsistent values, is [`IoError::Parse`] with
//! `line` = message number and "message N on topic T: …", or skipped and counted in lenient mode.
//! In lenient mode a file cut short is read up to the cut (counted as one truncated record).

use super::format::{LogBuilder, Record, RecordError};
use super::types::{LaserLog, LogOptions, StampedOdometry, StampedScan};
use crate::io::IoError;
use flatsam_factors::{LaserScan, Pose2};

/// Schema name of the scan messages read.
pub const LASER_SCAN_SCHEMA: &str = "sensor_msgs/msg/LaserScan";
/// Schema name of the odometry messages read.
pub const ODOMETRY_SCHEMA: &str = "nav_msgs/msg/Odometry";

/// Serde mirrors of the ROS 2 messages (shared with the writer).
pub use crate::io::ros2_msg as msg;

/// Encode a message as ROS 2 CDR (little-endian, with the encapsulation header), e.g. to write
/// test bags.
pub fn encode<T: serde::Serialize>(m: &T) -> Result<Vec<u8>, String> {
    cdr::serialize::<_, _, cdr::CdrLe>(m, cdr::Infinite).map_err(|e| e.to_string())
}

fn stamp_of(t: &msg::Time, log_time_ns: u64) -> f64 {
    if t.sec == 0 && t.nanosec == 0 {
        (log_time_ns / 1_000_000_000) as f64 + (log_time_ns % 1_000_000_000) as f64 / 1e9
    } else {
        t.sec as f64 + t.nanosec as f64 / 1e9
    }
}

fn decode_scan(data: &[u8], log_time: u64, index: usize) -> Result<StampedScan, String> {
    let m: msg::LaserScan = cdr::deserialize(data).map_err(|e| format!("undecodable: {e}"))?;
    let scan = LaserScan::try_uniform(
        m.angle_min as f64,
        m.angle_increment as f64,
        m.ranges.iter().map(|&r| r as f64).collect(),
        m.range_min as f64,
        m.range_max as f64,
    )
    .map_err(|e| e.to_string())?;
    Ok(StampedScan {
        stamp: stamp_of(&m.header.stamp, log_time),
        scan,
        odom: None,
        laser_offset: Pose2::identity(),
        source_index: index,
    })
}

fn decode_odometry(data: &[u8], log_time: u64, index: usize) -> Result<StampedOdometry, String> {
    let m: msg::Odometry = cdr::deserialize(data).map_err(|e| format!("undecodable: {e}"))?;
    let p = &m.pose.pose;
    let yaw = p.orientation.yaw();
    let v = (m.twist.twist.linear.x, m.twist.twist.angular.z);
    if ![p.position.x, p.position.y, yaw, v.0, v.1]
        .iter()
        .all(|x| x.is_finite())
    {
        return Err("pose or twist is not finite".into());
    }
    Ok(StampedOdometry {
        stamp: stamp_of(&m.header.stamp, log_time),
        pose: Pose2::new(p.position.x, p.position.y, yaw),
        velocity: Some(v),
        source_index: index,
    })
}

/// The offset of the first uncompressed chunk whose records run past its end, if any. The walk
/// over the file's top-level records stops quietly where they stop making sense (the reader
/// reports those errors itself).
pub fn overrunning_chunk(bytes: &[u8]) -> Option<usize> {
    const CHUNK: u8 = 0x06;
    let mut pos = super::MCAP_MAGIC.len();
    while pos + 9 <= bytes.len() {
        let end = record_end(bytes, pos)?;
        if end > bytes.len() {
            return None;
        }
        if bytes[pos] == CHUNK {
            // start and end times, uncompressed size (u64 each), crc (u32), compression
            // (u32-prefixed string), records (u64-prefixed bytes)
            let c = pos + 9 + 28;
            let compression_len = le_u32(bytes, c)? as usize;
            let records_at = c.checked_add(4)?.checked_add(compression_len)?;
            let records_len = usize::try_from(le_u64(bytes, records_at)?).ok()?;
            let start = records_at + 8;
            let stop = start.checked_add(records_len)?;
            if compression_len == 0 && stop <= end && !records_fit(&bytes[start..stop]) {
                return Some(pos);
            }
        }
        pos = end;
    }
    None
}

/// The records of an uncompressed chunk tile it exactly.
fn records_fit(records: &[u8]) -> bool {
    let mut pos = 0;
    while pos < records.len() {
        match record_end(records, pos) {
            Some(end) if end <= records.len() => pos = end,
            _ => return false,
        }
    }
    true
}

/// Where the record at `pos` (opcode, u64 length, body) ends, if its length field is there and
/// the sum does not overflow.
fn record_end(bytes: &[u8], pos: usize) -> Option<usize> {
    let len = usize::try_from(le_u64(bytes, pos.checked_add(1)?)?).ok()?;
    pos.checked_add(9)?.checked_add(len)
}

fn le_u64(bytes: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(
        bytes.get(at..at.checked_add(8)?)?.try_into().ok()?,
    ))
}

fn le_u32(bytes: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(
        bytes.get(at..at.checked_add(4)?)?.try_into().ok()?,
    ))
}

/// Read a ROS 2 MCAP bag held in memory; `name` is used in messages.
pub fn parse_mcap(bytes: &[u8], name: &str, opts: &LogOptions) -> Result<LaserLog, IoError> {
    let mut log = LogBuilder::new(name, *opts);
    read_records(bytes, &mut log)?;
    log.finish()
}

/// Read the messages of a bag into `log`.
///
/// The messages come from the mcap crate's streaming reader with a record length limit of the
/// file's size. mcap 0.26's `MessageStream` sets no such limit, and a record whose length field
/// is corrupted to near `u64::MAX` then overflows `9 + len` inside the crate and panics (slice
/// range out of bounds in `sans_io/linear_reader.rs`, inside or outside a chunk); with the limit
/// the crate reports `RecordTooLarge` instead. Within that limit, a record of an uncompressed
/// chunk that claims more bytes than the chunk has left underflows the chunk's remaining count
/// (`linear_reader.rs:745`, a panic where overflow checks are on, a wrapped count where they are
/// not), so uncompressed chunks are walked first ([`overrunning_chunk`]) and a bag with such a
/// record is refused (strict) or read up to that chunk (lenient). (Upstream bugs; these checks
/// are the workaround.)
pub fn read_records(bytes: &[u8], log: &mut LogBuilder) -> Result<(), IoError> {
    let name = log.source().to_string();
    let invalid = |message: String| IoError::Invalid {
        file: name.clone(),
        message,
    };
    if !bytes.starts_with(super::MCAP_MAGIC) {
        return Err(invalid("not an MCAP file (no MCAP magic)".into()));
    }
    let bytes = match overrunning_chunk(bytes) {
        None => bytes,
        Some(at) if log.options().lenient => {
            log.truncated();
            &bytes[..at]
        }
        Some(at) => {
            return Err(invalid(format!(
                "MCAP: a record inside the chunk at byte {at} runs past the chunk's end"
            )))
        }
    };
    let options =
        mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(bytes.len());
    let stream = mcap::io::MessageReader::new_with_options(std::io::Cursor::new(bytes), options);
    for (i, m) in stream.enumerate() {
        let index = i + 1;
        let m = match m {
            Ok(m) => m,
            Err(_) if log.options().lenient => {
                log.truncated();
                break;
            }
            Err(e) => {
                return Err(invalid(format!(
                    "MCAP: {e} (after {i} messages; use --lenient to read them)"
                )))
            }
        };
        let schema = m
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.as_str())
            .unwrap_or("(no schema)");
        let is_scan = schema == LASER_SCAN_SCHEMA;
        if !(is_scan || schema == ODOMETRY_SCHEMA) {
            log.count_other(schema, 1);
            continue;
        }
        let decoded = if m.channel.message_encoding != "cdr" {
            Err(format!(
                "message encoding '{}' is not cdr",
                m.channel.message_encoding
            ))
        } else if is_scan {
            decode_scan(&m.data, m.log_time, index).map(Record::Scan)
        } else {
            decode_odometry(&m.data, m.log_time, index).map(Record::Odometry)
        };
        let topic = &m.channel.topic;
        let decoded = decoded.map_err(|e| {
            RecordError::new(format!("message {index} on topic {topic} ({schema}): {e}"))
        });
        log.record(index, false, decoded)?;
    }
    Ok(())
}
