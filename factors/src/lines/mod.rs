//! Line landmarks: segments with covariance from the raw readings, association, merging.
//!
//! The plugin turns an ordered laser scan into [`LineSegment`]s (a [`LineExtractor`]), keeps
//! them as landmarks in the world frame ([`LineMap`]), and ties poses to landmarks with the
//! [`PoseLineFactor`](crate::PoseLineFactor) of [`pose_line`](crate::pose_line::pose_line).
//!
//! ## Extraction
//!
//! The valid readings are cut into runs where consecutive points lie farther apart than
//! `max(max_gap, gap_beams · r Δφ)`: a line never spans a gap. Within a run a reading belongs to
//! a line when its distance from it is at most `max(split_distance, k σ_n)`, `σ_n² = nᵀ C n`, the
//! reading's variance along the normal, with `C = σ_d² b bᵀ + d² σ_φ² b⊥ b⊥ᵀ` (see
//! [`RangeBearingNoise`](crate::scan_match::RangeBearingNoise)).
//! - [`SplitAndMerge`] splits a run at the reading farthest from the chord between its ends until
//!   every reading is within tolerance (the reading at a split, a corner or an outlier, goes to
//!   neither side), then merges neighbours whose joint fit holds.
//! - [`Incremental`] grows a line reading by reading (Garulli et al.'s segmentation), skipping
//!   fewer than `max_misses` readings off it in a row.
//!
//! ## The fit and its covariance
//!
//! [`fit_line`] minimises `Σ w_i (n(α)·p_i − ρ)²` with `w_i = 1/σ_n,i²` (Pfister's weighted fit).
//! Its covariance comes from the readings' through the stationarity conditions (the implicit
//! function theorem; Garulli et al.'s appendix for the unweighted case), plus that of the surface
//! error ([`surface_covariance`]): an offset and a tilt shared by the readings of one surface,
//! which no number of readings averages out. The ends are the extreme readings projected on the line; each end's position
//! along it is uncertain by a reading spacing (the surface ends somewhere before the next beam).
//!
//! ## Association and the map
//!
//! [`compare`] holds Pfister's tests for a pair of segments, in the frame at the new segment's
//! midpoint (so `ρ`'s variance is the uncertainty across the line there, not a lever arm from the
//! world's origin):
//! - the χ² gate `dᵀ (P_a + P_b)⁻¹ d ≤ χ²₂` on `d = (Δα, Δρ)`;
//! - the overlap test: the gap between the extents along the line over the facing ends'
//!   variances, `≤ χ²₁` (two aligned walls across a corridor are two landmarks);
//! - the probabilistic confidence test: the chance that a random line within the sensor's range
//!   passes the gate, `(Δ̄α / 2π) (Δ̄ρ / 2 d_max)` with `Δ̄ = √(χ² P)`, must be small.
//!
//! A segment enters the world frame with the pose's relative uncertainty
//! ([`LineMapParams::pose_sigma`]) added, and goes to the live landmark of least cost; failing
//! that, to a tentative line; failing that, it starts one. A tentative line seen from
//! [`LineMapParams::confirm`] keyframes becomes a landmark (Garulli et al.'s tentative list); one
//! not seen for [`LineMapParams::tentative_life`] keyframes is forgotten. A landmark that passes
//! every test with an older one is merged into it ([`fuse`]: information form on `(α, ρ)`; the
//! ends that pass [`endpoint_chi2`] averaged, the others the union of both extents).

mod extract;
mod fit;
mod map;
mod segment;

pub use extract::{
    surface_covariance, Incremental, LineExtractionParams, LineExtractor, SplitAndMerge,
};
pub use fit::{fit_line, LineFit};
pub use map::{
    compare, endpoint_chi2, fuse, overlap_chi2, LineCounts, LineEvent, LineLandmark, LineMap,
    LineMapParams, Refusal,
};
pub use segment::{difference_with_covariance, line_difference, position_along, LineSegment};

/// What the line plugin can refuse.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum LinesError {
    /// A parameter out of range.
    #[error("invalid line parameter: {0}")]
    InvalidParameter(String),
}
