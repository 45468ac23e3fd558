//! What the loop-closure queries found and refused: counts per source, the verified closures and
//! the rejected candidates.

use flatsam_factors::loop_closure::{CandidateSource, LoopClosure, Rejection};
use std::collections::BTreeMap;

/// Counts of the query, by source.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SourceCounts {
    /// Candidates that passed the gate (geometry) or the word-order check (appearance).
    pub candidates: usize,
    /// Candidates verified (the best few per keyframe).
    pub verified: usize,
    /// Verified candidates that gave a closure.
    pub closures: usize,
    /// Closures accepted as consistent (they entered the graph).
    pub accepted: usize,
}

/// What became of the candidates.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct LoopCounts {
    /// Candidates from geometry alone.
    pub geometric: SourceCounts,
    /// Candidates from appearance alone.
    pub appearance: SourceCounts,
    /// Candidates found by both.
    pub both: SourceCounts,
    /// Rejections by reason.
    pub rejected: BTreeMap<&'static str, usize>,
    /// Keyframes whose scan had too few words to look up.
    pub few_words: usize,
    /// Appearance closures the joint marginal could not judge (the graph's factorisation
    /// failed), kept on the prediction's test alone.
    pub marginal_unavailable: usize,
    /// Seconds spent finding candidates (projection, gate, database, word order).
    pub candidate_seconds: f64,
    /// Seconds spent building likelihood fields.
    pub grid_seconds: f64,
    /// Seconds spent verifying (wall clock, the candidates of a keyframe in parallel).
    pub verify_seconds: f64,
    /// Seconds spent judging consistency among closures.
    pub consistency_seconds: f64,
}

impl LoopCounts {
    pub(crate) fn source(&mut self, s: CandidateSource) -> &mut SourceCounts {
        match s {
            CandidateSource::Geometric => &mut self.geometric,
            CandidateSource::Appearance => &mut self.appearance,
            CandidateSource::Both => &mut self.both,
        }
    }
}

pub(crate) fn rejection_name(r: &Rejection) -> &'static str {
    match r {
        Rejection::NoPose => "no_pose",
        Rejection::Ambiguous { .. } => "ambiguous",
        Rejection::Match(_) => "match_failed",
        Rejection::Diverged => "diverged",
        Rejection::LowOverlap(_) => "low_overlap",
        Rejection::Inconsistent(_) => "inconsistent_with_graph",
        Rejection::InconsistentWithMarginal(_) => "inconsistent_with_marginal",
    }
}

/// A verified closure and what became of it.
#[derive(Clone, Debug, PartialEq)]
pub struct ClosureRecord {
    /// The closure.
    pub closure: LoopClosure,
    /// It entered the graph.
    pub added: bool,
    /// ... and the final solve dropped it again ([`super::Pruned`]).
    pub pruned: bool,
    /// Squared Mahalanobis distance from the graph's prediction.
    pub prediction_chi2: f64,
}

/// A candidate the verification refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RejectionRecord {
    /// The earlier keyframe.
    pub reference: usize,
    /// The current keyframe.
    pub current: usize,
    /// Where the candidate came from.
    pub source: CandidateSource,
    /// Why (the names of [`LoopCounts::rejected`]).
    pub reason: &'static str,
}
