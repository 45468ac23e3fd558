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

/// A robust kernel with its threshold parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum RobustKernel {
    Huber(f64),
    Cauchy(f64),
    Tukey(f64),
    GemanMcClure(f64),
    Dcs(f64),
}

impl RobustKernel {
    /// The loss `ρ(e)` of a whitened residual norm `e ≥ 0`.
    pub fn loss(&self, e: f64) -> f64 {
        let e2 = e * e;
        match *self {
            RobustKernel::Huber(k) => {
                if e <= k {
                    0.5 * e2
                } else {
                    k * (e - 0.5 * k)
                }
            }
            RobustKernel::Cauchy(k) => 0.5 * k * k * (1.0 + e2 / (k * k)).ln(),
            RobustKernel::Tukey(c) => {
                let c2 = c * c;
                if e <= c {
                    c2 / 6.0 * (1.0 - (1.0 - e2 / c2).powi(3))
                } else {
                    c2 / 6.0
                }
            }
            RobustKernel::GemanMcClure(c) => {
                let c2 = c * c;
                0.5 * c2 * e2 / (c2 + e2)
            }
            RobustKernel::Dcs(phi) => {
                if e2 <= phi {
                    0.5 * e2
                } else {
                    0.5 * phi * (3.0 * e2 - phi) / (phi + e2)
                }
            }
        }
    }
    /// The IRLS weight `w(e) = ρ'(e) / e`.
    pub fn weight(&self, e: f64) -> f64 {
        let e2 = e * e;
        match *self {
            RobustKernel::Huber(k) => {
                if e <= k {
                    1.0
                } else {
                    k / e
                }
            }
            RobustKernel::Cauchy(k) => 1.0 / (1.0 + e2 / (k * k)),
            RobustKernel::Tukey(c) => {
                if e <= c {
                    let u = 1.0 - e2 / (c * c);
                    u * u
                } else {
                    0.0
                }
            }
            RobustKernel::GemanMcClure(c) => {
                let c2 = c * c;
                c2 * c2 / ((c2 + e2) * (c2 + e2))
            }
            RobustKernel::Dcs(phi) => {
                if e2 <= phi {
                    1.0
                } else {
                    4.0 * phi * phi / ((phi + e2) * (phi + e2))
                }
            }
        }
    }
}
