//! Refined readings: the keyframes' ranges and poses solved together (multi-scan alignment).
//!
//! After `slam`'s final solve, every keyframe's scan is aligned **jointly** against the scans of
//! the `N − 1` keyframes before and after it (`--multi-scan N`): each valid reading becomes a
//! range variable with its sensor prior, each reading that lands on a surface of a scan in its
//! window gets a surface factor ([`flatsam_factors::readings`]), and the poses keep the edges
//! that do not come from those scans (odometry, loop closures, matches across more than `N`
//! keyframes). The pairwise scan matches inside the windows leave the graph: the surface factors
//! are the same information, reading by reading. One sparse problem holds every window, so a
//! reading seen from five keyframes is tied to all five at once, not to pairs.
//!
//! Each round fits every scan's surfaces at its current ranges, associates, and solves by
//! Levenberg-Marquardt with the range blocks eliminated first (the Schur complement on the poses,
//! [`Ordering::EliminateFirst`]); a few rounds let the associations follow the refined readings.
//! The result: refined poses and ranges ([`Refined`]), from which the map is drawn and which
//! [`crate::io::write_carmen`] writes as a log.

pub mod crisp;
mod keyframes;

pub use keyframes::{crispness, refine_slam, with_ranges, Crispness, RefinementReport};

use crate::keyframes::{EdgeSource, PoseEdge};
use crate::keys::pose_key;
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::readings::BeamRange;
use flatsam_factors::readings::{
    associate, reading_on_surface, reading_prior, ReadingsError, ReadingsParams, ScanSurfaces,
    SurfaceBias, SurfaceFactor,
};
use flatsam_factors::{
    Dcs, FactorError, FactorGraph, Key, LaserScan, NoiseModel, Pose2, RobustKernel, Values,
};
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
    /// Rounds of association and solve.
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
            rounds: 3,
            iterations: 10,
            covariances: false,
        }
    }
}

/// What [`refine`] did.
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

/// The key of reading `i` of keyframe `k`.
fn range_key(k: usize, i: usize) -> Key {
    Key::symbol('r', ((k as u64) << 20) | i as u64)
}

/// The key of the bias of surface run `run` of keyframe `k`.
fn bias_key(k: usize, run: u32) -> Key {
    Key::symbol('b', ((k as u64) << 20) | run as u64)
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
        kept,
        measured,
        mut values,
        kernel,
        mut report,
    } = setup(scans, laser, poses, edges, params)?;
    let n = scans.len();
    let mut ranges = measured.clone();
    let mut covariances = None;
    // the surfaces are fitted once, to the measured readings: what those readings share is each
    // surface run's bias, a variable of the problem
    let surfaces: Vec<ScanSurfaces> = scans
        .par_iter()
        .map(|s| params.readings.surfaces(s, laser, None))
        .collect::<Result<_, _>>()?;
    for _ in 0..params.rounds {
        let round = build_round(
            &surfaces,
            &ranges,
            &measured,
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
        let mut opt = LevenbergMarquardt::new(&round.graph, round.values, lm)?;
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
            let mut at = values.clone();
            for (k, r) in ranges.iter().enumerate() {
                for (i, v) in r.iter().enumerate() {
                    if solved.contains(range_key(k, i)) {
                        at.set(range_key(k, i), BeamRange(*v));
                    }
                }
            }
            let honest = build_round(
                &surfaces,
                &ranges,
                &measured,
                &values,
                &kept,
                &kernel,
                params,
                Stage::Covariance,
            )?;
            // the honest problem at the estimate: its poses, its ranges, biases at 0
            let mut point = honest.values;
            for (k, v) in at.iter() {
                if point.contains(k) {
                    point.set_boxed(k, v.clone_box());
                }
            }
            let mut m = flatsam_solvers::Marginals::new(
                &honest.graph,
                &point,
                &[pose_key(0)].into_iter().collect(),
            )?;
            covariances = Some(
                (0..n)
                    .map(|k| -> Result<Matrix3<f64>, SolverError> {
                        if k == 0 {
                            return Ok(Matrix3::zeros());
                        }
                        let c = m.marginal_covariance(pose_key(k as u64))?;
                        Ok(Matrix3::from_fn(|a, b| c[(a, b)]))
                    })
                    .collect::<Result<Vec<_>, _>>()?,
            );
        }
        report.readings = round.range_keys.len();
        report.surface_factors = round.surfaces.len();
        let mean = |s: f64, n: usize| s / n.max(1) as f64;
        let mut s = 0.0;
        for e in &kept {
            s += e.chi2(solved)?;
        }
        report.chi2_pose_edge = mean(s, kept.len());
        // the priors are plain: their error is ½ χ²
        let chi2_of = |range: std::ops::Range<usize>| -> Result<f64, FactorError> {
            let mut s = 0.0;
            for f in range.clone() {
                s += 2.0 * round.graph.get(f).expect("a prior").error(solved)?;
            }
            Ok(mean(s, range.len()))
        };
        let nr = round.range_keys.len();
        report.chi2_prior = chi2_of(kept.len()..kept.len() + nr)?;
        let ss = params.readings.noise.sigma_surface;
        let mut s = 0.0;
        for &b in &round.biases {
            s += (solved.get::<SurfaceBias>(b)?.0 / ss).powi(2);
        }
        report.chi2_bias = mean(s, round.biases.len());
        report.biases = round.biases.len();
        let mut s = 0.0;
        for (f, sigma) in &round.surfaces {
            s += (f.distance_at(solved)? / sigma).powi(2);
        }
        report.chi2_surface = mean(s, round.surfaces.len());
    }
    let (mut sq, mut count) = (0.0, 0usize);
    for (r, z) in ranges.iter().zip(&measured) {
        for (a, b) in r.iter().zip(z) {
            let d = (a - b).abs();
            sq += d * d;
            count += (d > 0.0) as usize;
            report.max_range_change = report.max_range_change.max(d);
        }
    }
    report.rms_range_change = (sq / count.max(1) as f64).sqrt();
    let poses = (0..n)
        .map(|k| values.get::<Pose2>(pose_key(k as u64)).copied())
        .collect::<Result<Vec<_>, _>>()?;
    let ranges = scans
        .iter()
        .zip(&ranges)
        .map(|(s, r)| {
            let mut all = s.ranges().to_vec();
            for (rd, v) in flatsam_factors::readings::readings(s, laser).iter().zip(r) {
                all[rd.beam] = *v;
            }
            all
        })
        .collect();
    report.seconds = t.elapsed().as_secs_f64();
    Ok(Refined {
        poses,
        ranges,
        covariances,
        report,
    })
}

/// What every round shares.
struct Setup<'e> {
    kept: Vec<&'e PoseEdge>,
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
    let within = |e: &PoseEdge| {
        e.source == EdgeSource::ScanMatch
            && (e.i.index() as i64 - e.j.index() as i64).unsigned_abs() < params.multi_scan as u64
    };
    let kept: Vec<&PoseEdge> = edges
        .iter()
        .filter(|e| !within(e) && e.information().is_some())
        .collect();
    let report = RefineReport {
        multi_scan: params.multi_scan,
        pose_edges: kept.len(),
        replaced_matches: edges.iter().filter(|e| within(e)).count(),
        ..Default::default()
    };
    let measured: Vec<Vec<f64>> = scans
        .iter()
        .map(|s| {
            flatsam_factors::readings::readings(s, laser)
                .iter()
                .map(|r| r.range)
                .collect()
        })
        .collect();
    let mut values = Values::new();
    for (k, p) in poses.iter().enumerate() {
        values.insert(pose_key(k as u64), *p)?;
    }
    let kernel: Option<Arc<dyn RobustKernel>> =
        (params.readings.kernel > 0.0).then(|| Arc::new(Dcs(params.readings.kernel)) as _);
    Ok(Setup {
        kept,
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
    /// Poses, ranges ([`BeamRange`]) and biases ([`SurfaceBias`]).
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
    let surfaces: Vec<ScanSurfaces> = scans
        .par_iter()
        .map(|sc| params.readings.surfaces(sc, laser, None))
        .collect::<Result<_, _>>()?;
    let round = build_round(
        &surfaces,
        &s.measured,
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

/// One round's problem: the kept pose edges, then the range priors, then the surface factors.
struct Round {
    graph: FactorGraph,
    values: Values,
    range_keys: Vec<Key>,
    /// The biases' keys.
    biases: Vec<Key>,
    /// The surface factors (also in `graph`) with their σ, for their χ².
    surfaces: Vec<(SurfaceFactor, f64)>,
}

/// What a round's problem is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    /// The estimate of poses and readings: each reading against each line it lands on, at the
    /// weight that line has for that reading (a reading uses a line once), the line's fit and its
    /// scan's surface error in the factor's noise.
    Estimate,
    /// The poses' covariance at the estimate, from a problem that counts each measurement once:
    /// each surface run of each scan has its bias ([`SurfaceBias`]); a line fitted to measured
    /// readings that `m` scans lean on tells each of them `1/m`; each pair of scans, matched both
    /// ways, counts once. (Estimating with these weights gives honest covariances on simulated
    /// logs too, but weaker surface factors, and poses and maps worse than the final solve's on
    /// the real ones.)
    Covariance,
}

#[allow(clippy::too_many_arguments)]
fn build_round(
    surfaces: &[ScanSurfaces],
    ranges: &[Vec<f64>],
    measured: &[Vec<f64>],
    poses: &Values,
    kept: &[&PoseEdge],
    kernel: &Option<Arc<dyn RobustKernel>>,
    params: &RefineParams,
    stage: Stage,
) -> Result<Round, RefineError> {
    let n = surfaces.len();
    let pose = |k: usize| poses.get::<Pose2>(pose_key(k as u64)).copied();
    // every ordered pair within the window, associated in parallel, collected in order
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|a| {
            let lo = a.saturating_sub(params.multi_scan - 1);
            let hi = (a + params.multi_scan).min(n);
            (lo..hi).filter(move |&b| b != a).map(move |b| (a, b))
        })
        .collect();
    let matches: Vec<_> = pairs
        .par_iter()
        .map(|&(a, b)| -> Result<_, FactorError> {
            Ok(associate(
                &surfaces[a],
                &ranges[a],
                &pose(a)?,
                &surfaces[b],
                &pose(b)?,
                &params.readings,
            ))
        })
        .collect::<Result<_, _>>()?;
    let mut graph = FactorGraph::new();
    for e in kept {
        graph.add(e.factor(None)?);
    }
    // the readings that found a surface, in key order
    let mut used: Vec<Vec<bool>> = ranges.iter().map(|r| vec![false; r.len()]).collect();
    for (&(a, _), m) in pairs.iter().zip(&matches) {
        for s in m {
            used[a][s.reading] = true;
        }
    }
    let with_bias = params.readings.noise.sigma_surface > 0.0 && stage == Stage::Covariance;
    let mut values = poses.clone();
    let mut range_keys = Vec::new();
    let mut bias_keys = std::collections::BTreeSet::new();
    for (k, u) in used.iter().enumerate() {
        for (i, _) in u.iter().enumerate().filter(|(_, u)| **u) {
            let key = range_key(k, i);
            let reading = &surfaces[k].readings[i];
            let incidence = surfaces[k]
                .prepared
                .surface(i)
                .map_or(std::f64::consts::FRAC_PI_2, |s| s.incidence);
            let sigma = params.readings.beam.sigma(measured[k][i], incidence);
            match surfaces[k].prepared.surface_run(i) {
                Some(run) if with_bias => {
                    let b = bias_key(k, run);
                    graph.add(reading_on_surface(
                        [key, b],
                        reading,
                        sigma,
                        incidence,
                        params.readings.beam.min_incidence,
                    )?);
                    bias_keys.insert(b);
                }
                _ => {
                    graph.add(reading_prior(key, reading, sigma)?);
                }
            }
            values.insert(key, BeamRange(ranges[k][i]))?;
            range_keys.push(key);
        }
    }
    let sigma_s = NoiseModel::isotropic(1, params.readings.noise.sigma_surface.max(1e-9))?;
    for &b in &bias_keys {
        graph.add(flatsam_factors::PriorFactor::new(
            b,
            SurfaceBias(0.0),
            sigma_s.clone(),
        )?);
        values.insert(b, SurfaceBias(0.0))?;
    }
    // how many scans lean on each measured reading's line: a line fitted to measured readings is
    // held fixed in each factor that uses it, so the scans that use it share what it tells
    let mut users: std::collections::BTreeMap<(usize, usize), std::collections::BTreeSet<usize>> =
        Default::default();
    for (&(a, b), m) in pairs.iter().zip(&matches) {
        for s in m {
            users.entry((b, s.nearest)).or_default().insert(a);
        }
    }
    let mut surface_list = Vec::new();
    for (&(a, b), m) in pairs.iter().zip(&matches) {
        for s in m {
            let bias = s.run.filter(|_| with_bias).map(|run| bias_key(b, run));
            if let Some(k) = bias {
                if bias_keys.insert(k) {
                    graph.add(flatsam_factors::PriorFactor::new(
                        k,
                        SurfaceBias(0.0),
                        sigma_s.clone(),
                    )?);
                    values.insert(k, SurfaceBias(0.0))?;
                }
            }
            // each pair of scans is matched both ways, so a factor carries half of what the two
            // views of the surface tell; and a line that m scans lean on tells each of them 1/m
            let sigma = match stage {
                Stage::Covariance => {
                    let m_users = users.get(&(b, s.nearest)).map_or(1, |u| u.len());
                    s.sigma * (2.0 * m_users as f64).sqrt()
                }
                Stage::Estimate => {
                    let ss = params.readings.noise.sigma_surface;
                    (s.sigma * s.sigma + ss * ss).sqrt()
                }
            };
            let mut noise = NoiseModel::isotropic(1, sigma)?;
            if let Some(k) = kernel {
                noise = noise.robust_shared(k.clone());
            }
            let f = SurfaceFactor::try_new(
                [
                    pose_key(a as u64),
                    range_key(a, s.reading),
                    pose_key(b as u64),
                ],
                bias,
                &surfaces[a].readings[s.reading],
                s.point,
                s.normal,
                noise,
            )?;
            surface_list.push((f.clone(), sigma));
            graph.add(f);
        }
    }
    Ok(Round {
        graph,
        values,
        range_keys,
        biases: bias_keys.into_iter().collect(),
        surfaces: surface_list,
    })
}
