//! Helpers shared by the solver tests.
#![allow(dead_code)]

use flatsam_factors::nalgebra::{Matrix3, Vector3};

/// Deterministic pseudo-random numbers in [-1, 1).
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// Diagonal information: `t` on x and y, `r` on θ.
pub fn info(t: f64, r: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(t, t, r))
}
