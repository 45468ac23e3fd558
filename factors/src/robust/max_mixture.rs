//! Max-mixtures with a null hypothesis (Olson & Agarwal 2013, "Inference on networks of
//! mixtures for robust robot mapping").
//!
//! A measurement is modelled as a mixture of its own Gaussian `N(0, Σ)` (weight `w₁`) and a
//! *null hypothesis* `N(0, Σ / s)`, `s ≪ 1` (weight `w₀`): "this measurement is wrong, almost
//! anything goes". Max-mixtures replace the sum by the max, so at each linearisation the more
//! likely component is chosen and the problem stays a least-squares one. In negative
//! log-likelihood, up to a constant shared by both, with `e²` the squared whitened residual of
//! dimension `d`:
//!
//! ```text
//! ρ(e) = min( ½ e²,  ½ s e² + c ),     c = ln(w₁ / w₀) + (d/2) ln(1/s)
//! ```
//!
//! so the weight is 1 up to the crossover `e² = 2c / (1 − s)` and `s` beyond. The `(d/2) ln(1/s)`
//! term is the broad component's normaliser: it is what keeps a consistent measurement on its
//! own Gaussian. With `w₀ / w₁ = 0.01` and `s = 10⁻⁶`, the crossover of a 3-dof edge is at
//! `χ² ≈ 50.7` (p ≈ 10⁻¹⁰ under the edge's own covariance), of a 2-dof one at `χ² ≈ 36.8`.

use super::RobustKernel;

/// Max-mixture of an edge's Gaussian and a null hypothesis (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaxMixture {
    scale: f64,
    offset: f64,
}

impl MaxMixture {
    /// The null hypothesis' weight relative to the measurement's, `w₀ / w₁`.
    pub const DEFAULT_NULL_WEIGHT: f64 = 0.01;
    /// The null hypothesis' information scale `s`.
    pub const DEFAULT_NULL_SCALE: f64 = 1e-6;

    /// The kernel for edges of dimension `dim`, with null weight `w₀ / w₁` and information scale
    /// `s` (both in `(0, 1)`); `None` if they are not.
    pub fn new(dim: usize, null_weight: f64, null_scale: f64) -> Option<Self> {
        let ok = |x: f64| x > 0.0 && x < 1.0;
        (ok(null_weight) && ok(null_scale) && dim > 0).then(|| MaxMixture {
            scale: null_scale,
            offset: (1.0 / null_weight).ln() + 0.5 * dim as f64 * (1.0 / null_scale).ln(),
        })
    }
    /// The kernel for edges of dimension `dim` with the default null hypothesis.
    pub fn for_dim(dim: usize) -> Self {
        Self::new(
            dim.max(1),
            Self::DEFAULT_NULL_WEIGHT,
            Self::DEFAULT_NULL_SCALE,
        )
        .expect("the defaults are in range")
    }
    /// The squared whitened residual beyond which the null hypothesis is chosen.
    pub fn crossover(&self) -> f64 {
        2.0 * self.offset / (1.0 - self.scale)
    }
}

impl RobustKernel for MaxMixture {
    fn name(&self) -> &str {
        "max-mixture"
    }
    fn loss(&self, e: f64) -> f64 {
        let e2 = e * e;
        (0.5 * e2).min(0.5 * self.scale * e2 + self.offset)
    }
    fn weight(&self, e: f64) -> f64 {
        if e * e <= self.crossover() {
            1.0
        } else {
            self.scale
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The crossover is where both components are equally likely, and the loss is their min.
    #[test]
    fn the_null_hypothesis_takes_over_at_the_crossover() {
        let k = MaxMixture::for_dim(3);
        let x = k.crossover();
        assert!((x - 50.66).abs() < 0.01, "{x}");
        let e = x.sqrt();
        assert!((0.5 * x - (0.5 * 1e-6 * x + k.offset)).abs() < 1e-9);
        assert_eq!(k.weight(e * 0.999), 1.0);
        assert_eq!(k.weight(e * 1.001), 1e-6);
        assert!((k.loss(2.0 * e) - (0.5 * 1e-6 * 4.0 * x + k.offset)).abs() < 1e-9);
        assert!((MaxMixture::for_dim(2).crossover() - 36.84).abs() < 0.01);
        assert!(MaxMixture::new(3, 0.0, 0.1).is_none());
    }
}
