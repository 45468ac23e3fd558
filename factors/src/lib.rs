//! # flatsam-factors — the model
//!
//! Everything flatsam optimises is written here, on [nalgebra] alone: planar geometry, keys and
//! values, noise models and robust kernels, the [`Factor`] trait, and the factor families.
//!
//! ## The problem
//!
//! A factor graph over variables `x = (x_1, …, x_n)` (poses, points, lines…) defines the cost
//!
//! ```text
//! F(x) = Σ_f ρ_f( ‖R_f r_f(x)‖ ),        ρ(e) = ½ e²  without a robust kernel,
//! ```
//!
//! where `r_f` is factor `f`'s residual and `R_f` the square-root information of its noise
//! (`R_fᵀ R_f = Σ_f⁻¹`). Solvers (in `flatsam-solvers`) minimise `F` by repeatedly linearising each
//! factor ([`Factor::linearize`]) around the current estimate:
//! `ρ_f ≈ ½ ‖b_f + Σ_i A_{f,i} δ_i‖²`, with the variables updated through their retraction
//! `x_i ← x_i ⊕ δ_i`.
//!
//! ## Measurements that may be wrong
//!
//! A loop closure may be plain wrong. [`robust`] holds the M-estimator kernels, the surrogate
//! losses of graduated non-convexity ([`GncKernel`], driven by `flatsam-solvers`' `gnc`) and
//! max-mixtures with a null hypothesis ([`MaxMixture`]); [`switchable`] wraps any factor in a
//! switch variable estimated with the rest (switchable constraints).
//!
//! ## Conventions (fixed for the whole project)
//!
//! - **Retraction**: for `Pose2`, the SE(2) exponential map with the perturbation on the right,
//!   `x ⊕ δ = x · Exp(δ)`, `δ = (v_x, v_y, ω)`. Points and vectors are additive; lines add in
//!   `(α, ρ)` then return to canonical form.
//! - **Between residual**: `r = Log(z⁻¹ · x_i⁻¹ · x_j)` in se(2), as GTSAM 4.3 (`Chart::Log`); g2o's
//!   `(x, y, wrapped θ)` of the same error pose is offered as `Chart::G2o`.
//! - **Cost**: the error reported is GTSAM's, `½ Σ ‖whitened residual‖²`; g2o's χ² is twice that.
//! - **Information order** in files: g2o `I11 I12 I13 I22 I23 I33` over `(x, y, θ)`.
//!
//! ## Extending
//!
//! New variable types implement [`Variable`]; new factors implement [`Factor`], or in a few lines
//! [`Residual1`] / [`Residual2`] wrapped in [`Factor1`] / [`Factor2`]. The [`testing`] module checks
//! both against numerical derivatives.

#![warn(missing_docs)]

pub mod between;
pub mod error;
pub mod factor;
pub mod geometry;
pub mod graph;
pub mod key;
pub mod linear_prior;
pub mod lines;
pub mod loop_closure;
pub mod noise;
pub mod odometry;
pub mod pose_line;
pub mod pose_point;
pub mod prior;
pub mod readings;
pub mod robust;
pub mod scan_match;
pub mod switchable;
pub mod testing;
pub mod values;
pub mod variable;

pub use between::{BetweenFactor, Chart};
pub use error::FactorError;
pub use factor::{Factor, Factor1, Factor2, LinearizedFactor, Residual1, Residual2};
pub use geometry::{wrap_angle, LaserScan, LieGroup, Line2, Point2, Pose2, Rot2};
pub use graph::FactorGraph;
pub use key::Key;
pub use linear_prior::LinearPrior;
pub use noise::NoiseModel;
pub use odometry::{
    DiffDrive, DiffDriveParams, KeyframeSelector, OdometryFactor, OdometryIncrement,
    OdometryPreintegrator, PoseOdometryModel, TwistModel,
};
pub use pose_line::PoseLineFactor;
pub use pose_point::{PosePointFactor, RangeBearingFactor};
pub use prior::PriorFactor;
pub use robust::{
    Cauchy, Dcs, GemanMcClure, GncKernel, GncLoss, Huber, MaxMixture, RobustKernel, Tukey,
};
pub use switchable::{switch, switch_prior, Switch, Switchable};
pub use values::Values;
pub use variable::{DynVariable, Variable, VectorVar, VectorX, DYNAMIC};

pub use nalgebra;
