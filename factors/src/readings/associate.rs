//! What makes the readings' factors: each reading of one scan matched to the surface another scan
//! sees at its end point.

use super::{Reading, ReadingsParams};
use crate::scan_match::PreparedScan;
use crate::{Point2, Pose2};
use nalgebra::Vector2;

/// One scan as the readings see it: its readings (robot frame) and its lines fitted to them.
#[derive(Clone)]
pub struct ScanSurfaces {
    /// The sensor's mounting in the robot frame.
    pub laser: Pose2,
    /// The scan's valid readings, in beam order.
    pub readings: Vec<Reading>,
    /// The scan prepared for its line fits (sensor frame; its `k`-th point is `readings[k]`).
    pub prepared: PreparedScan,
}

impl ScanSurfaces {
    /// The incidence of reading `i` on its own scan's surface there (radians; `π/2`, head-on,
    /// where the scan has no fit), for its beam model.
    pub fn incidence(&self, i: usize) -> f64 {
        self.prepared
            .surface(i)
            .map_or(std::f64::consts::FRAC_PI_2, |s| s.incidence)
    }
}

/// A reading matched to a surface of another scan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceMatch {
    /// The reading's index in its scan's [`ScanSurfaces::readings`].
    pub reading: usize,
    /// A point of the surface, in the other robot's frame.
    pub point: Point2,
    /// The surface's unit normal there, in the other robot's frame.
    pub normal: Vector2<f64>,
    /// The surface's standard deviation along its normal at the reading's foot, from its fit to
    /// the other scan's measured readings (the error those readings share is not in it: it is
    /// their scan's [`super::SurfaceBias`] on the surface run `run`).
    pub sigma: f64,
    /// The other scan's surface run there ([`PreparedScan::surface_run`]).
    pub run: Option<u32>,
    /// The other scan's reading nearest the end point (its index in [`ScanSurfaces::readings`]),
    /// through which the line is fitted.
    pub nearest: usize,
}

/// The readings of `a` (pose `xa`, current ranges `ranges`, one per reading) that land on a
/// surface of `b` (pose `xb`), with that surface.
///
/// A reading is matched to the nearest point of `b` at its current end point if that point has a
/// surface fit and
/// - the end point is within [`ReadingsParams::max_distance`] of it and of its line;
/// - both sensors see the surface from the same side (a thin wall's two faces are two surfaces);
/// - `a`'s own surface there, when it has one, is within [`ReadingsParams::max_normal_angle`] of
///   `b`'s (a corner's two walls are two surfaces).
pub fn associate(
    a: &ScanSurfaces,
    ranges: &[f64],
    xa: &Pose2,
    b: &ScanSurfaces,
    xb: &Pose2,
    params: &ReadingsParams,
) -> Vec<SurfaceMatch> {
    let sensor_b = xb.compose(&b.laser);
    let a_in_b = sensor_b.inverse().compose(&xa.compose(&a.laser));
    let cos_max = params.max_normal_angle.cos();
    let max_d2 = params.max_distance * params.max_distance;
    let mut out = Vec::new();
    for (i, (reading, &r)) in a.readings.iter().zip(ranges).enumerate() {
        // the end point in b's sensor frame
        let w = xa.transform_from(&reading.point_at(r));
        let q = sensor_b.transform_to(&w);
        let (k, d2) = b.prepared.nearest(&q);
        if d2 > max_d2 {
            continue;
        }
        let Some(s) = b.prepared.surface(k) else {
            continue;
        };
        let off = q - s.centroid;
        if s.normal.dot(&off).abs() > params.max_distance {
            continue;
        }
        // b's normal points at b's sensor; a's sensor must be on that side too
        if s.normal.dot(&(a_in_b.t - s.centroid)) <= 0.0 {
            continue;
        }
        if let Some(sa) = a.prepared.surface(i) {
            let na = a_in_b.r.rotate(&sa.normal);
            if na.dot(&s.normal) < cos_max {
                continue;
            }
        }
        // the fit's offset: the readings' variance along n over the points fitted; its tilt:
        // the direction's variance times the lever arm along the tangent
        let along = s.tangent.dot(&off);
        let c = b.prepared.noise_covariance(k);
        let var_n = s.normal.dot(&(c * s.normal));
        let var = var_n + s.direction_variance * along * along;
        // into b's robot frame
        out.push(SurfaceMatch {
            reading: i,
            point: b.laser.transform_from(&s.centroid),
            normal: b.laser.r.rotate(&s.normal),
            sigma: var.sqrt(),
            run: b.prepared.surface_run(k),
            nearest: k,
        });
    }
    out
}
