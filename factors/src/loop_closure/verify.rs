//! Gating candidates, and verifying one: correlative search, ambiguity test, refinement by a scan
//! matcher, agreement with the prediction.

use super::search::{branch_and_bound, SearchResult, Window};
use super::{CandidateSource, LikelihoodGrid, LoopClosure, LoopClosureError, Uncertain};
use crate::scan_match::{MatchResult, PreparedScan, ScanMatchError, ScanMatchFactor, ScanMatcher};
use crate::{Point2, Pose2};

/// Which earlier keyframes the current one may see.
#[derive(Clone, Debug, PartialEq)]
pub struct GateParams {
    /// Two keyframes this close (metres) share most of what they see.
    pub overlap_radius: f64,
    /// χ² quantile (2 degrees of freedom) the distance from the predicted translation to the
    /// overlap disc must be within (9.21: 99%).
    pub chi2: f64,
    /// Candidates predicted farther than this (metres) are not considered.
    pub max_distance: f64,
    /// The sensor's field of view (radians): two poses whose headings differ by more than
    /// `(1 − min_view_overlap) · field_of_view` look at mostly different things (a robot turned
    /// round in a corridor, with a 180° scanner). No constraint for a full circle.
    pub field_of_view: f64,
    /// See `field_of_view`.
    pub min_view_overlap: f64,
}

impl Default for GateParams {
    fn default() -> Self {
        GateParams {
            overlap_radius: 2.0,
            chi2: 9.21,
            max_distance: 10.0,
            field_of_view: 2.0 * std::f64::consts::PI,
            min_view_overlap: 1.0 / 3.0,
        }
    }
}

/// The squared Mahalanobis distance from the predicted translation of `predicted` (the current
/// keyframe in the candidate's frame) to the disc of radius `overlap_radius` about the candidate,
/// if the candidate passes the gate (which also asks that the two poses look the same way, for a
/// sensor that does not see all round).
pub fn gate(predicted: &Uncertain, p: &GateParams) -> Option<f64> {
    let t = predicted.pose.t;
    let d = t.norm();
    if d > p.max_distance {
        return None;
    }
    let max_heading = (1.0 - p.min_view_overlap) * p.field_of_view;
    if max_heading < std::f64::consts::PI && predicted.pose.theta().abs() > max_heading {
        return None;
    }
    let outside = t * (1.0 - p.overlap_radius / d.max(f64::MIN_POSITIVE)).max(0.0);
    let s = predicted.covariance.fixed_view::<2, 2>(0, 0).into_owned();
    let d2 = match s.try_inverse() {
        Some(w) => outside.dot(&(w * outside)),
        None => {
            if outside.norm() == 0.0 {
                0.0
            } else {
                f64::INFINITY
            }
        }
    };
    (d2 <= p.chi2).then_some(d2)
}

/// How a candidate is verified.
#[derive(Clone, Debug, PartialEq)]
pub struct VerifyParams {
    /// Cell size of the likelihood field (metres).
    pub resolution: f64,
    /// Width of the field's kernel (metres).
    pub kernel_width: f64,
    /// Levels of the branch-and-bound stack.
    pub depth: usize,
    /// Least score (mean field value at the scan's points) of a closure.
    pub min_score: f64,
    /// The search window covers this many standard deviations of the prediction ...
    pub window_sigmas: f64,
    /// ... but at least this much (metres, radians) ...
    pub min_window: (f64, f64),
    /// ... and at most this much.
    pub max_window: (f64, f64),
    /// Points farther than this from the sensor (metres) are left out of the search (they set the
    /// rotation step and are few and noisy).
    pub max_range: f64,
    /// A second pose at least this far from the best (metres, radians) scoring at least
    /// `ambiguity` times the best makes the place ambiguous (a corridor, a repeated room).
    pub ambiguity_radius: (f64, f64),
    /// See `ambiguity_radius`.
    pub ambiguity: f64,
    /// The refined pose may move at most this far from the search's (metres, radians).
    pub max_refinement: (f64, f64),
    /// Least fraction of the current scan's points the refining match pairs.
    pub min_overlap: f64,
    /// Squared Mahalanobis distance of the measurement from the prediction (under both
    /// covariances) above which the closure is refused. A test for gross contradictions only (a
    /// place matched turned round, a look-alike room far away): the graph's covariance, compounded
    /// along its sequential edges, leaves out their systematic errors, so after a long drift the
    /// true closures lie well beyond the χ² quantiles (on ACES a tenth of them beyond 500).
    pub max_prediction_chi2: f64,
    /// The same bound for a closure whose candidate came from appearance alone (its search window
    /// set by the interest points' alignment, not by the prediction, so that nothing else bounds
    /// it). In a building of identical offices only the prediction tells a place from its
    /// look-alike: on the simulated floors of `cargo bench --bench closures`, where every block
    /// is a copy of one, appearance closures a block's pitch off (10–16 m, χ² 240–500 with the
    /// estimate right to 0.2 m) entered in pairs and folded the map, 81.6% of 7,508 closures
    /// right; bounded at 100 (the 99.9% quantile of χ²₃, 16.3, with standard deviations up to
    /// 2.5 times too small) all 9,520 were. On the logs rebuilt from corrected logs the
    /// prediction is more overconfident than that: right appearance closures at χ² 185–197 close
    /// Freiburg campus's and Intel's large loops (revisits 0.34 → 1.04 m and 0.054 → 0.25 m
    /// without them). The default keeps `max_prediction_chi2`'s bound: the look-alikes are told
    /// apart after the verification, against the joint marginal of the whole graph, which
    /// counts the loops this single-path prediction leaves out (`flatsam`'s
    /// `LoopParams::max_appearance_marginal_chi2`, with [`Uncertain::relative`]).
    pub max_appearance_prediction_chi2: f64,
}

impl Default for VerifyParams {
    fn default() -> Self {
        VerifyParams {
            resolution: 0.05,
            kernel_width: 0.05,
            depth: 6,
            min_score: 0.45,
            window_sigmas: 3.0,
            min_window: (0.3, 5f64.to_radians()),
            max_window: (4.0, 30f64.to_radians()),
            max_range: 15.0,
            ambiguity_radius: (0.5, 10f64.to_radians()),
            ambiguity: 0.85,
            max_refinement: (0.15, 2f64.to_radians()),
            min_overlap: 0.4,
            max_prediction_chi2: 1000.0,
            max_appearance_prediction_chi2: 1000.0,
        }
    }
}

impl VerifyParams {
    /// The best pose of `points` in `grid` over `window` that scores at least `min_score`, and
    /// the best of the poses beyond `ambiguity_radius` from it that scores at least `ambiguity`
    /// times as much, if one does (the place is then ambiguous); `None` when no pose reaches
    /// `min_score`.
    pub fn search(
        &self,
        grid: &LikelihoodGrid,
        points: &[Point2],
        window: &Window,
    ) -> Option<(SearchResult, Option<SearchResult>)> {
        let best = branch_and_bound(grid, points, window, self.min_score, None)?;
        let exclude = (best.pose, self.ambiguity_radius.0, self.ambiguity_radius.1);
        let floor = self.ambiguity * best.score;
        let second = branch_and_bound(grid, points, window, floor, Some(exclude));
        Some((best, second))
    }

    /// Is `moved` (a refinement's step from the pose it started at) within `max_refinement`?
    pub fn within_refinement(&self, moved: &Pose2) -> bool {
        moved.t.norm() <= self.max_refinement.0 && moved.theta().abs() <= self.max_refinement.1
    }

    /// The search's best pose refined by `matcher` (sensor frames), accepted when the refinement
    /// stays within `max_refinement` of it and pairs at least `min_overlap` of the scan.
    pub fn refine(
        &self,
        matcher: &dyn ScanMatcher,
        reference: &PreparedScan,
        current: &PreparedScan,
        best: &Pose2,
    ) -> Result<MatchResult, Rejection> {
        let m = matcher
            .match_scans(reference, current, best)
            .map_err(Rejection::Match)?;
        if !self.within_refinement(&best.between(&m.delta)) {
            return Err(Rejection::Diverged);
        }
        if m.overlap < self.min_overlap {
            return Err(Rejection::LowOverlap(m.overlap));
        }
        Ok(m)
    }
}

/// A candidate for verification.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// The earlier keyframe.
    pub reference: usize,
    /// The current keyframe.
    pub current: usize,
    /// The current keyframe in the reference's robot frame as the graph predicts it, with its
    /// uncertainty: the measurement must agree with it.
    pub prior: Uncertain,
    /// Where to search instead of the prediction, and how far (metres, radians): the pose from
    /// matched interest points, for a candidate from appearance.
    pub initial: Option<(Pose2, f64, f64)>,
    /// Where it came from.
    pub source: CandidateSource,
}

/// Why a candidate was not accepted.
#[derive(Clone, Debug, PartialEq)]
pub enum Rejection {
    /// No pose in the window reached the least score.
    NoPose,
    /// Another pose far from the best scored nearly as well.
    Ambiguous {
        /// The best score.
        best: f64,
        /// The best score far from it.
        second: f64,
    },
    /// The refining scan match failed.
    Match(ScanMatchError),
    /// The refining match moved far from the search's pose.
    Diverged,
    /// The refining match paired too few points.
    LowOverlap(f64),
    /// The measurement disagrees with the prediction (squared Mahalanobis distance).
    Inconsistent(f64),
    /// The measurement disagrees with the joint estimate of its two keyframes, every loop of
    /// the graph counted (squared Mahalanobis distance; see [`Uncertain::relative`]).
    InconsistentWithMarginal(f64),
}

/// A verified candidate.
#[derive(Clone, Debug, PartialEq)]
pub struct Verification {
    /// The closure.
    pub closure: LoopClosure,
    /// The second-best distant score (0 when none reached the ambiguity level).
    pub second_score: f64,
    /// Branch-and-bound nodes evaluated.
    pub nodes: usize,
    /// Squared Mahalanobis distance of the measurement from the prediction.
    pub prediction_chi2: f64,
}

/// Verifies candidates (see the module notes).
pub struct Verifier {
    params: VerifyParams,
    matcher: Box<dyn ScanMatcher>,
}

impl Verifier {
    /// A verifier refining with `matcher`.
    pub fn try_new(
        params: VerifyParams,
        matcher: Box<dyn ScanMatcher>,
    ) -> Result<Self, LoopClosureError> {
        let ok = params.resolution > 0.0
            && params.kernel_width > 0.0
            && params.depth >= 1
            && params.depth <= 12
            && (0.0..=1.0).contains(&params.min_score)
            && params.min_window.0 > 0.0
            && params.min_window.0 <= params.max_window.0
            && params.min_window.1 >= 0.0
            && params.min_window.1 <= params.max_window.1
            && params.max_range > 0.0;
        if !ok {
            return Err(LoopClosureError::InvalidParameter(format!("{params:?}")));
        }
        Ok(Verifier { params, matcher })
    }
    /// The parameters.
    pub fn params(&self) -> &VerifyParams {
        &self.params
    }

    /// The likelihood field of a reference neighbourhood: the surfaces its scans saw, as
    /// polylines in the reference sensor frame.
    pub fn grid(&self, polylines: &[Vec<Point2>]) -> Option<LikelihoodGrid> {
        let p = &self.params;
        LikelihoodGrid::from_polylines(polylines, p.resolution, p.kernel_width, 0.0, p.depth)
    }

    /// The polylines of a scan's surfaces: its neighbouring points joined, within each run of
    /// points without a gap ([`PreparedScan::segment`]), moved by `to`.
    pub fn polylines(scan: &PreparedScan, to: &Pose2) -> Vec<Vec<Point2>> {
        let mut out: Vec<Vec<Point2>> = Vec::new();
        for k in 0..scan.len() {
            let p = to.transform_from(scan.point(k));
            match out.last_mut() {
                Some(line) if k > 0 && scan.segment(k) == scan.segment(k - 1) => line.push(p),
                _ => out.push(vec![p]),
            }
        }
        out
    }

    /// The points the search uses: those of `points` (in the current sensor frame) within
    /// `max_range`, one per grid cell.
    pub fn search_points(&self, points: impl Iterator<Item = Point2>) -> Vec<Point2> {
        super::search::search_points(points, self.params.resolution, self.params.max_range)
    }

    /// The search window for `candidate` (sensor frames): around the prediction moved into the
    /// sensor frames, `δ = L⁻¹ z L`, `Σ_δ = Ad(L⁻¹) Σ_z Ad(L⁻¹)ᵀ`, or around the candidate's own
    /// initial pose when it has one.
    fn window(&self, candidate: &Candidate, offset: &Pose2) -> Window {
        let p = &self.params;
        if let Some((pose, linear, angular)) = candidate.initial {
            let center = offset.inverse().compose(&pose).compose(offset);
            return Window::clamped(center, linear, angular, p.min_window, p.max_window);
        }
        let to_sensor = offset.inverse().adjoint();
        let cov = to_sensor * candidate.prior.covariance * to_sensor.transpose();
        let center = offset
            .inverse()
            .compose(&candidate.prior.pose)
            .compose(offset);
        Window::covering(center, &cov, p.window_sigmas, p.min_window, p.max_window)
    }

    /// Verify `candidate`: the reference keyframe's neighbourhood `grid` and prepared scan, the
    /// current keyframe's search points and prepared scan, both sensors mounted at `offset`.
    pub fn verify(
        &self,
        candidate: &Candidate,
        grid: &LikelihoodGrid,
        reference: &PreparedScan,
        points: &[Point2],
        current: &PreparedScan,
        offset: &Pose2,
    ) -> Result<Verification, Rejection> {
        self.verify_with_map(candidate, grid, reference, None, points, current, offset)
    }

    /// [`Verifier::verify`], the accepted match then refined once more against `local_map` (the
    /// reference's scan joined with its neighbours', [`PreparedScan::merged`]) when one is
    /// given: the tests (divergence, overlap) are those of the reference's scan alone, which
    /// they are set for; the measurement, and its covariance, are the local map's, which sees
    /// more of the place (kept when it moves at most `max_refinement` from the first).
    #[allow(clippy::too_many_arguments)]
    pub fn verify_with_map(
        &self,
        candidate: &Candidate,
        grid: &LikelihoodGrid,
        reference: &PreparedScan,
        local_map: Option<&PreparedScan>,
        points: &[Point2],
        current: &PreparedScan,
        offset: &Pose2,
    ) -> Result<Verification, Rejection> {
        let p = &self.params;
        let window = self.window(candidate, offset);
        let (best, second) = p.search(grid, points, &window).ok_or(Rejection::NoPose)?;
        let nodes = best.nodes + second.as_ref().map_or(0, |s| s.nodes);
        if let Some(s) = &second {
            return Err(Rejection::Ambiguous {
                best: best.score,
                second: s.score,
            });
        }
        let m = p.refine(self.matcher.as_ref(), reference, current, &best.pose)?;
        let m = local_map
            .and_then(|map| self.matcher.match_scans(map, current, &m.delta).ok())
            .filter(|r| p.within_refinement(&m.delta.between(&r.delta)))
            .unwrap_or(m);
        let (measured, covariance) = ScanMatchFactor::robot_motion(&m, offset);
        let d2 = candidate.prior.innovation2(&Uncertain {
            pose: measured,
            covariance,
        });
        let bound = match candidate.source {
            CandidateSource::Appearance => p.max_appearance_prediction_chi2,
            _ => p.max_prediction_chi2,
        };
        if d2 > bound {
            return Err(Rejection::Inconsistent(d2));
        }
        Ok(Verification {
            closure: LoopClosure {
                reference: candidate.reference,
                current: candidate.current,
                measured,
                covariance,
                score: best.score,
                source: candidate.source,
            },
            second_score: 0.0,
            nodes,
            prediction_chi2: d2,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loop_closure::CandidateSource;
    use crate::scan_match::{RangeBearingNoise, SurfaceParams, Wlsm};
    use crate::testing::scan::{Room, Sensor};
    use crate::testing::Rng;
    use nalgebra::Matrix3;

    #[test]
    fn a_local_map_refines_the_closure_and_leaves_the_decision_alone() {
        let room = Room::office();
        let sensor = Sensor::lms().with_surface_error(0.01);
        let noise = RangeBearingNoise::default();
        let surface = SurfaceParams::default();
        let mut rng = Rng::new(5);
        let mut prepare = |p: &Pose2| {
            PreparedScan::try_new(&room.scan(p, &sensor, &mut rng), &noise, &surface, 30).unwrap()
        };
        let verifier =
            Verifier::try_new(VerifyParams::default(), Box::new(Wlsm::default())).unwrap();
        let (mut plain, mut mapped) = (0.0, 0.0);
        let trials = 12;
        for t in 0..trials {
            let a = Pose2::new(-2.0 + 0.3 * t as f64, 0.2, 0.1 * t as f64);
            let around = [
                a.compose(&Pose2::new(-0.5, 0.0, -0.2)),
                a,
                a.compose(&Pose2::new(0.5, 0.0, 0.2)),
            ];
            let scans: Vec<PreparedScan> = around.iter().map(&mut prepare).collect();
            let to_a: Vec<Pose2> = around.iter().map(|p| a.between(p)).collect();
            let lines: Vec<Vec<Point2>> = scans
                .iter()
                .zip(&to_a)
                .flat_map(|(s, t)| Verifier::polylines(s, t))
                .collect();
            let grid = verifier.grid(&lines).unwrap();
            let map = PreparedScan::merged(&[
                (&scans[1], to_a[1]),
                (&scans[0], to_a[0]),
                (&scans[2], to_a[2]),
            ])
            .unwrap();
            let b = a.compose(&Pose2::new(0.3, -0.25, 0.4));
            let current = prepare(&b);
            let truth = a.between(&b);
            let candidate = Candidate {
                reference: 0,
                current: 1,
                prior: Uncertain {
                    pose: truth.compose(&Pose2::new(0.15, 0.1, 0.05)),
                    covariance: Matrix3::from_diagonal(&nalgebra::Vector3::new(0.04, 0.04, 0.01)),
                },
                initial: None,
                source: CandidateSource::Geometric,
            };
            let points = verifier.search_points(current.points().iter().copied());
            let id = Pose2::identity();
            let one = verifier.verify(&candidate, &grid, &scans[1], &points, &current, &id);
            let two = verifier.verify_with_map(
                &candidate,
                &grid,
                &scans[1],
                Some(&map),
                &points,
                &current,
                &id,
            );
            let (one, two) = (
                one.expect("verified"),
                two.expect("verified with the map too"),
            );
            assert_eq!(one.closure.score, two.closure.score);
            plain += truth.between(&one.closure.measured).t.norm();
            mapped += truth.between(&two.closure.measured).t.norm();
        }
        let (plain, mapped) = (plain / trials as f64, mapped / trials as f64);
        // (1.06 against 1.55 cm here)
        assert!(
            mapped < 0.8 * plain,
            "mean error with the local map {mapped} against {plain}"
        );
        assert!(mapped < 0.015, "{mapped}");
    }

    #[test]
    fn an_appearance_closure_far_from_the_prediction_meets_its_own_bound() {
        let room = Room::office();
        let sensor = Sensor::lms().with_surface_error(0.01);
        let (noise, surface) = (RangeBearingNoise::default(), SurfaceParams::default());
        let mut rng = Rng::new(9);
        let mut prepare = |p: &Pose2| {
            PreparedScan::try_new(&room.scan(p, &sensor, &mut rng), &noise, &surface, 30).unwrap()
        };
        let params = VerifyParams {
            max_appearance_prediction_chi2: 100.0,
            ..VerifyParams::default()
        };
        let verifier = Verifier::try_new(params, Box::new(Wlsm::default())).unwrap();
        let a = Pose2::new(-1.0, 0.5, 0.3);
        let b = a.compose(&Pose2::new(0.4, -0.2, 0.2));
        let (reference, current) = (prepare(&a), prepare(&b));
        let grid = verifier
            .grid(&Verifier::polylines(&reference, &Pose2::identity()))
            .unwrap();
        let points = verifier.search_points(current.points().iter().copied());
        let truth = a.between(&b);
        // the scans agree at the truth, which the alignment of interest points found; the
        // prediction is 3 m off it with σ = 0.2 m (χ² about 225)
        let candidate = |source| Candidate {
            reference: 0,
            current: 1,
            prior: Uncertain {
                pose: truth.compose(&Pose2::new(3.0, 0.0, 0.0)),
                covariance: Matrix3::from_diagonal(&nalgebra::Vector3::new(0.04, 0.04, 0.01)),
            },
            initial: Some((truth, 0.3, 0.1)),
            source,
        };
        let id = Pose2::identity();
        let verify = |c: &Candidate| verifier.verify(c, &grid, &reference, &points, &current, &id);
        let both = verify(&candidate(CandidateSource::Both)).expect("within the general bound");
        assert!(
            (100.0..1000.0).contains(&both.prediction_chi2),
            "{}",
            both.prediction_chi2
        );
        assert!(truth.between(&both.closure.measured).t.norm() < 0.05);
        match verify(&candidate(CandidateSource::Appearance)) {
            Err(Rejection::Inconsistent(d2)) => assert_eq!(d2, both.prediction_chi2),
            other => panic!("appearance alone must meet its own bound: {other:?}"),
        }
    }
}
