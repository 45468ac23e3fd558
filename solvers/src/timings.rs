//! Where a solve's time goes.

use std::time::Duration;

/// Wall time spent in each stage, summed over a solve.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Timings {
    /// Layout, pattern, ordering and symbolic factorisation (once).
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serialize_seconds"))]
    pub setup: Duration,
    /// Evaluating residuals and Jacobians.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serialize_seconds"))]
    pub linearize: Duration,
    /// Filling `H` and `g`.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serialize_seconds"))]
    pub assemble: Duration,
    /// Numeric factorisations.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serialize_seconds"))]
    pub factorize: Duration,
    /// Triangular solves.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serialize_seconds"))]
    pub solve: Duration,
    /// Evaluating the error of candidate steps.
    #[cfg_attr(feature = "serde", serde(serialize_with = "crate::serialize_seconds"))]
    pub evaluate: Duration,
}

impl std::ops::AddAssign for Timings {
    fn add_assign(&mut self, t: Timings) {
        self.setup += t.setup;
        self.linearize += t.linearize;
        self.assemble += t.assemble;
        self.factorize += t.factorize;
        self.solve += t.solve;
        self.evaluate += t.evaluate;
    }
}

impl Timings {
    /// Time spent in all stages together.
    pub fn total(&self) -> Duration {
        self.setup + self.linearize + self.assemble + self.factorize + self.solve + self.evaluate
    }
}
