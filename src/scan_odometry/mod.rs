//! Scan odometry: a laser log turned into a pose graph of keyframes, with an odometry factor and a
//! scan-match factor between each pair of consecutive keyframes.
//!
//! 1. **Odometry at each scan**: the odometry stream interpolated at the scan's stamp, shifted by
//!    the offset between the two clocks estimated from the matches, where the log's stamps are in
//!    order; else the pose the scan record carries (CARMEN); else the stream at the scan's stamp
//!    (ROS 2). A reading that repeats the one before it bit for bit is stale (the odometry
//!    stalled), and the run of repeats is bridged at constant velocity between the fresh readings
//!    on either side; a position repeated while the heading is read is bridged along the chord
//!    where the step after it catches up with a stall (`stale` in the source). Increments between scans get a covariance from
//!    [`PoseOdometryModel`] and are preintegrated.
//! 2. **Keyframes**: a scan becomes a keyframe when the preintegrated motion since the last one
//!    passes the [`KeyframeSelector`]'s thresholds, or when its stamp is one the caller asked for
//!    (e.g. the stamps of an evaluation's relations).
//! 3. **Matching**: each keyframe's scan is matched against the previous keyframe's, starting from
//!    the odometry (moved into the sensor frame, `L⁻¹ z L`); matches run in parallel. A match that
//!    fails, or disagrees with the odometry by more than `max_disagreement` (squared Mahalanobis
//!    distance under both covariances), is dropped and counted, unless the global search behind
//!    it (`search`) finds that the scans fit it better than the odometry's own pose by more than
//!    the odometry's doubt about it costs (`slip_evidence`): then the odometry slipped, and the
//!    match is kept ([`Link::slip`]).
//!    Each keyframe is also matched against the `extra_neighbors` keyframes before the previous
//!    one (from the chained estimate): overlapping sequential matches that `flatsam solve` fuses
//!    into a trajectory that drifts less than the chain of consecutive matches (no loop closure:
//!    only keyframes a few steps apart are matched).
//! 4. **Output**: the keyframe trajectory chained from the consecutive matches (odometry where a
//!    match was dropped), and a [`KeyframeGraph`] with an odometry factor per consecutive pair and
//!    every scan-match factor used.

use crate::io::{LaserLog, StampedOdometry};
use crate::keyframes::{EdgeSource, KeyframeGraph, PoseEdge};
use crate::keys::pose_key;
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::odometry::{
    DiffDriveParams, KeyframeSelector, OdometryIncrement, PoseOdometryModel, PoseOdometryParams,
};
use flatsam_factors::scan_match::{
    MatchResult, PointToLineIcp, PreparedScan, RangeBearingNoise, ScanMatchError, ScanMatcher,
    SurfaceParams, Wlsm,
};
use flatsam_factors::{FactorError, Pose2};
use std::sync::Arc;
use std::time::Instant;

mod calibration;
mod counted;
mod dense;
mod keyframes;
mod links;
mod matching;
mod search;
mod stale;
mod ticks;
mod timing;
pub use calibration::OdometryCalibration;
pub use counted::CountedMatcher;
use matching::{consecutive_matches, extra_matches, fuse, prepare, robot_frame};
pub use search::{match_with_search, FrontSearchParams, RecoveryParams, SearchedMatch};

/// Which scan matcher to use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum MatcherKind {
    /// Pfister's weighted scan matching.
    #[default]
    Wlsm,
    /// Point-to-line ICP.
    Icp,
}

impl MatcherKind {
    /// The matcher, with its default parameters.
    pub fn build(self) -> Box<dyn ScanMatcher> {
        match self {
            MatcherKind::Wlsm => Box::new(Wlsm::default()),
            MatcherKind::Icp => Box::new(PointToLineIcp::default()),
        }
    }
    /// The name on the command line and in reports (`wlsm`, `icp`).
    pub fn name(self) -> &'static str {
        match self {
            MatcherKind::Wlsm => "wlsm",
            MatcherKind::Icp => "icp",
        }
    }
}

/// Parameters of [`scan_odometry`].
#[derive(Clone, Debug)]
pub struct ScanOdometryParams {
    /// The scan matcher.
    pub matcher: MatcherKind,
    /// When a scan becomes a keyframe.
    pub keyframes: KeyframeSelector,
    /// Noise of the odometry increments between scans ([`PoseOdometryModel`]).
    pub odometry: PoseOdometryParams,
    /// Range and bearing noise of the laser.
    pub sensor_noise: RangeBearingNoise,
    /// The local line fits around the scans' points.
    pub surface: SurfaceParams,
    /// Scans with fewer valid readings cannot be keyframes.
    pub min_points: usize,
    /// Matches farther than this from the odometry (squared Mahalanobis distance of
    /// `Log(z_odom⁻¹ z_match)` under the sum of both covariances) are dropped.
    pub max_disagreement: f64,
    /// The same for the matches to earlier keyframes, which start from a guess chained over
    /// several steps and fail more often.
    pub max_extra_disagreement: f64,
    /// A consecutive match beyond `max_disagreement` is kept all the same when the global
    /// search ran (`search`) and its evidence over the odometry's own pose
    /// ([`SearchedMatch::evidence`], nats) exceeds this: the scans then say the odometry slipped
    /// (a wheel's rotation slip of 10° in a metre is far outside any Gaussian odometry model, and
    /// the match that corrects it is what the scans fit). A match that slid along a corridor or
    /// turned into a wrong basin fits the scans no better than the odometry's pose and is
    /// dropped as before. On the log rebuilt from the ACES corrected log (one scan a metre), the
    /// 3 kept of 19 dropped are the three slips (odometry 9.7–14.5° off, matches ≤ 1.2°), with
    /// evidence 150–263 against −81 to −6,943 for the 16 wrong matches. Infinite: never kept.
    pub slip_evidence: f64,
    /// Matches to earlier keyframes farther than this from the chain of consecutive estimates
    /// they started from (squared Mahalanobis distance under both covariances, the chain's
    /// compounded step by step) are dropped too. Off (infinite) by default: the chain's
    /// covariance leaves out the correlated errors of consecutive matches, so the test drops most
    /// extra matches, and without loop closures those are what hold the drift down (ACES
    /// relations, keyframes at the relations: 0.60 m with the test at 16.27, χ²₃ at 99.9%).
    /// `slam`, which closes loops, sets it: the extra matches it keeps are then consistent with
    /// their neighbourhood (mean χ² per scan-match edge after the final solve: Intel 16 → 3.4,
    /// MIT-CSAIL 190 → 28).
    pub max_chain_disagreement: f64,
    /// Stamps (seconds) whose scans must be keyframes, sorted or not.
    pub forced_stamps: Vec<f64>,
    /// Also match each keyframe against this many keyframes before the previous one.
    pub extra_neighbors: usize,
    /// The robot's wheels, for logs that record encoder counts instead of odometry poses
    /// (tinySLAM): the counts are integrated by this differential-drive model.
    pub wheels: Option<DiffDriveParams>,
    /// Scale the odometry's covariance so that it agrees with the consecutive scan matches as
    /// its model says ([`OdometryCalibration`]): odometry differs from robot to robot and log to
    /// log, and a model that trusts it too much bends the map. Off by default here: the
    /// keyframe graph alone, solved, scores better on the ACES relations without it (0.144 m
    /// against 0.154 m), as its long spans rest on the odometry the scale loosens; `slam`, whose
    /// loop closures hold the long spans, turns it on.
    pub calibrate_odometry: bool,
    /// A global search behind each consecutive match ([`match_with_search`]); off (`None`) by
    /// default here, `slam` turns it on.
    pub search: Option<FrontSearchParams>,
    /// [`ScanOdometry::dense_trajectory`] places each scan by a match against its keyframe's
    /// scan joined with this many keyframes' on either side (0: its keyframe's alone).
    pub dense_local_map: usize,
    /// Estimate the offset between the odometry's clock and the laser's from the consecutive
    /// matches, and read the odometry stream at the scans' stamps shifted by it (logs with a
    /// usable odometry stream only; see the `timing` notes in the module source).
    pub estimate_time_offset: bool,
    /// The largest offset searched (seconds).
    pub max_time_offset: f64,
    /// Read an odometry reading that repeats the one before it bit for bit as no reading, and
    /// bridge the run of repeats at constant velocity between the fresh readings on either side
    /// (`stale` in the module source): an odometry stream that stalls while the robot moves
    /// otherwise says the robot stood still, then jumped. The raw MIT-CSAIL log stalls three
    /// times for 0.86 s and jumps by 49.7°, 7.6° and 85.5°: held, the scan matches of the stalls
    /// disagree with the odometry's zero motion (d² 10⁴–10⁵) and are dropped; bridged, they are
    /// kept (`tests/stale_odometry.rs`), and with `FrontSearchParams::near_refinement` the map's
    /// revisit error falls from 0.062 m to 0.051 m. A position repeated while the heading is
    /// read is bridged too where the step after it catches up with a stall (three times on
    /// MIT-CSAIL, 0.66–0.83 m in 0.21 s): `slam`'s revisit error there falls from 0.052 m to
    /// 0.044 m. On.
    pub bridge_stale_odometry: bool,
    /// Weight each kept scan match by its covariance times its residual variance factor
    /// ([`MatchResult::residual_variance_factor`]): matches are tested against the odometry and
    /// the chain under the sensor's noise model, then one whose own residuals scatter more than
    /// the model allows enters the graph that much less certain (`slam` weighs its revisit
    /// matches the same way). On the raw SICK logs (ACES, Intel, MIT-CSAIL, DP-SLAM's loop5) the
    /// factor is 1 for 94–98% of the consecutive matches; with the tinySLAM logs' Hokuyo URG-04LX
    /// for 45–47%, and `slam`'s χ² per scan-match edge there falls from 7.33 and 6.84 to 4.91 and
    /// 5.30. The ACES relations go from 0.0360 to 0.0358 m, the revisit errors of the raw logs stay
    /// within a millimetre; of the logs rebuilt from corrected logs, Freiburg campus's from 0.170
    /// to 0.078 m and CSAIL's from 0.100 to 0.063 m, while Intel's goes from 0.055 to 0.239 m (a
    /// closure at its end loses its verification to another candidate, as it does without the
    /// weights at a surface error of 0.0147). On.
    pub residual_variance: bool,
}

impl ScanOdometryParams {
    /// What a kept match's covariance is scaled by in the graph: its residual variance factor
    /// when [`residual_variance`](Self::residual_variance) asks for it, else 1 (tested, the
    /// covariance is the model's).
    pub fn match_weight(&self, r: &MatchResult) -> f64 {
        if self.residual_variance {
            r.residual_variance_factor()
        } else {
            1.0
        }
    }
}

impl Default for ScanOdometryParams {
    fn default() -> Self {
        ScanOdometryParams {
            matcher: MatcherKind::default(),
            keyframes: KeyframeSelector::default(),
            odometry: PoseOdometryParams::default(),
            sensor_noise: RangeBearingNoise::default(),
            surface: SurfaceParams::default(),
            min_points: 30,
            max_disagreement: 100.0,
            max_extra_disagreement: 100.0,
            slip_evidence: 0.0,
            max_chain_disagreement: f64::INFINITY,
            forced_stamps: Vec::new(),
            extra_neighbors: 10,
            wheels: None,
            calibrate_odometry: false,
            search: None,
            dense_local_map: 1,
            estimate_time_offset: true,
            max_time_offset: 0.5,
            bridge_stale_odometry: true,
            residual_variance: true,
        }
    }
}

/// One keyframe.
#[derive(Clone, Debug, PartialEq)]
pub struct Keyframe {
    /// The scan's stamp (seconds).
    pub stamp: f64,
    /// Index of its scan in the log.
    pub scan: usize,
    /// Odometry pose at the scan.
    pub odometry: Pose2,
    /// Pose chained from the scan matches (odometry where a match was dropped).
    pub pose: Pose2,
}

/// Why a match between consecutive keyframes was not used.
#[derive(Clone, Debug, PartialEq)]
pub enum Dropped {
    /// The matcher failed.
    Failed(ScanMatchError),
    /// Squared Mahalanobis distance from the odometry.
    Disagrees(f64),
}

/// The link between keyframes `k − 1` and `k`.
#[derive(Clone, Debug)]
pub struct Link {
    /// The preintegrated odometry from keyframe `k − 1` to `k` (robot frame).
    pub odometry: OdometryIncrement,
    /// Robot-frame measurement and covariance from the matcher, if used.
    pub scan_match: Result<(Pose2, Matrix3<f64>, MatchResult), Dropped>,
    /// The match disagrees with the odometry beyond `max_disagreement` and was kept because the
    /// scans' evidence outweighs the odometry's ([`ScanOdometryParams::slip_evidence`]): the
    /// odometry slipped.
    pub slip: bool,
    /// The step was lost and the wide search found the match ([`SearchedMatch::recovered`]):
    /// the odometry missed it.
    pub recovered: bool,
}

impl Link {
    /// The odometry's edge of the step: none where the odometry missed it (a recovered step),
    /// since the edge would pull the step back to what the odometry read.
    pub fn odometry_edge(&self) -> Option<&OdometryIncrement> {
        (!self.recovered).then_some(&self.odometry)
    }
}

/// A match between keyframes `from` and `to > from + 1` (robot frame).
#[derive(Clone, Debug)]
pub struct ExtraMatch {
    /// Index of the earlier keyframe.
    pub from: usize,
    /// Index of the later keyframe.
    pub to: usize,
    /// The measured pose of keyframe `to` in the frame of keyframe `from`.
    pub measured: Pose2,
    /// Covariance of `measured` in its right-perturbation tangent `(v_x, v_y, ω)`.
    pub covariance: Matrix3<f64>,
}

/// The result of [`scan_odometry`].
#[derive(Clone, Debug)]
pub struct ScanOdometry {
    /// The keyframes, in log order.
    pub keyframes: Vec<Keyframe>,
    /// `links[k − 1]` joins keyframes `k − 1` and `k`.
    pub links: Vec<Link>,
    /// Matches to earlier keyframes that were used.
    pub extra: Vec<ExtraMatch>,
    /// Matches to earlier keyframes that failed or disagreed with the odometry.
    pub extra_dropped: usize,
    /// Scans skipped as keyframe candidates for too few valid readings.
    pub sparse_scans: usize,
    /// The matcher's name (`wlsm`, `icp`, or the caller's for [`scan_odometry_with`]).
    pub matcher: String,
    /// Seconds spent preparing scans and matching.
    pub prepare_seconds: f64,
    /// Seconds spent matching.
    pub match_seconds: f64,
    /// Each keyframe's scan as prepared for matching (or why it could not be).
    pub prepared: Vec<Result<Arc<PreparedScan>, ScanMatchError>>,
    /// The odometry pose at every scan of the log.
    pub odometry: Vec<Pose2>,
    /// The scales applied to the odometry model's covariance.
    pub odometry_calibration: OdometryCalibration,
    /// The offset (seconds) at which the odometry stream was read, relative to the scans' stamps
    /// (0 unless it was estimated; see [`ScanOdometryParams::estimate_time_offset`]).
    pub odometry_time_offset: f64,
}

/// What can stop scan odometry.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ScanOdometryError {
    /// The log has no scans; the payload is its name.
    #[error("{0}: the log has no scans")]
    NoScans(String),
    /// No scan has enough valid readings to be a keyframe.
    #[error("{log}: no scan has the {required} valid readings a keyframe needs (the densest has {most})")]
    TooSparse {
        /// The log's name.
        log: String,
        /// Valid readings a keyframe needs ([`ScanOdometryParams::min_points`]).
        required: usize,
        /// Valid readings of the densest scan.
        most: usize,
    },
    /// The log has no odometry; the payload is its name.
    #[error("{0}: the log has no odometry (neither in the scan records nor as a stream)")]
    NoOdometry(String),
    /// The log has wheel encoder counts but no odometry poses, and no
    /// [`ScanOdometryParams::wheels`] were given; the payload is its name.
    #[error("{0}: the log has wheel encoder counts but no odometry poses: give the robot's wheel radius, axle length and encoder ticks per revolution")]
    NoWheelGeometry(String),
    /// An invalid odometry, wheel or keyframe parameter, or a non-finite odometry reading.
    #[error("invalid parameter: {0}")]
    Parameter(#[from] FactorError),
    /// An invalid scan-match parameter.
    #[error("invalid scan-match parameter: {0}")]
    ScanMatch(#[from] ScanMatchError),
}

impl ScanOdometry {
    /// Consecutive matches used.
    pub fn used_matches(&self) -> usize {
        self.links.iter().filter(|l| l.scan_match.is_ok()).count()
    }
    /// Consecutive matches that failed.
    pub fn failed_matches(&self) -> usize {
        self.links
            .iter()
            .filter(|l| matches!(l.scan_match, Err(Dropped::Failed(_))))
            .count()
    }
    /// Consecutive matches kept against the odometry, which slipped ([`Link::slip`]).
    pub fn slips(&self) -> usize {
        self.links.iter().filter(|l| l.slip).count()
    }
    /// Consecutive matches found by the wide search of a lost step ([`Link::recovered`]).
    pub fn recoveries(&self) -> usize {
        self.links.iter().filter(|l| l.recovered).count()
    }
    /// Consecutive matches dropped for disagreeing with the odometry.
    pub fn rejected_matches(&self) -> usize {
        self.links
            .iter()
            .filter(|l| matches!(l.scan_match, Err(Dropped::Disagrees(_))))
            .count()
    }

    /// The keyframes as a pose graph: pose `k` at the chained estimate, and per consecutive pair
    /// an odometry edge ([`Link::odometry_edge`]) and (when used) a scan-match edge, then the
    /// matches to earlier keyframes.
    pub fn pose_graph(&self) -> KeyframeGraph {
        let mut g = KeyframeGraph::default();
        for (k, kf) in self.keyframes.iter().enumerate() {
            g.add_pose(pose_key(k as u64), kf.pose, kf.stamp);
        }
        let edge =
            |i: usize, j: usize, measured: Pose2, covariance: &Matrix3<f64>, source| PoseEdge {
                i: pose_key(i as u64),
                j: pose_key(j as u64),
                measured,
                covariance: *covariance,
                source,
            };
        for (k, link) in self.links.iter().enumerate() {
            if let Some(o) = link.odometry_edge() {
                g.edges
                    .push(edge(k, k + 1, o.delta, &o.covariance, EdgeSource::Odometry));
            }
            if let Ok((z, cov, _)) = &link.scan_match {
                g.edges.push(edge(k, k + 1, *z, cov, EdgeSource::ScanMatch));
            }
        }
        for m in &self.extra {
            g.edges.push(edge(
                m.from,
                m.to,
                m.measured,
                &m.covariance,
                EdgeSource::ScanMatch,
            ));
        }
        g
    }
}

/// Run scan odometry over `log` with the built-in matcher `params.matcher`.
pub fn scan_odometry(
    log: &LaserLog,
    params: &ScanOdometryParams,
) -> Result<ScanOdometry, ScanOdometryError> {
    let matcher = params.matcher.build();
    scan_odometry_with(log, params, matcher.as_ref(), params.matcher.name())
}

/// Run scan odometry over `log` with any [`ScanMatcher`] (`params.matcher` is ignored); `name`
/// labels the result.
pub fn scan_odometry_with(
    log: &LaserLog,
    params: &ScanOdometryParams,
    matcher: &dyn ScanMatcher,
    name: &str,
) -> Result<ScanOdometry, ScanOdometryError> {
    if log.scans.is_empty() {
        return Err(ScanOdometryError::NoScans(log.source.clone()));
    }
    params.keyframes.validate()?;
    let model = PoseOdometryModel::try_new(params.odometry)?;
    let from_ticks = ticks::ticks_odometry(log, params)?;
    let stream: &[StampedOdometry] = from_ticks.as_deref().unwrap_or(&log.odometry);
    let usable = timing::stream_usable(log);
    let bridge = params.bridge_stale_odometry;
    let trajectory = timing::stream_trajectory(stream, bridge);
    let records = timing::record_odometry(log, bridge);
    let mut odom = timing::odometry_at_scans(log, &trajectory, &records, usable, 0.0)?;
    let (chosen, mut increments, sparse_scans) =
        keyframes::select_keyframes(log, params, &model, &odom)?;

    // Prepare the keyframes' scans, then match consecutive ones, in parallel (rayon keeps the
    // order, so the result does not depend on the thread count).
    let t0 = Instant::now();
    let prepared = prepare(log, params, &chosen);
    let prepare_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let (matched, evidence): (Vec<_>, Vec<_>) =
        consecutive_matches(log, params, matcher, &chosen, &increments, &prepared)
            .into_iter()
            .map(|r| match r {
                Ok(m) => (Ok(m.result), (m.evidence, m.recovered)),
                Err(e) => (Err(e), (None, false)),
            })
            .unzip();
    // the odometry's clock against the laser's, from the matches (see `timing`)
    let mut time_offset = 0.0;
    if usable && params.estimate_time_offset {
        time_offset =
            timing::estimate_offset(log, &trajectory, params, &chosen, &matched, &increments);
        if time_offset != 0.0 {
            odom = timing::odometry_at_scans(log, &trajectory, &records, usable, time_offset)?;
            increments = timing::increments_between(log, params, &model, &odom, &chosen)?;
        }
    }
    let (calibration, links) =
        links::calibrated_links(log, params, &chosen, &mut increments, matched, &evidence);

    // Matches to earlier keyframes, starting from the chain of consecutive estimates.
    let extra_results = extra_matches(
        log,
        params,
        matcher,
        &chosen,
        &increments,
        &links,
        &prepared,
    );
    let extra_dropped = extra_results.iter().filter(|r| r.is_none()).count();
    let extra: Vec<ExtraMatch> = extra_results.into_iter().flatten().collect();
    let match_seconds = t1.elapsed().as_secs_f64();

    let keyframes = links::chain_keyframes(log, &chosen, &odom, &links);
    Ok(ScanOdometry {
        keyframes,
        links,
        extra,
        extra_dropped,
        sparse_scans,
        matcher: name.to_string(),
        prepare_seconds,
        match_seconds,
        prepared,
        odometry: odom,
        odometry_calibration: calibration,
        odometry_time_offset: time_offset,
    })
}
