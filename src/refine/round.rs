//! One round of the refinement: the problem of the kept pose edges, the readings' priors, the
//! surface biases and the surface factors, at the current poses and ranges.

use super::{RefineError, RefineParams};
use crate::keyframes::PoseEdge;
pub(super) use crate::keys::range_key;
use crate::keys::{bias_key, pose_key};
use flatsam_factors::readings::{
    associate, reading_on_surface, reading_prior, BeamRange, ScanSurfaces, SurfaceBias,
    SurfaceFactor, SurfaceMatch,
};
use flatsam_factors::{
    FactorError, FactorGraph, Key, NoiseModel, Pose2, PriorFactor, RobustKernel, Values,
};
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// One round's problem: the kept pose edges, then the range priors, then the surface factors.
pub(super) struct Round {
    pub graph: FactorGraph,
    pub values: Values,
    pub range_keys: Vec<Key>,
    /// The biases' keys.
    pub biases: Vec<Key>,
    /// The surface factors (also in `graph`) with their σ, for their χ².
    pub surfaces: Vec<(SurfaceFactor, f64)>,
}

/// What a round's problem is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Stage {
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

/// The graph and values under construction, and the surface biases added so far.
struct Builder<'a> {
    graph: FactorGraph,
    values: Values,
    bias_keys: BTreeSet<Key>,
    sigma_s: NoiseModel,
    params: &'a RefineParams,
}

impl Builder<'_> {
    /// The bias `b` of a surface run with its prior, once.
    fn bias(&mut self, b: Key) -> Result<(), RefineError> {
        if self.bias_keys.insert(b) {
            self.graph
                .add(PriorFactor::new(b, SurfaceBias(0.0), self.sigma_s.clone())?);
            self.values.insert(b, SurfaceBias(0.0))?;
        }
        Ok(())
    }
}

#[allow(clippy::too_many_arguments)]
pub(super) fn build_round(
    surfaces: &[ScanSurfaces],
    pairs: &[(usize, usize)],
    ranges: &[Vec<f64>],
    poses: &Values,
    kept: &[&PoseEdge],
    kernel: &Option<Arc<dyn RobustKernel>>,
    params: &RefineParams,
    stage: Stage,
) -> Result<Round, RefineError> {
    let pose = |k: usize| poses.get::<Pose2>(pose_key(k as u64)).copied();
    // every pair associated in parallel, collected in order
    let matches: Vec<Vec<SurfaceMatch>> = pairs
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
    let mut b = Builder {
        graph: FactorGraph::new(),
        values: poses.clone(),
        bias_keys: BTreeSet::new(),
        sigma_s: NoiseModel::isotropic(1, params.readings.noise.sigma_surface.max(1e-9))?,
        params,
    };
    for e in kept {
        b.graph.add(e.factor(None)?);
    }
    let with_bias = params.readings.noise.sigma_surface > 0.0 && stage == Stage::Covariance;
    let range_keys = add_readings(&mut b, surfaces, pairs, &matches, ranges, with_bias)?;
    let surface_list = add_surfaces(&mut b, surfaces, pairs, &matches, kernel, stage, with_bias)?;
    Ok(Round {
        graph: b.graph,
        values: b.values,
        range_keys,
        biases: b.bias_keys.into_iter().collect(),
        surfaces: surface_list,
    })
}

/// The readings that found a surface, in key order, as range variables with their priors (on
/// their surface run's bias when `with_bias`); their keys.
fn add_readings(
    b: &mut Builder,
    surfaces: &[ScanSurfaces],
    pairs: &[(usize, usize)],
    matches: &[Vec<SurfaceMatch>],
    ranges: &[Vec<f64>],
    with_bias: bool,
) -> Result<Vec<Key>, RefineError> {
    let mut used: Vec<Vec<bool>> = ranges.iter().map(|r| vec![false; r.len()]).collect();
    for (&(a, _), m) in pairs.iter().zip(matches) {
        for s in m {
            used[a][s.reading] = true;
        }
    }
    let beam = &b.params.readings.beam;
    let mut range_keys = Vec::new();
    for (k, u) in used.iter().enumerate() {
        for (i, _) in u.iter().enumerate().filter(|(_, u)| **u) {
            let key = range_key(k, i);
            let reading = &surfaces[k].readings[i];
            let incidence = surfaces[k].incidence(i);
            let sigma = beam.sigma(reading.range, incidence);
            match surfaces[k].prepared.surface_run(i) {
                Some(run) if with_bias => {
                    let bias = bias_key(k, run);
                    b.graph.add(reading_on_surface(
                        [key, bias],
                        reading,
                        sigma,
                        incidence,
                        beam.min_incidence,
                    )?);
                    b.bias_keys.insert(bias);
                }
                _ => {
                    b.graph.add(reading_prior(key, reading, sigma)?);
                }
            }
            b.values.insert(key, BeamRange(ranges[k][i]))?;
            range_keys.push(key);
        }
    }
    // the readings' biases, with their priors
    for &bias in &b.bias_keys {
        b.graph
            .add(PriorFactor::new(bias, SurfaceBias(0.0), b.sigma_s.clone())?);
        b.values.insert(bias, SurfaceBias(0.0))?;
    }
    Ok(range_keys)
}

/// A surface factor per association, weighted for `stage`; with their σ.
#[allow(clippy::too_many_arguments)]
fn add_surfaces(
    b: &mut Builder,
    surfaces: &[ScanSurfaces],
    pairs: &[(usize, usize)],
    matches: &[Vec<SurfaceMatch>],
    kernel: &Option<Arc<dyn RobustKernel>>,
    stage: Stage,
    with_bias: bool,
) -> Result<Vec<(SurfaceFactor, f64)>, RefineError> {
    // how many scans lean on each measured reading's line: a line fitted to measured readings is
    // held fixed in each factor that uses it, so the scans that use it share what it tells
    // (counted only for the covariance, which alone weighs by it)
    let mut users: BTreeMap<(usize, usize), BTreeSet<usize>> = Default::default();
    for (&(a, sb), m) in pairs.iter().zip(matches) {
        for s in m.iter().filter(|_| stage == Stage::Covariance) {
            users.entry((sb, s.nearest)).or_default().insert(a);
        }
    }
    let mut surface_list = Vec::new();
    for (&(a, sb), m) in pairs.iter().zip(matches) {
        for s in m {
            let bias = s.run.filter(|_| with_bias).map(|run| bias_key(sb, run));
            if let Some(k) = bias {
                b.bias(k)?;
            }
            // each pair of scans is matched both ways, so a factor carries half of what the two
            // views of the surface tell; and a line that m scans lean on tells each of them 1/m
            let sigma = match stage {
                Stage::Covariance => {
                    let m_users = users.get(&(sb, s.nearest)).map_or(1, |u| u.len());
                    s.sigma * (2.0 * m_users as f64).sqrt()
                }
                Stage::Estimate => {
                    let ss = b.params.readings.noise.sigma_surface;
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
                    pose_key(sb as u64),
                ],
                bias,
                &surfaces[a].readings[s.reading],
                s.point,
                s.normal,
                noise,
            )?;
            surface_list.push((f.clone(), sigma));
            b.graph.add(f);
        }
    }
    Ok(surface_list)
}
