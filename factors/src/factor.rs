//! The factor abstraction and its linearisation: the one bridge from nonlinear to linear.
//!
//! A factor `f` on variables `x_1 … x_k` contributes `ρ(‖R r(x)‖)` to the cost, where `r` is its
//! residual, `R` the square-root information of its [`NoiseModel`] and `ρ` the identity-like loss
//! `½ e²` (or a robust kernel). [`Factor::linearize`] returns the whitened residual `b = R r(x)` and
//! the whitened Jacobians `A_i = R ∂r/∂δ_i` with respect to the right-perturbed variables
//! `x_i ⊕ δ_i`, so that near `x` the factor's error is `½ ‖b + Σ A_i δ_i‖²`.
//!
//! Write a new factor either by implementing [`Factor`] directly (full control, used by the hot
//! pose-graph factors) or, in a few lines, by implementing [`Residual1`] / [`Residual2`] and
//! wrapping it in [`Factor1`] / [`Factor2`], which do the whitening and the robust reweighting.

use crate::{FactorError, Key, NoiseModel, Values, Variable};
use nalgebra::{DMatrix, DVector};

/// A nonlinear factor. Object safe: graphs hold `Box<dyn Factor>`.
pub trait Factor: Send + Sync {
    /// The variables this factor touches, in the order of its Jacobians.
    fn keys(&self) -> &[Key];
    /// Residual dimension.
    fn dim(&self) -> usize;
    /// Whitened, reweighted residual and Jacobians at `values`, written into `out` (whose buffers
    /// are reused between calls).
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError>;
    /// The factor's error at `values`: `½ ‖R r‖²`, or the robust loss.
    fn error(&self, values: &Values) -> Result<f64, FactorError>;
}

/// A factor linearised at a point: whitened Jacobian blocks (one per key, `dim × dim(key)`) and the
/// whitened residual, so that the local model is `½ ‖b + Σ A_i δ_i‖²`.
#[derive(Clone, Debug, Default)]
pub struct LinearizedFactor {
    /// The factor's variables, in the order of `jacobians`.
    pub keys: Vec<Key>,
    /// Whitened Jacobian blocks `A_i = R ∂r/∂δ_i`, one `dim × dim(key)` matrix per key.
    pub jacobians: Vec<DMatrix<f64>>,
    /// Whitened (and robustly reweighted) residual `b = R r(x)`, of length `dim`.
    pub residual: DVector<f64>,
    /// The factor's error at the linearisation point.
    pub error: f64,
}

impl LinearizedFactor {
    /// Shape the buffers for `keys` with the given variable dimensions, zeroed, reusing memory.
    pub fn reset(&mut self, keys: &[Key], dim: usize, var_dims: &[usize]) {
        self.keys.clear();
        self.keys.extend_from_slice(keys);
        self.jacobians
            .resize_with(var_dims.len(), || DMatrix::zeros(0, 0));
        for (j, &d) in self.jacobians.iter_mut().zip(var_dims) {
            if j.nrows() != dim || j.ncols() != d {
                *j = DMatrix::zeros(dim, d);
            } else {
                j.fill(0.0);
            }
        }
        if self.residual.len() != dim {
            self.residual = DVector::zeros(dim);
        }
        self.error = 0.0;
    }
    /// Whiten and reweight raw residual and Jacobians in place, and set `error`.
    pub fn whiten(&mut self, noise: &NoiseModel) {
        noise.whiten(self.residual.as_mut_slice());
        for j in &mut self.jacobians {
            noise.whiten_matrix(j);
        }
        let (sw, err) = noise.reweight(self.residual.norm_squared());
        if sw != 1.0 {
            self.residual *= sw;
            for j in &mut self.jacobians {
                *j *= sw;
            }
        }
        self.error = err;
    }
}

/// The error of a raw (unwhitened) residual under `noise`.
pub fn whitened_error(noise: &NoiseModel, residual: &mut [f64]) -> f64 {
    noise.whiten(residual);
    let sq: f64 = residual.iter().map(|x| x * x).sum();
    noise.loss(sq)
}

/// A residual on one variable. Fill `j` (pre-sized `DIM × a.dim()`, zeroed) when given.
pub trait Residual1: Send + Sync + 'static {
    /// The variable the residual depends on.
    type A: Variable;
    /// Residual dimension.
    const DIM: usize;
    /// The raw (unwhitened) residual at `a`; when `j` is given, also writes `∂r/∂δ_a` into it.
    fn residual(&self, a: &Self::A, j: Option<&mut DMatrix<f64>>) -> DVector<f64>;
}

/// A residual on two variables. Fill `ja`, `jb` (pre-sized, zeroed) when given.
pub trait Residual2: Send + Sync + 'static {
    /// The first variable.
    type A: Variable;
    /// The second variable.
    type B: Variable;
    /// Residual dimension.
    const DIM: usize;
    /// The raw (unwhitened) residual at `(a, b)`; when given, also writes `∂r/∂δ_a` into `ja` and
    /// `∂r/∂δ_b` into `jb`.
    fn residual(
        &self,
        a: &Self::A,
        b: &Self::B,
        ja: Option<&mut DMatrix<f64>>,
        jb: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64>;
}

/// A [`Factor`] from a [`Residual1`] and a noise model.
#[derive(Clone, Debug)]
pub struct Factor1<R> {
    keys: [Key; 1],
    noise: NoiseModel,
    /// The residual model.
    pub model: R,
}

/// A [`Factor`] from a [`Residual2`] and a noise model.
#[derive(Clone, Debug)]
pub struct Factor2<R> {
    keys: [Key; 2],
    noise: NoiseModel,
    /// The residual model.
    pub model: R,
}

fn check_dim(noise: &NoiseModel, dim: usize) -> Result<(), FactorError> {
    if noise.dim() != dim {
        return Err(FactorError::DimensionMismatch {
            expected: dim,
            got: noise.dim(),
        });
    }
    Ok(())
}

impl<R: Residual1> Factor1<R> {
    /// A factor on `key`. `Err(DimensionMismatch)` unless `noise` has dimension `R::DIM`.
    pub fn new(key: Key, noise: NoiseModel, model: R) -> Result<Self, FactorError> {
        check_dim(&noise, R::DIM)?;
        Ok(Factor1 {
            keys: [key],
            noise,
            model,
        })
    }
    /// The noise model, of dimension `R::DIM`.
    pub fn noise(&self) -> &NoiseModel {
        &self.noise
    }
}

impl<R: Residual2> Factor2<R> {
    /// A factor on `(a, b)`, in the order of `R::A`, `R::B`. `Err(DimensionMismatch)` unless
    /// `noise` has dimension `R::DIM`.
    pub fn new(a: Key, b: Key, noise: NoiseModel, model: R) -> Result<Self, FactorError> {
        check_dim(&noise, R::DIM)?;
        Ok(Factor2 {
            keys: [a, b],
            noise,
            model,
        })
    }
    /// The noise model, of dimension `R::DIM`.
    pub fn noise(&self) -> &NoiseModel {
        &self.noise
    }
}

fn copy_residual(out: &mut DVector<f64>, r: DVector<f64>) -> Result<(), FactorError> {
    if r.len() != out.len() {
        return Err(FactorError::DimensionMismatch {
            expected: out.len(),
            got: r.len(),
        });
    }
    out.copy_from(&r);
    Ok(())
}

impl<R: Residual1> Factor for Factor1<R> {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        R::DIM
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let a = values.get::<R::A>(self.keys[0])?;
        out.reset(&self.keys, R::DIM, &[a.dim()]);
        let r = self.model.residual(a, Some(&mut out.jacobians[0]));
        copy_residual(&mut out.residual, r)?;
        out.whiten(&self.noise);
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let a = values.get::<R::A>(self.keys[0])?;
        let mut r = self.model.residual(a, None);
        Ok(whitened_error(&self.noise, r.as_mut_slice()))
    }
}

impl<R: Residual2> Factor for Factor2<R> {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        R::DIM
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let a = values.get::<R::A>(self.keys[0])?;
        let b = values.get::<R::B>(self.keys[1])?;
        out.reset(&self.keys, R::DIM, &[a.dim(), b.dim()]);
        let (ja, jb) = out.jacobians.split_at_mut(1);
        let r = self
            .model
            .residual(a, b, Some(&mut ja[0]), Some(&mut jb[0]));
        copy_residual(&mut out.residual, r)?;
        out.whiten(&self.noise);
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let a = values.get::<R::A>(self.keys[0])?;
        let b = values.get::<R::B>(self.keys[1])?;
        let mut r = self.model.residual(a, b, None, None);
        Ok(whitened_error(&self.noise, r.as_mut_slice()))
    }
}
