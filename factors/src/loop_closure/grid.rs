//! A likelihood field on a regular grid, and the stack of max-filtered grids that bounds it.
//!
//! The field of a set of reference polylines (the surfaces a scan saw: neighbouring readings
//! joined) is, at every cell, `exp(−d² / 2σ²)` with `d` the distance from the cell's centre to the
//! nearest polyline (kernels combined by maximum, not by sum, so dense areas do not count twice).
//! Joining the readings keeps a far wall whole although its readings are far apart, so a scan
//! from another viewpoint, sampling the wall elsewhere, scores as well. A point of a scan placed
//! at pose `ξ` scores the value of the cell it lands in; a pose scores the mean over the scan's
//! points, in `[0, 1]`.
//!
//! For branch and bound, the grid at height `h` holds at each cell the maximum of the field over
//! the `2^h × 2^h` block of cells starting there:
//!
//! ```text
//! G_h(x, y) = max { G_0(x + i, y + j) : 0 ≤ i, j < 2^h },   G_h = max(G_{h−1}(x, y), G_{h−1}(x + 2^{h−1}, y), …)
//! ```
//!
//! so that the mean of `G_h` at a scan's points bounds the score of every translation of the
//! scan by `0 … 2^h − 1` cells in x and y (Hess et al. 2016). Each level costs one pass over the
//! grid (the doubling recurrence above, in x then in y).

use crate::Point2;

/// The field's unit as stored: `1 / QUANTUM` (a value of 1 is stored as `QUANTUM`).
pub(super) const QUANTUM: u32 = u16::MAX as u32;

/// A likelihood field with its branch-and-bound stack.
#[derive(Clone, Debug)]
pub struct LikelihoodGrid {
    resolution: f64,
    /// World coordinates of the lower corner of cell `(0, 0)`.
    origin: Point2,
    width: usize,
    height: usize,
    /// `levels[h]`, row-major, `(width + pad_h) × (height + pad_h)` with `pad_h = 2^h − 1` cells
    /// of margin before the grid in x and y (a block starting there reaches into the grid). The
    /// field in units of `1 / QUANTUM` (exact integer sums, in any order, for the search; the
    /// maximum commutes with the rounding, so the bounds stay exact).
    levels: Vec<Vec<u16>>,
}

impl LikelihoodGrid {
    /// The field of isolated `points` (see [`LikelihoodGrid::from_polylines`]).
    pub fn new(
        points: &[Point2],
        resolution: f64,
        sigma: f64,
        margin: f64,
        depth: usize,
    ) -> Option<Self> {
        let lines: Vec<Vec<Point2>> = points.iter().map(|p| vec![*p]).collect();
        Self::from_polylines(&lines, resolution, sigma, margin, depth)
    }

    /// The field of `polylines` (a single point is a polyline too) at `resolution` metres per
    /// cell with kernel width `sigma`, covering their bounding box plus `margin` metres, with
    /// `depth` levels (heights `0..depth`). `None` without points.
    pub fn from_polylines(
        polylines: &[Vec<Point2>],
        resolution: f64,
        sigma: f64,
        margin: f64,
        depth: usize,
    ) -> Option<Self> {
        let first = polylines.iter().flatten().next()?;
        let (mut lo, mut hi) = (*first, *first);
        for p in polylines.iter().flatten() {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let pad = margin + 3.0 * sigma;
        let origin = lo - Point2::new(pad, pad);
        let width = (((hi.x - lo.x) + 2.0 * pad) / resolution).ceil() as usize + 1;
        let height = (((hi.y - lo.y) + 2.0 * pad) / resolution).ceil() as usize + 1;
        let mut base = vec![0f32; width * height];
        let reach = (3.0 * sigma / resolution).ceil() as i64;
        let inv = 1.0 / (2.0 * sigma * sigma);
        let cell_of = |p: &Point2| {
            (
                ((p.x - origin.x) / resolution).floor() as i64,
                ((p.y - origin.y) / resolution).floor() as i64,
            )
        };
        for line in polylines {
            // each segment (a lone point is a segment of length 0)
            let segments = line.len().saturating_sub(1).max(1);
            for s in 0..segments {
                let a = line[s];
                let b = line[(s + 1).min(line.len() - 1)];
                let (ax, ay) = cell_of(&a);
                let (bx, by) = cell_of(&b);
                let e = b - a;
                let len2 = e.norm_squared();
                for y in (ay.min(by) - reach).max(0)..=(ay.max(by) + reach).min(height as i64 - 1) {
                    for x in
                        (ax.min(bx) - reach).max(0)..=(ax.max(bx) + reach).min(width as i64 - 1)
                    {
                        let c = origin + Point2::new(x as f64 + 0.5, y as f64 + 0.5) * resolution;
                        let t = if len2 > 0.0 {
                            ((c - a).dot(&e) / len2).clamp(0.0, 1.0)
                        } else {
                            0.0
                        };
                        let v = (-(c - a - e * t).norm_squared() * inv).exp() as f32;
                        let cell = &mut base[y as usize * width + x as usize];
                        if v > *cell {
                            *cell = v;
                        }
                    }
                }
            }
        }
        let base: Vec<u16> = base
            .into_iter()
            .map(|v| (v * QUANTUM as f32).round() as u16)
            .collect();
        let mut levels = vec![base];
        for h in 1..depth.max(1) {
            let next = max_filter(&levels[h - 1], width, height, h);
            levels.push(next);
        }
        Some(LikelihoodGrid {
            resolution,
            origin,
            width,
            height,
            levels,
        })
    }

    /// Metres per cell.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }
    /// Levels of the stack (heights `0..depth`).
    pub fn depth(&self) -> usize {
        self.levels.len()
    }
    /// Cells in x and y.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The cell a world point falls in (may be outside the grid).
    #[inline]
    pub fn cell(&self, p: &Point2) -> (i64, i64) {
        (
            ((p.x - self.origin.x) / self.resolution).floor() as i64,
            ((p.y - self.origin.y) / self.resolution).floor() as i64,
        )
    }

    /// `G_h` at cell `(x, y)`: the maximum of the field over the block `[x, x + 2^h) × [y, y + 2^h)`
    /// (0 where the block misses the grid).
    #[inline]
    pub fn value(&self, h: usize, x: i64, y: i64) -> f32 {
        let (data, w, hh) = self.level(h);
        let pad = (1i64 << h) - 1;
        let (ix, iy) = (x + pad, y + pad);
        if !(0..w as i64).contains(&ix) || !(0..hh as i64).contains(&iy) {
            return 0.0;
        }
        data[iy as usize * w + ix as usize] as f32 / QUANTUM as f32
    }

    /// Level `h` as stored: its cells row-major, its width and its height (the grid's plus the
    /// level's margin `2^h − 1`, which is also the offset of cell `(0, 0)`).
    pub(super) fn level(&self, h: usize) -> (&[u16], usize, usize) {
        let pad = (1usize << h) - 1;
        (&self.levels[h], self.width + pad, self.height + pad)
    }

    /// The field at a world point (the value of its cell).
    pub fn at(&self, p: &Point2) -> f32 {
        let (x, y) = self.cell(p);
        self.value(0, x, y)
    }
}

/// `G_h` from `G_{h−1}` (both with their margins): the maximum over a `2 × 2` arrangement of
/// blocks `s = 2^{h−1}` apart, in x then in y. In this level's coordinates (its margin is `s`
/// cells wider), the previous level's cell `x` is this level's `x` and `x + s`, so each pass is
/// `out[x] = max(prev[x], prev[x − s])`, zero outside.
fn max_filter(prev: &[u16], width: usize, height: usize, h: usize) -> Vec<u16> {
    let step = 1usize << (h - 1);
    let (pw, ph) = (width + step - 1, height + step - 1);
    let w = pw + step;
    let mut along_x = vec![0u16; w * ph];
    for (row, out) in prev.chunks_exact(pw).zip(along_x.chunks_exact_mut(w)) {
        out[..pw].copy_from_slice(row);
        for (o, v) in out[step..].iter_mut().zip(row) {
            *o = (*o).max(*v);
        }
    }
    let mut out = vec![0u16; w * (ph + step)];
    out[..w * ph].copy_from_slice(&along_x);
    for (o, v) in out[step * w..].iter_mut().zip(&along_x) {
        *o = (*o).max(*v);
    }
    out
}
