//! Laser readings as variables: the joint refinement of readings and poses.
//!
//! A pose graph built from pairwise scan matches never estimates the readings themselves: every
//! map drawn from it carries each reading's noise, and two views of one wall lie a few centimetres
//! apart. This plugin makes each reading's **range** a variable ([`BeamRange`], its end point
//! moving along its fixed beam) and ties it to the surfaces the other scans see, after Ruhnke et
//! al. (2011) and Deray's plan (3.1.1: multi-scan odometry with the readings refined in the
//! window):
//!
//! - **the sensor**: each measured range is the true one, plus the bias of its surface in its scan,
//!   plus noise: `z = r + β + ε`, `ε ~ N(0, σ²(r, α))` from the conic-beam model ([`BeamModel`]:
//!   range noise plus the depth spread of the beam's footprint, which grows with range and at
//!   grazing incidence `α`; [`reading_on_surface`]). The bias ([`SurfaceBias`], prior
//!   `N(0, σ_s²)`) is one variable per surface run of a scan: the error that readings of one
//!   surface share and that does not average out over them. Without it a hundred readings of one
//!   wall would tell the wall's place a hundred times over, and the poses' covariance would be
//!   ten times too confident;
//! - **the surfaces**: each reading of scan `a` that lands on a surface of scan `b` (a local
//!   line fit through `b`'s measured readings, the tangent being the principal direction of their
//!   covariance; [`associate`]) gets a [`SurfaceFactor`], the signed distance
//!   `nᵀ (x_b⁻¹ x_a p(r) − c) − β_b` of its end point from that line (`β_b` the line's bias in
//!   `b`, when modelled), with the fit's uncertainty as its noise, under a robust kernel.
//!
//! Solving poses and ranges together moves each reading towards the surface every scan agrees
//! on, by its own uncertainty: a far, grazing reading moves more than a near, head-on one.
//!
//! ## The reading blocks go first (Schur)
//!
//! A surface factor holds `b`'s line fixed, so each range is tied to poses and biases only: in
//! the normal equations the ranges' block is **diagonal**. Eliminating the ranges first (the ordering
//! `flatsam_solvers::Ordering::EliminateFirst`) is then the Schur
//! complement: `S = H_pp − H_pr H_rr⁻¹ H_rp` on the poses, with every range back-substituted
//! independently, as in bundle adjustment. It costs a few flops per reading, and the poses'
//! system keeps the pattern of the scans that overlap: the readings add no fill among themselves.
//!
//! ## Shape
//!
//! As every plugin: the measurement ([`Reading`], [`readings`]), what makes factors from sensor
//! data ([`ScanSurfaces`], [`associate`]), the factors ([`reading_on_surface`], [`reading_prior`],
//! [`SurfaceFactor`]),
//! [`ReadingsParams`] with its `Default`, and [`ReadingsError`].

mod associate;
mod beam;
mod factor;

pub use associate::{associate, ScanSurfaces, SurfaceMatch};
pub use beam::{readings, BeamModel, BeamRange, Reading, SurfaceBias};
pub use factor::{reading_on_surface, reading_prior, ReadingOnSurface, SurfaceFactor};

use crate::scan_match::{PreparedScan, RangeBearingNoise, ScanMatchError, SurfaceParams};
use crate::{FactorError, LaserScan, Pose2};

/// How readings are modelled and associated.
#[derive(Clone, Debug, PartialEq)]
pub struct ReadingsParams {
    /// The sensor model behind each range's prior.
    pub beam: BeamModel,
    /// The readings' noise as the surface fits see it, and the surface error `σ_s` each surface
    /// of a scan carries (see [`RangeBearingNoise`]).
    pub noise: RangeBearingNoise,
    /// The local line fits.
    pub surface: SurfaceParams,
    /// A reading farther than this from the other scan's nearest point, or from its surface,
    /// is not on it (metres). After a solved graph neighbouring scans agree to centimetres.
    pub max_distance: f64,
    /// The largest angle between the two scans' normals of one surface (radians).
    pub max_normal_angle: f64,
    /// `Φ` of the dynamic covariance scaling kernel on surface factors (0: none): a reading
    /// associated to the wrong surface is down-weighted rather than trusted. The default is the
    /// χ²₁ 99% quantile.
    pub kernel: f64,
}

impl Default for ReadingsParams {
    fn default() -> Self {
        ReadingsParams {
            beam: BeamModel::default(),
            noise: RangeBearingNoise::default(),
            surface: SurfaceParams::default(),
            max_distance: 0.15,
            max_normal_angle: 30f64.to_radians(),
            kernel: 6.63,
        }
    }
}

impl ReadingsParams {
    /// `Err(InvalidParameter)` on a non-finite or out-of-range field.
    pub fn validate(&self) -> Result<(), ReadingsError> {
        self.beam.validate()?;
        let bad = |what: &str| Err(ReadingsError::InvalidParameter(what.to_string()));
        if !(self.max_distance.is_finite() && self.max_distance > 0.0) {
            return bad("max_distance must be finite and > 0");
        }
        if !(self.max_normal_angle > 0.0 && self.max_normal_angle <= std::f64::consts::PI) {
            return bad("max_normal_angle must be in (0, pi]");
        }
        if !(self.kernel.is_finite() && self.kernel >= 0.0) {
            return bad("kernel must be finite and >= 0");
        }
        Ok(())
    }

    /// A scan as the readings see it: its valid readings and its lines fitted to them.
    pub fn surfaces(&self, scan: &LaserScan, laser: &Pose2) -> Result<ScanSurfaces, ReadingsError> {
        let readings = readings(scan, laser);
        let prepared = PreparedScan::try_new(scan, &self.noise, &self.surface, 3)?;
        debug_assert_eq!(prepared.len(), readings.len(), "both keep the valid beams");
        Ok(ScanSurfaces {
            laser: *laser,
            readings,
            prepared,
        })
    }
}
/// What can go wrong making the readings' factors.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadingsError {
    /// A parameter is out of range.
    #[error("invalid readings parameter: {0}")]
    InvalidParameter(String),
    /// A scan could not be prepared.
    #[error(transparent)]
    Scan(#[from] ScanMatchError),
    /// A factor could not be made.
    #[error(transparent)]
    Factor(#[from] FactorError),
}
