use super::{wrap_angle, Point2, Pose2};
use nalgebra::{Matrix2, Matrix2x3, Vector2};
use std::f64::consts::PI;

/// An infinite line in Hesse normal form: the points `p` with `n(α)·p = ρ`, `n(α) = (cos α, sin α)`.
///
/// The representation is canonical: `ρ ≥ 0` and `α ∈ (-π, π]` (a line through the origin keeps
/// the `α` it was given, wrapped).
///
/// ## The retraction turns the line about its anchor
///
/// A line carries an *anchor*: a point `a = ρ n + ψ₀ d` on it (`d = (−sin α, cos α)`, `ψ₀` its
/// position along the line; 0, the foot of the perpendicular from the origin, unless set). The
/// retraction `ℓ ⊕ (δα, δs)` moves the anchor by `δs` along the normal and turns the line by `δα`
/// about it: `α' = α + δα`, `ρ' = n(α')·(a + δs n)`, canonicalised, the anchor carried along.
/// With the anchor at the middle of the segment a landmark was seen on, `δα` and `δs` are nearly
/// independent whatever the line's distance from the origin; additive `(α, ρ)` (an anchor at the
/// foot point) couples them by that distance, and a map hundreds of metres from its origin
/// becomes numerically singular. `local` is the retraction's inverse (for lines within a right
/// angle of each other).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line2 {
    alpha: f64,
    rho: f64,
    anchor: f64,
}

impl Line2 {
    /// A line from any `(α, ρ)`: a negative `ρ` is flipped to `(α + π, -ρ)`.
    pub fn new(alpha: f64, rho: f64) -> Self {
        let (a, r) = if rho < 0.0 {
            (alpha + PI, -rho)
        } else {
            (alpha, rho)
        };
        Line2 {
            alpha: wrap_angle(a),
            rho: r,
            anchor: 0.0,
        }
    }
    /// The line through `point` with normal direction `alpha`, anchored at `point`.
    pub fn through_point(alpha: f64, point: &Point2) -> Self {
        let n = Vector2::new(alpha.cos(), alpha.sin());
        Line2::new(alpha, n.dot(point)).anchored_at(point)
    }
    /// The same line anchored at the foot of the perpendicular from `p` (see the type's notes).
    pub fn anchored_at(self, p: &Point2) -> Self {
        let d = self.direction();
        Line2 {
            anchor: d.dot(p),
            ..self
        }
    }
    /// The anchor's position `ψ₀` along the line's direction (m).
    pub fn anchor(&self) -> f64 {
        self.anchor
    }
    /// The anchor point `ρ n + ψ₀ d`.
    pub fn anchor_point(&self) -> Point2 {
        self.normal() * self.rho + self.direction() * self.anchor
    }
    /// The line's direction `d = (−sin α, cos α)`.
    pub fn direction(&self) -> Vector2<f64> {
        Vector2::new(-self.alpha.sin(), self.alpha.cos())
    }
    /// The line through two distinct points; `None` if they coincide.
    pub fn through(p: &Point2, q: &Point2) -> Option<Self> {
        let d = q - p;
        let n = d.norm();
        if n.is_nan() || n <= 0.0 {
            return None;
        }
        let normal = Vector2::new(-d.y, d.x) / n;
        Some(Line2::new(normal.y.atan2(normal.x), normal.dot(p)))
    }
    /// Direction `α` of the normal, in `(-π, π]` (rad).
    #[inline]
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    /// Distance `ρ ≥ 0` of the line from the origin (m).
    #[inline]
    pub fn rho(&self) -> f64 {
        self.rho
    }
    /// Unit normal `n(α)`.
    pub fn normal(&self) -> Vector2<f64> {
        Vector2::new(self.alpha.cos(), self.alpha.sin())
    }
    /// Signed distance of a point from the line (positive on the far side from the origin).
    pub fn signed_distance(&self, p: &Point2) -> f64 {
        self.normal().dot(p) - self.rho
    }
    /// The foot of the perpendicular from a point.
    pub fn project(&self, p: &Point2) -> Point2 {
        p - self.normal() * self.signed_distance(p)
    }

    /// Express a line given in the outer frame in the frame of `pose`, before canonicalisation:
    /// `α' = α - θ`, `ρ' = ρ - n(α)·t`, with the Jacobians of `(α', ρ')` with respect to the pose
    /// (right perturbation) and the line's `(α, ρ)`.
    pub fn transform_to_raw(&self, pose: &Pose2) -> (Vector2<f64>, Matrix2x3<f64>, Matrix2<f64>) {
        let n = self.normal();
        let a = self.alpha - pose.theta();
        let r = self.rho - n.dot(&pose.t);
        let nl = Vector2::new(a.cos(), a.sin());
        let jp = Matrix2x3::new(0.0, 0.0, -1.0, -nl.x, -nl.y, 0.0);
        let dn = Vector2::new(-n.y, n.x);
        let jl = Matrix2::new(1.0, 0.0, -dn.dot(&pose.t), 1.0);
        (Vector2::new(a, r), jp, jl)
    }
    /// The line as seen from `pose` (canonical form; the anchor carried to the same point).
    pub fn transform_to(&self, pose: &Pose2) -> Line2 {
        let (v, _, _) = self.transform_to_raw(pose);
        Line2::new(v.x, v.y).anchored_at(&pose.transform_to(&self.anchor_point()))
    }
    /// A line given in the frame of `pose`, expressed in the outer frame:
    /// `α' = α + θ`, `ρ' = ρ + n(α')·t` (the anchor carried to the same point).
    pub fn transform_from(&self, pose: &Pose2) -> Line2 {
        let a = self.alpha + pose.theta();
        Line2::new(a, self.rho + Vector2::new(a.cos(), a.sin()).dot(&pose.t))
            .anchored_at(&pose.transform_from(&self.anchor_point()))
    }
    /// `self ⊕ d`: the anchor moved by `d_s` along the normal, the line turned by `d_α` about it
    /// (see the type's notes), canonicalised.
    pub fn retract(&self, d: &Vector2<f64>) -> Line2 {
        let p = self.anchor_point() + self.normal() * d.y;
        Line2::through_point(self.alpha + d.x, &p)
    }
    /// `(δα, δs)` with `self ⊕ (δα, δs) = o` (`o` taken in whichever of its two forms has the
    /// closer angle).
    pub fn local(&self, o: &Line2) -> Vector2<f64> {
        let mut da = wrap_angle(o.alpha - self.alpha);
        let mut rho = o.rho;
        if da.abs() > PI / 2.0 {
            da = wrap_angle(da + PI);
            rho = -rho;
        }
        // the anchor moved along n(α) until it meets o: n_o·(a + s n) = ρ_o
        let no = Vector2::new((self.alpha + da).cos(), (self.alpha + da).sin());
        let s = (rho - no.dot(&self.anchor_point())) / no.dot(&self.normal());
        Vector2::new(da, s)
    }
    /// `∂(α, ρ)/∂(δα, δs)` of the retraction at `δ = 0`, before canonicalisation: `[[1, 0], [ψ₀, 1]]`
    /// (turning about the anchor moves the foot point's `ρ` by `ψ₀ δα`).
    pub fn retract_jacobian(&self) -> Matrix2<f64> {
        Matrix2::new(1.0, 0.0, self.anchor, 1.0)
    }
}
