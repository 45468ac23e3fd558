//! The account of a refinement: what it aligned, what it replaced, and the `χ²` of each kind of
//! factor after its last round.

use super::round::Round;
use super::RefineParams;
use crate::keyframes::PoseEdge;
use flatsam_factors::readings::SurfaceBias;
use flatsam_factors::{FactorError, Values};

/// What [`refine`](super::refine) did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RefineReport {
    /// Keyframes aligned jointly.
    pub multi_scan: usize,
    /// Rounds run.
    pub rounds: usize,
    /// Readings refined (with at least one surface factor) in the last round.
    pub readings: usize,
    /// Surface factors in the last round.
    pub surface_factors: usize,
    /// Pose edges kept beside them (odometry, closures, long matches).
    pub pose_edges: usize,
    /// Pairwise scan-match edges the surface factors replaced.
    pub replaced_matches: usize,
    /// Revisit pairs aligned (each both ways).
    pub revisit_pairs: usize,
    /// Loop closures between revisit pairs the surface factors replaced.
    pub replaced_closures: usize,
    /// RMS change of the refined ranges from the measured ones (metres).
    pub rms_range_change: f64,
    /// Largest such change (metres).
    pub max_range_change: f64,
    /// Mean `χ²` per surface factor after the last round (its dimension is 1).
    pub chi2_surface: f64,
    /// Mean `χ²` per range prior after the last round (dimension 1).
    pub chi2_prior: f64,
    /// Surface biases (one per surface run of a scan with a refined reading) in the last round.
    pub biases: usize,
    /// Mean `χ²` of the biases under their prior `N(0, σ_s²)` after the last round.
    pub chi2_bias: f64,
    /// Mean `χ²` per kept pose edge after the last round (dimension 3).
    pub chi2_pose_edge: f64,
    /// Levenberg-Marquardt iterations over all rounds.
    pub iterations: usize,
    /// Wall time (seconds).
    pub seconds: f64,
}

impl RefineReport {
    /// The counts and mean `χ²` of a round solved to `solved`: the kept pose edges, then the
    /// range priors, the biases and the surface factors.
    pub(super) fn after_round(
        &mut self,
        round: &Round,
        solved: &Values,
        kept: &[&PoseEdge],
        params: &RefineParams,
    ) -> Result<(), FactorError> {
        self.readings = round.range_keys.len();
        self.surface_factors = round.surfaces.len();
        let mean = |s: f64, n: usize| s / n.max(1) as f64;
        let mut s = 0.0;
        for e in kept {
            s += e.chi2(solved)?;
        }
        self.chi2_pose_edge = mean(s, kept.len());
        // the priors are plain: their error is ½ χ²
        let chi2_of = |range: std::ops::Range<usize>| -> Result<f64, FactorError> {
            let mut s = 0.0;
            for f in range.clone() {
                s += 2.0 * round.graph.get(f).expect("a prior").error(solved)?;
            }
            Ok(mean(s, range.len()))
        };
        let nr = round.range_keys.len();
        self.chi2_prior = chi2_of(kept.len()..kept.len() + nr)?;
        let ss = params.readings.noise.sigma_surface;
        let mut s = 0.0;
        for &b in &round.biases {
            s += (solved.get::<SurfaceBias>(b)?.0 / ss).powi(2);
        }
        self.chi2_bias = mean(s, round.biases.len());
        self.biases = round.biases.len();
        let mut s = 0.0;
        for (f, sigma) in &round.surfaces {
            s += (f.distance_at(solved)? / sigma).powi(2);
        }
        self.chi2_surface = mean(s, round.surfaces.len());
        Ok(())
    }

    /// The refined ranges' RMS and largest change from the measured ones.
    pub(super) fn range_changes(&mut self, ranges: &[Vec<f64>], measured: &[Vec<f64>]) {
        let (mut sq, mut count) = (0.0, 0usize);
        for (r, z) in ranges.iter().zip(measured) {
            for (a, b) in r.iter().zip(z) {
                let d = (a - b).abs();
                sq += d * d;
                count += (d > 0.0) as usize;
                self.max_range_change = self.max_range_change.max(d);
            }
        }
        self.rms_range_change = (sq / count.max(1) as f64).sqrt();
    }
}
