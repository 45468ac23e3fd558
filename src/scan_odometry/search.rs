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

use flatsam_factors::loop_closure::search::{
    branch_and_bound, log_likelihood_at, search_points, Window,
};
use flatsam_factors::loop_closure::{LikelihoodGrid, Verifier};
use flatsam_factors::scan_match::{MatchResult, PreparedScan, ScanMatchError, ScanMatcher};
use flatsam_factors::Pose2;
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
        }
    }
}

/// Match `current` against `reference` from `guess` (sensor frames, with covariance `cov`), and
/// from the best pose of a global search around it; the more probable refined match (see the
/// module notes). Fails only when both refinements fail.
pub fn match_with_search(
    matcher: &dyn ScanMatcher,
    params: &FrontSearchParams,
    reference: &PreparedScan,
    current: &PreparedScan,
    guess: &Pose2,
    cov: &Matrix3<f64>,
) -> Result<MatchResult, ScanMatchError> {
    let local = matcher.match_scans(reference, current, guess);
    let polylines = Verifier::polylines(reference, &Pose2::identity());
    let Some(grid) = LikelihoodGrid::from_polylines(
        &polylines,
        params.resolution,
        params.kernel_width,
        params.max_window.0,
        params.depth.max(1),
    ) else {
        return local;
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
    let Some(best) = branch_and_bound(&grid, &points, &window, 0.0, None) else {
        return local;
    };
    let searched = matcher.match_scans(reference, current, &best.pose);
    match (local, searched) {
        (Ok(a), Ok(b)) => {
            let info = cov.try_inverse().unwrap_or_else(Matrix3::zeros);
            let log_posterior = |m: &MatchResult| {
                let e = guess.between(&m.delta).log();
                log_likelihood_at(&grid, &points, &m.delta, params.outlier_floor)
                    - 0.5 * e.dot(&(info * e))
            };
            Ok(if log_posterior(&b) > log_posterior(&a) {
                b
            } else {
                a
            })
        }
        (Ok(a), Err(_)) => Ok(a),
        (Err(_), Ok(b)) => Ok(b),
        (Err(e), Err(_)) => Err(e),
    }
}
