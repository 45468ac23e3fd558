//! A line segment: the infinite line with its covariance, and the extent the readings cover.

use crate::geometry::wrap_angle;
use crate::{Line2, Point2, Pose2};
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Vector2};
use std::f64::consts::PI;

/// A line segment seen in one scan, in some frame (the sensor's, the robot's or the world's).
///
/// Pfister's segment `(α, ρ, ψa, ψb)`: the line in Hesse form with the covariance of `(α, ρ)`,
/// and the extent as two positions `ψ` along its direction `d = (−sin α, cos α)`, measured from
/// the foot of the perpendicular `ρ n`; a point of the segment is `ρ n + ψ d`, `ψa ≤ ψ ≤ ψb`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineSegment {
    /// The line (canonical, `ρ ≥ 0`).
    pub line: Line2,
    /// Covariance of `(α, ρ)`.
    pub covariance: Matrix2<f64>,
    /// The extent along the line's direction, `ψa ≤ ψb` (m).
    pub extent: [f64; 2],
    /// Standard deviation of each end's position along the line (m): where the surface ends
    /// between the last reading on it and the next beam.
    pub end_sigma: [f64; 2],
    /// Readings the line was fitted to.
    pub points: usize,
}

/// Where point `p` projects along `line`'s direction (`ψ`, [`Line2::direction`]).
pub fn position_along(line: &Line2, p: &Point2) -> f64 {
    line.direction().dot(p)
}

/// `b − a` for two lines as `(α, ρ)`, taking whichever of `b`'s two equivalent forms `(α, ρ)` and
/// `(α + π, −ρ)` has the closer angle (lines through the origin flip their canonical `α` by π).
pub fn line_difference(a: &Line2, b: &Line2) -> Vector2<f64> {
    let d = wrap_angle(b.alpha() - a.alpha());
    if d.abs() <= PI / 2.0 {
        Vector2::new(d, b.rho() - a.rho())
    } else {
        Vector2::new(wrap_angle(d + PI), -b.rho() - a.rho())
    }
}

/// `b − a` as [`line_difference`] takes it, with the covariance of that difference when `a` and
/// `b` are independent with covariances `pa`, `pb` (`b`'s flipped when its other form is used).
pub fn difference_with_covariance(
    a: &Line2,
    pa: &Matrix2<f64>,
    b: &Line2,
    pb: &Matrix2<f64>,
) -> (Vector2<f64>, Matrix2<f64>) {
    let flipped = wrap_angle(b.alpha() - a.alpha()).abs() > PI / 2.0;
    let mut pb = *pb;
    if flipped {
        pb[(0, 1)] = -pb[(0, 1)];
        pb[(1, 0)] = -pb[(1, 0)];
    }
    (line_difference(a, b), pa + pb)
}

impl LineSegment {
    /// The segment expressed in the frame of `pose` (the inverse of
    /// [`LineSegment::transform_from`] without pose uncertainty).
    pub fn transform_to(&self, pose: &Pose2) -> Self {
        self.transform_from(&pose.inverse(), None)
    }
    /// Its length (m).
    pub fn length(&self) -> f64 {
        self.extent[1] - self.extent[0]
    }
    /// The end points.
    pub fn endpoints(&self) -> [Point2; 2] {
        let (n, d) = (self.line.normal(), self.line.direction());
        self.extent.map(|s| n * self.line.rho() + d * s)
    }
    /// Its ends projected on `line`, in increasing order along it, with their σ.
    pub fn ends_along(&self, line: &Line2) -> ([f64; 2], [f64; 2]) {
        let e = self.endpoints().map(|q| position_along(line, &q));
        if e[0] <= e[1] {
            (e, self.end_sigma)
        } else {
            ([e[1], e[0]], [self.end_sigma[1], self.end_sigma[0]])
        }
    }
    /// The middle of the segment.
    pub fn midpoint(&self) -> Point2 {
        let [a, b] = self.endpoints();
        (a + b) * 0.5
    }

    /// The segment given in the frame of `pose`, expressed in the outer frame. The covariance is
    /// carried through the line's Jacobian; `pose_covariance` (right perturbation, `(x, y, θ)`),
    /// when given, adds the pose's uncertainty.
    pub fn transform_from(&self, pose: &Pose2, pose_covariance: Option<&Matrix3<f64>>) -> Self {
        let a = self.line.alpha() + pose.theta();
        let n = Vector2::new(a.cos(), a.sin());
        let np = Vector2::new(-n.y, n.x);
        let rho = self.line.rho() + n.dot(&pose.t);
        // ∂(α', ρ')/∂(α, ρ) and ∂(α', ρ')/∂(δt, δθ) with t' = t + R δt, θ' = θ + δθ
        let mut jl = Matrix2::new(1.0, 0.0, np.dot(&pose.t), 1.0);
        // nᵀ(α') R = n(α)ᵀ
        let rn = self.line.normal();
        let mut jx = Matrix2x3::new(0.0, 0.0, 1.0, rn.x, rn.y, np.dot(&pose.t));
        let flip = rho < 0.0;
        if flip {
            jl.row_mut(1).neg_mut();
            jx.row_mut(1).neg_mut();
        }
        let mut covariance = jl * self.covariance * jl.transpose();
        if let Some(p) = pose_covariance {
            covariance += jx * p * jx.transpose();
        }
        let line = Line2::new(a, rho);
        // the extent: the end points carried over and projected on the new line
        let ends = self
            .endpoints()
            .map(|p| position_along(&line, &pose.transform_from(&p)));
        let (extent, end_sigma) = if ends[0] <= ends[1] {
            (ends, self.end_sigma)
        } else {
            ([ends[1], ends[0]], [self.end_sigma[1], self.end_sigma[0]])
        };
        LineSegment {
            line,
            covariance,
            extent,
            end_sigma,
            points: self.points,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::numerical_jacobian;
    use nalgebra::DVector;

    fn segment() -> LineSegment {
        LineSegment {
            line: Line2::new(0.4, 1.5),
            covariance: Matrix2::new(1e-4, 2e-5, 2e-5, 4e-4),
            extent: [-1.0, 2.0],
            end_sigma: [0.05, 0.1],
            points: 30,
        }
    }

    #[test]
    fn transform_from_agrees_with_the_line_and_its_points() {
        let s = segment();
        let x = Pose2::new(3.0, -2.0, 2.5);
        let w = s.transform_from(&x, None);
        let l = s.line.transform_from(&x);
        assert!(line_difference(&l, &w.line).norm() < 1e-12);
        for p in s.endpoints() {
            assert!(w.line.signed_distance(&x.transform_from(&p)).abs() < 1e-12);
        }
        assert!((w.length() - s.length()).abs() < 1e-12);
    }

    #[test]
    fn transform_covariances_match_numerical_jacobians() {
        let s = segment();
        let x = Pose2::new(3.0, -2.0, 2.5);
        let f_line = |v: &[f64]| {
            let l = Line2::new(s.line.alpha() + v[0], s.line.rho() + v[1]).transform_from(&x);
            let d = line_difference(&s.line.transform_from(&x), &l);
            DVector::from_column_slice(d.as_slice())
        };
        let jl = numerical_jacobian(f_line, 2, 1e-6);
        let f_pose = |v: &[f64]| {
            let y = x.retract(&nalgebra::Vector3::new(v[0], v[1], v[2]));
            let d = line_difference(&s.line.transform_from(&x), &s.line.transform_from(&y));
            DVector::from_column_slice(d.as_slice())
        };
        let jx = numerical_jacobian(f_pose, 3, 1e-6);
        let p = Matrix3::from_diagonal(&nalgebra::Vector3::new(0.01, 0.02, 0.003));
        let want = &jl
            * nalgebra::DMatrix::from_column_slice(2, 2, s.covariance.as_slice())
            * jl.transpose()
            + &jx * nalgebra::DMatrix::from_column_slice(3, 3, p.as_slice()) * jx.transpose();
        let got = s.transform_from(&x, Some(&p)).covariance;
        for i in 0..2 {
            for j in 0..2 {
                assert!((got[(i, j)] - want[(i, j)]).abs() < 1e-8, "{got} vs {want}");
            }
        }
    }
}
