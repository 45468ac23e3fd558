//! Reading and writing graph files, and reading laser logs.
//!
//! - [`g2o`]: g2o text graphs (`VERTEX_SE2`, `EDGE_SE2`, `VERTEX_XY`, `EDGE_SE2_XY`, `FIX`) and TORO /
//!   HOG-Man graphs (`VERTEX2`, `EDGE2`), read into one [`GraphFile`] document and written back.
//! - [`laser_log`]: laser logs (time-stamped scans and odometry) from [`carmen`] text logs
//!   (optionally gzip-compressed), [`ros2`] MCAP bags, [`dpslam`] and [`tinyslam`] logs, through
//!   one [`read_laser_log`].
//! - [`atomic`]: outputs are written to a temporary file and renamed into place, so a failed run
//!   never leaves a half-written file.

pub mod atomic;
pub mod carmen;
pub mod document;
pub mod dpslam;
pub mod g2o;
pub mod laser_log;
#[cfg(feature = "mcap")]
pub mod ros2;
pub mod tinyslam;

pub use atomic::write_atomically;
pub use carmen::parse_carmen;
pub use document::{Edge, EdgeKind, GraphFile};
pub use g2o::{parse_graph, read_graph, write_g2o, write_toro, Format, ReadOptions};
pub use laser_log::{
    read_laser_log, LaserLog, LogAnomalies, LogOptions, StampedOdometry, StampedScan, WheelTicks,
};
#[cfg(feature = "mcap")]
pub use ros2::parse_mcap;

use std::path::PathBuf;

/// What can go wrong reading or writing a file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    /// A problem at a line of an input file.
    #[error("{file}:{line}: {message}")]
    Parse {
        file: String,
        line: usize,
        message: String,
    },
    /// A problem with the file as a whole.
    #[error("{file}: {message}")]
    Invalid { file: String, message: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}
