//! Switchable constraints (Sünderhauf & Protzel 2012, "Switchable Constraints for Robust Pose
//! Graph SLAM").
//!
//! Each measurement that may be wrong (a loop closure) gets a switch variable `s`, a scalar,
//! whose value `ψ(s) = clamp(s, 0, 1)` scales the measurement's whitened residual, and so its
//! information by `ψ²`. A prior holds `s` at 1 (`γ = 1`) with variance `Ξ` (Sünderhauf's
//! choice is `Ξ = 1`). The cost of a closure `f` becomes
//!
//! ```text
//! ½ ψ(s)² ‖R r_f(x)‖²  +  ½ (1 − s)² / Ξ
//! ```
//!
//! so turning a closure off costs at most `½ / Ξ`: a consistent closure keeps `s ≈ 1`, one the
//! graph contradicts has its switch driven towards 0, and the optimizer decides which, jointly
//! with the poses. [`Switchable`] wraps any factor (its noise model must be plain: the switch is
//! the robustness), and [`switch_prior`] is the prior; `ψ` is linear, whose gradient does not
//! vanish near 0 as a sigmoid's does.

use crate::{
    Factor, FactorError, Key, LinearizedFactor, NoiseModel, PriorFactor, Values, VectorVar,
};
use nalgebra::{DMatrix, SVector};

/// The switch variable's value type: a scalar.
pub type Switch = VectorVar<1>;

/// A switch at `value`.
pub fn switch(value: f64) -> Switch {
    VectorVar(SVector::<f64, 1>::new(value))
}

/// `ψ(s) = clamp(s, 0, 1)` and its derivative, taken as 1 on the closed range: switches start at
/// 1, where the derivative from above (0) would leave them there forever.
fn psi(s: f64) -> (f64, f64) {
    if s < 0.0 {
        (0.0, 0.0)
    } else if s > 1.0 {
        (1.0, 0.0)
    } else {
        (s, 1.0)
    }
}

/// A factor whose whitened residual is scaled by its switch `ψ(s)` (see the module docs).
pub struct Switchable {
    inner: Box<dyn Factor>,
    keys: Vec<Key>,
}

impl Switchable {
    /// `inner` switched by the variable `switch` (a [`Switch`]); the switch's key comes after
    /// the inner factor's. `inner` should have a plain (non-robust) noise model.
    pub fn new(inner: Box<dyn Factor>, switch: Key) -> Self {
        let mut keys = inner.keys().to_vec();
        keys.push(switch);
        Switchable { inner, keys }
    }
    /// The switch variable's key.
    pub fn switch_key(&self) -> Key {
        self.keys[self.keys.len() - 1]
    }
    /// The switched factor.
    pub fn inner(&self) -> &dyn Factor {
        self.inner.as_ref()
    }
    /// `ψ(s)` at `values`.
    pub fn scale(&self, values: &Values) -> Result<f64, FactorError> {
        Ok(psi(values.get::<Switch>(self.switch_key())?.0[0]).0)
    }
}

impl Factor for Switchable {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let (p, dp) = psi(values.get::<Switch>(self.switch_key())?.0[0]);
        self.inner.linearize(values, out)?;
        for j in &mut out.jacobians {
            *j *= p;
        }
        let js = DMatrix::from_column_slice(out.residual.len(), 1, out.residual.as_slice()) * dp;
        out.jacobians.push(js);
        out.keys.push(self.switch_key());
        out.residual *= p;
        out.error *= p * p;
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let p = self.scale(values)?;
        Ok(p * p * self.inner.error(values)?)
    }
}

/// The prior `½ (1 − s)² / Ξ` holding switch `key` at 1, with `Ξ = sigma²`.
pub fn switch_prior(key: Key, sigma: f64) -> Result<PriorFactor<Switch>, FactorError> {
    PriorFactor::new(key, switch(1.0), NoiseModel::isotropic(1, sigma)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::check_factor_jacobians;
    use crate::{BetweenFactor, Pose2};

    fn closure() -> Switchable {
        let noise = NoiseModel::from_sigmas(&[0.1, 0.2, 0.05]).unwrap();
        let z = Pose2::new(1.0, 0.5, 0.3);
        let inner = BetweenFactor::new(Key::pose(0), Key::pose(1), z, noise).unwrap();
        Switchable::new(Box::new(inner), Key::symbol('s', 0))
    }

    /// The switch scales the error by ψ², and the Jacobians (poses and switch) match central
    /// differences inside the switch's range.
    #[test]
    fn the_switch_scales_the_closure() {
        let f = closure();
        let mut v = Values::new();
        v.set(Key::pose(0), Pose2::new(0.1, -0.2, 0.4));
        v.set(Key::pose(1), Pose2::new(1.3, 0.4, 0.2));
        v.set(Key::symbol('s', 0), switch(1.0));
        let full = f.error(&v).unwrap();
        assert!(full > 0.1);
        for s in [0.3, 0.75] {
            v.set(Key::symbol('s', 0), switch(s));
            assert!((f.error(&v).unwrap() - s * s * full).abs() < 1e-12);
            check_factor_jacobians(&f, &v, 1e-6).unwrap();
        }
        v.set(Key::symbol('s', 0), switch(-0.5));
        assert_eq!(f.error(&v).unwrap(), 0.0);
        v.set(Key::symbol('s', 0), switch(1.5));
        assert_eq!(f.error(&v).unwrap(), full);
        let p = switch_prior(Key::symbol('s', 0), 1.0).unwrap();
        v.set(Key::symbol('s', 0), switch(0.0));
        assert!((p.error(&v).unwrap() - 0.5).abs() < 1e-12);
    }
}
