//! Checks for plugin authors: numerical Jacobians and the laws every group and variable must obey.
//!
//! Each check returns `Err(description)` rather than panicking, so it can be used in tests
//! (`check_…(…).unwrap()`) and in runtime self-checks alike. [`scan`] simulates laser scans of a
//! known room, for testing scan matchers against a known displacement and a known noise.

pub mod rng;
pub mod scan;

pub use rng::Rng;

use crate::{Factor, LieGroup, LinearizedFactor, Values, Variable};
use nalgebra::{DMatrix, DVector};

/// Central-difference Jacobian of `f` at `0 ∈ ℝⁿ`.
pub fn numerical_jacobian(f: impl Fn(&[f64]) -> DVector<f64>, n: usize, h: f64) -> DMatrix<f64> {
    let mut d = vec![0.0; n];
    let f0 = f(&d);
    let mut j = DMatrix::zeros(f0.len(), n);
    for c in 0..n {
        d[c] = h;
        let fp = f(&d);
        d[c] = -h;
        let fm = f(&d);
        d[c] = 0.0;
        j.set_column(c, &((fp - fm) / (2.0 * h)));
    }
    j
}

/// `Err` if `a` and `b` differ by more than `tol` (absolute, plus `tol` relative to the largest entry).
pub fn compare_matrices(
    what: &str,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    tol: f64,
) -> Result<(), String> {
    if a.shape() != b.shape() {
        return Err(format!("{what}: shapes {:?} vs {:?}", a.shape(), b.shape()));
    }
    let scale = 1.0 + a.amax().max(b.amax());
    let diff = (a - b).amax();
    if diff > tol * scale || !diff.is_finite() {
        return Err(format!(
            "{what}: max difference {diff:e} (tolerance {tol:e})\nanalytic {a}numerical {b}"
        ));
    }
    Ok(())
}

/// Compare a factor's analytic Jacobians with central differences of its whitened residual, each
/// variable perturbed through its own retraction.
pub fn check_factor_jacobians(
    factor: &dyn Factor,
    values: &Values,
    tol: f64,
) -> Result<(), String> {
    let mut lin = LinearizedFactor::default();
    factor
        .linearize(values, &mut lin)
        .map_err(|e| e.to_string())?;
    let e = factor.error(values).map_err(|e| e.to_string())?;
    if (e - lin.error).abs() > 1e-9 * (1.0 + e.abs()) {
        return Err(format!(
            "error() = {e} but linearize() reports {}",
            lin.error
        ));
    }
    for (i, &key) in factor.keys().iter().enumerate() {
        let dim = values.dim(key).ok_or(format!("missing variable {key}"))?;
        let num = numerical_jacobian(
            |d| {
                let mut v = values.clone();
                v.retract_key(key, d).expect("dimension checked");
                let mut l = LinearizedFactor::default();
                factor
                    .linearize(&v, &mut l)
                    .expect("linearized at the base point");
                l.residual
            },
            dim,
            1e-6,
        );
        compare_matrices(&format!("Jacobian wrt {key}"), &lin.jacobians[i], &num, tol)?;
    }
    Ok(())
}

/// Compare an analytic Jacobian of a map between groups, `f(x ⊕ δ) ≈ f(x) ⊕ J δ`, with numerical
/// differentiation through `Exp` and `Log`.
pub fn check_group_jacobian<G: LieGroup, H: LieGroup>(
    what: &str,
    f: impl Fn(&G) -> H,
    x: &G,
    analytic: &DMatrix<f64>,
    tol: f64,
) -> Result<(), String> {
    let fx = f(x);
    let num = numerical_jacobian(
        |d| fx.between(&f(&x.compose(&G::exp(d)))).log(),
        G::DOF,
        1e-6,
    );
    compare_matrices(what, analytic, &num, tol)
}

/// `d > tol`, and NaN counts as exceeding.
fn exceeds(d: f64, tol: f64) -> bool {
    d.is_nan() || d > tol
}

fn group_distance<G: LieGroup>(a: &G, b: &G) -> f64 {
    a.between(b).log().amax()
}

/// Group axioms and the exponential map on samples: identity, inverse, associativity,
/// `between = inverse ∘ compose`, `Exp(Log(g)) = g` and `Log(Exp(v)) = v`.
pub fn check_lie_group_laws<G: LieGroup>(
    samples: &[G],
    tangent: &[f64],
    tol: f64,
) -> Result<(), String> {
    let id = G::identity();
    for (i, a) in samples.iter().enumerate() {
        let checks = [
            ("a·e = a", group_distance(&a.compose(&id), a)),
            ("e·a = a", group_distance(&id.compose(a), a)),
            ("a·a⁻¹ = e", group_distance(&a.compose(&a.inverse()), &id)),
            ("a⁻¹·a = e", group_distance(&a.inverse().compose(a), &id)),
            (
                "Exp(Log(a)) = a",
                group_distance(&G::exp(a.log().as_slice()), a),
            ),
        ];
        for (law, d) in checks {
            if exceeds(d, tol) {
                return Err(format!("sample {i}: {law} fails by {d:e}"));
            }
        }
        for (j, b) in samples.iter().enumerate() {
            let d = group_distance(&a.between(b), &a.inverse().compose(b));
            if exceeds(d, tol) {
                return Err(format!(
                    "samples {i},{j}: between ≠ inverse·compose by {d:e}"
                ));
            }
            for c in samples {
                let d = group_distance(&a.compose(b).compose(c), &a.compose(&b.compose(c)));
                if exceeds(d, tol) {
                    return Err(format!(
                        "samples {i},{j}: compose is not associative ({d:e})"
                    ));
                }
            }
        }
    }
    let v = DVector::from_column_slice(tangent);
    let back = G::exp(tangent).log();
    if exceeds((back - v).amax(), tol) {
        return Err("Log(Exp(v)) ≠ v".into());
    }
    Ok(())
}

/// Retraction laws of a variable: `x ⊕ 0 = x`, `local(x, x ⊕ δ) = δ`, and the analytic
/// [`Variable::local_jacobian`] against numerical differentiation.
pub fn check_variable_laws<V: Variable>(x: &V, delta: &[f64], tol: f64) -> Result<(), String> {
    if delta.len() != x.dim() {
        return Err(format!(
            "δ has {} entries, x has dimension {}",
            delta.len(),
            x.dim()
        ));
    }
    let zero = vec![0.0; x.dim()];
    let d0 = x.local(&x.retract(&zero));
    if exceeds(d0.amax(), tol) {
        return Err(format!("local(x, x ⊕ 0) = {d0}"));
    }
    let d = x.local(&x.retract(delta));
    let want = DVector::from_column_slice(delta);
    if exceeds((&d - &want).amax(), tol) {
        return Err(format!("local(x, x ⊕ δ) = {d}, want {want}"));
    }
    let y = x.retract(delta);
    let num = numerical_jacobian(|e| x.local(&y.retract(e)), y.dim(), 1e-6);
    compare_matrices("local_jacobian", &x.local_jacobian(&y), &num, tol.max(1e-6))
}
