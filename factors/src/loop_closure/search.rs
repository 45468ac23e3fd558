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

/// Each point's cell per level at rotation `rot` with the window's centre translation, offset
/// by `−wx` so that translation offsets run over `0 ..= 2 wx` (and padded per level).
fn fill_cells(
    cells: &mut [Vec<(i64, i64)>],
    grid: &LikelihoodGrid,
    points: &[Point2],
    rot: &Rot2,
    center: &Point2,
    wx: i64,
) {
    for (k, p) in points.iter().enumerate() {
        let q = rot.rotate(p) + center;
        let (x, y) = grid.cell(&q);
        for (h, level) in cells.iter_mut().enumerate() {
            let pad = (1i64 << h) - 1;
            level[k] = (x - wx + pad, y - wx + pad);
        }
    }
}

/// The search's tree at one rotation.
struct Slice<'a> {
    grid: &'a LikelihoodGrid,
    /// per level, each point's cell ([`fill_cells`])
    cells: &'a [Vec<(i64, i64)>],
    points: f64,
    wx: i64,
    center: Point2,
    rot: Rot2,
    /// the excluded neighbourhood's centre and radius, when this rotation is within the
    /// excluded one
    exclude: Option<(Point2, f64)>,
}

impl Slice<'_> {
    /// The bound of the block of `2^h × 2^h` translations at `(x, y)` (the score at `h = 0`).
    fn score(&self, x: i64, y: i64, h: usize) -> f64 {
        let (data, w, hh) = self.grid.level(h);
        let (w, hh) = (w as i64, hh as i64);
        let mut sum = 0u64;
        for &(cx, cy) in &self.cells[h] {
            let (ix, iy) = (cx + x, cy + y);
            if (0..w).contains(&ix) && (0..hh).contains(&iy) {
                sum += data[(iy * w + ix) as usize] as u64;
            }
        }
        sum as f64 / (self.points * super::grid::QUANTUM as f64)
    }

    fn to_pose(&self, x: i64, y: i64) -> Pose2 {
        let r = self.grid.resolution();
        Pose2::from_parts(
            self.center + Point2::new((x - self.wx) as f64, (y - self.wx) as f64) * r,
            self.rot,
        )
    }

    /// Does the excluded neighbourhood hold the whole block of `node` (and, at the finest
    /// level, its pose)?
    fn excluded(&self, node: &Node) -> bool {
        let Some((e, lin)) = self.exclude else {
            return false;
        };
        let size = ((1i64 << node.h) - 1) as f64 * self.grid.resolution();
        let corner = self.to_pose(node.x, node.y).t - e;
        let far = Point2::new(
            corner.x.abs().max((corner.x + size).abs()),
            corner.y.abs().max((corner.y + size).abs()),
        );
        far.norm() <= lin || (node.h == 0 && corner.norm() <= lin)
    }

    /// The roots: blocks of `2^top` translations covering `0 ..= 2 wx`, the best last.
    fn roots(&self, top: usize, nodes: &mut usize) -> Vec<Node> {
        let block = 1i64 << top;
        let mut roots = Vec::new();
        let mut y = 0;
        while y <= 2 * self.wx {
            let mut x = 0;
            while x <= 2 * self.wx {
                *nodes += 1;
                roots.push(Node {
                    x,
                    y,
                    h: top,
                    bound: self.score(x, y, top),
                });
                x += block;
            }
            y += block;
        }
        roots.sort_by(|a, b| b.bound.total_cmp(&a.bound));
        roots.reverse();
        roots
    }

    /// The four children of `node` within the window, the best last.
    fn children(&self, node: &Node, nodes: &mut usize) -> Vec<Node> {
        let h = node.h - 1;
        let half = 1i64 << h;
        let mut children = Vec::with_capacity(4);
        for (dx, dy) in [(0, 0), (half, 0), (0, half), (half, half)] {
            let (x, y) = (node.x + dx, node.y + dy);
            if x > 2 * self.wx || y > 2 * self.wx {
                continue;
            }
            *nodes += 1;
            children.push(Node {
                x,
                y,
                h,
                bound: self.score(x, y, h),
            });
        }
        children.sort_by(|a, b| a.bound.total_cmp(&b.bound));
        children
    }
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
    let mut best: Option<SearchResult> = None;
    let mut best_score = min_score;
    let mut nodes = 0usize;
    let mut cells = vec![vec![(0i64, 0i64); points.len()]; grid.depth()];
    for j in -nth..=nth {
        let theta = window.center.theta() + j as f64 * dtheta;
        let rot = Rot2::from_angle(theta);
        fill_cells(&mut cells, grid, points, &rot, &window.center.t, wx);
        let slice = Slice {
            grid,
            cells: &cells,
            points: points.len() as f64,
            wx,
            center: window.center.t,
            rot,
            exclude: exclude
                .filter(|(e, _, ang)| crate::wrap_angle(theta - e.theta()).abs() <= *ang)
                .map(|(e, lin, _)| (e.t, lin)),
        };
        // depth first, the best child on top of the stack
        let mut stack = slice.roots(top, &mut nodes);
        while let Some(node) = stack.pop() {
            if node.bound <= best_score || slice.excluded(&node) {
                continue;
            }
            if node.h == 0 {
                best_score = node.bound;
                best = Some(SearchResult {
                    pose: slice.to_pose(node.x, node.y),
                    score: node.bound,
                    steps: (r, dtheta),
                    nodes: 0,
                });
                continue;
            }
            stack.extend(slice.children(&node, &mut nodes));
        }
    }
    best.map(|b| SearchResult { nodes, ..b })
}
