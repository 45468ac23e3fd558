//! Refined readings: the keyframes' ranges and poses solved together (multi-scan alignment).
//!
//! After `slam`'s final solve, every keyframe's scan is aligned **jointly** with the scans of the
//! `N − 1` keyframes before and after it (`--multi-scan N`) and with its revisits, the keyframes of
//! other passes whose scans overlap its own most ([`mod@pairs`]): each valid reading that lands on a
//! surface of one of those scans becomes a range variable with its sensor prior and a surface
//! factor per such scan ([`flatsam_factors::readings`]); the poses keep the edges that do not join
//! two aligned scans (odometry, the other loop closures, matches across `N` keyframes or more).
//! The pairwise scan matches and closures between aligned scans leave the graph: the surface
//! factors are the same information, reading by reading. One sparse problem holds every window,
//! so a reading seen from five keyframes is tied to all five at once, not to pairs, and two passes
//! through one corridor see one wall.
//!
//! Each scan's lines are fitted once, to its measured readings. Each round associates the
//! readings at the current poses and ranges and solves by Levenberg-Marquardt with the range
//! blocks eliminated first (the Schur complement on the poses, [`Ordering::EliminateFirst`]); a
//! few rounds let the associations follow.
//!
//! ## Two weightings
//!
//! A line fitted to measured readings and held fixed is a measurement used again by every scan
//! that leans on it, and each pair of scans is matched both ways. Weighting each surface factor
//! by what the line tells that one reading (its fit, and its scan's surface error) gives the
//! best readings and poses, but a pose covariance too confident by the number of reuses (NEES
//! about 110 on simulated logs where it should be 3). So the **estimate** takes those weights,
//! and the **covariance** ([`RefineParams::covariances`]) comes from the same problem at the
//! estimate with each measurement counted once: a line that `m` scans lean on tells each of them
//! `1/m`, the two directions of a pair count once, and each surface run of each scan has its bias
//! ([`flatsam_factors::readings::SurfaceBias`]). Estimating with the second weighting as well was
//! measured and not kept: on the real logs its weaker surface factors gave poses and maps worse
//! than the final solve's.
//!
//! The result: refined poses and ranges ([`Refined`]), from which `slam` draws the map and which
//! [`crate::io::write_carmen`] writes as a log.

pub mod crisp;
mod keyframes;
pub mod pairs;
mod report;
mod round;

use round::{build_round, range_key, Stage};

pub use keyframes::{crispness, refine_slam, Crispness, RefinementReport};
pub use pairs::{overlapping, pairs, Overlap, Pairs};
pub use report::RefineReport;

use crate::keyframes::{EdgeSource, PoseEdge};
use crate::keys::pose_key;
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::readings::BeamRange;
use flatsam_factors::readings::{ReadingsError, ReadingsParams, ScanSurfaces};
use flatsam_factors::{Dcs, FactorError, FactorGraph, Key, LaserScan, Pose2, RobustKernel, Values};
use flatsam_solvers::{
    LevenbergMarquardt, LevenbergMarquardtParams, Optimizer, Ordering, SolverError,
};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// Parameters of [`refine`].
#[derive(Clone, Debug, PartialEq)]
pub struct RefineParams {
    /// The readings' model and association.
    pub readings: ReadingsParams,
    /// Keyframes aligned jointly: each scan against the `multi_scan − 1` before and after it.
    pub multi_scan: usize,
    /// Also against this many revisits: the keyframes at least `multi_scan` away whose scans
    /// overlap its own most ([`mod@pairs`]; 0: none).
    pub revisits: usize,
    /// A revisit overlaps the keyframe's scan at least this much: the fraction of its readings
    /// with one of the revisit's within the association gate.
    pub revisit_overlap: f64,
    /// Rounds of association and solve (2: on ACES, Intel and MIT-CSAIL a third changed the wall
    /// thickness by under 1% and the revisit errors by at most 3%, and cost a third more).
    pub rounds: usize,
    /// Levenberg-Marquardt iterations per round.
    pub iterations: usize,
    /// Also compute the refined poses' marginal covariances (a factorisation more).
    pub covariances: bool,
}

impl Default for RefineParams {
    fn default() -> Self {
        RefineParams {
            readings: ReadingsParams::default(),
            multi_scan: 5,
            revisits: 4,
            revisit_overlap: 0.3,
            rounds: 2,
            iterations: 10,
            covariances: false,
        }
    }
}

/// Refined keyframes.
#[derive(Clone, Debug)]
pub struct Refined {
    /// Each keyframe's refined pose.
    pub poses: Vec<Pose2>,
    /// Each keyframe's ranges, one per beam: refined where a reading took part, as measured
    /// elsewhere.
    pub ranges: Vec<Vec<f64>>,
    /// The poses' marginal covariances (keyframe 0, held fixed, has zeros), when asked for.
    pub covariances: Option<Vec<Matrix3<f64>>>,
    /// The account.
    pub report: RefineReport,
}

/// What can stop [`refine`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RefineError {
    /// A parameter or an input is out of range.
    #[error("refine: {0}")]
    Invalid(String),
    /// The readings' model.
    #[error(transparent)]
    Readings(#[from] ReadingsError),
    /// A factor.
    #[error(transparent)]
    Factor(#[from] FactorError),
    /// The solve.
    #[error(transparent)]
    Solver(#[from] SolverError),
}

/// Refine the keyframes whose scans are `scans` (the sensor at `laser` on the robot), starting
/// from `poses`, with the pose edges `edges` (keyframe `k` is `x{k}`; keyframe 0 stays fixed).
/// Scan-match edges between keyframes fewer than [`RefineParams::multi_scan`] apart are replaced
/// by the surface factors; the other edges stay.
pub fn refine(
    scans: &[&LaserScan],
    laser: &Pose2,
    poses: &[Pose2],
    edges: &[PoseEdge],
    params: &RefineParams,
) -> Result<Refined, RefineError> {
    let t = Instant::now();
    let Setup {
        surfaces,
        kept,
        pairs,
        measured,
        mut values,
        kernel,
        mut report,
    } = setup(scans, laser, poses, edges, params)?;
    let n = scans.len();
    let mut ranges = measured.clone();
    let mut covariances = None;
    for _ in 0..params.rounds {
        let mut round = build_round(
            &surfaces,
            &pairs,
            &ranges,
            &values,
            &kept,
            &kernel,
            params,
            Stage::Estimate,
        )?;
        let mut lm = LevenbergMarquardtParams::default();
        lm.common.max_iterations = params.iterations;
        lm.common.fixed.insert(pose_key(0));
        lm.common.ordering = Ordering::EliminateFirst(round.range_keys.clone());
        let mut opt = LevenbergMarquardt::new(&round.graph, std::mem::take(&mut round.values), lm)?;
        let solve = opt.optimize()?;
        report.iterations += solve.iterations;
        report.rounds += 1;
        let solved = opt.values();
        for k in 0..n {
            let key = pose_key(k as u64);
            values.set(key, *solved.get::<Pose2>(key)?);
        }
        for (k, r) in ranges.iter_mut().enumerate() {
            for (i, v) in r.iter_mut().enumerate() {
                if let Ok(b) = solved.get::<BeamRange>(range_key(k, i)) {
                    *v = b.0.clamp(scans[k].range_min(), scans[k].range_max());
                }
            }
        }
        if params.covariances && report.rounds == params.rounds {
            let at = Estimate {
                surfaces: &surfaces,
                pairs: &pairs,
                ranges: &ranges,
                poses: &values,
            };
            covariances = Some(pose_covariances(&at, &kept, &kernel, params)?);
        }
        report.after_round(&round, solved, &kept, params)?;
    }
    report.range_changes(&ranges, &measured);
    let poses = (0..n)
        .map(|k| values.get::<Pose2>(pose_key(k as u64)).copied())
        .collect::<Result<Vec<_>, _>>()?;
    let ranges = all_ranges(scans, &surfaces, &ranges);
    report.seconds = t.elapsed().as_secs_f64();
    Ok(Refined {
        poses,
        ranges,
        covariances,
        report,
    })
}

/// Each keyframe's ranges, one per beam: `ranges` where a reading took part, as measured elsewhere.
fn all_ranges(
    scans: &[&LaserScan],
    surfaces: &[ScanSurfaces],
    ranges: &[Vec<f64>],
) -> Vec<Vec<f64>> {
    scans
        .iter()
        .zip(surfaces)
        .zip(ranges)
        .map(|((s, f), r)| {
            let mut all = s.ranges().to_vec();
            for (rd, v) in f.readings.iter().zip(r) {
                all[rd.beam] = *v;
            }
            all
        })
        .collect()
}

/// Where the refinement stands.
struct Estimate<'a> {
    surfaces: &'a [ScanSurfaces],
    pairs: &'a [(usize, usize)],
    ranges: &'a [Vec<f64>],
    poses: &'a Values,
}

/// The poses' marginal covariances at `at`, from the problem that counts each measurement once
/// ([`Stage::Covariance`]: built at the estimate's poses and ranges, the biases at 0).
fn pose_covariances(
    at: &Estimate<'_>,
    kept: &[&PoseEdge],
    kernel: &Option<Arc<dyn RobustKernel>>,
    params: &RefineParams,
) -> Result<Vec<Matrix3<f64>>, RefineError> {
    let honest = build_round(
        at.surfaces,
        at.pairs,
        at.ranges,
        at.poses,
        kept,
        kernel,
        params,
        Stage::Covariance,
    )?;
    let mut m = flatsam_solvers::Marginals::new(
        &honest.graph,
        &honest.values,
        &[pose_key(0)].into_iter().collect(),
    )?;
    let n = at.ranges.len();
    (0..n)
        .map(|k| {
            if k == 0 {
                return Ok(Matrix3::zeros());
            }
            let c = m.marginal_covariance(pose_key(k as u64))?;
            Ok(Matrix3::from_fn(|a, b| c[(a, b)]))
        })
        .collect()
}

/// What every round shares.
struct Setup<'e> {
    surfaces: Vec<ScanSurfaces>,
    kept: Vec<&'e PoseEdge>,
    pairs: Vec<(usize, usize)>,
    measured: Vec<Vec<f64>>,
    values: Values,
    kernel: Option<Arc<dyn RobustKernel>>,
    report: RefineReport,
}

fn setup<'e>(
    scans: &[&LaserScan],
    laser: &Pose2,
    poses: &[Pose2],
    edges: &'e [PoseEdge],
    params: &RefineParams,
) -> Result<Setup<'e>, RefineError> {
    params.readings.validate()?;
    if params.multi_scan < 2 || params.rounds == 0 {
        return Err(RefineError::Invalid(format!(
            "multi_scan {} (>= 2) and rounds {} (>= 1)",
            params.multi_scan, params.rounds
        )));
    }
    if scans.len() != poses.len() {
        return Err(RefineError::Invalid(format!(
            "{} scans for {} poses",
            scans.len(),
            poses.len()
        )));
    }
    // the surfaces are fitted once, to the measured readings: what those readings share is each
    // surface run's bias, a variable of the problem
    let surfaces: Vec<ScanSurfaces> = scans
        .par_iter()
        .map(|s| params.readings.surfaces(s, laser))
        .collect::<Result<_, _>>()?;
    let pairs = pairs(&surfaces, poses, params);
    let span = |e: &PoseEdge| {
        let (i, j) = (e.i.index() as usize, e.j.index() as usize);
        (i.min(j), i.max(j))
    };
    let in_sequence = |e: &PoseEdge| {
        e.source == EdgeSource::ScanMatch && {
            let (i, j) = span(e);
            j - i < params.multi_scan
        }
    };
    let revisit = |e: &PoseEdge| {
        matches!(e.source, EdgeSource::ScanMatch | EdgeSource::LoopClosure)
            && pairs.revisits.contains(&span(e))
    };
    let replaced = |e: &PoseEdge| in_sequence(e) || revisit(e);
    let kept: Vec<&PoseEdge> = edges
        .iter()
        .filter(|e| !replaced(e) && e.information().is_some())
        .collect();
    let report = RefineReport {
        multi_scan: params.multi_scan,
        pose_edges: kept.len(),
        replaced_matches: edges
            .iter()
            .filter(|e| replaced(e) && e.source == EdgeSource::ScanMatch)
            .count(),
        revisit_pairs: pairs.revisits.len(),
        replaced_closures: edges
            .iter()
            .filter(|e| revisit(e) && e.source == EdgeSource::LoopClosure)
            .count(),
        ..Default::default()
    };
    let measured: Vec<Vec<f64>> = surfaces
        .iter()
        .map(|s| s.readings.iter().map(|r| r.range).collect())
        .collect();
    let mut values = Values::new();
    for (k, p) in poses.iter().enumerate() {
        values.insert(pose_key(k as u64), *p)?;
    }
    let kernel: Option<Arc<dyn RobustKernel>> =
        (params.readings.kernel > 0.0).then(|| Arc::new(Dcs(params.readings.kernel)) as _);
    Ok(Setup {
        surfaces,
        kept,
        pairs: pairs.ordered,
        measured,
        values,
        kernel,
        report,
    })
}

/// The problem of [`refine`]'s first round, at the measured ranges, for a caller to inspect or
/// solve its own way.
pub struct RefinementProblem {
    /// Kept pose edges, then the range priors, the bias priors, the surface factors.
    pub graph: FactorGraph,
    /// Poses, ranges ([`BeamRange`]) and biases ([`SurfaceBias`](flatsam_factors::readings::SurfaceBias)).
    pub values: Values,
    /// The ranges' keys, in the order [`Ordering::EliminateFirst`] takes them.
    pub ranges: Vec<Key>,
    /// The pose held fixed (keyframe 0).
    pub fixed: Key,
}

/// [`refine`]'s first-round problem (see [`RefinementProblem`]).
pub fn refinement_problem(
    scans: &[&LaserScan],
    laser: &Pose2,
    poses: &[Pose2],
    edges: &[PoseEdge],
    params: &RefineParams,
) -> Result<RefinementProblem, RefineError> {
    let s = setup(scans, laser, poses, edges, params)?;
    let round = build_round(
        &s.surfaces,
        &s.pairs,
        &s.measured,
        &s.values,
        &s.kept,
        &s.kernel,
        params,
        Stage::Estimate,
    )?;
    Ok(RefinementProblem {
        graph: round.graph,
        values: round.values,
        ranges: round.range_keys,
        fixed: pose_key(0),
    })
}
