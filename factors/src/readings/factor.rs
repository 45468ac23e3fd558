//! The readings' factors: a prior on each range from the sensor, and the surface factor tying a
//! reading of one scan to the surface another scan sees there.

use super::{BeamRange, Reading, SurfaceBias};
use crate::{
    Factor, Factor2, FactorError, Key, LinearizedFactor, NoiseModel, Point2, Pose2, PriorFactor,
    Residual2, Values,
};
use nalgebra::{DMatrix, DVector, Vector2};

/// The prior on a reading's range alone: `N(z, σ²)`, `σ` from the [`super::BeamModel`] at the
/// reading (for a reading on no surface of its scan, which shares no error with others).
pub fn reading_prior(
    key: Key,
    reading: &Reading,
    sigma: f64,
) -> Result<PriorFactor<BeamRange>, FactorError> {
    PriorFactor::new(
        key,
        BeamRange(reading.range),
        NoiseModel::isotropic(1, sigma)?,
    )
}

/// A reading of a surface: the measured range is the true one plus the surface's bias plus
/// noise, `z = r + β + ε`, `ε ~ N(0, σ²)`; the residual is `r + β − z`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReadingOnSurface {
    /// The measured range `z`.
    pub measured: f64,
}

impl Residual2 for ReadingOnSurface {
    type A = BeamRange;
    type B = SurfaceBias;
    const DIM: usize = 1;
    fn residual(
        &self,
        r: &BeamRange,
        b: &SurfaceBias,
        jr: Option<&mut DMatrix<f64>>,
        jb: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        if let Some(j) = jr {
            j[(0, 0)] = 1.0;
        }
        if let Some(j) = jb {
            j[(0, 0)] = 1.0;
        }
        DVector::from_element(1, r.0 + b.0 - self.measured)
    }
}

/// The prior of a reading that shares the bias `bias` with the other readings of its surface:
/// `z = r + β + ε` (see [`ReadingOnSurface`]).
pub fn reading_on_surface(
    range: Key,
    bias: Key,
    reading: &Reading,
    sigma: f64,
) -> Result<Factor2<ReadingOnSurface>, FactorError> {
    Factor2::new(
        range,
        bias,
        NoiseModel::isotropic(1, sigma)?,
        ReadingOnSurface {
            measured: reading.range,
        },
    )
}

/// A reading of scan `a` lies on the surface scan `b` sees there.
///
/// With the reading's end point `p(r) = o + r u` in robot `a`'s frame and the surface a line
/// through `c` with unit normal `n` in robot `b`'s frame, the residual is the signed distance
///
/// `e = nᵀ (x_b⁻¹ x_a p(r) − c)`,
///
/// and with right perturbations `x ⊕ δ`, `δ = (δt, δθ)`, `J = [[0, −1], [1, 0]]`,
/// `q = x_b⁻¹ x_a p` and `R_ab = R_bᵀ R_a`:
///
/// `∂e/∂δt_a = nᵀ R_ab`, `∂e/∂δθ_a = nᵀ R_ab J p`, `∂e/∂r = nᵀ R_ab u`,
/// `∂e/∂δt_b = −nᵀ`, `∂e/∂δθ_b = −nᵀ J q`.
///
/// The surface is held fixed while the factor lives: it is refitted from `b`'s current readings
/// when the readings are associated again ([`super::associate`]), so `b`'s readings enter through
/// their own factors, not through this one's Jacobian (which keeps every reading tied to poses
/// only, and the reading blocks eliminable first; see the module docs).
#[derive(Clone, Debug)]
pub struct SurfaceFactor {
    keys: [Key; 3],
    origin: Point2,
    direction: Vector2<f64>,
    point: Point2,
    normal: Vector2<f64>,
    noise: NoiseModel,
}

impl SurfaceFactor {
    /// The reading `reading` (its range the variable `range`) of the scan at pose `a`, on the
    /// surface through `point` with unit `normal` in the frame of pose `b`; `noise` of dimension 1.
    pub fn try_new(
        [a, range, b]: [Key; 3],
        reading: &Reading,
        point: Point2,
        normal: Vector2<f64>,
        noise: NoiseModel,
    ) -> Result<Self, FactorError> {
        if noise.dim() != 1 {
            return Err(FactorError::DimensionMismatch {
                expected: 1,
                got: noise.dim(),
            });
        }
        let len = normal.norm();
        if !len.is_finite() || len < 1e-9 || !point.iter().all(|v| v.is_finite()) {
            return Err(FactorError::NonFinite("surface normal or point"));
        }
        Ok(SurfaceFactor {
            keys: [a, range, b],
            origin: reading.origin,
            direction: reading.direction,
            point,
            normal: normal / len,
            noise,
        })
    }
    /// The surface's point and unit normal in the frame of pose `b`.
    pub fn surface(&self) -> (Point2, Vector2<f64>) {
        (self.point, self.normal)
    }
    /// The noise model (dimension 1).
    pub fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn parts<'v>(&self, values: &'v Values) -> Result<(&'v Pose2, f64, &'v Pose2), FactorError> {
        Ok((
            values.get::<Pose2>(self.keys[0])?,
            values.get::<BeamRange>(self.keys[1])?.0,
            values.get::<Pose2>(self.keys[2])?,
        ))
    }
    /// The raw signed distance `e` at the poses and range.
    pub fn distance(&self, xa: &Pose2, r: f64, xb: &Pose2) -> f64 {
        let q = xb.transform_to(&xa.transform_from(&(self.origin + self.direction * r)));
        self.normal.dot(&(q - self.point))
    }
}

impl Factor for SurfaceFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        1
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let (xa, r, xb) = self.parts(values)?;
        out.reset(&self.keys, 1, &[3, 1, 3]);
        let p = self.origin + self.direction * r;
        let q = xb.transform_to(&xa.transform_from(&p));
        let n = self.normal;
        // nᵀ R_bᵀ R_a = (R_aᵀ R_b n)ᵀ
        let m = xa.r.unrotate(&xb.r.rotate(&n));
        let jp = Vector2::new(-p.y, p.x);
        let jq = Vector2::new(-q.y, q.x);
        let ja = &mut out.jacobians[0];
        ja[(0, 0)] = m.x;
        ja[(0, 1)] = m.y;
        ja[(0, 2)] = m.dot(&jp);
        out.jacobians[1][(0, 0)] = m.dot(&self.direction);
        let jb = &mut out.jacobians[2];
        jb[(0, 0)] = -n.x;
        jb[(0, 1)] = -n.y;
        jb[(0, 2)] = -n.dot(&jq);
        out.residual[0] = n.dot(&(q - self.point));
        out.whiten(&self.noise);
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let (xa, r, xb) = self.parts(values)?;
        let mut e = [self.distance(xa, r, xb)];
        Ok(crate::factor::whitened_error(&self.noise, &mut e))
    }
}
