//! The surrogate losses of graduated non-convexity (Yang et al. 2020, "Graduated Non-Convexity
//! for Robust Spatial Perception").
//!
//! GNC minimises a robust cost that is not convex (truncated least squares, Geman-McClure) by
//! following a family of surrogates `ρ_μ`, from a convex one to the cost itself, each solve
//! starting where the previous one ended. With `r²` a factor's squared whitened residual and `c̄²`
//! the inlier threshold (a χ² quantile of the factor's dimension), in this crate's convention
//! `ρ ≈ ½ r²` near zero:
//!
//! | loss | `ρ_μ(r)` | weight `w = ρ'/r` | convex at | the loss at |
//! |---|---|---|---|---|
//! | TLS | `½ r²` if `r² ≤ μ c̄²/(μ+1)`; `c̄ r √(μ(μ+1)) − ½ μ (c̄² + r²)` up to `r² ≤ (μ+1) c̄²/μ`; `½ c̄²` beyond | `1`; `c̄ √(μ(μ+1)) / r − μ`; `0` | `μ → 0` | `μ → ∞` |
//! | GM | `½ μ c̄² r² / (μ c̄² + r²)` | `(μ c̄² / (μ c̄² + r²))²` | `μ → ∞` | `μ = 1` |
//!
//! Minimising each `ρ_μ` by iteratively reweighted least squares is the paper's alternation of a
//! weighted least-squares solve and a closed-form weight update, run to its fixed point. The
//! schedule: `μ₀ = c̄² / (2 r²_max − c̄²)` for TLS, raised by a factor (1.4) each step until every
//! weight is 0 or 1; `μ₀ = 2 r²_max / c̄²` for GM, lowered by the factor down to 1.
//!
//! A [`GncKernel`] is an ordinary [`RobustKernel`] whose `μ` the driver (`flatsam-solvers`' GNC)
//! changes between solves; before the first step it is [`GncKernel::set_quadratic`]: plain least
//! squares, weight 1, as GNC starts.

use super::RobustKernel;
use std::sync::atomic::{AtomicU64, Ordering};

/// The robust cost GNC ends at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GncLoss {
    /// Truncated least squares: `½ min(r², c̄²)`.
    Tls,
    /// Geman-McClure: `½ c̄² r² / (c̄² + r²)`.
    GemanMcClure,
}

/// A GNC surrogate loss with its control parameter `μ` (see the module docs). Shared by the noise
/// models of the factors it robustifies; `μ` is changed only between solves, so a solve sees one
/// fixed loss.
#[derive(Debug)]
pub struct GncKernel {
    loss: GncLoss,
    barc2: f64,
    /// `μ`'s bits; `NaN` stands for the plain quadratic of the first step.
    mu: AtomicU64,
}

impl GncKernel {
    /// A kernel ending at `loss` with inlier threshold `c̄²` (`barc2`, on the squared whitened
    /// residual), starting quadratic. `barc2` must be positive and finite.
    pub fn new(loss: GncLoss, barc2: f64) -> Option<Self> {
        (barc2 > 0.0 && barc2.is_finite()).then(|| GncKernel {
            loss,
            barc2,
            mu: AtomicU64::new(f64::NAN.to_bits()),
        })
    }
    /// The loss it ends at.
    pub fn loss_kind(&self) -> GncLoss {
        self.loss
    }
    /// The inlier threshold `c̄²`.
    pub fn threshold(&self) -> f64 {
        self.barc2
    }
    /// The control parameter, `None` while quadratic.
    pub fn mu(&self) -> Option<f64> {
        let mu = f64::from_bits(self.mu.load(Ordering::Relaxed));
        (!mu.is_nan()).then_some(mu)
    }
    /// Set the control parameter (positive).
    pub fn set_mu(&self, mu: f64) {
        self.mu.store(mu.to_bits(), Ordering::Relaxed);
    }
    /// Back to the plain quadratic `½ r²`.
    pub fn set_quadratic(&self) {
        self.mu.store(f64::NAN.to_bits(), Ordering::Relaxed);
    }
    /// The first `μ` given the largest squared residual at the least-squares solution: the
    /// surrogate is then (nearly) convex over every residual.
    pub fn initial_mu(&self, r2_max: f64) -> f64 {
        let c2 = self.barc2;
        match self.loss {
            // 2 r²max ≤ c̄²: every residual is an inlier at μ = 1 already (a small μ would give
            // them all small weights, the flat start meant for residuals beyond c̄²)
            GncLoss::Tls if 2.0 * r2_max <= c2 => 1.0,
            GncLoss::Tls => c2 / (2.0 * r2_max - c2),
            GncLoss::GemanMcClure => (2.0 * r2_max / c2).max(1.0),
        }
    }
    /// The next `μ` of the schedule, `step > 1`.
    pub fn next_mu(&self, mu: f64, step: f64) -> f64 {
        match self.loss {
            GncLoss::Tls => mu * step,
            GncLoss::GemanMcClure => (mu / step).max(1.0),
        }
    }
    /// Whether `μ` is the schedule's end (GM: `μ = 1`; TLS never ends on `μ`, only when the
    /// weights are binary).
    pub fn at_end(&self, mu: f64) -> bool {
        matches!(self.loss, GncLoss::GemanMcClure) && mu <= 1.0
    }
    /// The weight of a squared whitened residual `r2` at control parameter `mu`.
    pub fn weight_at(&self, mu: f64, r2: f64) -> f64 {
        let c2 = self.barc2;
        match self.loss {
            GncLoss::Tls => {
                if r2 <= mu / (mu + 1.0) * c2 {
                    1.0
                } else if r2 >= (mu + 1.0) / mu * c2 {
                    0.0
                } else {
                    ((c2 * mu * (mu + 1.0)).sqrt() / r2.sqrt() - mu).clamp(0.0, 1.0)
                }
            }
            GncLoss::GemanMcClure => {
                let m = mu * c2;
                (m / (m + r2)).powi(2)
            }
        }
    }
    /// The surrogate loss of a squared whitened residual `r2` at control parameter `mu`.
    pub fn loss_at(&self, mu: f64, r2: f64) -> f64 {
        let c2 = self.barc2;
        match self.loss {
            GncLoss::Tls => {
                if r2 <= mu / (mu + 1.0) * c2 {
                    0.5 * r2
                } else if r2 >= (mu + 1.0) / mu * c2 {
                    0.5 * c2
                } else {
                    (c2 * mu * (mu + 1.0)).sqrt() * r2.sqrt() - 0.5 * mu * (c2 + r2)
                }
            }
            GncLoss::GemanMcClure => {
                let m = mu * c2;
                0.5 * m * r2 / (m + r2)
            }
        }
    }
}

impl RobustKernel for GncKernel {
    fn name(&self) -> &str {
        match self.loss {
            GncLoss::Tls => "gnc-tls",
            GncLoss::GemanMcClure => "gnc-gm",
        }
    }
    fn loss(&self, e: f64) -> f64 {
        match self.mu() {
            None => 0.5 * e * e,
            Some(mu) => self.loss_at(mu, e * e),
        }
    }
    fn weight(&self, e: f64) -> f64 {
        match self.mu() {
            None => 1.0,
            Some(mu) => self.weight_at(mu, e * e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The weight is the loss's derivative over `e`, by central differences, for both losses
    /// over the regions of TLS, and the loss is continuous.
    #[test]
    fn weights_are_the_derivative_of_the_losses() {
        for loss in [GncLoss::Tls, GncLoss::GemanMcClure] {
            let k = GncKernel::new(loss, 11.34).unwrap();
            for mu in [0.01, 0.3, 1.0, 4.0, 50.0] {
                k.set_mu(mu);
                for i in 1..400 {
                    let e = 0.05 * i as f64;
                    let h = 1e-6;
                    let d = (k.loss(e + h) - k.loss(e - h)) / (2.0 * h);
                    assert!(
                        (d / e - k.weight(e)).abs() < 1e-5,
                        "{loss:?} mu {mu} e {e}: {} vs {}",
                        d / e,
                        k.weight(e)
                    );
                    assert!((k.loss(e + 1e-9) - k.loss(e)).abs() < 1e-6);
                }
            }
        }
    }

    /// Convex at the start, the robust cost at the end: TLS at large `μ` is `½ min(r², c̄²)`, GM
    /// at `μ = 1` is Geman-McClure; quadratic before the first step.
    #[test]
    fn the_schedule_runs_from_quadratic_to_the_robust_cost() {
        let tls = GncKernel::new(GncLoss::Tls, 9.0).unwrap();
        assert_eq!(tls.weight(100.0), 1.0);
        tls.set_mu(1e8);
        for e in [0.5, 2.0, 2.9, 3.1, 10.0] {
            assert!((tls.loss(e) - 0.5 * (e * e).min(9.0)).abs() < 1e-3);
        }
        let gm = GncKernel::new(GncLoss::GemanMcClure, 9.0).unwrap();
        gm.set_mu(1.0);
        assert!((gm.loss(3.0) - 0.5 * 9.0 * 9.0 / 18.0).abs() < 1e-12);
        // the starting μ gives every residual weight: GM leaves the largest (2/3)² of it, TLS
        // puts it inside the band where the weight is neither 0 nor 1
        let mu = gm.initial_mu(400.0);
        assert!((gm.weight_at(mu, 400.0) - 4.0 / 9.0).abs() < 1e-12);
        let mu = tls.initial_mu(400.0);
        assert!(400.0 < (mu + 1.0) / mu * 9.0 && tls.weight_at(mu, 400.0) > 0.0);
        assert_eq!(gm.next_mu(1.2, 1.4), 1.0);
        assert!(gm.at_end(1.0) && !tls.at_end(1e9));
    }
}
