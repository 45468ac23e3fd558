//! Helpers shared by the solver tests.
#![allow(dead_code)]

use flatsam_factors::nalgebra::{DMatrix, DVector, Matrix3, SVector, Vector3};
use flatsam_factors::{Factor, FactorError, Key, LinearizedFactor, Values, VectorVar};

/// 2-vectors.
pub type V2 = VectorVar<2>;

/// Seeded pseudo-random numbers in [-1, 1).
pub struct Draws(flatsam_factors::testing::Rng);

impl Draws {
    pub fn new(seed: u64) -> Self {
        Draws(flatsam_factors::testing::Rng::new(seed))
    }
    pub fn next(&mut self) -> f64 {
        self.0.symmetric(1.0)
    }
}

/// Diagonal information: `t` on x and y, `r` on θ.
pub fn info(t: f64, r: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(t, t, r))
}

/// `r = Σ A_i x_i − z` with unit noise: a linear-Gaussian factor on 2-vectors.
pub struct Linear {
    pub keys: Vec<Key>,
    pub a: Vec<DMatrix<f64>>,
    pub z: DVector<f64>,
}

impl Factor for Linear {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        self.z.len()
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let r = self.residual(values)?;
        out.reset(&self.keys, self.z.len(), &vec![2; self.keys.len()]);
        for (j, a) in out.jacobians.iter_mut().zip(&self.a) {
            j.copy_from(a);
        }
        out.error = 0.5 * r.norm_squared();
        out.residual = r;
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        Ok(0.5 * self.residual(values)?.norm_squared())
    }
}

impl Linear {
    fn residual(&self, values: &Values) -> Result<DVector<f64>, FactorError> {
        let mut r = -self.z.clone();
        for (k, a) in self.keys.iter().zip(&self.a) {
            let x = values.get::<V2>(*k)?;
            r += a * DVector::from_column_slice(x.0.as_slice());
        }
        Ok(r)
    }
    pub fn random(keys: Vec<Key>, rng: &mut Draws) -> Self {
        let a = keys
            .iter()
            .map(|_| DMatrix::from_fn(2, 2, |i, j| if i == j { 2.0 } else { 0.0 } + rng.next()))
            .collect();
        Linear {
            keys,
            a,
            z: DVector::from_fn(2, |_, _| rng.next()),
        }
    }
}

pub fn v2(x: f64, y: f64) -> V2 {
    VectorVar(SVector::<f64, 2>::new(x, y))
}

/// A window of `lag` poses updated by Gauss-Newton to convergence (at most 5 iterations).
pub fn gn(lag: usize) -> flatsam_solvers::WindowParams {
    let mut p = flatsam_solvers::WindowParams::with_lag(flatsam_solvers::Lag::Poses(lag));
    p.optimizer = flatsam_solvers::WindowOptimizer::GaussNewton;
    p.common.max_iterations = 5;
    p.common.relative_tolerance = 1e-14;
    p.common.absolute_tolerance = 1e-14;
    p
}
