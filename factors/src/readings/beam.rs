//! The measurement: one laser reading, its range as a variable, and the conic-beam sensor model
//! that says how far the range may be from the surface.

use crate::{LaserScan, Point2, Pose2, Variable};
use nalgebra::{DMatrix, DVector, Vector2};

/// The range of one laser reading, as a variable (metres, one coordinate): the reading's end
/// point moves along its fixed beam, which is what a refined log can write back (CARMEN and ROS
/// logs store ranges at fixed bearings).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeamRange(pub f64);

impl Variable for BeamRange {
    const DIM: usize = 1;
    const NAME: &'static str = "BeamRange";
    #[inline]
    fn retract(&self, d: &[f64]) -> Self {
        BeamRange(self.0 + d[0])
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        DVector::from_element(1, o.0 - self.0)
    }
    fn local_jacobian(&self, _: &Self) -> DMatrix<f64> {
        DMatrix::identity(1, 1)
    }
}

/// The range error shared by the readings of one surface in one scan (metres): the sensor's
/// systematic error there (range, material, incidence) and the surface's roughness at scales above
/// the beam spacing. It does not average out over the surface's readings, so it is a variable of
/// its own, with the prior `N(0, σ_s²)` ([`super::RangeBearingNoise::sigma_surface`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceBias(pub f64);

impl Variable for SurfaceBias {
    const DIM: usize = 1;
    const NAME: &'static str = "SurfaceBias";
    #[inline]
    fn retract(&self, d: &[f64]) -> Self {
        SurfaceBias(self.0 + d[0])
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        DVector::from_element(1, o.0 - self.0)
    }
    fn local_jacobian(&self, _: &Self) -> DMatrix<f64> {
        DMatrix::identity(1, 1)
    }
}

/// One valid reading of a scan, with its beam in the **robot** frame: the end point is
/// `origin + range · direction`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// Index of the beam in its scan.
    pub beam: usize,
    /// The measured range (metres).
    pub range: f64,
    /// The sensor's position in the robot frame (the beam's apex).
    pub origin: Point2,
    /// The beam's unit direction in the robot frame.
    pub direction: Vector2<f64>,
}

impl Reading {
    /// The end point at range `r`, in the robot frame.
    #[inline]
    pub fn point_at(&self, r: f64) -> Point2 {
        self.origin + self.direction * r
    }
}

/// The valid readings of one scan, taken by a sensor mounted at `laser` in the robot frame.
pub fn readings(scan: &LaserScan, laser: &Pose2) -> Vec<Reading> {
    (0..scan.len())
        .filter(|&i| scan.is_valid(i))
        .map(|i| {
            let a = scan.angles()[i];
            Reading {
                beam: i,
                range: scan.ranges()[i],
                origin: laser.t,
                direction: laser.r.rotate(&Point2::new(a.cos(), a.sin())),
            }
        })
        .collect()
}

/// The conic-beam sensor model (Ruhnke et al. 2011, after Deray's plan 3.1.1).
///
/// A beam is a cone of full aperture `β`: at range `r` it lights a footprint of width
/// `w = 2 r tan(β/2)` across the beam. On a surface met at incidence `α` (the angle between the
/// beam and the surface, `π/2` head-on) the footprint spans the depths `±(w/2) cot α` along the
/// beam, and the sensor returns an average over it. With the return uniform over that span the
/// reading's variance is
///
/// `σ²(r, α) = σ_r² + (w cot α)² / 12`,
///
/// the range noise of the electronics plus the footprint's depth spread: readings far away and
/// at grazing incidence are worth less. `α` is clamped at [`BeamModel::min_incidence`] (a beam
/// parallel to a wall hits it nowhere in particular).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeamModel {
    /// Range noise `σ_r` (metres).
    pub sigma_range: f64,
    /// Full aperture `β` of the beam (radians).
    pub aperture: f64,
    /// The smallest incidence the model uses (radians).
    pub min_incidence: f64,
}

impl Default for BeamModel {
    /// 1 cm range noise and a 0.25° aperture (a SICK LMS-class scanner: about one beam spacing
    /// of a 0.25°-resolution scan; a 1° scan's beams do not overlap), incidence clamped at 10°.
    fn default() -> Self {
        BeamModel {
            sigma_range: 0.01,
            aperture: 0.25f64.to_radians(),
            min_incidence: 10f64.to_radians(),
        }
    }
}

impl BeamModel {
    /// The reading's variance at range `r` and incidence `α` (see the type's docs).
    pub fn variance(&self, range: f64, incidence: f64) -> f64 {
        let w = 2.0 * range.abs() * (0.5 * self.aperture).tan();
        let a = incidence
            .abs()
            .clamp(self.min_incidence, std::f64::consts::FRAC_PI_2);
        let spread = w / a.tan();
        self.sigma_range * self.sigma_range + spread * spread / 12.0
    }
    /// Its standard deviation.
    pub fn sigma(&self, range: f64, incidence: f64) -> f64 {
        self.variance(range, incidence).sqrt()
    }
    /// `Err` unless every field is finite, `σ_r > 0`, `β ≥ 0` and `0 < min_incidence ≤ π/2`.
    pub fn validate(&self) -> Result<(), super::ReadingsError> {
        let ok = self.sigma_range.is_finite()
            && self.sigma_range > 0.0
            && self.aperture.is_finite()
            && self.aperture >= 0.0
            && self.min_incidence > 0.0
            && self.min_incidence <= std::f64::consts::FRAC_PI_2;
        if ok {
            Ok(())
        } else {
            Err(super::ReadingsError::InvalidParameter(format!(
                "beam model {self:?}: needs sigma_range > 0, aperture >= 0, 0 < min_incidence <= pi/2"
            )))
        }
    }
}
