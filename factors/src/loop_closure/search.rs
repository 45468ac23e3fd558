//! Correlative scan matching by branch and bound over a search window (Olson 2009; Hess et al.
//! 2016): the pose of a scan in a reference's likelihood field that maximises the mean field
//! value at the scan's points, exactly, over every pose of a discretised window.
//!
//! The window is `(±W_x, ±W_y, ±W_θ)` around a centre pose. Translations are steps of one cell
//! `r`; rotations are steps of `δθ = arccos(1 − r² / 2 d²)`, with `d` the farthest point's range, so
//! that no point moves by more than a cell between two rotations. Each rotation is one tree whose
//! nodes are blocks of `2^h × 2^h` translations; a node's bound is the mean of the max-filtered
//! grid `G_h` at the rotated points ([`super::LikelihoodGrid`]), which no translation in the block
//! can beat. Depth first, best child first, a node whose bound does not exceed the best leaf so far
//! (initially the acceptance score) is pruned; so the result is the brute-force optimum, or nothing
//! when no pose reaches the acceptance score.

use super::LikelihoodGrid;
use crate::{Point2, Pose2, Rot2};
use nalgebra::Matrix3;

/// A search window around a centre pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    /// The pose the window is centred on (the scan's frame in the reference's).
    pub center: Pose2,
    /// Half-widths in x and y (metres).
    pub linear: f64,
    /// Half-width in rotation (radians).
    pub angular: f64,
}

impl Window {
    /// A window of half-widths `linear` (metres) and `angular` (radians), each clamped to
    /// `[min, max]` (metres, radians).
    pub fn clamped(
        center: Pose2,
        linear: f64,
        angular: f64,
        min: (f64, f64),
        max: (f64, f64),
    ) -> Window {
        Window {
            center,
            linear: linear.max(min.0).min(max.0),
            angular: angular.max(min.1).min(max.1),
        }
    }

    /// The window covering `sigmas` standard deviations of a pose at `center` with covariance
    /// `cov` (right tangent, the frames of the search): the larger translational one in x and
    /// y, the rotational one in rotation; clamped as [`Window::clamped`].
    pub fn covering(
        center: Pose2,
        cov: &Matrix3<f64>,
        sigmas: f64,
        min: (f64, f64),
        max: (f64, f64),
    ) -> Window {
        let sigma_t = cov
            .fixed_view::<2, 2>(0, 0)
            .symmetric_eigenvalues()
            .max()
            .max(0.0)
            .sqrt();
        let sigma_r = cov[(2, 2)].max(0.0).sqrt();
        Window::clamped(center, sigmas * sigma_t, sigmas * sigma_r, min, max)
    }
}

/// The best pose found and its score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchResult {
    /// The scan's frame in the reference's frame.
    pub pose: Pose2,
    /// Mean field value at the scan's points, in `[0, 1]`.
    pub score: f64,
    /// The discretisation: translation step (metres) and rotation step (radians).
    pub steps: (f64, f64),
    /// Tree nodes whose bound was evaluated (the work done).
    pub nodes: usize,
}

/// The rotation step that moves a point at range `max_range` by at most one cell `resolution`.
pub fn angular_step(resolution: f64, max_range: f64) -> f64 {
    let d = max_range.max(3.0 * resolution);
    (1.0 - resolution * resolution / (2.0 * d * d)).acos()
}

/// The points of `points` (a scan's, in its own frame) within `max_range`, one per grid cell of
/// `resolution`: what a search scores (the first point of each cell, in order).
pub fn search_points(
    points: impl Iterator<Item = Point2>,
    resolution: f64,
    max_range: f64,
) -> Vec<Point2> {
    let r = resolution;
    let mut seen = std::collections::BTreeSet::new();
    points
        .filter(|q| q.norm() <= max_range)
        .filter(|q| seen.insert(((q.x / r).floor() as i64, (q.y / r).floor() as i64)))
        .collect()
}

/// The log-likelihood of `points` placed at `pose` under the field read as a likelihood-field
/// sensor model (Thrun et al., *Probabilistic Robotics* 6.4): each point independently,
/// `p = floor + (1 − floor) f(point)`, the floor standing for readings the reference does not
/// explain (clutter, things that moved); `Σ ln p`. At one pose, without discretisation.
pub fn log_likelihood_at(
    grid: &LikelihoodGrid,
    points: &[Point2],
    pose: &Pose2,
    floor: f64,
) -> f64 {
    let floor = floor.clamp(1e-6, 1.0);
    points
        .iter()
        .map(|p| (floor + (1.0 - floor) * grid.at(&pose.transform_from(p)) as f64).ln())
        .sum()
}

/// The mean field value at `points` placed at `pose`: the share of the scan the reference's
/// surfaces explain, in `[0, 1]` (what [`branch_and_bound`] scores, at one pose, without
/// discretisation; 0 for no points).
pub fn mean_field_at(grid: &LikelihoodGrid, points: &[Point2], pose: &Pose2) -> f64 {
    let sum: f64 = points
        .iter()
        .map(|p| grid.at(&pose.transform_from(p)) as f64)
        .sum();
    sum / points.len().max(1) as f64
}

struct Node {
    x: i64,
    y: i64,
    h: usize,
    bound: f64,
}

/// Search `window` for the pose of `points` (in the scan's frame) in `grid` that scores best,
/// above `min_score`. `exclude`, when given, is a pose and a translation / rotation radius whose
/// neighbourhood is left out (to find the best *other* pose, for an ambiguity test).
pub fn branch_and_bound(
    grid: &LikelihoodGrid,
    points: &[Point2],
    window: &Window,
    min_score: f64,
    exclude: Option<(Pose2, f64, f64)>,
) -> Option<SearchResult> {
    if points.is_empty() {
        return None;
    }
    let r = grid.resolution();
    let max_range = points.iter().map(|p| p.norm()).fold(0.0, f64::max);
    let dtheta = angular_step(r, max_range);
    let wx = (window.linear / r).ceil() as i64;
    let nth = (window.angular / dtheta).ceil() as i64;
    let top = grid.depth() - 1;
    let n = points.len() as f64;
    let mut best: Option<SearchResult> = None;
    let mut best_score = min_score;
    let mut nodes = 0usize;
    // per level, each point's cell in the level's stored array
    let mut cells = vec![vec![(0i64, 0i64); points.len()]; grid.depth()];
    for j in -nth..=nth {
        let theta = window.center.theta() + j as f64 * dtheta;
        let rot = Rot2::from_angle(theta);
        // cell of each rotated point with the window's centre translation, offset by −wx so that
        // translation offsets run over 0 ..= 2 wx
        for (k, p) in points.iter().enumerate() {
            let q = rot.rotate(p) + window.center.t;
            let (x, y) = grid.cell(&q);
            for (h, level) in cells.iter_mut().enumerate() {
                let pad = (1i64 << h) - 1;
                level[k] = (x - wx + pad, y - wx + pad);
            }
        }
        let score = |x: i64, y: i64, h: usize| -> f64 {
            let (data, w, hh) = grid.level(h);
            let (w, hh) = (w as i64, hh as i64);
            let mut sum = 0u64;
            for &(cx, cy) in &cells[h] {
                let (ix, iy) = (cx + x, cy + y);
                if (0..w).contains(&ix) && (0..hh).contains(&iy) {
                    sum += data[(iy * w + ix) as usize] as u64;
                }
            }
            sum as f64 / (n * super::grid::QUANTUM as f64)
        };
        let excluded_rotation =
            exclude.is_some_and(|(e, _, ang)| crate::wrap_angle(theta - e.theta()).abs() <= ang);
        // roots: blocks of 2^top translations covering 0 ..= 2 wx
        let block = 1i64 << top;
        let mut roots = Vec::new();
        let mut y = 0;
        while y <= 2 * wx {
            let mut x = 0;
            while x <= 2 * wx {
                nodes += 1;
                roots.push(Node {
                    x,
                    y,
                    h: top,
                    bound: score(x, y, top),
                });
                x += block;
            }
            y += block;
        }
        roots.sort_by(|a, b| b.bound.total_cmp(&a.bound));
        let mut stack: Vec<Node> = roots.into_iter().rev().collect();
        while let Some(node) = stack.pop() {
            if node.bound <= best_score {
                continue;
            }
            let to_pose = |x: i64, y: i64| {
                Pose2::from_parts(
                    window.center.t + Point2::new((x - wx) as f64, (y - wx) as f64) * r,
                    rot,
                )
            };
            if let Some((e, lin, _)) = exclude {
                if excluded_rotation {
                    // the whole block lies within the excluded translation radius: skip it
                    let size = ((1i64 << node.h) - 1) as f64 * r;
                    let corner = to_pose(node.x, node.y).t - e.t;
                    let far = Point2::new(
                        corner.x.abs().max((corner.x + size).abs()),
                        corner.y.abs().max((corner.y + size).abs()),
                    );
                    if far.norm() <= lin {
                        continue;
                    }
                }
            }
            if node.h == 0 {
                if let Some((e, lin, _)) = exclude {
                    if excluded_rotation && (to_pose(node.x, node.y).t - e.t).norm() <= lin {
                        continue;
                    }
                }
                best_score = node.bound;
                best = Some(SearchResult {
                    pose: to_pose(node.x, node.y),
                    score: node.bound,
                    steps: (r, dtheta),
                    nodes: 0,
                });
                continue;
            }
            let h = node.h - 1;
            let half = 1i64 << h;
            let mut children = Vec::with_capacity(4);
            for (dx, dy) in [(0, 0), (half, 0), (0, half), (half, half)] {
                let (x, y) = (node.x + dx, node.y + dy);
                if x > 2 * wx || y > 2 * wx {
                    continue;
                }
                nodes += 1;
                children.push(Node {
                    x,
                    y,
                    h,
                    bound: score(x, y, h),
                });
            }
            // best child on top of the stack
            children.sort_by(|a, b| a.bound.total_cmp(&b.bound));
            stack.extend(children);
        }
    }
    best.map(|b| SearchResult { nodes, ..b })
}
