//! Interest points of a 2D scan and their rotation-invariant descriptors, in the spirit of FLIRT
//! (Tipaldi & Arras 2010): corners found in a scale space of the scan's curves, each described by
//! a polar occupancy grid of its surroundings aligned with its own orientation (the β-grid).
//!
//! ## Detection
//!
//! 1. The valid points are cut into *segments* where the gap between neighbours exceeds the
//!    adaptive breakpoint distance `d_k sin Δφ / sin(λ − Δφ) + 3σ` (Borges & Aldon 2004: the
//!    largest gap a surface seen at incidence `λ` leaves between two beams `Δφ` apart).
//! 2. Along each segment, with arc length `s`, the tangent direction `ψ(s)` (unwrapped) is smoothed
//!    by a Gaussian of width `σ_i` in arc length, at scales `σ_i = σ_0 · 1.4^i`. The response is
//!    the scale-normalised curvature `R_i = σ_i ∂ψ_σ/∂s`: for a corner that turns by `Δψ` it peaks
//!    at `Δψ / √(2π)` at every scale, so a threshold on `|R|` is a threshold on the corner's angle.
//! 3. Interest points are the maxima of `|R|` over the neighbouring points and scales, at least
//!    `σ_i` (in arc length) from a segment's ends, merged within `merge_radius`. The near side of
//!    each occluding edge (neighbouring segments whose ranges jump) is one too: an object's edge
//!    seen against what lies behind it.
//! 4. Orientation: the bisector of the (finely smoothed) tangent directions one detection scale
//!    before and after the point, on the side the curve turns to; the scan frame does not enter,
//!    so it turns with the scan.
//!
//! ## Description
//!
//! The β-grid is a polar grid of `rings × sectors` cells around the point, its first sector along
//! the point's orientation, out to `radius`. Each beam of the scan that crosses the disk traces its
//! ray: every cell the ray passes through before its end point counts a *miss*, the cell holding
//! the end point a *hit*. A cell's value is `hits / (hits + misses)` (½ where no ray reached), the
//! vector is normalised to sum 1, and two descriptors are compared by the symmetric χ² distance
//! `½ Σ (a − b)² / (a + b)`.

use crate::{LaserScan, Point2};
use std::f64::consts::PI;

/// Parameters of detection and description.
#[derive(Clone, Debug, PartialEq)]
pub struct KeypointParams {
    /// Smallest smoothing scale `σ_0` (metres of arc length).
    pub base_scale: f64,
    /// Number of scales (`σ_i = σ_0 · 1.4^i`).
    pub scales: usize,
    /// Least `|R|` of an interest point (0.15: corners of about 22° and more).
    pub min_response: f64,
    /// Breakpoint incidence `λ` (radians) and range noise `σ` (metres) of the segmentation.
    pub breakpoint_incidence: f64,
    /// Range noise used by the breakpoint test (metres).
    pub range_noise: f64,
    /// Segments with fewer points are left out.
    pub min_segment_points: usize,
    /// Interest points closer than this (metres) are merged (the stronger one stays).
    pub merge_radius: f64,
    /// A gap between neighbouring segments whose ranges differ by at least this (metres) is an
    /// occluding edge: the near side is an interest point.
    pub edge_jump: f64,
    /// β-grid radius (metres), rings and sectors.
    pub radius: f64,
    /// Rings of the β-grid.
    pub rings: usize,
    /// Sectors of the β-grid.
    pub sectors: usize,
}

impl Default for KeypointParams {
    fn default() -> Self {
        KeypointParams {
            base_scale: 0.2,
            scales: 5,
            min_response: 0.15,
            breakpoint_incidence: 10f64.to_radians(),
            range_noise: 0.01,
            min_segment_points: 5,
            merge_radius: 0.2,
            edge_jump: 0.3,
            radius: 1.0,
            rings: 4,
            sectors: 12,
        }
    }
}

/// An interest point with its descriptor.
#[derive(Clone, Debug, PartialEq)]
pub struct Keypoint {
    /// Position in the scan's frame.
    pub point: Point2,
    /// Orientation in the scan's frame (radians).
    pub orientation: f64,
    /// Detection scale (metres).
    pub scale: f64,
    /// `|R|` at detection.
    pub response: f64,
    /// Bearing of the point from the sensor (radians), the order of interest points in a scan.
    pub bearing: f64,
    /// The β-grid, `rings × sectors` values summing to 1 (ring-major).
    pub descriptor: Vec<f32>,
}

/// Symmetric χ² distance `½ Σ (a − b)² / (a + b)` of two descriptors (0 for identical ones, at
/// most 1 for normalised ones).
pub fn chi2_distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let s = (x + y) as f64;
            if s > 0.0 {
                ((x - y) as f64).powi(2) / s
            } else {
                0.0
            }
        })
        .sum::<f64>()
        * 0.5
}

/// The valid points of `scan` cut into segments (index lists into the scan's beams).
fn segments(scan: &LaserScan, p: &KeypointParams) -> Vec<Vec<(usize, Point2)>> {
    let valid = scan.valid_points();
    let mut out: Vec<Vec<(usize, Point2)>> = Vec::new();
    let mut cur: Vec<(usize, Point2)> = Vec::new();
    for (n, &(i, q)) in valid.iter().enumerate() {
        if let Some(&(j, prev)) = cur.last() {
            let dphi = (scan.angles()[i] - scan.angles()[j]).abs();
            let d = scan.ranges()[j];
            let lambda = p.breakpoint_incidence;
            let gap = if dphi < lambda {
                d * dphi.sin() / (lambda - dphi).sin() + 3.0 * p.range_noise
            } else {
                0.0
            };
            if (q - prev).norm() > gap {
                out.push(std::mem::take(&mut cur));
            }
        }
        cur.push((i, q));
        if n + 1 == valid.len() {
            out.push(std::mem::take(&mut cur));
        }
    }
    out.retain(|s| s.len() >= p.min_segment_points);
    out
}

/// A segment's tangent direction smoothed at several scales, and its curvature response.
struct Responses {
    /// arc length at each point
    s: Vec<f64>,
    /// the scales (arc length)
    scales: Vec<f64>,
    /// per scale, `σ dψ/ds` of the smoothed tangent direction at each point
    resp: Vec<Vec<f64>>,
    /// per scale, the smoothed tangent direction at each point
    smoothed: Vec<Vec<f64>>,
}

impl Responses {
    fn new(pts: &[Point2], p: &KeypointParams) -> Self {
        let n = pts.len();
        let mut s = vec![0.0; n];
        for k in 1..n {
            s[k] = s[k - 1] + (pts[k] - pts[k - 1]).norm();
        }
        // tangent direction at each point, unwrapped along the segment
        let mut psi = vec![0.0; n];
        for k in 0..n {
            let (a, b) = (pts[k.saturating_sub(1)], pts[(k + 1).min(n - 1)]);
            let d = b - a;
            psi[k] = d.y.atan2(d.x);
            if k > 0 {
                let step = crate::wrap_angle(psi[k] - psi[k - 1]);
                psi[k] = psi[k - 1] + step;
            }
        }
        let total = s[n - 1];
        let scales: Vec<f64> = (0..p.scales)
            .map(|i| p.base_scale * 1.4f64.powi(i as i32))
            .collect();
        let mut resp = vec![vec![0.0; n]; scales.len()];
        let mut smoothed = vec![vec![0.0; n]; scales.len()];
        for (i, &sigma) in scales.iter().enumerate() {
            let smooth: Vec<f64> = (0..n).map(|k| gaussian_at(&s, &psi, k, sigma)).collect();
            for k in 0..n {
                let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
                let ds = s[b] - s[a];
                if ds > 0.0 {
                    resp[i][k] = sigma * (smooth[b] - smooth[a]) / ds;
                }
                smoothed[i][k] = smooth[k];
            }
        }
        // scales too large for the point's distance to the segment's ends do not compete
        for (i, &sigma) in scales.iter().enumerate() {
            for k in 0..n {
                if s[k] < sigma || total - s[k] < sigma {
                    resp[i][k] = 0.0;
                }
            }
        }
        Responses {
            s,
            scales,
            resp,
            smoothed,
        }
    }

    /// Is the response at scale `i`, point `k` a maximum over the neighbouring points at this
    /// scale and the neighbouring scales? An ideal corner responds alike at every scale, so
    /// another scale must beat it by 2% (the smallest scale that sees it wins near-ties), the
    /// same scale by anything.
    fn is_max(&self, i: usize, k: usize) -> bool {
        let r = self.resp[i][k].abs();
        let n = self.s.len() as i64;
        for di in [-1i64, 0, 1] {
            let ii = i as i64 + di;
            if ii < 0 || ii >= self.scales.len() as i64 {
                continue;
            }
            for dk in [-1i64, 0, 1] {
                let kk = k as i64 + dk;
                if (di, dk) == (0, 0) || kk < 0 || kk >= n {
                    continue;
                }
                let other = self.resp[ii as usize][kk as usize].abs();
                let beaten = match di {
                    0 => other > r || (other == r && dk < 0),
                    -1 => other * 1.02 >= r,
                    _ => other > r * 1.02,
                };
                if beaten {
                    return false;
                }
            }
        }
        true
    }

    /// The place of the maximum at scale `i`, point `k`: the strongest response of the same
    /// sign at the finest scale within the detection's reach (coarse scales blur a corner's
    /// position).
    fn place(&self, i: usize, k: usize, min_response: f64) -> usize {
        let (s, sigma) = (&self.s, self.scales[i]);
        let sign = self.resp[i][k].signum();
        let mut at = k;
        for fine in 0..=i {
            let reach = self.scales[fine].max(sigma * 0.5);
            let (mut best, mut best_r) = (at, 0.0);
            for (kk, rr) in self.resp[fine].iter().enumerate() {
                if (s[kk] - s[k]).abs() <= reach && rr * sign > best_r {
                    best = kk;
                    best_r = rr * sign;
                }
            }
            if best_r >= min_response {
                at = best;
                break;
            }
        }
        at
    }

    /// The orientation at `at` of a detection of scale `sigma` and curvature sign `sign`: the
    /// bisector of the tangents a scale before and after, on the concave side (the side the
    /// curve turns to).
    fn orientation(&self, at: usize, sigma: f64, sign: f64) -> f64 {
        let s = &self.s;
        let near = |target: f64| {
            (0..s.len())
                .min_by(|&x, &y| (s[x] - target).abs().total_cmp(&(s[y] - target).abs()))
                .unwrap_or(at)
        };
        let (before, after) = (near(s[at] - sigma), near(s[at] + sigma));
        let (psi1, psi2) = (self.smoothed[0][before], self.smoothed[0][after]);
        crate::wrap_angle(0.5 * (psi1 + psi2) + sign * std::f64::consts::FRAC_PI_2)
    }
}

/// `psi` smoothed by a Gaussian of `sigma` in arc length `s` at point `k` (cut at 3σ).
fn gaussian_at(s: &[f64], psi: &[f64], k: usize, sigma: f64) -> f64 {
    let (mut w, mut acc) = (0.0, 0.0);
    for l in 0..s.len() {
        let ds = s[l] - s[k];
        if ds.abs() > 3.0 * sigma {
            continue;
        }
        let g = (-ds * ds / (2.0 * sigma * sigma)).exp();
        w += g;
        acc += g * psi[l];
    }
    acc / w
}

/// Detection candidates of one segment: `(index in segment, scale, |R|, orientation)`.
fn detect_segment(seg: &[(usize, Point2)], p: &KeypointParams) -> Vec<(usize, f64, f64, f64)> {
    let pts: Vec<Point2> = seg.iter().map(|s| s.1).collect();
    let rs = Responses::new(&pts, p);
    let mut found = Vec::new();
    for (i, &sigma) in rs.scales.iter().enumerate() {
        for k in 0..pts.len() {
            let r = rs.resp[i][k].abs();
            if r < p.min_response || !rs.is_max(i, k) {
                continue;
            }
            let at = rs.place(i, k, p.min_response);
            let orientation = rs.orientation(at, sigma, rs.resp[i][k].signum());
            found.push((at, sigma, r, orientation));
        }
    }
    found
}

/// The interest points of `scan`, in bearing order, with their descriptors.
pub fn keypoints(scan: &LaserScan, p: &KeypointParams) -> Vec<Keypoint> {
    let mut all: Vec<Keypoint> = Vec::new();
    let segs = segments(scan, p);
    // occluding edges: where a segment ends in front of the next (or begins in front of the
    // previous), its end is the edge of an object seen against what is behind; the far side is
    // wherever the shadow falls, so only the near side is a point of the place
    for pair in segs.windows(2) {
        let (a, b) = (pair[0].last(), pair[1].first());
        let (Some(&(ia, pa)), Some(&(ib, pb))) = (a, b) else {
            continue;
        };
        let (ra, rb) = (scan.ranges()[ia], scan.ranges()[ib]);
        if (ra - rb).abs() < p.edge_jump {
            continue;
        }
        let (seg, near, beam) = if ra < rb {
            (&pair[0], pa, ia)
        } else {
            (&pair[1], pb, ib)
        };
        // orientation: along the surface, into it from its edge
        let inner = seg
            .iter()
            .map(|q| q.1)
            .find(|q| (q - near).norm() >= p.base_scale)
            .unwrap_or_else(|| seg[seg.len() / 2].1);
        let d = inner - near;
        if d.norm() == 0.0 {
            continue;
        }
        all.push(Keypoint {
            point: near,
            orientation: d.y.atan2(d.x),
            scale: p.base_scale,
            response: p.min_response,
            bearing: scan.angles()[beam],
            descriptor: Vec::new(),
        });
    }
    for seg in segs {
        for (k, scale, response, orientation) in detect_segment(&seg, p) {
            let (beam, point) = seg[k];
            all.push(Keypoint {
                point,
                orientation,
                scale,
                response,
                bearing: scan.angles()[beam],
                descriptor: Vec::new(),
            });
        }
    }
    // merge neighbours: strongest first
    all.sort_by(|a, b| {
        b.response
            .total_cmp(&a.response)
            .then(a.bearing.total_cmp(&b.bearing))
    });
    let mut kept: Vec<Keypoint> = Vec::new();
    for k in all {
        if kept
            .iter()
            .all(|q| (q.point - k.point).norm() > p.merge_radius)
        {
            kept.push(k);
        }
    }
    kept.sort_by(|a, b| a.bearing.total_cmp(&b.bearing));
    for k in &mut kept {
        k.descriptor = beta_grid(scan, &k.point, k.orientation, p);
    }
    kept
}

/// The β-grid of the scan around `center`, its first sector along `orientation`.
pub fn beta_grid(
    scan: &LaserScan,
    center: &Point2,
    orientation: f64,
    p: &KeypointParams,
) -> Vec<f32> {
    let cells = p.rings * p.sectors;
    let (mut hits, mut misses) = (vec![0u32; cells], vec![0u32; cells]);
    let step = p.radius / (4.0 * p.rings as f64);
    let cell_of = |q: &Point2| -> Option<usize> {
        let d = q - center;
        let r = d.norm();
        if r >= p.radius {
            return None;
        }
        let ring = ((r / p.radius) * p.rings as f64) as usize;
        let a = (d.y.atan2(d.x) - orientation).rem_euclid(2.0 * PI);
        let sector = ((a / (2.0 * PI)) * p.sectors as f64) as usize % p.sectors;
        Some(ring.min(p.rings - 1) * p.sectors + sector)
    };
    for i in 0..scan.len() {
        if !scan.is_valid(i) {
            continue;
        }
        let end = scan.point(i);
        let dir = end / end.norm();
        // the ray from the sensor to `end` against the disk: |t dir − c|² = R²
        let b = dir.dot(center);
        let disc = b * b - (center.norm_squared() - p.radius * p.radius);
        if disc <= 0.0 {
            continue;
        }
        let (t0, t1) = ((b - disc.sqrt()).max(0.0), b + disc.sqrt());
        let range = end.norm();
        if t0 >= range {
            continue; // the ray ends before the disk
        }
        let end_cell = cell_of(&end);
        let mut last = None;
        let mut t = t0;
        while t < t1.min(range) {
            if let Some(c) = cell_of(&(dir * t)) {
                if Some(c) != last && Some(c) != end_cell {
                    misses[c] += 1;
                }
                last = Some(c);
            }
            t += step;
        }
        if let Some(c) = end_cell {
            hits[c] += 1;
        }
    }
    let mut v: Vec<f32> = hits
        .iter()
        .zip(&misses)
        .map(|(&h, &m)| {
            if h + m == 0 {
                0.5
            } else {
                h as f32 / (h + m) as f32
            }
        })
        .collect();
    let sum: f32 = v.iter().sum();
    if sum > 0.0 {
        v.iter_mut().for_each(|x| *x /= sum);
    }
    v
}
