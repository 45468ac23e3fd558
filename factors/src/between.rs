//! Between factors on poses: odometry and loop closures.
//!
//! A measurement `z` of the motion from pose `x_i` to pose `x_j` has the error pose
//! `E = z⁻¹ · x_i⁻¹ · x_j` (identity when the measurement is met). Its residual is a chart of `E`:
//!
//! - [`Chart::Log`] (default, as GTSAM 4.3): `r = Log(E) ∈ se(2)`, with Jacobians
//!   `∂r/∂δ_j = J_r⁻¹(r)` and `∂r/∂δ_i = −J_r⁻¹(r) · Ad(x_j⁻¹ x_i)`;
//! - [`Chart::G2o`] (as g2o's `EDGE_SE2`): `r = (t_E, wrap(θ_E))`, with `M = diag(R_E, 1)` in place
//!   of `J_r⁻¹`.
//!
//! Both have the same minimum when every measurement can be met, and differ on inconsistent,
//! ill-conditioned graphs (MIT scores 20.60 in the log chart at its optimum, 54.2 in g2o's).

use crate::{Factor, FactorError, Key, LinearizedFactor, NoiseModel, Pose2, Values};
use nalgebra::{Matrix3, Vector3};

/// The chart in which the error pose of a [`BetweenFactor`] is measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Chart {
    /// `Log(E)`, the SE(2) logarithm (GTSAM).
    #[default]
    Log,
    /// `(x, y, wrapped θ)` of `E` (g2o).
    G2o,
}

/// A relative-pose measurement between two `Pose2` variables.
#[derive(Clone, Debug)]
pub struct BetweenFactor {
    keys: [Key; 2],
    measured: Pose2,
    measured_inv: Pose2,
    noise: NoiseModel,
    /// `R` of the noise model, kept fixed-size for the hot path.
    sqrt_info: Matrix3<f64>,
    chart: Chart,
}

impl BetweenFactor {
    /// A factor measuring `z = measured` of `x_i⁻¹ · x_j`, in the [`Chart::Log`] chart.
    /// `Err(DimensionMismatch)` unless `noise` is 3-dimensional.
    pub fn new(i: Key, j: Key, measured: Pose2, noise: NoiseModel) -> Result<Self, FactorError> {
        if noise.dim() != 3 {
            return Err(FactorError::DimensionMismatch {
                expected: 3,
                got: noise.dim(),
            });
        }
        Ok(BetweenFactor {
            keys: [i, j],
            measured,
            measured_inv: measured.inverse(),
            sqrt_info: Matrix3::from_fn(|a, b| noise.sqrt_information_entry(a, b)),
            noise,
            chart: Chart::Log,
        })
    }
    /// The same factor, measuring its error pose in `chart`.
    pub fn with_chart(mut self, chart: Chart) -> Self {
        self.chart = chart;
        self
    }
    /// The measured relative pose `z`, of `x_j` in the frame of `x_i`.
    pub fn measured(&self) -> &Pose2 {
        &self.measured
    }
    /// The noise model of the residual (3-dimensional, in the factor's chart).
    pub fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    /// The chart the error pose is measured in.
    pub fn chart(&self) -> Chart {
        self.chart
    }

    /// Raw residual with the Jacobians `(∂r/∂δ_i, ∂r/∂δ_j)`.
    #[inline]
    pub fn evaluate(&self, xi: &Pose2, xj: &Pose2) -> (Vector3<f64>, Matrix3<f64>, Matrix3<f64>) {
        let d = xi.between(xj);
        let e = self.measured_inv.compose(&d);
        let (r, m) = match self.chart {
            Chart::Log => {
                let r = e.log();
                (r, Pose2::right_jacobian_inverse(&r))
            }
            Chart::G2o => {
                let (c, s) = (e.r.cos(), e.r.sin());
                (
                    Vector3::new(e.t.x, e.t.y, e.theta()),
                    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
                )
            }
        };
        // Ad(x_j⁻¹ x_i) = Ad(d⁻¹)
        let ji = -(m * d.inverse().adjoint());
        (r, ji, m)
    }

    #[inline]
    fn residual(&self, xi: &Pose2, xj: &Pose2) -> Vector3<f64> {
        let e = self.measured_inv.compose(&xi.between(xj));
        match self.chart {
            Chart::Log => e.log(),
            Chart::G2o => Vector3::new(e.t.x, e.t.y, e.theta()),
        }
    }
}

impl Factor for BetweenFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        3
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let xi = values.get::<Pose2>(self.keys[0])?;
        let xj = values.get::<Pose2>(self.keys[1])?;
        let (r, ji, jj) = self.evaluate(xi, xj);
        let (mut r, mut ji, mut jj) =
            (self.sqrt_info * r, self.sqrt_info * ji, self.sqrt_info * jj);
        let (sw, err) = self.noise.reweight(r.norm_squared());
        if sw != 1.0 {
            r *= sw;
            ji *= sw;
            jj *= sw;
        }
        out.reset(&self.keys, 3, &[3, 3]);
        out.residual.copy_from_slice(r.as_slice());
        out.jacobians[0].copy_from_slice(ji.as_slice());
        out.jacobians[1].copy_from_slice(jj.as_slice());
        out.error = err;
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let xi = values.get::<Pose2>(self.keys[0])?;
        let xj = values.get::<Pose2>(self.keys[1])?;
        let r = self.sqrt_info * self.residual(xi, xj);
        Ok(self.noise.loss(r.norm_squared()))
    }
}

/// `impl Factor` for a type that is a [`BetweenFactor`] underneath (field `$inner`), with a
/// measurement and noise of its own making (odometry, scan matching).
macro_rules! impl_factor_via_between {
    ($t:ty, $inner:ident) => {
        impl $crate::Factor for $t {
            fn keys(&self) -> &[$crate::Key] {
                $crate::Factor::keys(&self.$inner)
            }
            fn dim(&self) -> usize {
                3
            }
            fn linearize(
                &self,
                values: &$crate::Values,
                out: &mut $crate::LinearizedFactor,
            ) -> Result<(), $crate::FactorError> {
                $crate::Factor::linearize(&self.$inner, values, out)
            }
            fn error(&self, values: &$crate::Values) -> Result<f64, $crate::FactorError> {
                $crate::Factor::error(&self.$inner, values)
            }
        }
    };
}
pub(crate) use impl_factor_via_between;
