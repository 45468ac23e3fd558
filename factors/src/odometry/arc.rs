//! The circular arc: the motion of a non-holonomic robot that moves `s` metres forward while
//! turning by `θ`, and its Jacobians in the right-perturbation tangent.
//!
//! The arc is the SE(2) exponential of the body twist `ξ = (s, 0, θ)`:
//!
//! ```text
//! Exp(s, 0, θ) = ( R(θ), s · (A(θ), B(θ)) )
//! A(θ) = sin θ / θ,   B(θ) = (1 − cos θ) / θ
//! C(θ) = (θ − sin θ) / θ²,   D(θ) = (1 − cos θ) / θ²
//! ```
//!
//! All four coefficients are evaluated without cancellation, so the straight-line limit `θ → 0`
//! (`A → 1`, `B → 0`, `C → 0`, `D → ½`) is continuous to machine precision:
//!
//! - `A = sinc θ` (`sin θ / θ` has no cancellation; a two-term series only at `|θ| < 10⁻⁴`);
//! - `B = sin(θ/2) · sinc(θ/2)` and `D = ½ sinc²(θ/2)`, from `1 − cos θ = 2 sin²(θ/2)`;
//! - `C` by its Taylor series `θ/3! − θ³/5! + θ⁵/7! − θ⁷/9! + θ⁹/11!` for `|θ| < 0.1` (truncation
//!   below 10⁻²⁰), directly above (relative rounding below 10⁻¹³).
//!
//! If the arc parameters move by `(ds, dθ)`, the arc moves on the right by
//! `ε = J_arc · (ds, dθ)`, i.e. `Exp(s + ds, 0, θ + dθ) ≈ Exp(s, 0, θ) · Exp(ε)`, with
//!
//! ```text
//!          ⎡  A   s·C ⎤
//! J_arc =  ⎢ −B   s·D ⎥
//!          ⎣  0    1  ⎦
//! ```
//!
//! the `(v_x, ω)` columns of the SE(2) right Jacobian `J_r(ξ)` at `ξ = (s, 0, θ)`. The full
//! right Jacobian at a general `ξ = (x, y, θ)` is
//! `J_r = [[A, B, x·C − y·D], [−B, A, x·D + y·C], [0, 0, 1]]` ([`right_jacobian`]).

use crate::{Point2, Pose2, Rot2};
use nalgebra::{Matrix3, Matrix3x2, Vector3};

/// `sin x / x`, exact at 0.
#[inline]
pub fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        // next term x⁴/120 < 10⁻¹⁸
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

/// The arc coefficients `A, B, C, D` of one turning angle (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArcCoefficients {
    /// `sin θ / θ`.
    pub a: f64,
    /// `(1 − cos θ) / θ`.
    pub b: f64,
    /// `(θ − sin θ) / θ²`.
    pub c: f64,
    /// `(1 − cos θ) / θ²`.
    pub d: f64,
}

impl ArcCoefficients {
    /// The coefficients at `θ`, free of cancellation for every `θ`.
    pub fn new(theta: f64) -> Self {
        let half = 0.5 * theta;
        let sh = sinc(half);
        let c = if theta.abs() < 0.1 {
            let t2 = theta * theta;
            // (θ − sin θ)/θ² = θ/3! − θ³/5! + θ⁵/7! − θ⁷/9! + θ⁹/11!
            theta
                * (1.0 / 6.0
                    - t2 * (1.0 / 120.0
                        - t2 * (1.0 / 5040.0 - t2 * (1.0 / 362_880.0 - t2 / 39_916_800.0))))
        } else {
            (theta - theta.sin()) / (theta * theta)
        };
        ArcCoefficients {
            a: sinc(theta),
            b: half.sin() * sh,
            c,
            d: 0.5 * sh * sh,
        }
    }
}

/// `Exp(x, y, θ)`, the pose reached by holding the body twist `(x, y, θ)` for unit time, evaluated
/// with the cancellation-free coefficients (equal to [`Pose2::exp`] up to rounding).
pub fn exp(xi: &Vector3<f64>) -> Pose2 {
    let k = ArcCoefficients::new(xi[2]);
    Pose2::from_parts(
        Point2::new(k.a * xi[0] - k.b * xi[1], k.b * xi[0] + k.a * xi[1]),
        Rot2::from_angle(xi[2]),
    )
}

/// The arc `Exp(s, 0, θ)`: forward travel `s` along a circle while turning by `θ`.
pub fn arc_pose(s: f64, theta: f64) -> Pose2 {
    exp(&Vector3::new(s, 0.0, theta))
}

/// `∂ε/∂(s, θ)` of the arc in its right-perturbation tangent (module docs).
pub fn arc_jacobian(s: f64, theta: f64) -> Matrix3x2<f64> {
    let k = ArcCoefficients::new(theta);
    Matrix3x2::new(k.a, s * k.c, -k.b, s * k.d, 0.0, 1.0)
}

/// The SE(2) right Jacobian `J_r(ξ)`, `Exp(ξ + δ) ≈ Exp(ξ) · Exp(J_r(ξ) δ)`, free of
/// cancellation near `ω = 0`.
pub fn right_jacobian(xi: &Vector3<f64>) -> Matrix3<f64> {
    let (x, y) = (xi[0], xi[1]);
    let k = ArcCoefficients::new(xi[2]);
    Matrix3::new(
        k.a,
        k.b,
        x * k.c - y * k.d,
        -k.b,
        k.a,
        x * k.d + y * k.c,
        0.0,
        0.0,
        1.0,
    )
}
