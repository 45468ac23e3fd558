//! Which scans are aligned against which: the keyframes near in sequence, and the revisits.
//!
//! A reading of keyframe `a` is matched against the lines of keyframe `b` for every ordered pair
//! `(a, b)` this module lists:
//! - **in sequence**: `0 < |a − b| < N` (`--multi-scan N`);
//! - **revisits**: `b` is at least `N` keyframes away and its scan overlaps `a`'s at the starting
//!   estimate (the final solve's): of `a`'s readings (every [`SAMPLE`]-th), at least a fraction
//!   [`RefineParams::revisit_overlap`] have a reading of `b` within the association gate
//!   ([`flatsam_factors::readings::ReadingsParams::max_distance`]). Each keyframe takes the
//!   [`RefineParams::revisits`] most overlapping, greedily from different passes (a keyframe
//!   fewer than `N` from one already taken is not taken), so one visit's lines lean on several
//!   other visits'. Each revisit is listed both ways.
//!
//! Without revisits, two passes through one corridor are tied only by the loop closure between
//! them, one relative pose, so the walls they see stay two walls a few centimetres apart; with
//! them, each reading of one pass leans on the other pass's lines as on its neighbours', and the
//! edges between a revisit pair (its closure or its match) leave the graph like the sequential
//! matches do.

use super::RefineParams;
use flatsam_factors::readings::ScanSurfaces;
use flatsam_factors::{Point2, Pose2};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use rayon::prelude::*;
use std::collections::BTreeSet;

/// Every `SAMPLE`-th reading of a scan tells where it overlaps others.
pub const SAMPLE: usize = 4;

/// Which keyframes' readings lean on which keyframes' lines.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Pairs {
    /// Every ordered pair: the readings of `a` against the lines of `b`.
    pub ordered: Vec<(usize, usize)>,
    /// The revisits, `a < b`.
    pub revisits: BTreeSet<(usize, usize)>,
}

/// The pairs of the keyframes whose scans are `surfaces` (from
/// [`ReadingsParams::surfaces`](flatsam_factors::readings::ReadingsParams::surfaces)), at `poses`
/// (see the module docs).
pub fn pairs(surfaces: &[ScanSurfaces], poses: &[Pose2], params: &RefineParams) -> Pairs {
    let n = poses.len();
    let w = params.multi_scan;
    let mut set: BTreeSet<(usize, usize)> = BTreeSet::new();
    for a in 0..n {
        for b in a.saturating_sub(w - 1)..(a + w).min(n) {
            if b != a {
                set.insert((a, b));
            }
        }
    }
    let revisits = if params.revisits > 0 && n > w {
        revisit_pairs(surfaces, poses, params)
    } else {
        BTreeSet::new()
    };
    for &(a, b) in &revisits {
        set.insert((a, b));
        set.insert((b, a));
    }
    Pairs {
        ordered: set.into_iter().collect(),
        revisits,
    }
}

/// Each keyframe's sampled readings in the world.
fn sampled(surfaces: &[ScanSurfaces], poses: &[Pose2]) -> Vec<Vec<Point2>> {
    surfaces
        .iter()
        .zip(poses)
        .map(|(s, p)| {
            s.readings
                .iter()
                .step_by(SAMPLE)
                .map(|r| p.transform_from(&r.point_at(r.range)))
                .collect()
        })
        .collect()
}

fn revisit_pairs(
    surfaces: &[ScanSurfaces],
    poses: &[Pose2],
    params: &RefineParams,
) -> BTreeSet<(usize, usize)> {
    overlapping(
        &sampled(surfaces, poses),
        &Overlap {
            min_gap: params.multi_scan,
            per_keyframe: params.revisits,
            min_overlap: params.revisit_overlap,
            radius: params.readings.max_distance,
        },
    )
}

/// What [`overlapping`] takes as a revisit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Overlap {
    /// Keyframes at least this many apart.
    pub min_gap: usize,
    /// At most this many per keyframe, at least `min_gap` apart from one another.
    pub per_keyframe: usize,
    /// The fewest of a keyframe's points with one of the other's within `radius` (a fraction).
    pub min_overlap: f64,
    /// How near a point of the other keyframe must be (metres).
    pub radius: f64,
}

/// The revisit pairs `(a, b)`, `a < b`, of keyframes whose points in the world are `points`:
/// each keyframe takes the [`Overlap::per_keyframe`] others that overlap it most, greedily from
/// different passes (see the module docs).
pub fn overlapping(points: &[Vec<Point2>], o: &Overlap) -> BTreeSet<(usize, usize)> {
    let w = o.min_gap;
    let mut coords = Vec::new();
    let mut owner = Vec::new();
    for (k, pts) in points.iter().enumerate() {
        for p in pts {
            coords.push([p.x, p.y]);
            owner.push(k);
        }
    }
    if coords.is_empty() || o.per_keyframe == 0 {
        return BTreeSet::new();
    }
    let tree: ImmutableKdTree<f64, u32, 2, 32> = ImmutableKdTree::new_from_slice(&coords);
    let r = o.radius;
    let chosen: Vec<Vec<usize>> = points
        .par_iter()
        .enumerate()
        .map(|(a, pts)| {
            // each other keyframe once per point of a's it has a point near, then counted
            let mut near = Vec::new();
            let mut seen = Vec::new();
            for p in pts {
                seen.clear();
                for q in tree.within_unsorted::<SquaredEuclidean>(&[p.x, p.y], r * r) {
                    let b = owner[q.item as usize];
                    if b.abs_diff(a) >= w {
                        seen.push(b);
                    }
                }
                seen.sort_unstable();
                seen.dedup();
                near.extend_from_slice(&seen);
            }
            near.sort_unstable();
            let need = (o.min_overlap * pts.len() as f64).ceil().max(1.0) as usize;
            let mut order: Vec<(usize, usize)> = near
                .chunk_by(|x, y| x == y)
                .map(|c| (c[0], c.len()))
                .filter(|&(_, hits)| hits >= need)
                .collect();
            // most overlap first; ties by index, so every run chooses the same
            order.sort_by(|x, y| y.1.cmp(&x.1).then(x.0.cmp(&y.0)));
            let mut taken: Vec<usize> = Vec::new();
            for (b, _) in order {
                if taken.len() == o.per_keyframe {
                    break;
                }
                if taken.iter().all(|&t| t.abs_diff(b) >= w) {
                    taken.push(b);
                }
            }
            taken
        })
        .collect();
    let mut out = BTreeSet::new();
    for (a, bs) in chosen.iter().enumerate() {
        for &b in bs {
            out.insert((a.min(b), a.max(b)));
        }
    }
    out
}
