//! The loop closures' parameters: where candidates come from, how they are verified and judged.

use flatsam_factors::loop_closure::keypoints::KeypointParams;
use flatsam_factors::loop_closure::{GateParams, VerifyParams};

/// Candidates from appearance.
#[derive(Clone, Debug, PartialEq)]
pub struct AppearanceParams {
    /// Interest points and descriptors.
    pub keypoints: KeypointParams,
    /// The most similar documents the database returns.
    pub top: usize,
    /// A scan with fewer words is not looked up.
    pub min_words: usize,
    /// Least `g` (3.9) of the word-order check.
    pub min_order_score: f64,
    /// Least matched interest points in order, and least inliers of the alignment.
    pub min_matches: usize,
    /// Inlier distance of the alignment (metres).
    pub tolerance: f64,
    /// The verification window around the aligned pose (metres, radians).
    pub window: (f64, f64),
}

impl Default for AppearanceParams {
    fn default() -> Self {
        AppearanceParams {
            keypoints: KeypointParams::default(),
            top: 5,
            min_words: 4,
            min_order_score: 0.1,
            min_matches: 3,
            tolerance: 0.2,
            window: (0.6, 15f64.to_radians()),
        }
    }
}

/// How loop closures are found and accepted.
#[derive(Clone, Debug, PartialEq)]
pub struct LoopParams {
    /// Look for candidates from the estimate and its uncertainty.
    pub geometric: bool,
    /// Which keyframes the current one may see.
    pub gate: GateParams,
    /// Verification.
    pub verify: VerifyParams,
    /// Appearance, when a vocabulary is given.
    pub appearance: AppearanceParams,
    /// Keyframes this close in sequence to the current one are never candidates: they are
    /// matched in sequence already.
    pub recent: usize,
    /// Verifications per keyframe at most (the best candidates first).
    pub max_candidates: usize,
    /// Candidates chosen for verification are more than this many keyframes apart (a candidate
    /// next to a better one would verify the same piece of map again); 0 keeps the best ones
    /// whatever their places.
    pub candidate_separation: usize,
    /// The likelihood field of a candidate holds its scan and those of this many keyframes on
    /// either side of it.
    pub neighbourhood: usize,
    /// The accepted match is refined once more against the candidate's scan joined with those of
    /// this many keyframes on either side (0: not at all; see [`Verifier::verify_with_map`](flatsam_factors::loop_closure::Verifier::verify_with_map)).
    pub refine_local_map: usize,
    /// Two closures are consistent when the cycle they close with the sequential chain is within
    /// this χ²₃ quantile (11.34: 99%).
    pub consistency_chi2: f64,
    /// Closures enter the graph once this many are mutually consistent.
    pub min_consistent: usize,
    /// A closure is judged against this many closures before it.
    pub consistency_window: usize,
    /// A closure whose candidate came from appearance alone is refused when its measurement's
    /// squared Mahalanobis distance from the joint estimate of its two keyframes exceeds this
    /// (∞: no such test). The verification's prediction
    /// ([`VerifyParams::max_appearance_prediction_chi2`](flatsam_factors::loop_closure::VerifyParams::max_appearance_prediction_chi2))
    /// compounds the covariance along the graph's most certain path alone, which is
    /// conservative: in a graph with loops the two keyframes are pinned to each other far more
    /// tightly. The joint marginal of the whole graph, `J Σ Jᵀ` over the two poses' 6 × 6 block
    /// of `H⁻¹` ([`Uncertain::relative`](flatsam_factors::loop_closure::Uncertain::relative)),
    /// counts every loop. Measured: on the simulated floors of `cargo bench --bench closures`
    /// the appearance closures a block's pitch off (which folded the twin and bare floors) lie at
    /// 19,000–102,000 under the marginal (240–880 under the projection, σ 5–15 cm and 0.3–0.5°
    /// with the estimate right to 0.05–0.2 m); the right appearance closures of the logs rebuilt
    /// from corrected logs lie at most at 1,283 (Intel's large loop: the chain before it holds
    /// consecutive matches 10–18° wrong, which no covariance of a consecutive match accounts
    /// for). The bound sits at the geometric middle of that gap.
    pub max_appearance_marginal_chi2: f64,
    /// Paths of the covariance projection stop past this uncertainty (trace of the
    /// translational block, m²).
    pub max_projection: f64,
    /// A link whose scan match and odometry disagree beyond this (squared Mahalanobis distance
    /// under both covariances) is in doubt: one of the two is wrong. A geometric candidate
    /// whose window found no pose is then verified again over the window of a second projection,
    /// in which every edge across a doubtful link carries `δ δᵀ` on its covariance (`δ` the
    /// disagreement). The first verification is unchanged. Off (infinite) by default, with
    /// `FrontSearchParams::near_refinement`, which it serves. With that on, at 11.34 (χ²₃ at
    /// 99%), the log rebuilt from
    /// MIT-CSAIL's corrected log closes its last loop again (revisits 1.16 → 0.057 m; 0.100
    /// with neither), after one consecutive match confidently 20° off the corrected log; the
    /// other rebuilt logs are unchanged.
    pub doubt_chi2: f64,
    /// Likelihood fields kept for reuse.
    pub cache: usize,
    /// The query holds the current scan and those of this many keyframes before it (a larger
    /// piece of the place is more distinctive).
    pub query_keyframes: usize,
}

impl Default for LoopParams {
    fn default() -> Self {
        LoopParams {
            geometric: true,
            gate: GateParams::default(),
            verify: VerifyParams::default(),
            appearance: AppearanceParams::default(),
            recent: 20,
            max_candidates: 6,
            candidate_separation: 3,
            neighbourhood: 3,
            refine_local_map: 1,
            consistency_chi2: 11.34,
            min_consistent: 2,
            consistency_window: 50,
            max_appearance_marginal_chi2: 5000.0,
            max_projection: 400.0,
            doubt_chi2: f64::INFINITY,
            cache: 48,
            query_keyframes: 2,
        }
    }
}
