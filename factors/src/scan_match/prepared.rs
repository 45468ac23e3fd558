//! A scan made ready for matching: its valid points, a local line fit at each point (tangent,
//! normal, incidence angle), each point's sensor-noise covariance, and a kd-tree over the points.
//!
//! Both matchers use the same preparation, so a keyframe's scan is prepared once and matched
//! against its neighbours as often as needed.

use super::{RangeBearingNoise, ScanMatchError};
use crate::{LaserScan, Point2};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use nalgebra::{Matrix2, Vector2};

/// How the local line fit around each point is made.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceParams {
    /// Neighbours taken on each side of a point, in beam order (the fit uses up to `2w + 1` points).
    pub half_window: usize,
    /// Neighbours farther than this from the point (metres) are left out of its fit: they lie on
    /// another surface.
    pub max_neighbor_distance: f64,
    /// A fit whose points scatter more than this (RMS distance to the line, metres) is not a line
    /// (a corner, clutter): the point gets no tangent.
    pub max_fit_rms: f64,
}

impl Default for SurfaceParams {
    fn default() -> Self {
        SurfaceParams {
            half_window: 3,
            max_neighbor_distance: 0.3,
            max_fit_rms: 0.03,
        }
    }
}

/// The local surface at a point, from a line fit through its neighbours.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Unit tangent of the fitted line.
    pub tangent: Vector2<f64>,
    /// Unit normal, pointing towards the sensor.
    pub normal: Vector2<f64>,
    /// Incidence angle `α ∈ (0, π/2]` between the beam and the surface (`π/2`: the beam hits the
    /// surface head-on).
    pub incidence: f64,
    /// Variance of the fitted direction (rad²): the fit's residual variance over the points'
    /// spread along the line, `σ² / Σ (s_i − s̄)²`.
    pub direction_variance: f64,
    /// The centroid of the fitted points: the line passes through it.
    pub centroid: Point2,
    /// How many points the fit used.
    pub points: usize,
}

/// A scan ready for matching.
#[derive(Clone)]
pub struct PreparedScan {
    points: Vec<Point2>,
    ranges: Vec<f64>,
    bearings: Vec<f64>,
    surfaces: Vec<Option<Surface>>,
    noise_cov: Vec<Matrix2<f64>>,
    surface_variance: f64,
    segments: Vec<u32>,
    surface_runs: Vec<Option<u32>>,
    histogram: Vec<f64>,
    angular_step: f64,
    tree: ImmutableKdTree<f64, u32, 2, 32>,
}

impl PreparedScan {
    /// Prepare the valid beams of `scan`. Fails when fewer than `min_points` beams are valid.
    pub fn try_new(
        scan: &LaserScan,
        noise: &RangeBearingNoise,
        surface: &SurfaceParams,
        min_points: usize,
    ) -> Result<Self, ScanMatchError> {
        let valid = scan.valid_points();
        let min_points = min_points.max(3);
        if valid.len() < min_points {
            return Err(ScanMatchError::TooFewPoints {
                valid: valid.len(),
                required: min_points,
            });
        }
        let points: Vec<Point2> = valid.iter().map(|v| v.1).collect();
        let ranges: Vec<f64> = valid.iter().map(|v| scan.ranges()[v.0]).collect();
        let bearings: Vec<f64> = valid.iter().map(|v| scan.angles()[v.0]).collect();
        let angular_step = median_step(scan.angles());
        let surfaces: Vec<Option<Surface>> = (0..points.len())
            .map(|k| fit_surface(&points, k, surface))
            .collect();
        let noise_cov = ranges
            .iter()
            .zip(&bearings)
            .map(|(&r, &b)| noise.point_covariance(r, b))
            .collect();
        // Runs of neighbouring points (no gap wider than the fit's neighbour distance).
        let mut segments = Vec::with_capacity(points.len());
        let mut id = 0u32;
        for k in 0..points.len() {
            if k > 0 && (points[k] - points[k - 1]).norm() > surface.max_neighbor_distance {
                id += 1;
            }
            segments.push(id);
        }
        let surface_runs = surface_runs(&surfaces, &segments);
        let coords: Vec<[f64; 2]> = points.iter().map(|p| [p.x, p.y]).collect();
        let mut prepared = PreparedScan {
            tree: ImmutableKdTree::new_from_slice(&coords),
            points,
            ranges,
            bearings,
            surfaces,
            noise_cov,
            surface_variance: noise.sigma_surface * noise.sigma_surface,
            segments,
            surface_runs,
            histogram: Vec::new(),
            angular_step,
        };
        prepared.histogram = super::histogram::histogram(&prepared, 0.0);
        Ok(prepared)
    }

    /// Several prepared scans as one reference, each moved into a common frame by its pose there
    /// (a local map: the keyframes around a scan, placed by the solved graph). Each point keeps
    /// its own scan's surface fit (rotated with it), range, bearing and noise (its covariance
    /// rotated, `R Σ Rᵀ`); runs and segments stay per scan (renumbered, so none spans two
    /// scans); the surface variance and angular step are the first part's. `None` without parts.
    pub fn merged(parts: &[(&PreparedScan, crate::Pose2)]) -> Option<PreparedScan> {
        let first = parts.first()?.0;
        let n: usize = parts.iter().map(|(p, _)| p.len()).sum();
        let mut out = PreparedScan {
            points: Vec::with_capacity(n),
            ranges: Vec::with_capacity(n),
            bearings: Vec::with_capacity(n),
            surfaces: Vec::with_capacity(n),
            noise_cov: Vec::with_capacity(n),
            surface_variance: first.surface_variance,
            segments: Vec::with_capacity(n),
            surface_runs: Vec::with_capacity(n),
            histogram: Vec::new(),
            angular_step: first.angular_step,
            tree: ImmutableKdTree::new_from_slice(&[[0.0, 0.0]]),
        };
        let (mut segment_base, mut run_base) = (0u32, 0u32);
        for (scan, pose) in parts {
            let r = pose.r.matrix();
            out.points
                .extend(scan.points.iter().map(|p| pose.transform_from(p)));
            out.ranges.extend_from_slice(&scan.ranges);
            out.bearings.extend_from_slice(&scan.bearings);
            out.surfaces.extend(scan.surfaces.iter().map(|s| {
                s.map(|s| Surface {
                    tangent: r * s.tangent,
                    normal: r * s.normal,
                    centroid: pose.transform_from(&s.centroid),
                    ..s
                })
            }));
            out.noise_cov
                .extend(scan.noise_cov.iter().map(|c| r * c * r.transpose()));
            out.segments
                .extend(scan.segments.iter().map(|g| g + segment_base));
            out.surface_runs
                .extend(scan.surface_runs.iter().map(|u| u.map(|u| u + run_base)));
            segment_base += scan.segments.last().map_or(0, |g| g + 1);
            run_base += scan
                .surface_runs
                .iter()
                .flatten()
                .max()
                .map_or(0, |u| u + 1);
        }
        let coords: Vec<[f64; 2]> = out.points.iter().map(|p| [p.x, p.y]).collect();
        out.tree = ImmutableKdTree::new_from_slice(&coords);
        out.histogram = super::histogram::histogram(&out, 0.0);
        Some(out)
    }

    /// The orientation histogram of the scan's surfaces (see [`super::histogram`]).
    pub(crate) fn histogram(&self) -> &[f64] {
        &self.histogram
    }

    /// Number of (valid) points.
    pub fn len(&self) -> usize {
        self.points.len()
    }
    /// Whether the scan has no valid points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    /// The valid points in beam order (sensor frame, metres).
    pub fn points(&self) -> &[Point2] {
        &self.points
    }
    /// Point `k` (sensor frame, metres).
    pub fn point(&self, k: usize) -> &Point2 {
        &self.points[k]
    }
    /// Measured range of point `k` (metres).
    pub fn range(&self, k: usize) -> f64 {
        self.ranges[k]
    }
    /// Bearing of point `k` (radians, sensor frame).
    pub fn bearing(&self, k: usize) -> f64 {
        self.bearings[k]
    }
    /// The local surface at point `k`, if its neighbours fit a line.
    pub fn surface(&self, k: usize) -> Option<&Surface> {
        self.surfaces[k].as_ref()
    }
    /// The surface error's variance σ_s² (m², see [`RangeBearingNoise::sigma_surface`]).
    pub fn surface_variance(&self) -> f64 {
        self.surface_variance
    }
    /// Sensor-noise covariance of point `k` (sensor frame).
    pub fn noise_covariance(&self, k: usize) -> &Matrix2<f64> {
        &self.noise_cov[k]
    }
    /// The run of neighbouring points (one surface, seen without a gap) that point `k` belongs to;
    /// runs are numbered in beam order.
    pub fn segment(&self, k: usize) -> u32 {
        self.segments[k]
    }
    /// The run of neighbouring points on one flat surface that point `k` belongs to (`None` for a
    /// point without a fitted surface): a run ends at a gap and where the surface turns by more
    /// than 15° (0.26 rad) between neighbours. Runs are numbered in beam order.
    pub fn surface_run(&self, k: usize) -> Option<u32> {
        self.surface_runs[k]
    }
    /// Angle between neighbouring beams (the median spacing of the scan's bearings).
    pub fn angular_step(&self) -> f64 {
        self.angular_step
    }
    /// Index and squared distance of the point nearest to `q`.
    #[inline]
    pub fn nearest(&self, q: &Point2) -> (usize, f64) {
        let n = self.tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y]);
        (n.item as usize, n.distance)
    }
}

fn median_step(angles: &[f64]) -> f64 {
    let mut steps: Vec<f64> = angles
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .filter(|s| *s > 0.0)
        .collect();
    if steps.is_empty() {
        return 0.0;
    }
    steps.sort_by(f64::total_cmp);
    steps[steps.len() / 2]
}

/// Total least-squares line through the neighbours of point `k` (principal axis of their scatter).
fn fit_surface(points: &[Point2], k: usize, params: &SurfaceParams) -> Option<Surface> {
    let p = points[k];
    let lo = k.saturating_sub(params.half_window);
    let hi = (k + params.half_window + 1).min(points.len());
    let max_d2 = params.max_neighbor_distance * params.max_neighbor_distance;
    // Walk outwards from k and stop at the first gap on each side, so the fit stays on one surface.
    let mut members = vec![p];
    for side in [-1isize, 1] {
        let mut prev = p;
        let mut idx = k as isize + side;
        while idx >= lo as isize && idx < hi as isize {
            let q = points[idx as usize];
            if (q - prev).norm_squared() > max_d2 {
                break;
            }
            members.push(q);
            prev = q;
            idx += side;
        }
    }
    if members.len() < 3 {
        return None;
    }
    let n = members.len() as f64;
    let mean = members.iter().fold(Vector2::zeros(), |a, q| a + q) / n;
    let mut s = Matrix2::zeros();
    for q in &members {
        let d = q - mean;
        s += d * d.transpose();
    }
    s /= n;
    let eig = s.symmetric_eigen();
    let (i_min, i_max) = if eig.eigenvalues[0] <= eig.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let rms = eig.eigenvalues[i_min].max(0.0).sqrt();
    // σ² of the residuals with two parameters fitted; the spread is Σ (s_i − s̄)² = n λ_max
    let direction_variance = if members.len() > 2 {
        eig.eigenvalues[i_min].max(0.0) * n / (n - 2.0) / (n * eig.eigenvalues[i_max])
    } else {
        0.0
    };
    if rms > params.max_fit_rms || eig.eigenvalues[i_max] <= 0.0 {
        return None;
    }
    let tangent: Vector2<f64> = eig.eigenvectors.column(i_max).into_owned().normalize();
    let mut normal = Vector2::new(-tangent.y, tangent.x);
    if normal.dot(&p) > 0.0 {
        normal = -normal;
    }
    let r = p.norm();
    if r <= 0.0 {
        return None;
    }
    // cos(π/2 − α) = |n · b|: the beam along the normal hits head-on.
    let incidence = (normal.dot(&p).abs() / r).clamp(0.0, 1.0).asin();
    Some(Surface {
        tangent,
        normal,
        incidence,
        direction_variance,
        centroid: mean,
        points: members.len(),
    })
}

/// Neighbouring points whose fitted surfaces turn by more than this (radians) lie on different
/// surfaces (a corner, a bend).
pub const SURFACE_TURN: f64 = 0.26;

/// Runs of neighbouring points on one flat surface (see [`PreparedScan::surface_run`]).
fn surface_runs(surfaces: &[Option<Surface>], segments: &[u32]) -> Vec<Option<u32>> {
    let cos_turn = SURFACE_TURN.cos();
    let mut out = Vec::with_capacity(surfaces.len());
    let (mut id, mut next) = (0u32, 0u32);
    let mut prev: Option<(usize, Vector2<f64>)> = None;
    for (k, s) in surfaces.iter().enumerate() {
        match s {
            None => {
                out.push(None);
                prev = None;
            }
            Some(s) => {
                let same = prev.is_some_and(|(j, n)| {
                    j + 1 == k && segments[j] == segments[k] && n.dot(&s.normal) >= cos_turn
                });
                if !same {
                    id = next;
                    next += 1;
                }
                out.push(Some(id));
                prev = Some((k, s.normal));
            }
        }
    }
    out
}

impl std::fmt::Debug for PreparedScan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PreparedScan")
            .field("points", &self.points.len())
            .field("angular_step", &self.angular_step)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scan_match::{ScanMatcher, Wlsm};
    use crate::testing::scan::{Room, Sensor};
    use crate::testing::Rng;
    use crate::Pose2;

    fn prepared(room: &Room, at: &Pose2, rng: &mut Rng) -> PreparedScan {
        let scan = room.scan(at, &Sensor::lms(), rng);
        PreparedScan::try_new(
            &scan,
            &RangeBearingNoise::default(),
            &SurfaceParams::default(),
            30,
        )
        .unwrap()
    }

    #[test]
    fn a_merged_scan_holds_each_part_moved_and_keeps_runs_apart() {
        let room = Room::office();
        let mut rng = Rng::new(3);
        let a = prepared(&room, &Pose2::new(-2.0, 0.5, 0.3), &mut rng);
        let b = prepared(&room, &Pose2::new(1.0, -0.5, 2.0), &mut rng);
        let t = Pose2::new(0.4, -0.2, 0.7);
        let m = PreparedScan::merged(&[(&a, Pose2::identity()), (&b, t)]).unwrap();
        assert_eq!(m.len(), a.len() + b.len());
        for k in 0..b.len() {
            let j = a.len() + k;
            assert!((m.point(j) - t.transform_from(b.point(k))).norm() < 1e-12);
            assert_eq!(m.range(j), b.range(k));
            if let (Some(sm), Some(sb)) = (m.surface(j), b.surface(k)) {
                assert!((sm.normal - t.r.matrix() * sb.normal).norm() < 1e-12);
                assert_eq!(sm.incidence, sb.incidence);
            }
            let c = t.r.matrix() * b.noise_covariance(k) * t.r.matrix().transpose();
            assert!((m.noise_covariance(j) - c).norm() < 1e-15);
        }
        // no segment or run joins the two parts
        let last_a = m.segment(a.len() - 1);
        assert!((a.len()..m.len()).all(|j| m.segment(j) > last_a));
        let runs_a: Vec<u32> = (0..a.len()).filter_map(|j| m.surface_run(j)).collect();
        let runs_b: Vec<u32> = (a.len()..m.len())
            .filter_map(|j| m.surface_run(j))
            .collect();
        assert!(runs_b.iter().all(|r| !runs_a.contains(r)));
        // the nearest point of a moved point of b is itself
        let q = t.transform_from(b.point(5));
        assert_eq!(m.nearest(&q).0, a.len() + 5);
        assert!(PreparedScan::merged(&[]).is_none());
    }

    #[test]
    fn a_scan_matched_against_a_local_map_finds_its_pose() {
        let room = Room::office();
        let mut rng = Rng::new(11);
        let poses = [
            Pose2::new(-1.0, 0.0, 0.0),
            Pose2::new(-0.4, 0.1, 0.25),
            Pose2::new(0.2, 0.2, 0.5),
        ];
        let scans: Vec<PreparedScan> = poses.iter().map(|p| prepared(&room, p, &mut rng)).collect();
        // the local map in the frame of the middle keyframe
        let parts: Vec<(&PreparedScan, Pose2)> = [1, 0, 2]
            .iter()
            .map(|&j| (&scans[j], poses[1].between(&poses[j])))
            .collect();
        let map = PreparedScan::merged(&parts).unwrap();
        let at = Pose2::new(-0.1, 0.15, 0.4);
        let current = prepared(&room, &at, &mut rng);
        let truth = poses[1].between(&at);
        let guess = truth.compose(&Pose2::new(0.05, -0.04, 0.03));
        let r = Wlsm::default().match_scans(&map, &current, &guess).unwrap();
        let e = truth.between(&r.delta);
        assert!(
            e.t.norm() < 0.01 && e.theta().abs() < 0.2f64.to_radians(),
            "{e:?}"
        );
    }
}
