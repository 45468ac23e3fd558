//! What a factorised system says about the problem's rank: singular directions, and variables
//! nothing constrains.

use super::LinearSystem;
use crate::backend::Backend;
use flatsam_factors::Key;

impl LinearSystem {
    /// Probe the last factorisation for regularised pivots: solve `H x = H v` for a fixed
    /// pseudo-random `v`. A full-rank `H` returns `x = v`; a singular one (a gauge freedom, an
    /// unobserved direction) returns `x` differing from `v` along the null space, since those
    /// directions were decoupled. Only meaningful after an undamped factorisation.
    pub fn is_singular(&mut self) -> bool {
        if let Backend::Iterative(it) = &self.backend {
            // conjugate gradients converge on a positive definite system
            return !it.last.converged;
        }
        let n = self.layout.dim();
        // deterministic, well-spread probe vector
        let v: Vec<f64> = (0..n)
            .map(|i| ((i as f64 + 1.0) * 0.618_033_988_749_895).fract() - 0.5)
            .collect();
        let mut x = self.multiply(&v);
        self.solve_in_place(&mut x);
        let num: f64 = x.iter().zip(&v).map(|(a, b)| (a - b) * (a - b)).sum();
        let den: f64 = v.iter().map(|b| b * b).sum();
        num > 1e-8 * den
    }

    /// Variables whose own block of `H` is singular: nothing constrains some direction of them
    /// (a landmark seen once by a bearing-only factor, a variable whose factors are all robustly
    /// rejected…). Cross-variable singularities, such as an unanchored component, are the gauge
    /// rule's business.
    pub fn unconstrained_variables(&self) -> Vec<Key> {
        let max_diag = self
            .diag
            .iter()
            .cloned()
            .fold(0.0, f64::max)
            .max(f64::MIN_POSITIVE);
        (0..self.layout.len())
            .filter(|&b| {
                !self
                    .pattern
                    .diagonal_block_exceeds(&self.h, b, 1e-12 * max_diag)
            })
            .map(|b| self.layout.keys()[b])
            .collect()
    }
}
