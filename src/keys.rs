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
