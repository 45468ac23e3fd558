//! The commands.

pub mod certify;
pub mod info;
pub mod solve;
