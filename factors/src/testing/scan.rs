//! Simulated laser scans of a known room: exact ray casting plus Gaussian range and bearing noise
//! from a small seeded generator, so tests and benchmarks are reproducible.

use crate::{LaserScan, Point2, Pose2};

/// A simulated planar laser: `beams` bearings evenly spread over `fov` (centred on the sensor's x
/// axis), readings beyond `max_range` reported as `max_range` (no return); noise: range
/// `N(0, σ_r²)`, and each beam actually fired at its bearing `+ N(0, σ_b²)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensor {
    /// Number of beams.
    pub beams: usize,
    /// Angular span from the first to the last beam (rad).
    pub fov: f64,
    /// Maximum range (m); beams without a wall closer than this report it.
    pub max_range: f64,
    /// Range noise `σ_r` (m).
    pub sigma_range: f64,
    /// Bearing noise `σ_b` (rad).
    pub sigma_bearing: f64,
    /// Surface error `σ_s` (m): in each scan, each wall is seen displaced along its normal by one
    /// draw of `N(0, σ_s²)` (what a systematic range error, the surface's material or its
    /// roughness does to all the readings of one surface alike).
    pub sigma_surface: f64,
}

impl Sensor {
    /// 181 beams over 180°, 30 m, σ_r = 1 cm, σ_b = 0.1° (a SICK LMS-class scanner).
    pub fn lms() -> Sensor {
        Sensor {
            beams: 181,
            fov: std::f64::consts::PI,
            max_range: 30.0,
            sigma_range: 0.01,
            sigma_bearing: 0.1f64.to_radians(),
            sigma_surface: 0.0,
        }
    }
    /// The same sensor with a surface error `σ_s`.
    pub fn with_surface_error(self, sigma_surface: f64) -> Sensor {
        Sensor {
            sigma_surface,
            ..self
        }
    }
    /// The same sensor without noise.
    pub fn noise_free(self) -> Sensor {
        Sensor {
            sigma_range: 0.0,
            sigma_bearing: 0.0,
            sigma_surface: 0.0,
            ..self
        }
    }
}

/// A room made of wall segments.
#[derive(Clone, Debug)]
pub struct Room {
    /// Wall segments as `(start, end)` points (world frame, m).
    pub walls: Vec<(Point2, Point2)>,
}

/// The walls of the closed polygon through `corners` `(x, y)`, in order (the last joined to the
/// first).
pub fn polygon(corners: &[(f64, f64)]) -> Vec<(Point2, Point2)> {
    let p = |(x, y): (f64, f64)| Point2::new(x, y);
    (0..corners.len())
        .map(|i| (p(corners[i]), p(corners[(i + 1) % corners.len()])))
        .collect()
}

impl Room {
    /// A 12 m × 8 m room with an L-shaped alcove, two pillars and a slanted cabinet: enough
    /// structure in every direction for the displacement to be observable from anywhere inside.
    pub fn office() -> Room {
        let mut walls = polygon(&[
            (-6.0, -4.0),
            (6.0, -4.0),
            (6.0, 1.5),
            (4.5, 1.5),
            (4.5, 4.0),
            (-6.0, 4.0),
        ]);
        walls.extend(polygon(&[
            (-2.0, 1.0),
            (-1.4, 1.0),
            (-1.4, 1.6),
            (-2.0, 1.6),
        ]));
        walls.extend(polygon(&[
            (2.0, -2.2),
            (2.5, -2.2),
            (2.5, -1.7),
            (2.0, -1.7),
        ]));
        walls.extend(polygon(&[
            (-5.0, -3.0),
            (-3.8, -3.6),
            (-3.5, -3.0),
            (-4.7, -2.4),
        ]));
        Room { walls }
    }

    /// A straight corridor 2 m wide and 200 m long: the displacement along it is unobservable.
    pub fn corridor() -> Room {
        let p = Point2::new;
        Room {
            walls: vec![
                (p(-100.0, -1.0), p(100.0, -1.0)),
                (p(-100.0, 1.0), p(100.0, 1.0)),
            ],
        }
    }

    /// Distance from `q` to the nearest wall.
    pub fn clearance(&self, q: &Point2) -> f64 {
        self.walls
            .iter()
            .map(|(a, b)| {
                let e = b - a;
                let s = ((q - a).dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
                (a + e * s - q).norm()
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// A pose drawn uniformly in the box `|x| ≤ hx`, `|y| ≤ hy`, any heading, at least `clearance`
    /// from every wall and inside the room (a ray cast from it hits a wall in every direction).
    pub fn free_pose(&self, hx: f64, hy: f64, clearance: f64, rng: &mut Rng) -> Pose2 {
        loop {
            let q = Point2::new(rng.symmetric(hx), rng.symmetric(hy));
            let inside = (0..8).all(|i| self.cast(&q, i as f64 * 0.785).is_some());
            // Inside an obstacle the walls are close on every side; demand open space around.
            let open = (0..8).all(|i| self.cast(&q, i as f64 * 0.785).is_some_and(|r| r > 0.8));
            if inside && open && self.clearance(&q) >= clearance {
                return Pose2::new(q.x, q.y, rng.symmetric(std::f64::consts::PI));
            }
        }
    }

    /// A [`Room::free_pose`] `a` and `b = a · δ`, with `δ` uniform in `±max_t` (each of x, y) and
    /// `±max_r` (heading): a pair of sensor poses for a matching trial.
    pub fn free_pair(
        &self,
        hx: f64,
        hy: f64,
        clearance: f64,
        max_t: f64,
        max_r: f64,
        rng: &mut Rng,
    ) -> (Pose2, Pose2) {
        let a = self.free_pose(hx, hy, clearance, rng);
        let (dx, dy, dr) = (
            rng.symmetric(max_t),
            rng.symmetric(max_t),
            rng.symmetric(max_r),
        );
        (a, a.compose(&Pose2::new(dx, dy, dr)))
    }

    /// Exact range along the ray from `origin` in direction `angle` (world frame), or `None`.
    pub fn cast(&self, origin: &Point2, angle: f64) -> Option<f64> {
        let d = Point2::new(angle.cos(), angle.sin());
        let mut best: Option<f64> = None;
        for (a, b) in &self.walls {
            let e = b - a;
            let den = d.x * (-e.y) - d.y * (-e.x);
            if den.abs() < 1e-14 {
                continue;
            }
            let w = a - origin;
            // origin + t d = a + s e  →  t d − s e = w
            let t = (w.x * (-e.y) - w.y * (-e.x)) / den;
            let s = (d.x * w.y - d.y * w.x) / den;
            if t > 0.0 && (0.0..=1.0).contains(&s) && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
        best
    }

    /// A scan of the room from a sensor at `pose`.
    pub fn scan(&self, pose: &Pose2, sensor: &Sensor, rng: &mut Rng) -> LaserScan {
        let step = if sensor.beams > 1 {
            sensor.fov / (sensor.beams - 1) as f64
        } else {
            0.0
        };
        let angles: Vec<f64> = (0..sensor.beams)
            .map(|i| -0.5 * sensor.fov + i as f64 * step)
            .collect();
        // this scan's view of the walls: each displaced along its normal by its surface error
        let seen = if sensor.sigma_surface > 0.0 {
            let walls = self
                .walls
                .iter()
                .map(|(a, b)| {
                    let e = (b - a).normalize();
                    let shift = Point2::new(-e.y, e.x) * (sensor.sigma_surface * rng.normal());
                    (a + shift, b + shift)
                })
                .collect();
            Room { walls }
        } else {
            self.clone()
        };
        let ranges = angles
            .iter()
            .map(|&a| {
                let fired = a + sensor.sigma_bearing * rng.normal();
                match seen.cast(&pose.t, pose.theta() + fired) {
                    Some(r) if r < sensor.max_range => r + sensor.sigma_range * rng.normal(),
                    _ => sensor.max_range,
                }
            })
            .collect();
        LaserScan::try_new(angles, ranges, 0.0, sensor.max_range)
            .expect("simulated scan is well formed")
    }
}

pub use super::rng::Rng;
