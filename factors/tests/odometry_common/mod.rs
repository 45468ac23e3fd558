//! Helpers of the odometry tests (`odometry.rs`, `odometry_models.rs`): Gaussian samples and
//! covariances, pose comparisons, a differential-drive base.
#![allow(dead_code)]

use flatsam_factors::nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen, Vector3};
use flatsam_factors::odometry::DiffDriveParams;
use flatsam_factors::testing::Rng;
use flatsam_factors::Pose2;

// ---------------------------------------------------------------------------------------------
// helpers

/// A sample of `N(0, cov)` for a symmetric positive-semidefinite `cov` (given its square root).
pub fn gaussian3(rng: &mut Rng, sqrt_cov: &Matrix3<f64>) -> Vector3<f64> {
    sqrt_cov * Vector3::new(rng.normal(), rng.normal(), rng.normal())
}

/// `S` with `S Sᵀ = cov`, from the eigendecomposition (works for rank-deficient `cov`).
pub fn sqrt_psd(cov: &Matrix3<f64>) -> Matrix3<f64> {
    let e = SymmetricEigen::new(*cov);
    let d = Matrix3::from_diagonal(&e.eigenvalues.map(|l| l.max(0.0).sqrt()));
    e.eigenvectors * d
}

pub fn sample_covariance(xs: &[Vector3<f64>]) -> Matrix3<f64> {
    let n = xs.len() as f64;
    let mean = xs.iter().fold(Vector3::zeros(), |a, x| a + x) / n;
    xs.iter()
        .map(|x| (x - mean) * (x - mean).transpose())
        .fold(Matrix3::zeros(), |a, m| a + m)
        / (n - 1.0)
}

/// Every entry within `tol` of the propagated covariance, relative to `√(P_ii P_jj)`.
pub fn assert_cov_close(what: &str, sample: &Matrix3<f64>, prop: &Matrix3<f64>, tol: f64) {
    for i in 0..3 {
        for j in 0..3 {
            let scale = (prop[(i, i)] * prop[(j, j)]).sqrt();
            let d = (sample[(i, j)] - prop[(i, j)]).abs();
            assert!(
                d <= tol * scale + 1e-15,
                "{what}: entry ({i},{j}) sample {} vs propagated {} (rel {:.3})\nsample {sample}propagated {prop}",
                sample[(i, j)],
                prop[(i, j)],
                d / scale
            );
        }
    }
}

/// `Log(a⁻¹ b)` as a `DVector`.
pub fn local(a: &Pose2, b: &Pose2) -> DVector<f64> {
    DVector::from_column_slice(a.between(b).log().as_slice())
}

pub fn dm<const R: usize, const C: usize>(
    m: &flatsam_factors::nalgebra::SMatrix<f64, R, C>,
) -> DMatrix<f64> {
    DMatrix::from_column_slice(R, C, m.as_slice())
}

pub fn pose_close(a: &Pose2, b: &Pose2, tol: f64) -> bool {
    a.between(b).log().amax() <= tol && (a.t - b.t).amax() <= tol * (1.0 + a.t.amax())
}

/// A base with unequal wheels, and noise large enough to be seen but small enough for first order.
pub fn diff_drive_params() -> DiffDriveParams {
    DiffDriveParams {
        wheel_radius_left: 0.098,
        wheel_radius_right: 0.1,
        axle_length: 0.35,
        k_left: 2e-4,
        k_right: 1.5e-4,
        ticks_per_revolution: Some(2048.0),
        floor_sigmas: [0.0; 3],
    }
}

/// Wheel angles `(φ_l, φ_r)` that give the arc `(s, θ)` on [`diff_drive_params`].
pub fn wheels_for(s: f64, theta: f64) -> (f64, f64) {
    let p = diff_drive_params();
    let (sl, sr) = (
        s - 0.5 * theta * p.axle_length,
        s + 0.5 * theta * p.axle_length,
    );
    (sl / p.wheel_radius_left, sr / p.wheel_radius_right)
}

pub const TURNS: [f64; 7] = [0.0, 1e-12, 1e-9, 0.2, -0.7, 3.0, -3.1];
