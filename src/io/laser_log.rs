//! Laser logs: time-stamped scans and odometry, read from CARMEN text logs or ROS 2 bags.
//!
//! [`read_laser_log`] picks the reader from the file's content and name:
//!
//! | content / name | reader |
//! |---|---|
//! | starts with the MCAP magic `\x89MCAP0\r\n`, or ends in `.mcap` | [`super::ros2`] (feature `mcap`) |
//! | starts with the gzip magic `1f 8b` (any name, typically `.clf.gz`, `.log.gz`) | decompressed, then as below |
//! | anything else (typically `.clf`, `.log`) | [`super::carmen`] |
//!
//! Whatever the source, a [`LaserLog`] holds its scans and odometry sorted by stamp (a stable sort:
//! records with equal stamps keep their file order). Records that arrive out of order, beams with
//! no return and the like are *counted* in [`LogAnomalies`], not refused: real logs have them (the
//! Intel log has 631 FLASER records out of order). What is refused is a record that cannot be read
//! (see each reader), unless [`LogOptions::lenient`] is set, in which case it is skipped and counted.
//!
//! A log with neither a scan nor an odometry record (an empty file, a file of comments or unknown
//! records only) is an error, [`IoError::Invalid`] "no laser scans or odometry records".

use super::IoError;
use flatsam_factors::{LaserScan, Pose2};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

/// One laser scan with its time and where the sensor was.
#[derive(Clone, Debug, PartialEq)]
pub struct StampedScan {
    /// Seconds (CARMEN: the record's `ipc_timestamp`; ROS 2: the header stamp).
    pub stamp: f64,
    pub scan: LaserScan,
    /// The robot's odometry pose carried by the record (CARMEN `FLASER` / `ROBOTLASER1`).
    pub odom: Option<Pose2>,
    /// The sensor's pose in the robot frame; identity when the source does not tell.
    pub laser_offset: Pose2,
    /// 1-based line number (CARMEN) or message number in file order (MCAP).
    pub source_index: usize,
}

/// One odometry reading.
#[derive(Clone, Debug, PartialEq)]
pub struct StampedOdometry {
    /// Seconds.
    pub stamp: f64,
    /// The robot pose in the odometry frame.
    pub pose: Pose2,
    /// Forward and angular velocity `(v, ω)` (m/s, rad/s), when recorded.
    pub velocity: Option<(f64, f64)>,
    /// 1-based line number (CARMEN) or message number in file order (MCAP).
    pub source_index: usize,
}

/// What was odd about a log, counted. None of these is an error.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LogAnomalies {
    /// Scans whose stamp is earlier than the previous scan's (in file order).
    pub scans_out_of_order: usize,
    /// Odometry records whose stamp is earlier than the previous one's.
    pub odometry_out_of_order: usize,
    /// Scans with the same stamp as the previous scan.
    pub duplicate_scan_stamps: usize,
    /// Records cut short at the end of the file (an unterminated last line, a cut gzip or MCAP
    /// stream in lenient mode).
    pub truncated_lines: usize,
    /// Malformed records skipped in lenient mode.
    pub skipped_lines: usize,
    /// Beams at or beyond the sensor's maximum range ("no return"; `+inf` in ROS).
    pub max_range_beams: usize,
    /// Beams that are not a measurement: NaN, `-inf`, negative, zero, or not above the minimum range.
    pub invalid_beams: usize,
}

impl LogAnomalies {
    /// Every count by name, in a fixed order (for reports).
    pub fn counts(&self) -> [(&'static str, usize); 7] {
        [
            ("scans_out_of_order", self.scans_out_of_order),
            ("odometry_out_of_order", self.odometry_out_of_order),
            ("duplicate_scan_stamps", self.duplicate_scan_stamps),
            ("truncated_lines", self.truncated_lines),
            ("skipped_lines", self.skipped_lines),
            ("max_range_beams", self.max_range_beams),
            ("invalid_beams", self.invalid_beams),
        ]
    }
}

/// A whole log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LaserLog {
    /// The file name, for messages.
    pub source: String,
    /// Scans sorted by stamp.
    pub scans: Vec<StampedScan>,
    /// Odometry sorted by stamp (CARMEN `ODOM` lines, ROS 2 `nav_msgs/msg/Odometry`).
    pub odometry: Vec<StampedOdometry>,
    pub anomalies: LogAnomalies,
    /// Records of other kinds, skipped, per type (CARMEN `PARAM`, `SYNC`, `NEFF`…; MCAP schema
    /// names). Comments are not counted.
    pub other_records: BTreeMap<String, usize>,
    /// Wheel encoder counts, when the log records them instead of odometry poses (tinySLAM).
    pub wheel_ticks: Vec<WheelTicks>,
    /// The log carries no time: stamps are record numbers (DP-SLAM).
    pub synthetic_stamps: bool,
}

/// Cumulative wheel encoder counts at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WheelTicks {
    pub stamp: f64,
    pub left: i64,
    pub right: i64,
    /// 1-based line number.
    pub source_index: usize,
}

impl LaserLog {
    /// An empty log read from `source`.
    pub fn new(source: &str) -> Self {
        LaserLog {
            source: source.to_string(),
            ..LaserLog::default()
        }
    }
    /// Seconds from the first to the last scan (from the first to the last odometry record if
    /// there are no scans; 0 for a single record).
    pub fn duration(&self) -> f64 {
        let span = |first: Option<f64>, last: Option<f64>| match (first, last) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        };
        if self.scans.is_empty() {
            span(
                self.odometry.first().map(|o| o.stamp),
                self.odometry.last().map(|o| o.stamp),
            )
        } else {
            span(
                self.scans.first().map(|s| s.stamp),
                self.scans.last().map(|s| s.stamp),
            )
        }
    }
    /// Scans per second (0 when the duration is 0).
    pub fn scan_rate(&self) -> f64 {
        let d = self.duration();
        if d > 0.0 && self.scans.len() > 1 {
            (self.scans.len() - 1) as f64 / d
        } else {
            0.0
        }
    }
    /// Beams over all scans.
    pub fn total_beams(&self) -> usize {
        self.scans.iter().map(|s| s.scan.len()).sum()
    }
    /// Beams that hit a surface ([`LaserScan::is_valid`]).
    pub fn valid_beams(&self) -> usize {
        self.scans.iter().map(|s| s.scan.valid_count()).sum()
    }
    /// Field of view of the first scan (radians).
    pub fn field_of_view(&self) -> Option<f64> {
        self.scans.first().map(|s| s.scan.field_of_view())
    }
    /// Angle between consecutive beams of the first scan (radians).
    pub fn angular_resolution(&self) -> Option<f64> {
        let s = &self.scans.first()?.scan;
        if s.len() < 2 {
            return None;
        }
        Some(s.field_of_view() / (s.len() - 1) as f64)
    }
    /// Scans that carry an odometry pose.
    pub fn scans_with_odometry(&self) -> usize {
        self.scans.iter().filter(|s| s.odom.is_some()).count()
    }
    /// Whether there is any odometry: odometry records, or poses inside the scans.
    pub fn has_odometry(&self) -> bool {
        !self.odometry.is_empty() || self.scans.iter().any(|s| s.odom.is_some())
    }

    /// Count anomalies that need the whole log, then sort by stamp (stable). Readers call this last.
    pub(crate) fn finish(&mut self) -> Result<(), IoError> {
        if self.scans.is_empty() && self.odometry.is_empty() {
            return Err(IoError::Invalid {
                file: self.source.clone(),
                message: "no laser scans or odometry records".into(),
            });
        }
        let a = &mut self.anomalies;
        for w in self.scans.windows(2) {
            if w[1].stamp < w[0].stamp {
                a.scans_out_of_order += 1;
            } else if w[1].stamp == w[0].stamp {
                a.duplicate_scan_stamps += 1;
            }
        }
        a.odometry_out_of_order += self
            .odometry
            .windows(2)
            .filter(|w| w[1].stamp < w[0].stamp)
            .count();
        for s in &self.scans {
            let (max, invalid) = classify_beams(&s.scan);
            a.max_range_beams += max;
            a.invalid_beams += invalid;
        }
        self.scans.sort_by(|a, b| a.stamp.total_cmp(&b.stamp));
        self.odometry.sort_by(|a, b| a.stamp.total_cmp(&b.stamp));
        self.wheel_ticks.sort_by(|a, b| a.stamp.total_cmp(&b.stamp));
        Ok(())
    }
}

/// `(no-return beams, invalid beams)` of a scan; the rest are [`LaserScan::is_valid`].
pub fn classify_beams(scan: &LaserScan) -> (usize, usize) {
    let (mut max, mut invalid) = (0, 0);
    for (i, &r) in scan.ranges().iter().enumerate() {
        if scan.is_valid(i) {
            continue;
        }
        if r >= scan.range_max() {
            max += 1; // includes +inf
        } else {
            invalid += 1;
        }
    }
    (max, invalid)
}

/// How to read a log.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LogOptions {
    /// Skip malformed records (counted in [`LogAnomalies::skipped_lines`]) instead of failing.
    pub lenient: bool,
}

const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];
/// The 8 bytes every MCAP file starts with.
pub const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Read a CARMEN log (plain or gzip) or a ROS 2 MCAP bag.
pub fn read_laser_log(path: &Path, opts: &LogOptions) -> Result<LaserLog, IoError> {
    let name = path.display().to_string();
    let raw = std::fs::read(path).map_err(|source| IoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut truncated_stream = false;
    let bytes = if raw.starts_with(&GZIP_MAGIC) {
        let mut out = Vec::new();
        match flate2::read::MultiGzDecoder::new(&raw[..]).read_to_end(&mut out) {
            Ok(_) => out,
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof && opts.lenient => {
                truncated_stream = true;
                out
            }
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
                return Err(IoError::Invalid {
                    file: name,
                    message: format!(
                        "gzip stream is cut short after {} bytes of text (use --lenient to read them)",
                        out.len()
                    ),
                })
            }
            Err(e) => {
                return Err(IoError::Invalid {
                    file: name,
                    message: format!("not a valid gzip stream: {e}"),
                })
            }
        }
    } else {
        raw
    };
    let is_mcap = bytes.starts_with(MCAP_MAGIC)
        || path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    if is_mcap {
        return read_mcap_bytes(&bytes, &name, opts);
    }
    let text = match std::str::from_utf8(&bytes) {
        Ok(t) => std::borrow::Cow::Borrowed(t),
        Err(_) if opts.lenient => String::from_utf8_lossy(&bytes),
        Err(e) => {
            let line = 1 + bytes[..e.valid_up_to()]
                .iter()
                .filter(|b| **b == b'\n')
                .count();
            return Err(IoError::Parse {
                file: name,
                line,
                message: "not UTF-8 text (not a CARMEN log?)".into(),
            });
        }
    };
    let mut log = if super::dpslam::is_dpslam(&text) {
        super::dpslam::parse_dpslam(&text, &name, opts)?
    } else if super::tinyslam::is_tinyslam(&text) {
        super::tinyslam::parse_tinyslam(&text, &name, opts)?
    } else {
        super::carmen::parse_carmen_unsorted(&text, &name, opts)?
    };
    if truncated_stream && text.ends_with('\n') {
        // the cut fell on a line boundary: the last record may be whole, but the stream was cut
        log.anomalies.truncated_lines += 1;
    }
    log.finish()?;
    Ok(log)
}

#[cfg(feature = "mcap")]
fn read_mcap_bytes(bytes: &[u8], name: &str, opts: &LogOptions) -> Result<LaserLog, IoError> {
    super::ros2::parse_mcap(bytes, name, opts)
}

#[cfg(not(feature = "mcap"))]
fn read_mcap_bytes(_: &[u8], name: &str, _: &LogOptions) -> Result<LaserLog, IoError> {
    Err(IoError::Invalid {
        file: name.to_string(),
        message: "MCAP bags need flatsam built with the `mcap` feature".into(),
    })
}

/// The lines of a text log with their 1-based numbers, and whether each is a last line the file
/// cuts short (no final newline): what every text reader treats as truncated rather than malformed.
pub(crate) fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str, bool)> {
    let unterminated = !text.is_empty() && !text.ends_with('\n');
    let last = text.lines().count();
    text.lines()
        .enumerate()
        .map(move |(i, raw)| (i + 1, raw, unterminated && i + 1 == last))
}
