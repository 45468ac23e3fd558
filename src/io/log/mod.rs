//! Laser logs: time-stamped scans and odometry, from CARMEN text logs, ROS 2 bags, DP-SLAM and
//! tinySLAM logs, or a format of the caller's.
//!
//! [`read_laser_log`] decompresses a gzip file (detected by its magic bytes `1f 8b`, whatever its
//! name), then gives the bytes to the first [`LogFormat`] that recognises them:
//!
//! | format | recognised by | module |
//! |---|---|---|
//! | ROS 2 bag (MCAP) | the MCAP magic `\x89MCAP0\r\n`, or a `.mcap` name | [`ros2`] (feature `mcap`) |
//! | DP-SLAM | a first record `Odometry …` or `Laser …` | [`dpslam`] |
//! | tinySLAM / CoreSLAM | a first line of numbers, more than the header's | [`tinyslam`] |
//! | CARMEN (`.clf`, `.log`) | anything else | [`carmen`] |
//!
//! A [`LogReader`] holds that list; [`LogReader::with_format`] puts a format of the caller's in
//! front of the built-in ones, so a new log format needs no change to flatsam.
//!
//! Whatever the source, a [`LaserLog`] holds its scans and odometry sorted by stamp (a stable sort:
//! records with equal stamps keep their file order). Records that arrive out of order, beams with
//! no return and the like are *counted* in [`LogAnomalies`], not refused: real logs have them (the
//! Intel log has 631 FLASER records out of order). What is refused is a record that cannot be read
//! (see each reader), unless [`LogOptions::lenient`] is set, in which case it is skipped and counted
//! (the rules are in [`mod@format`], shared by every reader).
//!
//! A log with neither a scan nor an odometry record (an empty file, a file of comments or unknown
//! records only) is an error, [`IoError::Invalid`] "no laser scans or odometry records".

pub mod carmen;
pub mod carmen_out;
pub mod dpslam;
pub mod format;
#[cfg(feature = "mcap")]
pub mod ros2;
pub mod tinyslam;
pub mod types;

pub use format::{LogBuilder, LogFormat, Record, RecordError};
pub use types::{
    classify_beams, LaserLog, LogAnomalies, LogOptions, LogSummary, Span, StampedOdometry,
    StampedScan, WheelTicks,
};

use super::IoError;
use std::io::Read;
use std::path::Path;

const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];
/// The 8 bytes every MCAP file starts with.
pub const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// The formats a log may be in, tried in order.
pub struct LogReader {
    formats: Vec<Box<dyn LogFormat>>,
}

impl Default for LogReader {
    /// The built-in formats.
    fn default() -> Self {
        LogReader {
            formats: vec![
                Box::new(McapFormat),
                Box::new(dpslam::DpSlam),
                Box::new(tinyslam::TinySlam),
                Box::new(carmen::Carmen),
            ],
        }
    }
}

impl LogReader {
    /// Try `format` before the formats already known.
    pub fn with_format(mut self, format: Box<dyn LogFormat>) -> Self {
        self.formats.insert(0, format);
        self
    }
    /// The formats' names, in the order they are tried.
    pub fn formats(&self) -> Vec<&str> {
        self.formats.iter().map(|f| f.name()).collect()
    }

    /// Read the log at `path`.
    pub fn read(&self, path: &Path, opts: &LogOptions) -> Result<LaserLog, IoError> {
        let raw = std::fs::read(path).map_err(|source| IoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        self.read_bytes(&raw, path, opts)
    }

    /// Read a log held in memory; `path` names it (messages, extension).
    pub fn read_bytes(
        &self,
        raw: &[u8],
        path: &Path,
        opts: &LogOptions,
    ) -> Result<LaserLog, IoError> {
        let name = path.display().to_string();
        let (bytes, cut_stream) = gunzip(raw, &name, opts)?;
        let format = self
            .formats
            .iter()
            .find(|f| f.detect(&bytes, path))
            .ok_or_else(|| IoError::Invalid {
                file: name.clone(),
                message: format!(
                    "not a laser log in any known format ({})",
                    self.formats().join(", ")
                ),
            })?;
        let mut log = LogBuilder::new(&name, *opts);
        format.read(&bytes, &mut log)?;
        if cut_stream && bytes.ends_with(b"\n") {
            // the cut fell on a line boundary: the last record may be whole, but the stream was cut
            log.truncated();
        }
        log.finish()
    }
}

/// Read a laser log in any of the built-in formats (see the module notes).
pub fn read_laser_log(path: &Path, opts: &LogOptions) -> Result<LaserLog, IoError> {
    LogReader::default().read(path, opts)
}

/// The bytes, decompressed when they are gzip; and whether a gzip stream was cut short (lenient).
fn gunzip<'a>(
    raw: &'a [u8],
    name: &str,
    opts: &LogOptions,
) -> Result<(std::borrow::Cow<'a, [u8]>, bool), IoError> {
    if !raw.starts_with(&GZIP_MAGIC) {
        return Ok((std::borrow::Cow::Borrowed(raw), false));
    }
    let mut out = Vec::new();
    match flate2::read::MultiGzDecoder::new(raw).read_to_end(&mut out) {
        Ok(_) => Ok((out.into(), false)),
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof && opts.lenient => {
            Ok((out.into(), true))
        }
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Err(IoError::Invalid {
            file: name.to_string(),
            message: format!(
                "gzip stream is cut short after {} bytes of text (use --lenient to read them)",
                out.len()
            ),
        }),
        Err(e) => Err(IoError::Invalid {
            file: name.to_string(),
            message: format!("not a valid gzip stream: {e}"),
        }),
    }
}

/// ROS 2 bags: the [`ros2`] reader, or an error naming the missing feature.
struct McapFormat;

impl LogFormat for McapFormat {
    fn name(&self) -> &str {
        "ros2-mcap"
    }
    fn detect(&self, bytes: &[u8], path: &Path) -> bool {
        bytes.starts_with(MCAP_MAGIC)
            || path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("mcap"))
    }
    #[cfg(feature = "mcap")]
    fn read(&self, bytes: &[u8], log: &mut LogBuilder) -> Result<(), IoError> {
        ros2::read_records(bytes, log)
    }
    #[cfg(not(feature = "mcap"))]
    fn read(&self, _: &[u8], log: &mut LogBuilder) -> Result<(), IoError> {
        Err(IoError::Invalid {
            file: log.source().to_string(),
            message: "MCAP bags need flatsam built with the `mcap` feature".into(),
        })
    }
}
