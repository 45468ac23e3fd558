//! Loop closure: recognising a place seen before, and the relative pose that ties the two visits.
//!
//! A loop closure is a relative-pose measurement between the current keyframe and an earlier one
//! that the sequential matches do not connect. This module holds its parts; the pipeline that
//! runs them per keyframe is the application's (`flatsam::slam`).
//!
//! 1. **Candidates from geometry**: earlier keyframes the current one may see, judged on the
//!    predicted relative pose and its covariance ([`gate`]): the squared Mahalanobis distance from
//!    the predicted translation to a disc of radius `overlap_radius` (within which two scans share
//!    most of a scene) must be within a χ² quantile, and the predicted distance below a cap.
//! 2. **Candidates from appearance** (Deray et al.): interest points with rotation-invariant
//!    descriptors ([`keypoints`]), quantised into the words of a [`Vocabulary`] trained offline;
//!    a tf-idf [`Database`] with pose-graph adjacency gives the `n` most similar earlier keyframes
//!    ([`bow`]); the order of the words along both scans is checked by a forward-only HMM and its
//!    Viterbi path ([`word_order`]); matched interest points give an initial relative pose
//!    ([`alignment`]).
//! 3. **Verification** ([`Verifier`]): from the candidate's initial pose and a search window large
//!    enough for its uncertainty, an exact branch-and-bound correlative search ([`search`]) of the
//!    current scan in the likelihood field of the candidate's neighbourhood ([`LikelihoodGrid`]),
//!    accepted on its score and on the absence of a second, distant pose scoring nearly as well;
//!    then a scan match (WLSM or ICP) from that pose gives the measurement and its covariance.
//! 4. **Consistency**: with the graph — the measurement's Mahalanobis distance to the prediction —
//!    and among closures ([`consistency`], pairwise consistency maximisation). Each accepted closure
//!    becomes a [`LoopClosureFactor`], robust by default.

pub mod alignment;
pub mod bow;
pub mod consistency;
mod factor;
mod grid;
pub mod keypoints;
pub mod search;
mod verify;
pub mod vocabulary;
pub mod word_order;

pub use bow::Database;
pub use consistency::{ConsistencySet, Uncertain};
pub use factor::LoopClosureFactor;
pub use grid::LikelihoodGrid;
pub use keypoints::{Keypoint, KeypointParams};
pub use verify::{gate, Candidate, GateParams, Rejection, Verification, Verifier, VerifyParams};
pub use vocabulary::{Vocabulary, VocabularyParams};

use crate::Pose2;
use nalgebra::Matrix3;

/// Where a candidate came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum CandidateSource {
    /// The estimate and its uncertainty.
    Geometric,
    /// The bag-of-words database and the word-order check.
    Appearance,
    /// Both.
    Both,
}

impl CandidateSource {
    /// Every source, in the order reports list them.
    pub const ALL: [CandidateSource; 3] = [
        CandidateSource::Geometric,
        CandidateSource::Appearance,
        CandidateSource::Both,
    ];
    /// The source named `name` ([`CandidateSource::as_str`]), if any.
    pub fn from_name(name: &str) -> Option<CandidateSource> {
        Self::ALL.into_iter().find(|s| s.as_str() == name)
    }
    /// The name used in reports.
    pub fn as_str(&self) -> &'static str {
        match self {
            CandidateSource::Geometric => "geometric",
            CandidateSource::Appearance => "appearance",
            CandidateSource::Both => "both",
        }
    }
    /// Whether the source includes geometry.
    pub fn geometric(&self) -> bool {
        matches!(self, CandidateSource::Geometric | CandidateSource::Both)
    }
    /// Whether the source includes appearance.
    pub fn appearance(&self) -> bool {
        matches!(self, CandidateSource::Appearance | CandidateSource::Both)
    }
}

/// A verified loop closure: the motion from the earlier keyframe to the current one, measured by
/// matching their scans.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopClosure {
    /// The earlier keyframe (its index among the keyframes).
    pub reference: usize,
    /// The current keyframe.
    pub current: usize,
    /// `x_reference⁻¹ x_current` (robot frames).
    pub measured: Pose2,
    /// Its covariance in the right tangent of `measured`.
    pub covariance: Matrix3<f64>,
    /// The correlative search's score, in `[0, 1]`.
    pub score: f64,
    /// Where the candidate came from.
    pub source: CandidateSource,
}

/// What can go wrong in loop closure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LoopClosureError {
    /// A parameter out of range.
    #[error("invalid loop-closure parameter: {0}")]
    InvalidParameter(String),
    /// A vocabulary that cannot be trained or read.
    #[error("vocabulary: {0}")]
    Vocabulary(String),
    /// The scan matcher failed.
    #[error(transparent)]
    ScanMatch(#[from] crate::scan_match::ScanMatchError),
}
