//! How file ids map to keys: pose `i` is `x{i}`, point `i` is `l{i}`.

use flatsam_factors::Key;

#[inline]
pub fn pose_key(id: u64) -> Key {
    Key::pose(id)
}

#[inline]
pub fn point_key(id: u64) -> Key {
    Key::landmark(id)
}
