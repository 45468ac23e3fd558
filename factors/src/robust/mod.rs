//! Robust kernels (M-estimators), applied by iteratively reweighted least squares.
//!
//! A kernel replaces the factor's error `½ e²` (with `e = ‖R r‖` the whitened residual norm) by a
//! loss `ρ(e)` that grows more slowly for large `e`. Gauss-Newton on `ρ` is carried out by scaling the
//! whitened residual and Jacobian by `√w(e)`, with the weight `w(e) = ρ'(e) / e`.
//!
//! | kernel | `ρ(e)` | `w(e)` |
//! |---|---|---|
//! | Huber(k) | `e²/2` if `e ≤ k`, else `k(e − k/2)` | `1`, else `k/e` |
//! | Cauchy(k) | `k²/2 · ln(1 + e²/k²)` | `1 / (1 + e²/k²)` |
//! | Tukey(c) | `c²/6 · (1 − (1 − e²/c²)³)` if `e ≤ c`, else `c²/6` | `(1 − e²/c²)²`, else `0` |
//! | Geman-McClure(c) | `c² e² / (2 (c² + e²))` | `c⁴ / (c² + e²)²` |
//! | DCS(Φ) | `e²/2` if `e² ≤ Φ`, else `Φ (3e² − Φ) / (2 (Φ + e²))` | `1`, else `4Φ² / (Φ + e²)²` |
//!
//! DCS is Agarwal et al.'s dynamic covariance scaling, whose scale `s = min(1, 2Φ/(Φ + e²))` is `√w`.
//!
//! Two more families live in submodules: [`gnc`], the surrogate losses of graduated
//! non-convexity whose control parameter a driver changes between solves, and [`max_mixture`],
//! an edge's Gaussian against a null hypothesis.
//!
//! [`RobustKernel`] is a trait: a kernel of one's own is a type with a loss and a weight
//! (`tests/custom_kernel.rs` adds one from outside the crate).

pub mod gnc;
pub mod max_mixture;

pub use gnc::{GncKernel, GncLoss};
pub use max_mixture::MaxMixture;

/// A robust kernel: a loss `ρ(e)` of the whitened residual norm and its IRLS weight. Object safe;
/// noise models hold `Arc<dyn RobustKernel>`, so a kernel written outside this crate plugs in as
/// the built-in ones do.
pub trait RobustKernel: Send + Sync + std::fmt::Debug {
    /// A short name for reports (`huber`, `dcs`…).
    fn name(&self) -> &str;
    /// The loss `ρ(e)` of a whitened residual norm `e ≥ 0`; `ρ(e) ≈ ½ e²` near 0.
    fn loss(&self, e: f64) -> f64;
    /// The IRLS weight `w(e) = ρ'(e) / e`, in `[0, 1]` for the built-in kernels.
    fn weight(&self, e: f64) -> f64;
}

/// Huber: quadratic up to `k`, linear beyond.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Huber(pub f64);
/// Cauchy (Lorentzian) with scale `k`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cauchy(pub f64);
/// Tukey's biweight: zero weight beyond `c`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tukey(pub f64);
/// Geman-McClure with scale `c`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GemanMcClure(pub f64);
/// Dynamic covariance scaling (Agarwal et al.) with `Φ`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dcs(pub f64);

impl RobustKernel for Huber {
    fn name(&self) -> &str {
        "huber"
    }
    fn loss(&self, e: f64) -> f64 {
        let k = self.0;
        if e <= k {
            0.5 * e * e
        } else {
            k * (e - 0.5 * k)
        }
    }
    fn weight(&self, e: f64) -> f64 {
        if e <= self.0 {
            1.0
        } else {
            self.0 / e
        }
    }
}

impl RobustKernel for Cauchy {
    fn name(&self) -> &str {
        "cauchy"
    }
    fn loss(&self, e: f64) -> f64 {
        let k2 = self.0 * self.0;
        0.5 * k2 * (1.0 + e * e / k2).ln()
    }
    fn weight(&self, e: f64) -> f64 {
        1.0 / (1.0 + e * e / (self.0 * self.0))
    }
}

impl RobustKernel for Tukey {
    fn name(&self) -> &str {
        "tukey"
    }
    fn loss(&self, e: f64) -> f64 {
        let c2 = self.0 * self.0;
        if e <= self.0 {
            c2 / 6.0 * (1.0 - (1.0 - e * e / c2).powi(3))
        } else {
            c2 / 6.0
        }
    }
    fn weight(&self, e: f64) -> f64 {
        if e <= self.0 {
            let u = 1.0 - e * e / (self.0 * self.0);
            u * u
        } else {
            0.0
        }
    }
}

impl RobustKernel for GemanMcClure {
    fn name(&self) -> &str {
        "geman-mcclure"
    }
    fn loss(&self, e: f64) -> f64 {
        let c2 = self.0 * self.0;
        0.5 * c2 * e * e / (c2 + e * e)
    }
    fn weight(&self, e: f64) -> f64 {
        let c2 = self.0 * self.0;
        c2 * c2 / ((c2 + e * e) * (c2 + e * e))
    }
}

impl RobustKernel for Dcs {
    fn name(&self) -> &str {
        "dcs"
    }
    fn loss(&self, e: f64) -> f64 {
        let (phi, e2) = (self.0, e * e);
        if e2 <= phi {
            0.5 * e2
        } else {
            0.5 * phi * (3.0 * e2 - phi) / (phi + e2)
        }
    }
    fn weight(&self, e: f64) -> f64 {
        let (phi, e2) = (self.0, e * e);
        if e2 <= phi {
            1.0
        } else {
            4.0 * phi * phi / ((phi + e2) * (phi + e2))
        }
    }
}
