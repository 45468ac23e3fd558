//! The variable abstraction: anything with a retraction can be optimised.

use crate::{Line2, Point2, Pose2, Rot2};
use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use std::any::Any;
use std::fmt::Debug;

/// [`Variable::DIM`] of a variable whose dimension is known only at run time (a scan's readings
/// as one block, a spline's control points…): its [`Variable::dim`] gives the dimension of each
/// value.
pub const DYNAMIC: usize = usize::MAX;

/// A variable on a manifold of dimension [`Variable::dim`], with retraction `x ⊕ δ` and its local
/// inverse `local(x, y) = δ` such that `x ⊕ δ = y`.
///
/// Implement this for a new variable type; [`crate::Values`] stores it through [`DynVariable`].
///
/// **Fixed or run-time dimension.** Most variables have one dimension for the type (a pose 3, a
/// point 2): set `DIM` to it and leave [`Variable::dim`] alone, which returns `DIM`, a constant
/// the compiler folds, so the fixed-size paths pay nothing. A type whose values differ in
/// dimension sets `DIM = `[`DYNAMIC`] and overrides [`Variable::dim`]; everything past the model
/// (the solvers' layouts, the factors' Jacobian shapes) reads the dimension of each value, never
/// the constant. Generic code over `V: Variable` must do the same: call `x.dim()`.
pub trait Variable: Clone + Debug + Send + Sync + 'static {
    /// Tangent-space dimension of every value of the type, or [`DYNAMIC`].
    const DIM: usize;
    /// Human-readable type name for error messages.
    const NAME: &'static str;
    /// Tangent-space dimension of this value: `DIM`, unless the type is [`DYNAMIC`], in which case
    /// it must be overridden.
    #[inline(always)]
    fn dim(&self) -> usize {
        debug_assert!(
            Self::DIM != DYNAMIC,
            "{} has DIM = DYNAMIC and must override Variable::dim",
            Self::NAME
        );
        Self::DIM
    }
    /// `self ⊕ δ`, `delta.len() == self.dim()`.
    fn retract(&self, delta: &[f64]) -> Self;
    /// `δ` with `self ⊕ δ = other`.
    fn local(&self, other: &Self) -> DVector<f64>;
    /// `∂ local(self, other ⊕ δ) / ∂δ` at `δ = 0` (`dim × dim`). The default differentiates
    /// numerically; override it with the analytic form where one is known.
    fn local_jacobian(&self, other: &Self) -> DMatrix<f64> {
        crate::testing::numerical_jacobian(
            |d| self.local(&other.retract(d)),
            Variable::dim(other),
            1e-6,
        )
    }
}

/// Object-safe face of [`Variable`], implemented for every `Variable`.
pub trait DynVariable: Debug + Send + Sync {
    /// Tangent-space dimension ([`Variable::dim`]).
    fn dim(&self) -> usize;
    /// The type's name ([`Variable::NAME`]).
    fn type_name(&self) -> &'static str;
    /// `self ← self ⊕ δ`, `delta.len() == dim()`.
    fn retract_in_place(&mut self, delta: &[f64]);
    /// `self ← base ⊕ δ` without allocating; `false` if `base` is of another type.
    fn assign_retracted(&mut self, base: &dyn DynVariable, delta: &[f64]) -> bool;
    /// `self ← other` without allocating; `false` if `other` is of another type.
    fn assign_from(&mut self, other: &dyn DynVariable) -> bool;
    /// A boxed copy.
    fn clone_box(&self) -> Box<dyn DynVariable>;
    /// As [`Any`], for downcasting to the concrete type.
    fn as_any(&self) -> &dyn Any;
    /// As mutable [`Any`], for downcasting to the concrete type.
    fn as_any_mut(&mut self) -> &mut dyn Any;
    /// `local(self, other)` if `other` has the same type.
    fn local_dyn(&self, other: &dyn DynVariable) -> Option<DVector<f64>>;
}

impl<V: Variable> DynVariable for V {
    #[inline]
    fn dim(&self) -> usize {
        Variable::dim(self)
    }
    fn type_name(&self) -> &'static str {
        V::NAME
    }
    fn retract_in_place(&mut self, delta: &[f64]) {
        *self = self.retract(delta);
    }
    fn assign_retracted(&mut self, base: &dyn DynVariable, delta: &[f64]) -> bool {
        match base.as_any().downcast_ref::<V>() {
            Some(b) => {
                *self = b.retract(delta);
                true
            }
            None => false,
        }
    }
    fn assign_from(&mut self, other: &dyn DynVariable) -> bool {
        match other.as_any().downcast_ref::<V>() {
            Some(o) => {
                self.clone_from(o);
                true
            }
            None => false,
        }
    }
    fn clone_box(&self) -> Box<dyn DynVariable> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
    fn local_dyn(&self, other: &dyn DynVariable) -> Option<DVector<f64>> {
        other.as_any().downcast_ref::<V>().map(|o| self.local(o))
    }
}

impl Clone for Box<dyn DynVariable> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

impl Variable for Pose2 {
    const DIM: usize = 3;
    const NAME: &'static str = "Pose2";
    fn retract(&self, d: &[f64]) -> Self {
        Pose2::retract(self, &Vector3::new(d[0], d[1], d[2]))
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        DVector::from_column_slice(Pose2::local(self, o).as_slice())
    }
    fn local_jacobian(&self, o: &Self) -> DMatrix<f64> {
        let r = Pose2::local(self, o);
        DMatrix::from_column_slice(3, 3, Pose2::right_jacobian_inverse(&r).as_slice())
    }
}

impl Variable for Point2 {
    const DIM: usize = 2;
    const NAME: &'static str = "Point2";
    fn retract(&self, d: &[f64]) -> Self {
        self + Vector2::new(d[0], d[1])
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        DVector::from_column_slice((o - self).as_slice())
    }
    fn local_jacobian(&self, _: &Self) -> DMatrix<f64> {
        DMatrix::identity(2, 2)
    }
}

impl Variable for Rot2 {
    const DIM: usize = 1;
    const NAME: &'static str = "Rot2";
    fn retract(&self, d: &[f64]) -> Self {
        Rot2::retract(self, d[0])
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        DVector::from_element(1, Rot2::local(self, o))
    }
}

impl Variable for Line2 {
    const DIM: usize = 2;
    const NAME: &'static str = "Line2";
    fn retract(&self, d: &[f64]) -> Self {
        Line2::retract(self, &Vector2::new(d[0], d[1]))
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        DVector::from_column_slice(Line2::local(self, o).as_slice())
    }
}

/// A plain vector variable of a length fixed by its type (biases, calibration…); [`VectorX`] for a
/// length known at run time.
#[derive(Clone, Debug, PartialEq)]
pub struct VectorVar<const N: usize>(pub nalgebra::SVector<f64, N>);

impl<const N: usize> Variable for VectorVar<N> {
    const DIM: usize = N;
    const NAME: &'static str = "Vector";
    fn retract(&self, d: &[f64]) -> Self {
        VectorVar(self.0 + nalgebra::SVector::<f64, N>::from_column_slice(d))
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        DVector::from_column_slice((o.0 - self.0).as_slice())
    }
}

/// A plain vector variable whose length is known only at run time (a scan's ranges as one block,
/// a set of calibration parameters read from a file…): `DIM` is [`DYNAMIC`], each value's
/// dimension is its length. `local` between vectors of different lengths is not defined: the
/// solvers never ask for it (a variable keeps its dimension through a solve).
#[derive(Clone, Debug, PartialEq)]
pub struct VectorX(pub DVector<f64>);

impl Variable for VectorX {
    const DIM: usize = DYNAMIC;
    const NAME: &'static str = "VectorX";
    #[inline]
    fn dim(&self) -> usize {
        self.0.len()
    }
    fn retract(&self, d: &[f64]) -> Self {
        VectorX(&self.0 + DVector::from_column_slice(d))
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        &o.0 - &self.0
    }
    fn local_jacobian(&self, o: &Self) -> DMatrix<f64> {
        let n = Variable::dim(o);
        DMatrix::identity(n, n)
    }
}
