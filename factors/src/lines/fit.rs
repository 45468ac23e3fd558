//! The weighted total-least-squares line through a set of points, with its covariance.

use crate::geometry::wrap_angle;
use crate::{Line2, Point2};
use nalgebra::{Matrix2, Vector2};

/// A fitted line and what the fit says about it.
#[derive(Clone, Debug, PartialEq)]
pub struct LineFit {
    /// The line (canonical, `ρ ≥ 0`).
    pub line: Line2,
    /// Covariance of `(α, ρ)` from the points' covariances (first order).
    pub covariance: Matrix2<f64>,
    /// The largest distance of a point from the line (m).
    pub max_distance: f64,
}

/// Weights `1 / (nᵀ C_i n)` are refined this many times from the unweighted fit.
const REWEIGHTS: usize = 2;

/// The direction `α` minimising `Σ w_i (n(α)·(p_i − c))²` and the weighted centroid `c`.
fn principal(points: &[Point2], w: &[f64]) -> (f64, Point2) {
    let sw: f64 = w.iter().sum();
    let c = points
        .iter()
        .zip(w)
        .fold(Vector2::zeros(), |a, (p, wi)| a + p * *wi)
        / sw;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (p, wi) in points.iter().zip(w) {
        let d = p - c;
        sxx += wi * d.x * d.x;
        syy += wi * d.y * d.y;
        sxy += wi * d.x * d.y;
    }
    // nᵀ S n = (Sxx+Syy)/2 + (Sxx−Syy)/2 cos 2α + Sxy sin 2α is least at 2α = atan2(−2Sxy, Syy−Sxx)
    (0.5 * (-2.0 * sxy).atan2(syy - sxx), c)
}

/// Fit the line minimising `Σ w_i (n(α)·p_i − ρ)²` with `w_i = 1 / (nᵀ C_i n)`, the variance of
/// point `i` along the normal (Pfister's weighted fit; the weights follow the normal, so they are
/// refined a few times from the unweighted fit). `surface_variance` (m²) is added to `ρ`'s
/// variance: an error shared by all the points of one surface, which no number of points averages
/// out. `None` with fewer than two points or a degenerate set (all points at one place).
///
/// The covariance is the first-order propagation of the points' covariances through the fit's
/// stationarity conditions `g(θ, p) = ∇_θ E = 0`, `θ = (α, ρ)`: by the implicit function theorem
/// `∂θ/∂p_i = −H⁻¹ ∂g/∂p_i`, with (writing `e_i = n·p_i − ρ`, `t_i = n⊥·p_i`, `n⊥ = (−sin α, cos α)`)
///
/// ```text
/// H = Σ w_i [ t_i² − e_i (n·p_i)   −t_i ]      ∂g/∂p_i = w_i [ t_i nᵀ + e_i n⊥ᵀ ]
///           [ −t_i                  1  ],                    [ −nᵀ               ]
/// Σ_θ = Σ_i (∂θ/∂p_i) C_i (∂θ/∂p_i)ᵀ.
/// ```
///
/// This is the Jacobian Garulli et al. write in closed form for the unweighted fit (their
/// appendix), taken here through the weighted one.
pub fn fit_line(
    points: &[Point2],
    covariances: &[Matrix2<f64>],
    surface_variance: f64,
) -> Option<LineFit> {
    if points.len() < 2 || points.len() != covariances.len() {
        return None;
    }
    let mut w = vec![1.0; points.len()];
    let (mut alpha, mut c) = principal(points, &w);
    for _ in 0..REWEIGHTS {
        let n = Vector2::new(alpha.cos(), alpha.sin());
        for (wi, cov) in w.iter_mut().zip(covariances) {
            *wi = 1.0 / n.dot(&(cov * n)).max(1e-12);
        }
        (alpha, c) = principal(points, &w);
    }
    let mut n = Vector2::new(alpha.cos(), alpha.sin());
    let mut rho = n.dot(&c);
    if rho < 0.0 {
        alpha = wrap_angle(alpha + std::f64::consts::PI);
        n = -n;
        rho = -rho;
    }
    let np = Vector2::new(-n.y, n.x);
    let mut h = Matrix2::<f64>::zeros();
    let mut max_distance: f64 = 0.0;
    for (p, wi) in points.iter().zip(&w) {
        let e = n.dot(p) - rho;
        let t = np.dot(p);
        max_distance = max_distance.max(e.abs());
        h[(0, 0)] += wi * (t * t - e * n.dot(p));
        h[(0, 1)] -= wi * t;
        h[(1, 1)] += wi;
    }
    h[(1, 0)] = h[(0, 1)];
    let h_inv = h.try_inverse()?;
    let mut cov = Matrix2::<f64>::zeros();
    for ((p, wi), ci) in points.iter().zip(&w).zip(covariances) {
        let e = n.dot(p) - rho;
        let t = np.dot(p);
        let row_a = (n * t + np * e).transpose() * *wi;
        let row_r = -n.transpose() * *wi;
        let dg = Matrix2::from_rows(&[row_a, row_r]);
        let j: Matrix2<f64> = -h_inv * dg;
        cov += j * ci * j.transpose();
    }
    cov[(1, 1)] += surface_variance;
    let line = Line2::new(alpha, rho);
    let ok = cov.iter().all(|v| v.is_finite()) && line.alpha().is_finite();
    ok.then_some(LineFit {
        line,
        covariance: (cov + cov.transpose()) * 0.5,
        max_distance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_points_give_their_line_and_a_tiny_covariance() {
        let l = Line2::new(0.3, 2.0);
        let (n, t) = (l.normal(), Vector2::new(-l.normal().y, l.normal().x));
        let pts: Vec<Point2> = (0..20).map(|i| n * 2.0 + t * (i as f64 * 0.1)).collect();
        let covs = vec![Matrix2::identity() * 1e-6; pts.len()];
        let f = fit_line(&pts, &covs, 0.0).unwrap();
        assert!((f.line.alpha() - 0.3).abs() < 1e-12 && (f.line.rho() - 2.0).abs() < 1e-12);
        assert!(f.max_distance < 1e-12);
        // 20 points over 1.9 m with σ = 1 mm along the normal: σ_ρ at the centroid ~ 1 mm / √20
        assert!(f.covariance[(1, 1)].sqrt() < 2e-3, "{}", f.covariance);
        assert!(fit_line(&pts[..1], &covs[..1], 0.0).is_none());
        assert!(fit_line(&[pts[0], pts[0]], &covs[..2], 0.0).is_none());
    }
}
