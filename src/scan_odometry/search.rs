//! A global search behind each consecutive match.
//!
//! A local matcher (WLSM, ICP) converges to the basin its guess lies in. Where the robot turns
//! quickly, or the odometry slips, the guess can lie in a wrong basin: the match then lands a few
//! degrees or decimetres off, agrees with itself (small residuals, a confident covariance), and
//! bends the map. So the reference scan's surfaces become a likelihood field, and branch and
//! bound (Olson 2009; Hess et al. 2016, as the loop closures use it) finds the pose of the current
//! scan's points that scores best over a window around the odometry's guess, sized by the
//! odometry's covariance (`window_sigmas` standard deviations, clamped). The local matcher then
//! refines from that pose too, and of the two refined matches the more probable is kept: the
//! scan's log-likelihood in the field (a likelihood-field model, one point per cell, with a
//! floor for readings the reference does not explain) plus the odometry's log-prior, `−½ d²`
//! with `d²` the squared Mahalanobis distance from the guess. Neither alone will do: the field
//! alone, in a corridor, prefers the poses that keep more of the scan inside the reference's
//! field, so too short a step (on ACES, 6 of the 28 consecutive matches where the two differ
//! took a step 0.2–0.6 m shorter than the odometry's, against it); the prior alone keeps a local
//! match that stuck near the guess in a wrong basin.
//!
//! The same posterior, at the guess itself (no prior cost there), tells a wheel slip from a wrong
//! match when the kept match disagrees with the odometry ([`SearchedMatch::evidence`]): after a
//! slip the odometry's pose leaves most of the scan off the reference's surfaces, and the match
//! that puts it back gains far more likelihood than its distance from the odometry costs; a
//! match that slid along a corridor or turned into a wrong basin fits no better than the
//! odometry's pose, and its distance from it makes its evidence negative.
//!
//! **Lost.** Where the odometry says nothing of a step (a gap in the log: the robot turned in
//! place with no wheel reading between the two scans, 80° on the log rebuilt from Seattle's
//! corrected log), the true pose lies outside any window the odometry's covariance sets, and
//! neither the guess nor the best pose in the window puts much of the scan on the reference's
//! surfaces. When both explain less than [`RecoveryParams::lost_score`] of it (the mean field value
//! at its points), the search runs again over a window that ignores the odometry's heading
//! (`±π`), and its best pose is taken as the loop closures take theirs, without a prior and under
//! their tests ([`RecoveryParams::tests`]): when it explains at least `min_score` of the scan, no
//! pose farther than `ambiguity_radius` from it scores `ambiguity` times as much, and the local
//! matcher refines it without moving far and pairs `min_overlap` of the scan
//! ([`SearchedMatch::recovered`]).
//!
//! The window's best pose can fit passably in a wrong basin even so: in a room of square walls, a
//! scan turned 80° from a guess that explains 3% of it found a pose turned 10° that explained
//! 36%. So where the guess alone explains less than [`RecoveryParams::lost_guess_score`] of the
//! scan (the odometry has lost the step whatever the window found), the wide search runs too,
//! and overrules the window's match when its pose lies beyond the ambiguity radius from it and
//! the window's match explains less than `ambiguity` times what it does (80° and 52% there). A
//! recovered step has no odometry edge in the graphs ([`super::Link::odometry_edge`]): the
//! odometry missed it.

use flatsam_factors::loop_closure::search::{
    branch_and_bound, log_likelihood_at, mean_field_at, search_points, Window,
};
use flatsam_factors::loop_closure::{LikelihoodGrid, Verifier, VerifyParams};
use flatsam_factors::scan_match::{MatchResult, PreparedScan, ScanMatchError, ScanMatcher};
use flatsam_factors::{Point2, Pose2};
use nalgebra::Matrix3;

/// The global search behind consecutive matches.
#[derive(Clone, Debug, PartialEq)]
pub struct FrontSearchParams {
    /// Cell size of the likelihood field (metres).
    pub resolution: f64,
    /// Width of the field's kernel (metres).
    pub kernel_width: f64,
    /// Levels of the branch-and-bound stack.
    pub depth: usize,
    /// The window covers this many standard deviations of the odometry ...
    pub window_sigmas: f64,
    /// ... but at least this much (metres, radians) ...
    pub min_window: (f64, f64),
    /// ... and at most this much.
    pub max_window: (f64, f64),
    /// Points farther than this from the sensor (metres) are left out of the search.
    pub max_range: f64,
    /// The likelihood of a point the reference's field does not explain, in `(0, 1]`.
    pub outlier_floor: f64,
    /// The wide search where the odometry's guess and the window's best both fit badly (see the
    /// module notes); `None`: never.
    pub recovery: Option<RecoveryParams>,
    /// Also refine the search's best pose as a near start ([`ScanMatcher::refine_scans`]: the
    /// gate at its final size, no rotation search), a third candidate for the posterior where
    /// the scans prefer it to the odometry's own pose. Off by default. On the log rebuilt from
    /// MIT-CSAIL's corrected log (a scan a metre), the wide refinements moved search poses that
    /// were right to within 0.05 m and 1° by 0.4–1.8 m or 10–60° (13 of its consecutive
    /// matches were dropped, several more kept wrong); with this on, the consecutive matches
    /// come out right. Over the logs rebuilt from the corrected logs (`cargo bench --bench slam
    /// -- derived`, with `LoopParams::doubt_chi2` at 11.34 against both off) the revisits improve
    /// on Acapulco (0.120 → 0.099 m, and 0.976 → 0.097 at `surface=0.0147`), ACES (0.064 →
    /// 0.047), MIT-CSAIL (0.100 → 0.057), Intel (0.055 → 0.040; 0.253 → 0.040) and the infinite
    /// corridor (0.108 → 0.083), and worsen on Freiburg campus (0.170 → 0.419; over three
    /// surface errors 0.192 → 0.212 on average, unsteady either way); the raw ACES relations go
    /// 0.0360 → 0.0346 m, Intel and MIT-CSAIL stay (0.039, 0.044 → 0.043 m; MIT-CSAIL got worse,
    /// 0.047 → 0.062, until `ScanOdometryParams::bridge_stale_odometry` kept its stalls' matches).
    /// Off because of a log with no reference: on the DP-SLAM `loop5` log, 7 of its 113
    /// consecutive matches are then dropped (none without), and its loop (keyframes 6 and
    /// 109–111) is no longer closed. The cause is the odometry calibration: with the near
    /// matches its translation scale falls from 38.9 to 0.48 (a median over pairs of which many
    /// are turns in place, whose χ² hardly depends on it). The gate, which takes the scales
    /// alone (`OdometryCalibration::scales_only`), then drops the matches of six turns in place
    /// (odometry translation 0, 18–35°; d² 110–371), and the keyframe graph's covariance
    /// shrinks until the start (keyframes 0–6) is no longer a geometric candidate of the end
    /// (keyframes 100–113) at all; without the option the closures there are found at a
    /// prediction χ² of 48–56. Keeping the per-turn translation deviation in the gate keeps
    /// those matches but not the candidates; fitting the scales on the straighter half of the
    /// pairs, or estimating the laser's mounting from the matches, loses the loop without the
    /// option too.
    pub near_refinement: bool,
}

/// The wide search of a lost step (module notes, **Lost**).
#[derive(Clone, Debug, PartialEq)]
pub struct RecoveryParams {
    /// A step is lost when the guess and the window's best pose both score below this (mean
    /// field value at the scan's points, in `[0, 1]`).
    pub lost_score: f64,
    /// Half-widths of the wide window around the guess (metres, radians).
    pub window: (f64, f64),
    /// The tests of its best pose: those of a loop closure's, `min_score`, `ambiguity_radius`,
    /// `ambiguity`, `max_refinement` and `min_overlap` (the rest of the struct sets the
    /// closures' windows and field, and is not read here).
    pub tests: VerifyParams,
    /// The odometry's guess alone is lost when the reference explains less than this of the scan
    /// there (mean field value). Then the wide search runs too, and may overrule the window's
    /// match (module notes); and a scan that the last keyframe's scan explains below this where
    /// the odometry puts it becomes a keyframe, so that a motion the odometry missed is a step
    /// of its own (see `select_keyframes`'s notes in the module source).
    pub lost_guess_score: f64,
}

impl Default for RecoveryParams {
    /// Lost below 0.3; a window of ±1 m and ±180°; the loop closures' tests (score 0.45,
    /// ambiguity 0.85 beyond 0.5 m or 10°, refinement within 0.15 m and 2°, overlap 0.4).
    /// On the bundled logs 1 (ACES), 5 (Intel) and 9 (MIT-CSAIL) of the consecutive matches
    /// fit below 0.3, so the wide search costs little. Scans lost below 0.1 at the guess (and found
    /// by the wide search) added 6, 7 and 24 keyframes to those logs' 700, 1707 and 675.
    fn default() -> Self {
        RecoveryParams {
            lost_score: 0.3,
            window: (1.0, std::f64::consts::PI),
            tests: VerifyParams::default(),
            lost_guess_score: 0.1,
        }
    }
}

impl Default for FrontSearchParams {
    /// The loop closures' field (5 cm cells and kernel), a window of 3σ of the odometry, at
    /// least 0.2 m and 10°, at most 0.5 m and 25°; a point's likelihood at least 0.1.
    fn default() -> Self {
        FrontSearchParams {
            resolution: 0.05,
            kernel_width: 0.05,
            depth: 5,
            window_sigmas: 3.0,
            min_window: (0.2, 10f64.to_radians()),
            max_window: (0.5, 25f64.to_radians()),
            max_range: 15.0,
            outlier_floor: 0.1,
            recovery: Some(RecoveryParams::default()),
            near_refinement: false,
        }
    }
}

/// A match from [`match_with_search`].
#[derive(Clone, Debug)]
pub struct SearchedMatch {
    /// The more probable of the two refined matches.
    pub result: MatchResult,
    /// Its log-posterior over the guess's own: `ℓ(δ) − ½ d²(δ) − ℓ(guess)`, with `ℓ` the scan's
    /// log-likelihood in the reference's field and `d²` the squared Mahalanobis distance from
    /// the guess. Positive when the scans' evidence for the match outweighs the odometry's
    /// doubt about it (a wheel slip the match corrects); `None` when the field could not be
    /// built.
    pub evidence: Option<f64>,
    /// The step was lost and the wide search found the match ([`RecoveryParams`]); its evidence
    /// is then the log-likelihood's gain over the guess alone (the odometry, which missed the
    /// step, has no say).
    pub recovered: bool,
}

/// Match `current` against `reference` from `guess` (sensor frames, with covariance `cov`), and
/// from the best pose of a global search around it; the more probable refined match (see the
/// module notes), with its evidence over the guess. Fails only when every refinement fails.
pub fn match_with_search(
    matcher: &dyn ScanMatcher,
    params: &FrontSearchParams,
    reference: &PreparedScan,
    current: &PreparedScan,
    guess: &Pose2,
    cov: &Matrix3<f64>,
) -> Result<SearchedMatch, ScanMatchError> {
    let local = matcher.match_scans(reference, current, guess);
    let polylines = Verifier::polylines(reference, &Pose2::identity());
    let Some(grid) = LikelihoodGrid::from_polylines(
        &polylines,
        params.resolution,
        params.kernel_width,
        params.max_window.0,
        params.depth.max(1),
    ) else {
        return local.map(|result| SearchedMatch {
            result,
            evidence: None,
            recovered: false,
        });
    };
    let points = search_points(
        current.points().iter().copied(),
        params.resolution,
        params.max_range,
    );
    let window = Window::covering(
        *guess,
        cov,
        params.window_sigmas,
        params.min_window,
        params.max_window,
    );
    let best = branch_and_bound(&grid, &points, &window, 0.0, None).map(|b| b.pose);
    let info = cov.try_inverse().unwrap_or_else(Matrix3::zeros);
    let posterior = |m: &MatchResult| {
        let e = guess.between(&m.delta).log();
        log_likelihood_at(&grid, &points, &m.delta, params.outlier_floor) - 0.5 * e.dot(&(info * e))
    };
    let at_guess = log_likelihood_at(&grid, &points, guess, params.outlier_floor);
    let scored = |r: Result<MatchResult, ScanMatchError>| r.map(|m| (posterior(&m), m));
    let mut tries = vec![scored(local)];
    if let Some(b) = &best {
        tries.push(scored(matcher.match_scans(reference, current, b)));
        if params.near_refinement {
            // a candidate only where the scans prefer it to the odometry's own pose
            let near = scored(matcher.refine_scans(reference, current, b)).ok();
            tries.extend(near.filter(|(p, _)| *p > at_guess).map(Ok));
        }
    }
    let (log_posterior, result) = most_probable(tries)?;
    let scans = (reference, current);
    let found = params
        .recovery
        .as_ref()
        .and_then(|recovery| recovered(matcher, recovery, (&grid, &points), scans, guess, &result));
    if let Some(m) = found {
        let gain = log_likelihood_at(&grid, &points, &m.delta, params.outlier_floor);
        return Ok(SearchedMatch {
            evidence: Some(gain - at_guess),
            result: m,
            recovered: true,
        });
    }
    Ok(SearchedMatch {
        evidence: Some(log_posterior - at_guess),
        result,
        recovered: false,
    })
}

/// The most probable of the refined matches `tries` (each with its log-posterior; the first of
/// equals), or the first one's error when they all failed.
fn most_probable(
    tries: Vec<Result<(f64, MatchResult), ScanMatchError>>,
) -> Result<(f64, MatchResult), ScanMatchError> {
    let mut chosen: Option<(f64, MatchResult)> = None;
    let mut first_error = None;
    for t in tries {
        match t {
            Ok(c) if chosen.as_ref().is_none_or(|b| c.0 > b.0) => chosen = Some(c),
            Ok(_) => {}
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    match (chosen, first_error) {
        (Some(c), _) => Ok(c),
        (None, Some(e)) => Err(e),
        (None, None) => Err(ScanMatchError::InvalidParameter(
            "no match was tried".into(),
        )),
    }
}

/// The match of a lost step (module notes, **Lost**), or `None`: where the guess and the
/// window's match both fit badly, the wide search's match when its tests pass; where only the
/// guess does, that match only when it lies beyond the ambiguity radius from the window's and
/// explains clearly more of the scan.
fn recovered(
    matcher: &dyn ScanMatcher,
    recovery: &RecoveryParams,
    (grid, points): (&LikelihoodGrid, &[Point2]),
    (reference, current): (&PreparedScan, &PreparedScan),
    guess: &Pose2,
    window_match: &MatchResult,
) -> Option<MatchResult> {
    let fit = |pose: &Pose2| mean_field_at(grid, points, pose);
    let (found, at) = (fit(&window_match.delta), fit(guess));
    let lost = found.max(at) < recovery.lost_score;
    if !lost && at >= recovery.lost_guess_score {
        return None;
    }
    let m = recover(matcher, recovery, grid, points, reference, current, guess)?;
    let t = &recovery.tests;
    let apart = window_match.delta.between(&m.delta);
    let far = apart.t.norm() > t.ambiguity_radius.0 || apart.theta().abs() > t.ambiguity_radius.1;
    (lost || (far && found < t.ambiguity * fit(&m.delta))).then_some(m)
}

/// The wide search of a lost step and its tests (module notes, **Lost**): the refined match, or
/// `None` when a test refuses it.
fn recover(
    matcher: &dyn ScanMatcher,
    params: &RecoveryParams,
    grid: &LikelihoodGrid,
    points: &[Point2],
    reference: &PreparedScan,
    current: &PreparedScan,
    guess: &Pose2,
) -> Option<MatchResult> {
    let window = Window {
        center: *guess,
        linear: params.window.0,
        angular: params.window.1,
    };
    let t = &params.tests;
    let (best, second) = t.search(grid, points, &window)?;
    if second.is_some() {
        return None;
    }
    t.refine(matcher, reference, current, &best.pose).ok()
}
