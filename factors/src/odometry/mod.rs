//! Odometry: relative motion between keyframes with a covariance from a motion model.
//!
//! Odometry turns proprioceptive readings — wheel encoders, commanded or measured velocities, or
//! the pose a robot base integrated itself — into relative motions with an uncertainty, and those
//! into factors linking consecutive poses. The pipeline is
//!
//! ```text
//! readings ──model──▶ OdometryIncrement ──OdometryPreintegrator──▶ increment since the keyframe
//!                                                   │  KeyframeSelector: due?
//!                                                   ▼
//!                                 OdometryFactor(x_k, x_k+1)  (a BetweenFactor)
//! ```
//!
//! # The increment and its covariance
//!
//! An [`OdometryIncrement`] is `δ`, the pose of the robot at the end of an interval in the robot
//! frame at its start, and `Σ`, its covariance in the crate's right-perturbation tangent:
//! `δ_true = δ · Exp(ε)`, `ε = (v_x, v_y, ω) ~ N(0, Σ)`. This is the tangent of the between
//! residual `Log(z⁻¹ x_i⁻¹ x_j)`, so `Σ` is the factor's noise as it stands. Every model computes
//! `Σ` the same way: from the covariance `Σ_u` of its inputs `u` and the Jacobian `J = ∂ε/∂u`,
//! defined by `δ(u + du) ≈ δ(u) · Exp(J du)`, as `Σ = J Σ_u Jᵀ` (first-order propagation, checked
//! against Monte Carlo in the tests).
//!
//! # The arc
//!
//! A differential drive cannot move sideways: holding its two wheel speeds (equivalently a body
//! twist `(v, ω)`) constant, it runs along a circle of radius `v/ω`. Travelling `s` along it while
//! turning by `θ` is the SE(2) exponential of `(s, 0, θ)`:
//!
//! ```text
//! δ = Exp(s, 0, θ) = ( s·sin θ/θ,  s·(1 − cos θ)/θ,  θ )
//! ```
//!
//! exact for every `θ`, the straight line being its limit `θ → 0`. Its Jacobian wrt `(s, θ)` is
//!
//! ```text
//!          ⎡  A   s·C ⎤      A = sin θ/θ          C = (θ − sin θ)/θ²
//! J_arc =  ⎢ −B   s·D ⎥      B = (1 − cos θ)/θ     D = (1 − cos θ)/θ²
//!          ⎣  0    1  ⎦
//! ```
//!
//! whose entries at `θ → 0` are `(1, 0, 0)` and `(0, s/2, 1)`: a heading error `dθ` also moves
//! the end point sideways by `s/2 · dθ`. [`arc`] evaluates `A…D` without cancellation, so
//! `θ = 0` exactly and `θ = 10⁻¹²` give the same numbers.
//!
//! # The models
//!
//! - [`DiffDrive`] — wheel encoders. `Δs = (r_r φ_r + r_l φ_l)/2`, `Δθ = (r_r φ_r − r_l φ_l)/b`,
//!   `δ = Exp(Δs, 0, Δθ)`; each wheel's travel has variance `k |Δs_wheel|` plus the encoder
//!   quantisation `(2π r/N)²/12`, propagated by `J_φ = J_arc · ∂(Δs, Δθ)/∂(φ_l, φ_r)`. The Jacobian
//!   wrt the calibration `(r_l, r_r, b)` is exposed for self-calibration.
//! - [`TwistModel`] — velocities `(v, ω)` held for `dt`: `δ = Exp(v dt, 0, ω dt)`; velocity
//!   variances `α_vv v² + α_vω ω² + σ_v0²` and `α_ωv v² + α_ωω ω² + σ_ω0²`, propagated by
//!   `J = J_arc · dt` (and `J_arc · (v, ω)` for jitter on `dt`).
//! - [`PoseOdometryModel`] — successive odometry poses (CARMEN `ODOM`, ROS odometry):
//!   `δ = p_k⁻¹ p_{k+1}`, written as the twist `ξ = Log(δ)`; independent along-track, lateral and
//!   heading noise on `ξ` with variances linear in the travelled arc length and rotation, mapped by
//!   the right Jacobian `J_r(ξ)` — on an arc the same columns as `J_arc`, so the three models agree
//!   on how heading error becomes lateral error.
//!
//! Two inputs cannot explain three degrees of freedom: the wheel and twist covariances
//! `J Σ_u Jᵀ` have rank 2. Each model adds `floor_sigmas` (unmodelled lateral slip), which makes
//! `Σ` positive definite as a factor needs.
//!
//! # Error growth and preintegration
//!
//! Between keyframes the increments are composed ([`OdometryPreintegrator`]):
//!
//! ```text
//! Δ ← Δ · δ,        Σ ← Ad(δ⁻¹) Σ Ad(δ⁻¹)ᵀ + Σ_δ
//! ```
//!
//! from `Δ Exp(e) δ Exp(n) = Δ δ Exp(Ad(δ⁻¹) e) Exp(n)`. The adjoint carries an earlier heading
//! error into lateral position error proportional to the distance travelled since: on a straight
//! line the lateral variance grows like `L³` while the along-track variance grows like `L`, the
//! error ellipse stretching perpendicular to the motion; on a circle it rotates with the robot
//! (Schwertfeger, CS283, odometry error growth). Uncertainty is unbounded — only exteroceptive
//! factors (scan matching, loop closures) bound it.
//!
//! # Keyframes and factors
//!
//! [`KeyframeSelector`] decides from the preintegrated path length, rotation and time when a new
//! pose is added (defaults 0.5 m, 0.5 rad: enough motion to be worth a pose, little enough for the
//! scans to overlap). [`OdometryFactor`] then links the two poses with the preintegrated increment,
//! a [`crate::BetweenFactor`] with [`crate::NoiseModel::from_covariance`] of `Σ`.

pub mod arc;
mod diff_drive;
mod factor;
mod increment;
mod keyframe;
mod pose_odometry;
mod preintegration;
mod twist;

pub use diff_drive::{DiffDrive, DiffDriveParams};
pub use factor::OdometryFactor;
pub use increment::{check_covariance, OdometryIncrement};
pub use keyframe::{KeyframeReason, KeyframeSelector};
pub use pose_odometry::{PoseOdometryModel, PoseOdometryParams};
pub use preintegration::OdometryPreintegrator;
pub use twist::{TwistModel, TwistParams};
