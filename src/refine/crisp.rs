//! How crisp a map is: the thickness of its walls.
//!
//! A map drawn from a perfect trajectory with perfect readings puts every point of a wall on one
//! line; pose errors and reading noise spread the points across it. [`wall_thickness`] measures
//! that spread: for each map point with enough neighbours within `radius` (from every scan), the
//! neighbours' principal direction is the wall; where the neighbourhood is a line (its spread
//! along the principal direction at least [`ELONGATION`] times that across), the point's distance
//! to the line through the neighbours' centroid counts. The RMS of those distances is the wall
//! thickness. It is computed the same way on any two maps of one log, so refinement can be
//! compared with no refinement.

use flatsam_factors::{LaserScan, Point2, Pose2};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use nalgebra::Matrix2;
use rayon::prelude::*;

/// The neighbourhood's variance along the wall over that across it, at least. With the default
/// radius of 0.3 m a straight wall's spread along is about `0.6² / 12`, so a neighbourhood up to
/// about 6 cm thick (σ across) still counts: thick walls are measured, not left out.
pub const ELONGATION: f64 = 9.0;

/// The fewest neighbours a point needs to count.
pub const MIN_NEIGHBOURS: usize = 8;

/// A map's wall thickness.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct WallThickness {
    /// Map points.
    pub points: usize,
    /// Points on a wall (a linear neighbourhood).
    pub on_walls: usize,
    /// RMS distance of those points to their walls (metres).
    pub rms: f64,
    /// The median distance (metres): the typical point, where the RMS weighs the few far from
    /// their neighbourhood's line (clutter, corners within the radius) most.
    pub median: f64,
}

/// The points of `scans`, each from its sensor's pose in the world, beams within `max_range`.
pub fn map_points<'a>(
    scans: impl Iterator<Item = (Pose2, &'a LaserScan)>,
    max_range: f64,
) -> Vec<Point2> {
    let mut out = Vec::new();
    for (pose, scan) in scans {
        for i in 0..scan.len() {
            if scan.is_valid(i) && scan.ranges()[i] <= max_range {
                out.push(pose.transform_from(&scan.point(i)));
            }
        }
    }
    out
}

/// The neighbourhood radius the measurements use (metres).
pub const RADIUS: f64 = 0.3;

/// The wall thickness of `points` with neighbourhoods of `radius` (see the module docs).
pub fn wall_thickness(points: &[Point2], radius: f64) -> WallThickness {
    if points.is_empty() {
        return WallThickness::default();
    }
    let coords: Vec<[f64; 2]> = points.iter().map(|p| [p.x, p.y]).collect();
    let tree: ImmutableKdTree<f64, u32, 2, 32> = ImmutableKdTree::new_from_slice(&coords);
    let r2 = radius * radius;
    let d2: Vec<Option<f64>> = points
        .par_iter()
        .map(|p| {
            let near = tree.within_unsorted::<SquaredEuclidean>(&[p.x, p.y], r2);
            if near.len() < MIN_NEIGHBOURS {
                return None;
            }
            let n = near.len() as f64;
            let mean = near
                .iter()
                .fold(Point2::zeros(), |a, q| a + points[q.item as usize])
                / n;
            let mut s = Matrix2::zeros();
            for q in &near {
                let d = points[q.item as usize] - mean;
                s += d * d.transpose();
            }
            let eig = (s / n).symmetric_eigen();
            let (lo, hi) = if eig.eigenvalues[0] <= eig.eigenvalues[1] {
                (0, 1)
            } else {
                (1, 0)
            };
            if eig.eigenvalues[hi] >= ELONGATION * eig.eigenvalues[lo].max(0.0) {
                let normal = eig.eigenvectors.column(lo);
                let e = normal.dot(&(p - mean));
                Some(e * e)
            } else {
                None
            }
        })
        .collect();
    let mut on: Vec<f64> = d2.into_iter().flatten().collect();
    if on.is_empty() {
        return WallThickness {
            points: points.len(),
            ..Default::default()
        };
    }
    let rms = (on.iter().sum::<f64>() / on.len() as f64).sqrt();
    let mid = on.len() / 2;
    let median = on
        .select_nth_unstable_by(mid, |a, b| a.total_cmp(b))
        .1
        .sqrt();
    WallThickness {
        points: points.len(),
        on_walls: on.len(),
        rms,
        median,
    }
}
