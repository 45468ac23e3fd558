//! Multi-scan odometry in the window (`slam --online-multi-scan N`): each new keyframe's scan
//! aligned jointly with the `N − 1` before it, its readings refined online.
//!
//! Pairwise matching ties each scan to its neighbours one pair at a time, and never estimates the
//! readings. Here, as in the batch refinement ([`crate::refine`]), a reading that lands on a
//! surface another scan sees becomes a range variable ([`flatsam_factors::readings`]) with its
//! sensor prior, tied by a surface factor to that scan's pose; but online, in the window:
//!
//! - when keyframe `k` arrives, its readings are associated with the surfaces of the `N − 1`
//!   keyframes before it and theirs with its own, at the window's estimate, and enter the window
//!   as **local** variables and factors ([`Window::add_local_variable`]): the global graph never
//!   holds a reading;
//! - the window's update then solves the `N` scans' poses and readings together: the scans are
//!   aligned against one another at once, not in pairs;
//! - once the `N − 1` keyframes after it have been aligned with it, a keyframe's readings are
//!   retired ([`Window::retire`]): the next update marginalises them, the Schur complement of
//!   what they told onto the poses they touched entering the window's prior. Each reading shares
//!   factors with poses only, so this costs a few flops per reading;
//! - the pairwise matches between keyframes aligned so go to the global graph alone
//!   ([`Window::add_global_factor`]) and to the final solve: the map keeps one measurement of each
//!   pair, and the window does not count the scans twice;
//! - a pair whose scans overlap too little (less than [`MultiScanParams::min_overlap`] of either
//!   scan's readings on the other's surfaces, at a turn or across a gap in a sparse log) is not
//!   aligned by its readings: its pairwise match, found by the front end's wider search, stays in
//!   the window.
//!
//! The window's estimate of each keyframe when it is the newest is the online odometry
//! ([`crate::slam::Slam::online`]).

use super::SlamError;
use crate::io::LaserLog;
use crate::keys::{pose_key, range_key};
use crate::scan_odometry::ScanOdometry;
use flatsam_factors::readings::{
    associate, reading_prior, BeamRange, ReadingsParams, ScanSurfaces, SurfaceFactor, SurfaceMatch,
};
use flatsam_factors::{Key, NoiseModel, Pose2, RobustKernel};
use flatsam_solvers::Window;
use rayon::prelude::*;
use std::sync::Arc;

/// Parameters of the window's multi-scan odometry.
#[derive(Clone, Debug, PartialEq)]
pub struct MultiScanParams {
    /// Keyframes aligned jointly: each new one with the `keyframes − 1` before it (at least 2, at
    /// most the window's lag).
    pub keyframes: usize,
    /// The readings' model and association.
    pub readings: ReadingsParams,
    /// Two keyframes are aligned by their readings when each has at least this share of its
    /// readings on the other's surfaces; otherwise their pairwise match stays in the window (the
    /// batch refinement's gate for revisits, [`crate::refine::RefineParams::revisit_overlap`]).
    pub min_overlap: f64,
}

impl Default for MultiScanParams {
    fn default() -> Self {
        MultiScanParams {
            keyframes: 5,
            readings: ReadingsParams::default(),
            min_overlap: 0.3,
        }
    }
}

/// What the multi-scan odometry did.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct MultiScanReport {
    /// Keyframes aligned jointly.
    pub keyframes: usize,
    /// Readings that became variables.
    pub readings: usize,
    /// Surface factors given to the window.
    pub surface_factors: usize,
    /// Pairwise matches given to the global graph alone.
    pub global_only_matches: usize,
    /// Keyframe pairs whose scans overlap too little to be aligned by their readings.
    pub weak_pairs: usize,
}

/// The multi-scan odometry's state.
pub(super) struct MultiScan {
    params: MultiScanParams,
    /// Each keyframe's scan as the readings see it.
    surfaces: Vec<ScanSurfaces>,
    /// For each keyframe, which readings have a variable.
    open: Vec<Vec<bool>>,
    kernel: Option<Arc<dyn RobustKernel>>,
    /// The factor `√(2 (N − 1))` of a surface factor's σ: a line fitted to one scan's measured
    /// readings and held fixed is leaned on by the readings of the `N − 1` scans around it, and
    /// each pair is matched both ways, so each factor tells that share of it (the batch
    /// refinement's covariance weighting, [`crate::refine`]). Weighting each factor by the whole
    /// fit was measured and not kept: the online estimate's 1 s spans were off by 0.193 m (at
    /// most 6.2) on ACES and 0.093 m (at most 7.8) on MIT-CSAIL, against 0.143 (1.5) and 0.074
    /// (3.0) with the share.
    reuse: f64,
    /// The newest keyframe, and the keyframes its readings were aligned with.
    current: usize,
    aligned: Vec<usize>,
    pub report: MultiScanReport,
}

impl MultiScan {
    /// The keyframes' surfaces, fitted in parallel. `Err` on parameters out of range or a window
    /// shorter than the alignment.
    pub fn new(
        log: &LaserLog,
        front: &ScanOdometry,
        params: &MultiScanParams,
        lag: usize,
    ) -> Result<Self, SlamError> {
        params.readings.validate()?;
        if !(0.0..=1.0).contains(&params.min_overlap) {
            return Err(SlamError::Invalid(format!(
                "multi-scan min_overlap {} must be in [0, 1]",
                params.min_overlap
            )));
        }
        if params.keyframes < 2 || params.keyframes > lag {
            return Err(SlamError::Invalid(format!(
                "multi-scan keyframes {} must be in 2..={lag} (the window's lag)",
                params.keyframes
            )));
        }
        let surfaces = front
            .keyframes
            .par_iter()
            .map(|kf| {
                let s = &log.scans[kf.scan];
                params.readings.surfaces(&s.scan, &s.laser_offset)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let open = surfaces
            .iter()
            .map(|s| vec![false; s.readings.len()])
            .collect();
        let kernel = super::kernel(params.readings.kernel);
        Ok(MultiScan {
            params: params.clone(),
            surfaces,
            open,
            kernel,
            reuse: (2.0 * (params.keyframes - 1) as f64).sqrt(),
            current: 0,
            aligned: Vec::new(),
            report: MultiScanReport {
                keyframes: params.keyframes,
                ..Default::default()
            },
        })
    }

    /// Keyframe `k` (already in the window) aligned with the keyframes before it: the readings
    /// of each pair on the other's surfaces, into the window, for the pairs whose scans overlap
    /// at least [`MultiScanParams::min_overlap`] both ways. The others keep their pairwise match
    /// in the window ([`MultiScan::replaces`]).
    pub fn keyframe(&mut self, k: usize, w: &mut Window) -> Result<(), SlamError> {
        let first = (k + 1).saturating_sub(self.params.keyframes);
        self.current = k;
        self.aligned.clear();
        for b in first..k {
            let (kb, bk) = (self.associate(k, b, w)?, self.associate(b, k, w)?);
            let share = |m: &[SurfaceMatch], a: usize| {
                m.len() as f64 / self.surfaces[a].readings.len().max(1) as f64
            };
            if share(&kb, k).min(share(&bk, b)) < self.params.min_overlap {
                self.report.weak_pairs += 1;
                continue;
            }
            self.add(k, b, kb, w)?;
            self.add(b, k, bk, w)?;
            self.aligned.push(b);
        }
        Ok(())
    }

    /// Whether the pairwise match from `i` into the current keyframe `j` goes to the global
    /// graph alone: the two were aligned by their readings.
    pub fn replaces(&self, i: usize, j: usize) -> bool {
        j == self.current && self.aligned.contains(&i)
    }

    /// After keyframe `k`'s update: the readings of the keyframe that has now been aligned with
    /// all its neighbours leave at the next update.
    pub fn retire(&mut self, k: usize, w: &mut Window) -> Result<(), SlamError> {
        let Some(old) = (k + 1).checked_sub(self.params.keyframes) else {
            return Ok(());
        };
        let keys: Vec<Key> = (0..self.open[old].len())
            .filter(|&i| self.open[old][i])
            .map(|i| range_key(old, i))
            .collect();
        w.retire(keys)?;
        Ok(())
    }

    /// The readings of `a` that land on the surfaces of `b`, at the window's estimate.
    fn associate(&self, a: usize, b: usize, w: &Window) -> Result<Vec<SurfaceMatch>, SlamError> {
        let pose = |w: &Window, k: usize| w.value::<Pose2>(pose_key(k as u64)).copied();
        let (xa, xb) = (pose(w, a)?, pose(w, b)?);
        let (sa, sb) = (&self.surfaces[a], &self.surfaces[b]);
        let ranges: Vec<f64> = (0..sa.readings.len())
            .map(|i| {
                let open = self.open[a][i];
                let current = open.then(|| w.value::<BeamRange>(range_key(a, i)).ok());
                current.flatten().map_or(sa.readings[i].range, |r| r.0)
            })
            .collect();
        Ok(associate(sa, &ranges, &xa, sb, &xb, &self.params.readings))
    }

    /// The readings of `a` matched to `b`'s surfaces, with their priors when new, into the window.
    fn add(
        &mut self,
        a: usize,
        b: usize,
        matches: Vec<SurfaceMatch>,
        w: &mut Window,
    ) -> Result<(), SlamError> {
        let sa = &self.surfaces[a];
        let beam = &self.params.readings.beam;
        let ss = self.params.readings.noise.sigma_surface;
        for m in matches {
            let key = range_key(a, m.reading);
            let reading = &sa.readings[m.reading];
            if !self.open[a][m.reading] {
                let incidence = sa.incidence(m.reading);
                w.add_local_variable(key, BeamRange(reading.range))?;
                w.add_local_factor(reading_prior(
                    key,
                    reading,
                    beam.sigma(reading.range, incidence),
                )?)?;
                self.open[a][m.reading] = true;
                self.report.readings += 1;
            }
            let sigma = (m.sigma * m.sigma + ss * ss).sqrt() * self.reuse;
            let mut noise = NoiseModel::isotropic(1, sigma)?;
            if let Some(k) = &self.kernel {
                noise = noise.robust_shared(k.clone());
            }
            w.add_local_factor(SurfaceFactor::try_new(
                [pose_key(a as u64), key, pose_key(b as u64)],
                None,
                reading,
                m.point,
                m.normal,
                noise,
            )?)?;
            self.report.surface_factors += 1;
        }
        Ok(())
    }
}
