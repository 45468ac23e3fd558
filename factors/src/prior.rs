//! Priors: a Gaussian on one variable around a measured value.
//!
//! The residual is `r = local(z, x)`, the tangent vector from the prior mean `z` to `x`, and its
//! Jacobian is [`Variable::local_jacobian`] (for `Pose2`, `J_r⁻¹(r)`).

use crate::{Factor, FactorError, Key, LinearizedFactor, NoiseModel, Values, Variable};

/// A prior on a variable of any [`Variable`] type.
#[derive(Clone, Debug)]
pub struct PriorFactor<V: Variable> {
    key: [Key; 1],
    mean: V,
    noise: NoiseModel,
}

impl<V: Variable> PriorFactor<V> {
    /// A prior with mean `mean` on `key`. `Err(DimensionMismatch)` unless `noise` has the mean's
    /// dimension.
    pub fn new(key: Key, mean: V, noise: NoiseModel) -> Result<Self, FactorError> {
        if noise.dim() != mean.dim() {
            return Err(FactorError::DimensionMismatch {
                expected: mean.dim(),
                got: noise.dim(),
            });
        }
        Ok(PriorFactor {
            key: [key],
            mean,
            noise,
        })
    }
    /// The prior mean `z`.
    pub fn mean(&self) -> &V {
        &self.mean
    }
    /// The noise model, over the tangent space of `V`.
    pub fn noise(&self) -> &NoiseModel {
        &self.noise
    }
}

impl<V: Variable> Factor for PriorFactor<V> {
    fn keys(&self) -> &[Key] {
        &self.key
    }
    fn dim(&self) -> usize {
        self.mean.dim()
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let x = values.get::<V>(self.key[0])?;
        let d = self.mean.dim();
        if x.dim() != d {
            return Err(FactorError::DimensionMismatch {
                expected: d,
                got: x.dim(),
            });
        }
        out.reset(&self.key, d, &[d]);
        out.residual.copy_from(&self.mean.local(x));
        out.jacobians[0].copy_from(&self.mean.local_jacobian(x));
        out.whiten(&self.noise);
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let x = values.get::<V>(self.key[0])?;
        let mut r = self.mean.local(x);
        Ok(crate::factor::whitened_error(&self.noise, r.as_mut_slice()))
    }
}
