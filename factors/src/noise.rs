//! Gaussian noise models, whitening by the square-root information.
//!
//! A measurement with covariance `Σ` (information `Λ = Σ⁻¹`) contributes `½ ‖e‖²_Σ = ½ eᵀ Λ e` to the
//! cost. With the upper-triangular square root `R` (`Rᵀ R = Λ`, from a Cholesky factorisation), the
//! **whitened** residual `R e` has identity covariance: `½ ‖R e‖²`. Jacobians are whitened the same way
//! (`R J`), so every solver sees unit-covariance least squares.
//!
//! A [`NoiseModel`] may carry a [`RobustKernel`]: the whitened residual and Jacobian are then
//! reweighted (iteratively reweighted least squares, see [`crate::robust`]).

use crate::robust::RobustKernel;
use crate::FactorError;
use nalgebra::{DMatrix, DVector};
use std::sync::Arc;

#[derive(Clone, Debug, PartialEq)]
enum Whitener {
    Unit,
    Isotropic(f64),
    Diagonal(DVector<f64>),
    /// Upper-triangular square-root information.
    Full(DMatrix<f64>),
}

/// A Gaussian noise model of dimension `dim`, optionally robustified.
#[derive(Clone, Debug)]
pub struct NoiseModel {
    dim: usize,
    whitener: Whitener,
    robust: Option<Arc<dyn RobustKernel>>,
}

impl PartialEq for NoiseModel {
    /// Equal whitening, and the same kernel object (or none).
    fn eq(&self, other: &Self) -> bool {
        let same_kernel = match (&self.robust, &other.robust) {
            (None, None) => true,
            (Some(a), Some(b)) => Arc::ptr_eq(a, b),
            _ => false,
        };
        self.dim == other.dim && self.whitener == other.whitener && same_kernel
    }
}

fn check_finite(xs: &[f64], what: &'static str) -> Result<(), FactorError> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(FactorError::NonFinite(what))
    }
}

fn check_square(m: &DMatrix<f64>) -> Result<(), FactorError> {
    if m.nrows() != m.ncols() {
        return Err(FactorError::DimensionMismatch {
            expected: m.nrows(),
            got: m.ncols(),
        });
    }
    Ok(())
}

impl NoiseModel {
    /// Identity covariance.
    pub fn unit(dim: usize) -> Self {
        NoiseModel {
            dim,
            whitener: Whitener::Unit,
            robust: None,
        }
    }
    /// `σ² I`; `σ` must be positive and finite.
    pub fn isotropic(dim: usize, sigma: f64) -> Result<Self, FactorError> {
        if !(sigma > 0.0 && sigma.is_finite()) {
            return Err(FactorError::NotPositiveDefinite);
        }
        Ok(NoiseModel {
            dim,
            whitener: Whitener::Isotropic(1.0 / sigma),
            robust: None,
        })
    }
    /// Independent components with standard deviations `sigmas`.
    pub fn from_sigmas(sigmas: &[f64]) -> Result<Self, FactorError> {
        check_finite(sigmas, "sigmas")?;
        if sigmas.iter().any(|s| *s <= 0.0) {
            return Err(FactorError::NotPositiveDefinite);
        }
        Ok(NoiseModel {
            dim: sigmas.len(),
            whitener: Whitener::Diagonal(DVector::from_iterator(
                sigmas.len(),
                sigmas.iter().map(|s| 1.0 / s),
            )),
            robust: None,
        })
    }
    /// From a symmetric positive-definite information matrix `Λ`.
    pub fn from_information(info: DMatrix<f64>) -> Result<Self, FactorError> {
        check_square(&info)?;
        check_finite(info.as_slice(), "information matrix")?;
        let chol =
            nalgebra::Cholesky::new(symmetrize(info)).ok_or(FactorError::NotPositiveDefinite)?;
        // Λ = L Lᵀ, so R = Lᵀ is upper triangular with Rᵀ R = Λ (in place: one of these is
        // built per edge of a graph file)
        let mut r = chol.unpack();
        r.transpose_mut();
        if r.diagonal().iter().any(|d| d.is_nan() || *d <= 0.0) {
            return Err(FactorError::NotPositiveDefinite);
        }
        Ok(NoiseModel {
            dim: r.nrows(),
            whitener: Whitener::Full(r),
            robust: None,
        })
    }
    /// From a symmetric positive-definite covariance `Σ`.
    pub fn from_covariance(cov: DMatrix<f64>) -> Result<Self, FactorError> {
        check_square(&cov)?;
        check_finite(cov.as_slice(), "covariance matrix")?;
        let chol =
            nalgebra::Cholesky::new(symmetrize(cov)).ok_or(FactorError::NotPositiveDefinite)?;
        let info = chol.inverse();
        Self::from_information(info)
    }
    /// From an upper-triangular square-root information `R` (`Rᵀ R = Λ`), as iSAM files store it.
    pub fn from_sqrt_information(r: DMatrix<f64>) -> Result<Self, FactorError> {
        check_square(&r)?;
        check_finite(r.as_slice(), "square-root information")?;
        Self::from_information(r.transpose() * &r)
    }
    /// The same model with a robust kernel.
    pub fn robust(self, kernel: impl RobustKernel + 'static) -> Self {
        self.robust_shared(Arc::new(kernel))
    }
    /// The same model with a shared robust kernel (one kernel object for many factors).
    pub fn robust_shared(mut self, kernel: Arc<dyn RobustKernel>) -> Self {
        self.robust = Some(kernel);
        self
    }
    /// The robust kernel, if any.
    pub fn kernel(&self) -> Option<&Arc<dyn RobustKernel>> {
        self.robust.as_ref()
    }
    /// The residual dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// The square-root information `R` as a dense matrix.
    pub fn sqrt_information(&self) -> DMatrix<f64> {
        match &self.whitener {
            Whitener::Unit => DMatrix::identity(self.dim, self.dim),
            Whitener::Isotropic(s) => DMatrix::identity(self.dim, self.dim) * *s,
            Whitener::Diagonal(d) => DMatrix::from_diagonal(d),
            Whitener::Full(r) => r.clone(),
        }
    }
    /// Entry `(a, b)` of [`NoiseModel::sqrt_information`], without building the matrix.
    pub(crate) fn sqrt_information_entry(&self, a: usize, b: usize) -> f64 {
        match &self.whitener {
            Whitener::Unit => f64::from(u8::from(a == b)),
            Whitener::Isotropic(s) => {
                if a == b {
                    *s
                } else {
                    0.0
                }
            }
            Whitener::Diagonal(d) => {
                if a == b {
                    d[a]
                } else {
                    0.0
                }
            }
            Whitener::Full(r) => r[(a, b)],
        }
    }
    /// `Λ = Rᵀ R`.
    pub fn information(&self) -> DMatrix<f64> {
        let r = self.sqrt_information();
        r.transpose() * r
    }
    /// `Σ = Λ⁻¹`.
    pub fn covariance(&self) -> DMatrix<f64> {
        let r = self.sqrt_information();
        let ri = r
            .solve_upper_triangular(&DMatrix::identity(self.dim, self.dim))
            .expect("R has a positive diagonal by construction");
        &ri * ri.transpose()
    }
    /// `e ← R e` in place.
    #[inline]
    pub fn whiten(&self, e: &mut [f64]) {
        match &self.whitener {
            Whitener::Unit => {}
            Whitener::Isotropic(s) => e.iter_mut().for_each(|x| *x *= s),
            Whitener::Diagonal(d) => e.iter_mut().zip(d.iter()).for_each(|(x, s)| *x *= s),
            Whitener::Full(r) => {
                // upper triangular: row i uses e[i..], so go top-down in place
                let n = self.dim;
                for i in 0..n {
                    let mut acc = 0.0;
                    for j in i..n {
                        acc += r[(i, j)] * e[j];
                    }
                    e[i] = acc;
                }
            }
        }
    }
    /// `J ← R J` in place (`J` has `dim` rows).
    #[inline]
    pub fn whiten_matrix(&self, j: &mut DMatrix<f64>) {
        match &self.whitener {
            Whitener::Unit => {}
            Whitener::Isotropic(s) => *j *= *s,
            Whitener::Diagonal(d) => {
                for (i, s) in d.iter().enumerate() {
                    j.row_mut(i).scale_mut(*s);
                }
            }
            Whitener::Full(_) => {
                for mut c in j.column_iter_mut() {
                    self.whiten(c.as_mut_slice());
                }
            }
        }
    }
    /// Robust reweighting of a whitened residual: returns `(√w, ρ)`, the factor to scale the
    /// whitened residual and Jacobian by and the factor's error (`½‖e‖²` without a kernel).
    #[inline]
    pub fn reweight(&self, whitened_sq_norm: f64) -> (f64, f64) {
        match &self.robust {
            None => (1.0, 0.5 * whitened_sq_norm),
            Some(k) => {
                let e = whitened_sq_norm.sqrt();
                (k.weight(e).sqrt(), k.loss(e))
            }
        }
    }
    /// The error of a whitened residual.
    #[inline]
    pub fn loss(&self, whitened_sq_norm: f64) -> f64 {
        match &self.robust {
            None => 0.5 * whitened_sq_norm,
            Some(k) => k.loss(whitened_sq_norm.sqrt()),
        }
    }
}

/// `(M + Mᵀ) / 2`, in place.
fn symmetrize(mut m: DMatrix<f64>) -> DMatrix<f64> {
    for j in 0..m.ncols() {
        for i in 0..j {
            let v = (m[(i, j)] + m[(j, i)]) * 0.5;
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every whitener's entries, read one by one, are its square-root information, bit for bit;
    /// and the information's square root is upper triangular with `Rᵀ R = (Λ + Λᵀ) / 2`.
    #[test]
    fn entries_are_the_square_root_information() {
        let info = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.2, 3.0, 0.2, 0.4, 0.3, 2.0]);
        let models = [
            NoiseModel::unit(3),
            NoiseModel::isotropic(3, 0.3).unwrap(),
            NoiseModel::from_sigmas(&[0.1, 0.2, 0.05]).unwrap(),
            NoiseModel::from_information(info.clone()).unwrap(),
        ];
        for m in &models {
            let r = m.sqrt_information();
            for a in 0..3 {
                for b in 0..3 {
                    assert_eq!(
                        m.sqrt_information_entry(a, b).to_bits(),
                        r[(a, b)].to_bits()
                    );
                }
            }
        }
        let r = models[3].sqrt_information();
        assert!((0..3).all(|j| (j + 1..3).all(|i| r[(i, j)] == 0.0)));
        let sym = (&info + info.transpose()) * 0.5;
        assert!((r.transpose() * &r - sym).abs().max() < 1e-12);
    }
}
