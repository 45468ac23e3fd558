//! A pose observing an infinite line landmark in Hesse form `(α, ρ)`.
//!
//! The landmark `ℓ = (α, ρ)` lives in the world frame. Seen from pose `x = (t, θ)` it is
//! `(α − θ, ρ − n(α)·t)` ([`Line2::transform_to_raw`]). A measured line `z = (α_z, ρ_z)` (canonical,
//! `ρ_z ≥ 0`) is compared with whichever of the two equivalent predictions `(α', ρ')` and
//! `(α' + π, −ρ')` has the closer angle, so the residual stays smooth when the line passes behind
//! the robot: `r = (wrap(α' − α_z), ρ' − ρ_z)`. The landmark's Jacobian is taken in its tangent
//! (a turn about its anchor and a shift along its normal, see [`Line2`]).

use crate::factor::{Factor2, Residual2};
use crate::geometry::wrap_angle;
use crate::{FactorError, Key, Line2, NoiseModel, Pose2};
use nalgebra::{DMatrix, DVector};
use std::f64::consts::PI;

/// A line measured in the robot frame.
#[derive(Clone, Debug)]
pub struct ObservedLine {
    /// The line in the robot frame (canonical: `ρ ≥ 0`).
    pub measured: Line2,
}

impl Residual2 for ObservedLine {
    type A = Pose2;
    type B = Line2;
    const DIM: usize = 2;
    fn residual(
        &self,
        x: &Pose2,
        l: &Line2,
        jx: Option<&mut DMatrix<f64>>,
        jl: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        let (p, mut dx, dl) = l.transform_to_raw(x);
        // ∂/∂(α, ρ) times ∂(α, ρ)/∂(δα, δs), the landmark's tangent (see [`Line2`])
        let mut dl = dl * l.retract_jacobian();
        let z = &self.measured;
        let ea = wrap_angle(p.x - z.alpha());
        let eb = wrap_angle(p.x + PI - z.alpha());
        let r = if ea.abs() <= eb.abs() {
            [ea, p.y - z.rho()]
        } else {
            dx.row_mut(1).neg_mut();
            dl.row_mut(1).neg_mut();
            [eb, -p.y - z.rho()]
        };
        if let Some(j) = jx {
            j.copy_from(&dx);
        }
        if let Some(j) = jl {
            j.copy_from(&dl);
        }
        DVector::from_column_slice(&r)
    }
}

/// A pose observing a line landmark.
pub type PoseLineFactor = Factor2<ObservedLine>;

/// Build a [`PoseLineFactor`].
pub fn pose_line(
    pose: Key,
    line: Key,
    measured: Line2,
    noise: NoiseModel,
) -> Result<PoseLineFactor, FactorError> {
    Factor2::new(pose, line, noise, ObservedLine { measured })
}
