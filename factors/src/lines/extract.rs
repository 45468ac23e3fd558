//! Line segments from an ordered scan: split-and-merge, and incremental line tracking.

use super::fit::fit_line;
use super::segment::{position_along, LineSegment};
use super::LinesError;
use crate::scan_match::RangeBearingNoise;
use crate::{LaserScan, Point2};
use nalgebra::{Matrix2, Vector2};

/// Something that finds line segments in a scan: the extension point for extractors.
pub trait LineExtractor: Send + Sync {
    /// A short name for reports.
    fn name(&self) -> &str;
    /// The segments of `scan`, in the sensor frame, in the order of the scan's beams.
    fn extract(&self, scan: &LaserScan) -> Vec<LineSegment>;
}

/// What both extractors share: the sensor's noise, when readings belong to one line, and which
/// segments are kept.
#[derive(Clone, Debug, PartialEq)]
pub struct LineExtractionParams {
    /// The readings' noise (their covariances weigh the fit and give the line's covariance; the
    /// surface error is added to `ρ`'s variance).
    pub noise: RangeBearingNoise,
    /// A reading belongs to a line when its distance from it is at most the larger of this (m) ...
    pub split_distance: f64,
    /// ... and this many standard deviations of the reading along the line's normal.
    pub split_sigmas: f64,
    /// Consecutive readings farther apart than the larger of this (m) ...
    pub max_gap: f64,
    /// ... and this many beam spacings at their range start a new run: a line never spans a gap.
    pub gap_beams: f64,
    /// Segments of fewer readings are dropped.
    pub min_points: usize,
    /// Segments shorter than this (m) are dropped.
    pub min_length: f64,
}

impl Default for LineExtractionParams {
    fn default() -> Self {
        LineExtractionParams {
            noise: RangeBearingNoise::default(),
            split_distance: 0.03,
            split_sigmas: 3.0,
            max_gap: 0.2,
            gap_beams: 4.0,
            min_points: 8,
            min_length: 0.3,
        }
    }
}

impl LineExtractionParams {
    /// `Err(InvalidParameter)` unless every threshold is positive and finite.
    pub fn validate(&self) -> Result<(), LinesError> {
        let pos = |v: f64| v > 0.0 && v.is_finite();
        let ok = pos(self.split_distance)
            && pos(self.split_sigmas)
            && pos(self.max_gap)
            && self.gap_beams >= 0.0
            && self.gap_beams.is_finite()
            && self.min_points >= 2
            && self.min_length >= 0.0
            && self.min_length.is_finite()
            && pos(self.noise.sigma_range);
        if ok {
            Ok(())
        } else {
            Err(LinesError::InvalidParameter(format!(
                "line extraction needs positive distances and at least 2 points, got {self:?}"
            )))
        }
    }
}

/// The valid readings of a scan as points with their covariances, cut into runs at gaps.
pub(crate) struct Readings {
    pub points: Vec<Point2>,
    pub covariances: Vec<Matrix2<f64>>,
    /// Where each run starts and ends (exclusive) in `points`.
    pub runs: Vec<(usize, usize)>,
}

impl Readings {
    pub fn of(scan: &LaserScan, p: &LineExtractionParams) -> Self {
        let mut r = Readings {
            points: Vec::with_capacity(scan.len()),
            covariances: Vec::with_capacity(scan.len()),
            runs: Vec::new(),
        };
        let (angles, ranges) = (scan.angles(), scan.ranges());
        let mut last: Option<f64> = None;
        let mut start = 0;
        for i in 0..scan.len() {
            if !scan.is_valid(i) {
                continue;
            }
            let (d, a) = (ranges[i], angles[i]);
            let q = Vector2::new(d * a.cos(), d * a.sin());
            if let (Some(pd), Some(prev)) = (last, r.points.last()) {
                // one beam's spacing at this range (not the bearing across skipped beams)
                let step = if i > 0 {
                    (a - angles[i - 1]).abs()
                } else {
                    0.0
                };
                let spacing = step * d.max(pd);
                if (q - prev).norm() > p.max_gap.max(p.gap_beams * spacing) {
                    r.runs.push((start, r.points.len()));
                    start = r.points.len();
                }
            }
            r.points.push(q);
            r.covariances.push(p.noise.point_covariance(d, a));
            last = Some(d);
        }
        if r.points.len() > start {
            r.runs.push((start, r.points.len()));
        }
        r
    }

    /// The distance a reading may lie from a line of normal `n` and still belong to it.
    fn tolerance(&self, i: usize, n: &Vector2<f64>, p: &LineExtractionParams) -> f64 {
        let s = n.dot(&(self.covariances[i] * n)).sqrt();
        p.split_distance.max(p.split_sigmas * s)
    }

    /// Whether every reading of `a..b` lies within tolerance of the fit through them.
    fn fits(&self, a: usize, b: usize, p: &LineExtractionParams) -> bool {
        match fit_line(&self.points[a..b], &self.covariances[a..b], 0.0) {
            Some(f) => {
                let n = f.line.normal();
                (a..b).all(|i| {
                    f.line.signed_distance(&self.points[i]).abs() <= self.tolerance(i, &n, p)
                })
            }
            None => false,
        }
    }

    /// The segment of readings `a..b`, if it is long enough and the fit holds.
    pub fn segment(&self, a: usize, b: usize, p: &LineExtractionParams) -> Option<LineSegment> {
        if b - a < p.min_points {
            return None;
        }
        let f = fit_line(&self.points[a..b], &self.covariances[a..b], 0.0)?;
        let ends = [self.points[a], self.points[b - 1]].map(|q| position_along(&f.line, &q));
        // an end lies between its last reading and the next beam: a reading spacing away
        let gap = |i: usize, j: usize| (self.points[i] - self.points[j]).norm();
        let sig = [gap(a, a + 1), gap(b - 1, b - 2)];
        let (extent, end_sigma) = if ends[0] <= ends[1] {
            (ends, sig)
        } else {
            ([ends[1], ends[0]], [sig[1], sig[0]])
        };
        let s = LineSegment {
            line: f.line,
            covariance: f.covariance + surface_covariance(p.noise.sigma_surface, extent),
            extent,
            end_sigma,
            points: b - a,
        };
        (s.length() >= p.min_length).then_some(s)
    }
}

/// The covariance of `(α, ρ)` from the surface error over a segment of extent `[ψa, ψb]`: the
/// readings of one surface are off along its normal by `δ(ψ) = c + s (ψ − ψm)`, one offset `c`
/// (σ_s) and one tilt `s` (σ_s over the half length, so each end is off by about σ_s more) shared
/// by them all, which no number of readings averages out. As the line moves by `(dα, dρ)` the
/// normal offset at `ψ` is `dρ − ψ dα`, so `dα = −s`, `dρ = c − s ψm`.
pub fn surface_covariance(sigma_surface: f64, extent: [f64; 2]) -> Matrix2<f64> {
    let half = ((extent[1] - extent[0]) / 2.0).max(1e-3);
    let (vc, vs) = (sigma_surface.powi(2), (sigma_surface / half).powi(2));
    let m = (extent[0] + extent[1]) / 2.0;
    Matrix2::new(vs, vs * m, vs * m, vc + vs * m * m)
}

/// Split-and-merge: each run is split at the reading farthest from the chord between its ends
/// until every reading is within tolerance; adjacent pieces whose joint fit holds are merged
/// again; each piece is fitted ([`super::fit_line`]).
#[derive(Clone, Debug, Default)]
pub struct SplitAndMerge {
    /// Thresholds.
    pub params: LineExtractionParams,
}

impl SplitAndMerge {
    /// With `params`, checked.
    pub fn try_new(params: LineExtractionParams) -> Result<Self, LinesError> {
        params.validate()?;
        Ok(SplitAndMerge { params })
    }

    /// The pieces of run `a..b` after splitting, in order.
    fn split(&self, r: &Readings, a: usize, b: usize, out: &mut Vec<(usize, usize)>) {
        let p = &self.params;
        let mut stack = vec![(a, b)];
        while let Some((a, b)) = stack.pop() {
            if b - a < 3 {
                out.push((a, b));
                continue;
            }
            let (pa, pb) = (r.points[a], r.points[b - 1]);
            let d = pb - pa;
            let len = d.norm();
            let n = if len > 0.0 {
                Vector2::new(-d.y, d.x) / len
            } else {
                Vector2::new(1.0, 0.0)
            };
            let (mut worst, mut k) = (0.0, a);
            for i in a + 1..b - 1 {
                let excess = n.dot(&(r.points[i] - pa)).abs() / r.tolerance(i, &n, p);
                if excess > worst {
                    (worst, k) = (excess, i);
                }
            }
            if worst <= 1.0 {
                out.push((a, b));
            } else {
                // the reading at the split belongs to neither side (a corner, or an outlier)
                stack.push((k + 1, b));
                stack.push((a, k));
            }
        }
    }
}

impl LineExtractor for SplitAndMerge {
    fn name(&self) -> &str {
        "split-and-merge"
    }
    fn extract(&self, scan: &LaserScan) -> Vec<LineSegment> {
        let p = &self.params;
        let r = Readings::of(scan, p);
        let mut out = Vec::new();
        for &(a, b) in &r.runs {
            let mut pieces = Vec::new();
            self.split(&r, a, b, &mut pieces);
            pieces.sort_unstable();
            // merge neighbours (pieces one reading apart across a split) whose joint fit holds
            let mut merged: Vec<(usize, usize)> = Vec::with_capacity(pieces.len());
            for (s, e) in pieces {
                if let Some(last) = merged.last_mut() {
                    if s <= last.1 + 1 && last.1 - last.0 >= 2 && e - s >= 2 && r.fits(last.0, e, p)
                    {
                        last.1 = e;
                        continue;
                    }
                }
                merged.push((s, e));
            }
            out.extend(merged.into_iter().filter_map(|(s, e)| r.segment(s, e, p)));
        }
        out
    }
}

/// Incremental line tracking (Garulli et al.'s segmentation): readings are taken in order; one
/// joins the current line when it lies within tolerance of the line fitted so far and within the
/// gap of the last reading taken; after `max_misses` readings in a row that do not, the line is
/// closed and a new one starts from the reading after its last.
#[derive(Clone, Debug)]
pub struct Incremental {
    /// Thresholds.
    pub params: LineExtractionParams,
    /// Consecutive readings off the line that close it (outliers fewer than this are skipped).
    pub max_misses: usize,
}

impl Default for Incremental {
    fn default() -> Self {
        Incremental {
            params: LineExtractionParams::default(),
            max_misses: 3,
        }
    }
}

/// Running sums of an unweighted total-least-squares fit.
#[derive(Default)]
struct Sums {
    n: f64,
    x: Vector2<f64>,
    xx: f64,
    yy: f64,
    xy: f64,
}

impl Sums {
    fn add(&mut self, p: &Point2) {
        self.n += 1.0;
        self.x += p;
        self.xx += p.x * p.x;
        self.yy += p.y * p.y;
        self.xy += p.x * p.y;
    }
    /// The fitted normal and the distance of `p` from the line.
    fn distance(&self, p: &Point2) -> (Vector2<f64>, f64) {
        let c = self.x / self.n;
        let sxx = self.xx / self.n - c.x * c.x;
        let syy = self.yy / self.n - c.y * c.y;
        let sxy = self.xy / self.n - c.x * c.y;
        let a = 0.5 * (-2.0 * sxy).atan2(syy - sxx);
        let n = Vector2::new(a.cos(), a.sin());
        (n, n.dot(&(p - c)).abs())
    }
}

impl LineExtractor for Incremental {
    fn name(&self) -> &str {
        "incremental"
    }
    fn extract(&self, scan: &LaserScan) -> Vec<LineSegment> {
        let p = &self.params;
        let r = Readings::of(scan, p);
        let mut out = Vec::new();
        for &(a, b) in &r.runs {
            let mut start = a;
            while b - start >= 2 {
                let mut sums = Sums::default();
                sums.add(&r.points[start]);
                sums.add(&r.points[start + 1]);
                let (mut last, mut misses, mut taken) = (start + 1, 0, vec![start, start + 1]);
                let mut k = start + 2;
                while k < b && misses < self.max_misses.max(1) {
                    let (n, dist) = sums.distance(&r.points[k]);
                    if dist <= r.tolerance(k, &n, p) {
                        sums.add(&r.points[k]);
                        taken.push(k);
                        last = k;
                        misses = 0;
                    } else {
                        misses += 1;
                    }
                    k += 1;
                }
                if taken.len() == last - start + 1 {
                    out.extend(r.segment(start, last + 1, p));
                } else {
                    // skipped outliers inside: fit the readings taken
                    let sub = Readings {
                        points: taken.iter().map(|&i| r.points[i]).collect(),
                        covariances: taken.iter().map(|&i| r.covariances[i]).collect(),
                        runs: Vec::new(),
                    };
                    out.extend(sub.segment(0, taken.len(), p));
                }
                start = last + 1;
            }
        }
        out
    }
}
