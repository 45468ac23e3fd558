//! Points on the unit sphere `S^{N−1} ⊂ ℝᴺ`: the rows of a Burer-Monteiro factor.

use flatsam_factors::nalgebra::{DMatrix, DVector, SVector};
use flatsam_factors::Variable;

/// A unit vector in `ℝᴺ`, with tangent dimension `N − 1`.
///
/// Retraction: `y ⊕ δ = (y + B δ) / ‖y + B δ‖`, where the columns of `B` (`N × (N−1)`) are an
/// orthonormal basis of the tangent space `y^⊥`, taken from the Householder reflection that maps
/// `y` to `∓e₀` (a deterministic, smooth function of `y` away from `y₀ = 0`'s sign flip).
#[derive(Clone, Debug, PartialEq)]
pub struct SphereVec<const N: usize>(pub SVector<f64, N>);

impl<const N: usize> SphereVec<N> {
    /// Normalise `v` (`None` for the zero vector).
    pub fn new(v: SVector<f64, N>) -> Option<Self> {
        let n = v.norm();
        (n > 0.0 && n.is_finite()).then(|| SphereVec(v / n))
    }
    /// Orthonormal basis of the tangent space at this point (`N × (N−1)`).
    pub fn tangent_basis(&self) -> DMatrix<f64> {
        let y = &self.0;
        let s = if y[0] >= 0.0 { 1.0 } else { -1.0 };
        let mut v = *y;
        v[0] += s;
        let vv = v.norm_squared();
        // H = I − 2 v vᵀ / vᵀv maps y to −s e₀; its other columns span y^⊥
        let mut b = DMatrix::zeros(N, N - 1);
        for c in 1..N {
            for r in 0..N {
                let id = if r == c { 1.0 } else { 0.0 };
                b[(r, c - 1)] = id - 2.0 * v[r] * v[c] / vv;
            }
        }
        b
    }
}

impl<const N: usize> Variable for SphereVec<N> {
    const DIM: usize = N - 1;
    const NAME: &'static str = "SphereVec";
    fn retract(&self, d: &[f64]) -> Self {
        let b = self.tangent_basis();
        let step = b * DVector::from_column_slice(d);
        let mut v = self.0;
        for i in 0..N {
            v[i] += step[i];
        }
        SphereVec(v / v.norm())
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        let b = self.tangent_basis();
        let c = self.0.dot(&o.0);
        b.transpose() * DVector::from_column_slice(o.0.as_slice()) / c
    }
}
