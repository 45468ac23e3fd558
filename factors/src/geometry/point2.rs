use super::LieGroup;
use nalgebra::{DVector, Vector2};

/// A point (or vector) in the plane. As a Lie group it is `(ℝ², +)`.
pub type Point2 = Vector2<f64>;

impl LieGroup for Point2 {
    const DOF: usize = 2;
    fn identity() -> Self {
        Vector2::zeros()
    }
    fn compose(&self, o: &Self) -> Self {
        self + o
    }
    fn inverse(&self) -> Self {
        -self
    }
    fn exp(v: &[f64]) -> Self {
        Vector2::new(v[0], v[1])
    }
    fn log(&self) -> DVector<f64> {
        DVector::from_column_slice(self.as_slice())
    }
}
