//! The commands.

pub mod certify;
pub mod eval;
pub mod info;
pub mod log_info;
pub mod scan_odometry;
pub mod solve;
