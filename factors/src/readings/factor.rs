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

/// A reading of a surface: the scan sees the surface moved along its normal by the bias `β`, so
/// the measured range is the true one plus `β / sin α` (at incidence `α` a normal offset is that
/// much longer along the beam) plus noise: `z = r + g β + ε`, `g = 1 / sin α`, `ε ~ N(0, σ²)`;
/// the residual is `r + g β − z`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReadingOnSurface {
    /// The measured range `z`.
    pub measured: f64,
    /// The gain `g = 1 / sin α` of the bias along the beam.
    pub gain: f64,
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
            j[(0, 0)] = self.gain;
        }
        DVector::from_element(1, r.0 + self.gain * b.0 - self.measured)
    }
}

/// The prior of a reading met at incidence `incidence` that shares the bias `bias` with the other
/// readings of its surface: `z = r + β / sin α + ε` (see [`ReadingOnSurface`]; `α` is clamped
/// at `min_incidence`).
pub fn reading_on_surface(
    [range, bias]: [Key; 2],
    reading: &Reading,
    sigma: f64,
    incidence: f64,
    min_incidence: f64,
) -> Result<Factor2<ReadingOnSurface>, FactorError> {
    let a = incidence
        .abs()
        .clamp(min_incidence.max(1e-3), std::f64::consts::FRAC_PI_2);
    Factor2::new(
        range,
        bias,
        NoiseModel::isotropic(1, sigma)?,
        ReadingOnSurface {
            measured: reading.range,
            gain: 1.0 / a.sin(),
        },
    )
}

/// A reading of scan `a` lies on the surface scan `b` sees there.
///
/// With the reading's end point `p(r) = o + r u` in robot `a`'s frame and the surface a line
/// through `c` with unit normal `n` (towards `b`'s sensor) in robot `b`'s frame, fitted to `b`'s
/// *measured* readings, the residual is the signed distance
///
/// `e = nᵀ (x_b⁻¹ x_a p(r) − c) − β_b`,
///
/// where `β_b`, when given, is the bias of that surface in scan `b` ([`SurfaceBias`]: `b` sees
/// the surface `β_b` farther than it is, so the true line runs through `c + β_b n`). With right
/// perturbations `x ⊕ δ`, `δ = (δt, δθ)`, `J = [[0, −1], [1, 0]]`, `q = x_b⁻¹ x_a p` and
/// `R_ab = R_bᵀ R_a`:
///
/// `∂e/∂δt_a = nᵀ R_ab`, `∂e/∂δθ_a = nᵀ R_ab J p`, `∂e/∂r = nᵀ R_ab u`,
/// `∂e/∂δt_b = −nᵀ`, `∂e/∂δθ_b = −nᵀ J q`, `∂e/∂β_b = −1`.
///
/// The line's fit is held fixed while the factor lives, and `b`'s readings enter through their
/// own priors, not through this factor: every reading is tied to poses and biases only, so the
/// reading blocks are eliminable first (see the module docs).
#[derive(Clone, Debug)]
pub struct SurfaceFactor {
    keys: [Key; 4],
    len: usize,
    origin: Point2,
    direction: Vector2<f64>,
    point: Point2,
    normal: Vector2<f64>,
    noise: NoiseModel,
}

impl SurfaceFactor {
    /// The reading `reading` (its range the variable `range`) of the scan at pose `a`, on the
    /// surface through `point` with unit `normal` in the frame of pose `b`, with that surface's
    /// bias in `b` when given; `noise` of dimension 1.
    pub fn try_new(
        [a, range, b]: [Key; 3],
        bias: Option<Key>,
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
            keys: [a, range, b, bias.unwrap_or(b)],
            len: 3 + usize::from(bias.is_some()),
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
    fn parts<'v>(
        &self,
        values: &'v Values,
    ) -> Result<(&'v Pose2, f64, &'v Pose2, f64), FactorError> {
        let bias = if self.len == 4 {
            values.get::<SurfaceBias>(self.keys[3])?.0
        } else {
            0.0
        };
        Ok((
            values.get::<Pose2>(self.keys[0])?,
            values.get::<BeamRange>(self.keys[1])?.0,
            values.get::<Pose2>(self.keys[2])?,
            bias,
        ))
    }
    /// The raw residual `e` at the poses, range and bias (0 without one).
    pub fn distance(&self, xa: &Pose2, r: f64, xb: &Pose2, bias: f64) -> f64 {
        let q = xb.transform_to(&xa.transform_from(&(self.origin + self.direction * r)));
        self.normal.dot(&(q - self.point)) - bias
    }
    /// [`SurfaceFactor::distance`] at `values`.
    pub fn distance_at(&self, values: &Values) -> Result<f64, FactorError> {
        let (xa, r, xb, bias) = self.parts(values)?;
        Ok(self.distance(xa, r, xb, bias))
    }
}

impl Factor for SurfaceFactor {
    fn keys(&self) -> &[Key] {
        &self.keys[..self.len]
    }
    fn dim(&self) -> usize {
        1
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let (xa, r, xb, bias) = self.parts(values)?;
        out.reset(&self.keys[..self.len], 1, &[3, 1, 3, 1][..self.len]);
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
        if self.len == 4 {
            out.jacobians[3][(0, 0)] = -1.0;
        }
        out.residual[0] = n.dot(&(q - self.point)) - bias;
        out.whiten(&self.noise);
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let mut e = [self.distance_at(values)?];
        Ok(crate::factor::whitened_error(&self.noise, &mut e))
    }
}
