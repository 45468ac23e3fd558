//! Occupancy grids of the map: laser scans at their estimated poses, rays traced cell by cell.
//!
//! Each cell holds the log-odds `l = ln(p / (1 − p))` of being occupied, starting at 0 (unknown,
//! `p = ½`). A beam that returns adds `l_hit` to the cell of its end point and `l_miss` (negative)
//! to every cell it crosses before (Bresenham's line); values are clamped so that a cell can change
//! its mind. Beams without a return mark nothing (the no-return value of a log says nothing about
//! where the beam went).
//!
//! The grid is written as ROS's `map_server` reads it: a PGM image (8-bit, rows from the top, free
//! 254, occupied 0, unknown 205) and a YAML file with its resolution and the world position of its
//! lower-left corner; and as a PNG image with the same shades.

use flatsam_factors::{LaserScan, Point2, Pose2};

/// How the grid is built.
#[derive(Clone, Debug, PartialEq)]
pub struct MapParams {
    /// Cell size (metres).
    pub resolution: f64,
    /// Beams longer than this (metres) are left out.
    pub max_range: f64,
    /// Log-odds added for a beam ending in a cell (0.85: `p = 0.7`).
    pub hit: f32,
    /// Log-odds added for a beam crossing a cell (−0.4: `p = 0.4`).
    pub miss: f32,
    /// Log-odds are clamped to `±clamp`.
    pub clamp: f32,
    /// Cells above this probability are occupied, below `free_threshold` free (ROS's defaults).
    pub occupied_threshold: f64,
    /// See `occupied_threshold`.
    pub free_threshold: f64,
}

impl Default for MapParams {
    fn default() -> Self {
        MapParams {
            resolution: 0.05,
            max_range: 30.0,
            hit: 0.85,
            miss: -0.4,
            clamp: 5.0,
            occupied_threshold: 0.65,
            free_threshold: 0.196,
        }
    }
}

/// An occupancy grid.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyGrid {
    params: MapParams,
    /// World position of the lower-left corner of cell `(0, 0)`.
    origin: Point2,
    width: usize,
    height: usize,
    log_odds: Vec<f32>,
}

impl OccupancyGrid {
    /// The grid of `scans`, each with the pose of its sensor in the world.
    pub fn build<'a>(
        scans: impl Iterator<Item = (Pose2, &'a LaserScan)> + Clone,
        params: &MapParams,
    ) -> OccupancyGrid {
        let r = params.resolution;
        let (mut lo, mut hi) = (
            Point2::new(f64::MAX, f64::MAX),
            Point2::new(f64::MIN, f64::MIN),
        );
        for (pose, scan) in scans.clone() {
            lo = lo.inf(&pose.t);
            hi = hi.sup(&pose.t);
            for i in (0..scan.len()).filter(|&i| usable(scan, i, params)) {
                let p = pose.transform_from(&scan.point(i));
                lo = lo.inf(&p);
                hi = hi.sup(&p);
            }
        }
        if lo.x > hi.x {
            lo = Point2::zeros();
            hi = Point2::zeros();
        }
        let margin = Point2::new(2.0 * r, 2.0 * r);
        let origin = lo - margin;
        let width = (((hi.x - lo.x) / r).ceil() as usize + 5).min(1 << 15);
        let height = (((hi.y - lo.y) / r).ceil() as usize + 5).min(1 << 15);
        let mut g = OccupancyGrid {
            params: params.clone(),
            origin,
            width,
            height,
            log_odds: vec![0.0; width * height],
        };
        for (pose, scan) in scans {
            g.insert(&pose, scan);
        }
        g
    }

    fn cell(&self, p: &Point2) -> (i64, i64) {
        let r = self.params.resolution;
        (
            ((p.x - self.origin.x) / r).floor() as i64,
            ((p.y - self.origin.y) / r).floor() as i64,
        )
    }

    fn add(&mut self, x: i64, y: i64, v: f32) {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return;
        }
        let c = &mut self.log_odds[y as usize * self.width + x as usize];
        *c = (*c + v).clamp(-self.params.clamp, self.params.clamp);
    }

    /// Trace the beams of one scan taken from `pose`.
    pub fn insert(&mut self, pose: &Pose2, scan: &LaserScan) {
        let (sx, sy) = self.cell(&pose.t);
        for i in 0..scan.len() {
            if !usable(scan, i, &self.params) {
                continue;
            }
            let (ex, ey) = self.cell(&pose.transform_from(&scan.point(i)));
            // Bresenham from the sensor's cell to the end point's, the end point excluded
            let (dx, dy) = ((ex - sx).abs(), -(ey - sy).abs());
            let (stepx, stepy) = ((ex - sx).signum(), (ey - sy).signum());
            let (mut x, mut y, mut err) = (sx, sy, dx + dy);
            while (x, y) != (ex, ey) {
                self.add(x, y, self.params.miss);
                let e2 = 2 * err;
                if e2 >= dy {
                    err += dy;
                    x += stepx;
                }
                if e2 <= dx {
                    err += dx;
                    y += stepy;
                }
            }
            self.add(ex, ey, self.params.hit);
        }
    }

    /// The grid's entropy: `Σ H(p_c)` over the observed cells (a log-odds other than 0), with
    /// `H(p) = −p log₂ p − (1 − p) log₂ (1 − p)`, in bits, and the number of those cells. A crisper
    /// map of the same place has lower entropy: its walls are decided in fewer, surer cells.
    pub fn entropy(&self) -> (f64, usize) {
        let mut h = 0.0;
        let mut cells = 0;
        for &l in &self.log_odds {
            if l == 0.0 {
                continue;
            }
            let p = 1.0 / (1.0 + (-(l as f64)).exp());
            let q = 1.0 - p;
            h -= p * p.log2() + if q > 0.0 { q * q.log2() } else { 0.0 };
            cells += 1;
        }
        (h, cells)
    }

    /// Cells in x and y.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    /// Metres per cell.
    pub fn resolution(&self) -> f64 {
        self.params.resolution
    }
    /// World position of the grid's lower-left corner.
    pub fn origin(&self) -> Point2 {
        self.origin
    }
    /// The occupancy probability of the cell holding world point `p` (½ outside the grid).
    pub fn probability(&self, p: &Point2) -> f64 {
        let (x, y) = self.cell(p);
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return 0.5;
        }
        let l = self.log_odds[y as usize * self.width + x as usize] as f64;
        1.0 / (1.0 + (-l).exp())
    }

    /// Cells observed occupied, free and unknown.
    pub fn counts(&self) -> (usize, usize, usize) {
        let (mut occ, mut free) = (0, 0);
        for &l in &self.log_odds {
            let p = 1.0 / (1.0 + (-(l as f64)).exp());
            if p > self.params.occupied_threshold {
                occ += 1;
            } else if p < self.params.free_threshold {
                free += 1;
            }
        }
        (occ, free, self.log_odds.len() - occ - free)
    }

    /// The grid as ROS's `nav_msgs/OccupancyGrid` holds it: rows from the origin (`+y` row by
    /// row, `+x` along a row), the occupancy probability in percent, −1 for a cell no beam
    /// reached.
    pub fn occupancy_percent(&self) -> Vec<i8> {
        self.log_odds
            .iter()
            .map(|&l| {
                if l == 0.0 {
                    -1
                } else {
                    let p = 1.0 / (1.0 + (-(l as f64)).exp());
                    (100.0 * p).round() as i8
                }
            })
            .collect()
    }

    /// The map's parameters.
    pub fn params(&self) -> &MapParams {
        &self.params
    }

    /// The shade of each pixel, rows from the top (ROS map_server's trinary image).
    pub fn shades(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.width * self.height);
        for row in (0..self.height).rev() {
            for x in 0..self.width {
                let l = self.log_odds[row * self.width + x] as f64;
                let p = 1.0 / (1.0 + (-l).exp());
                out.push(if l == 0.0 {
                    205
                } else if p > self.params.occupied_threshold {
                    0
                } else if p < self.params.free_threshold {
                    254
                } else {
                    205
                });
            }
        }
        out
    }

    /// The grid as a binary PGM (P5) image.
    pub fn to_pgm(&self) -> Vec<u8> {
        let mut out = format!(
            "P5\n# flatsam occupancy grid\n{} {}\n255\n",
            self.width, self.height
        )
        .into_bytes();
        out.extend(self.shades());
        out
    }

    /// The map_server YAML describing the image `image` (a file name beside the YAML).
    pub fn yaml(&self, image: &str) -> String {
        format!(
            "image: {image}\nmode: trinary\nresolution: {}\norigin: [{:.6}, {:.6}, 0.0]\nnegate: 0\noccupied_thresh: {}\nfree_thresh: {}\n",
            self.params.resolution,
            self.origin.x,
            self.origin.y,
            self.params.occupied_threshold,
            self.params.free_threshold
        )
    }

    /// The grid as an 8-bit grayscale PNG image.
    pub fn to_png(&self) -> Result<Vec<u8>, png::EncodingError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header()?;
            w.write_image_data(&self.shades())?;
        }
        Ok(out)
    }
}

fn usable(scan: &LaserScan, i: usize, p: &MapParams) -> bool {
    scan.is_valid(i) && scan.ranges()[i] <= p.max_range
}
