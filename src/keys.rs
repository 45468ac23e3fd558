//! How file ids map to keys: pose `i` is `x{i}`, point `i` is `l{i}`, line `i` is `L{i}`.

use flatsam_factors::Key;

/// The key of pose `id` of a file: `x{id}`.
#[inline]
pub fn pose_key(id: u64) -> Key {
    Key::pose(id)
}

/// The key of point `id` of a file: `l{id}`.
#[inline]
pub fn point_key(id: u64) -> Key {
    Key::landmark(id)
}

/// The key of line `id` of a file: `L{id}`.
#[inline]
pub fn line_key(id: u64) -> Key {
    Key::line(id)
}

/// The key of reading `i` of keyframe `k` as a range variable: `r{k·2²⁰ + i}`.
#[inline]
pub fn range_key(k: usize, i: usize) -> Key {
    Key::symbol('r', ((k as u64) << 20) | i as u64)
}

/// The key of the bias of surface run `run` of keyframe `k`: `b{k·2²⁰ + run}`.
#[inline]
pub fn bias_key(k: usize, run: u32) -> Key {
    Key::symbol('b', ((k as u64) << 20) | run as u64)
}
