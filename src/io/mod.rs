//! Reading and writing graph files, and reading laser logs.
//!
//! - [`g2o`]: g2o text graphs (`VERTEX_SE2`, `EDGE_SE2`, `VERTEX_XY`, `EDGE_SE2_XY`, `FIX`) and TORO /
//!   HOG-Man graphs (`VERTEX2`, `EDGE2`), read into one [`GraphFile`] document and written back.
//! - [`log`]: laser logs (time-stamped scans and odometry) from [`carmen`] text logs
//!   (optionally gzip-compressed), ROS 2 MCAP bags, [`dpslam`] and [`tinyslam`] logs, or a format
//!   of the caller's ([`LogFormat`]), through one [`LogReader`] ([`read_laser_log`]).
//! - [`tables`]: relations, `t x y θ` trajectories and vertex stamps (numeric text tables).
//! - [`output`]: outputs are checked before any work (never an input, never a device), staged in
//!   temporary files and renamed into place together, so a failed run leaves every file as it was.

pub mod document;
pub mod g2o;
pub mod log;
pub mod output;
#[cfg(feature = "mcap")]
pub mod ros2_msg;
pub mod tables;

pub use document::{Edge, EdgeKind, GraphFile, LineVertex, PoseOrder, VertexKind};
pub use g2o::{parse_graph, read_graph, write_g2o, write_toro, Format, ReadOptions};
pub use log::carmen::{self, parse_carmen};
pub use log::carmen_out::{write_carmen, CarmenScan};
#[cfg(feature = "mcap")]
pub use log::ros2::{self, parse_mcap};
pub use log::{dpslam, tinyslam};
pub use log::{
    read_laser_log, LaserLog, LogAnomalies, LogBuilder, LogFormat, LogOptions, LogReader,
    LogSummary, Record, RecordError, StampedOdometry, StampedScan, WheelTicks,
};
pub use output::{write_atomically, Outputs, Target};

use std::path::PathBuf;

/// What can go wrong reading or writing a file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// A problem at a line of an input file.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file's name, as given.
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the line.
        message: String,
    },
    /// A problem with the file as a whole.
    #[error("{file}: {message}")]
    Invalid {
        /// The file's name, as given.
        file: String,
        /// What is wrong with the file.
        message: String,
    },
    /// An input could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The input.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// An output could not be written.
    #[error("{path}: cannot write: {source}")]
    Write {
        /// The output.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// An output that flatsam refuses to write.
    #[error("{path}: refusing to write: {reason}")]
    Refused {
        /// The output.
        path: PathBuf,
        /// Why it is refused.
        reason: String,
    },
}
