//! One window update: optimise the active variables, then marginalise those that left.

use super::marginalize::marginalize;
use super::{Entry, Lag, UpdateReport, Window, WindowError, WindowOptimizer};
use crate::{
    GaussNewton, GaussNewtonParams, LevenbergMarquardt, LevenbergMarquardtParams, Optimizer,
    StopReason, Timings,
};
use flatsam_factors::{Factor, Key, Pose2};
use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::Instant;

impl Window {
    /// Run at most `common.max_iterations` iterations on the active variables, then marginalise
    /// the variables beyond the lag into the prior.
    pub fn update(&mut self) -> Result<UpdateReport, WindowError> {
        let t0 = Instant::now();
        if let Some(report) = self.settled_update(t0)? {
            return Ok(report);
        }
        let graph = self.graph();
        let init = self.values.clone();
        // iterate by hand: the optimizers' full report (rank diagnostics) is not needed here
        type Run = (usize, f64, f64, StopReason, Timings);
        fn run(o: &mut dyn Optimizer) -> Result<Run, WindowError> {
            let e0 = o.error();
            loop {
                let r = o.iterate()?;
                if let Some(stop) = r.stop {
                    return Ok((r.iteration, e0, r.error, stop, o.timings()));
                }
            }
        }
        let ((values, system), (iterations, initial_error, error, stop, timings)) =
            match self.params.optimizer {
                WindowOptimizer::GaussNewton => {
                    // monotone: an update has a few iterations and no room to walk uphill
                    let p = GaussNewtonParams {
                        common: self.params.common.clone(),
                        max_uphill: 0,
                    };
                    let mut o = GaussNewton::with_system(&graph, init, p, self.system.take())?;
                    let r = run(&mut o)?;
                    (o.into_parts(), r)
                }
                WindowOptimizer::LevenbergMarquardt => {
                    let p = LevenbergMarquardtParams {
                        common: self.params.common.clone(),
                        ..Default::default()
                    };
                    let mut o =
                        LevenbergMarquardt::with_system(&graph, init, p, self.system.take())?;
                    let r = run(&mut o)?;
                    (o.into_parts(), r)
                }
            };
        drop(graph);
        self.stats.reused_analyses += usize::from(system.reused_analysis());
        // kept for the next update: its buffers, and its analysis if the window keeps its shape
        self.system = Some(system);
        self.values = values;
        self.settled = stop.converged();
        self.last_error = error;
        let t1 = Instant::now();
        self.stats.optimized_updates += 1;
        self.stats.iterations += iterations;
        self.stats.timings += timings;
        self.finish(t0, t1, iterations, initial_error, error, stop, timings)
    }

    /// When the last update converged and every fresh factor is met at the current estimate, the
    /// estimate is still optimal: skip the iterations.
    fn settled_update(&mut self, t0: Instant) -> Result<Option<UpdateReport>, WindowError> {
        let tol = self.params.common.absolute_tolerance;
        if !self.settled {
            return Ok(None);
        }
        let mut added = 0.0;
        for id in &self.fresh {
            if let Some(e) = self.factors.get(id) {
                added += e.factor.error(&self.values)?;
                if added > tol {
                    return Ok(None);
                }
            }
        }
        let t1 = Instant::now();
        let e = self.last_error + added;
        self.last_error = e;
        let r = self.finish(
            t0,
            t1,
            0,
            e,
            e,
            StopReason::AbsoluteDecrease,
            Timings::default(),
        )?;
        Ok(Some(r))
    }

    #[allow(clippy::too_many_arguments)]
    fn finish(
        &mut self,
        t0: Instant,
        t1: Instant,
        iterations: usize,
        initial_error: f64,
        error: f64,
        stop_reason: StopReason,
        timings: Timings,
    ) -> Result<UpdateReport, WindowError> {
        self.fresh.clear();
        let marginalized = self.marginalize_old()?;
        let t2 = Instant::now();
        self.stats.updates += 1;
        self.stats.marginalized += marginalized.len();
        self.stats.marginalize_time += t2 - t1;
        if self.prior_stats.dimension > self.stats.max_prior.dimension {
            self.stats.max_prior = self.prior_stats.clone();
        }
        if self.prior_stats.dense {
            self.stats.dense_updates += 1;
        }
        Ok(UpdateReport {
            iterations,
            initial_error,
            error,
            stop_reason,
            marginalized,
            prior: self.prior_stats.clone(),
            active_states: self.states.len(),
            active_landmarks: self.landmarks.len(),
            active_factors: self.factors.len(),
            optimize_time: t1 - t0,
            marginalize_time: t2 - t1,
            timings,
        })
    }

    /// The states beyond the lag, and the landmarks no remaining active state observes.
    fn leaving(&mut self) -> BTreeSet<Key> {
        let mut states = Vec::new();
        match self.params.lag {
            Lag::Poses(n) => {
                while self.states.len() > n {
                    states.extend(self.states.pop_front());
                }
            }
            Lag::Seconds(s) => {
                let newest = self.states.back().map_or(f64::NEG_INFINITY, |x| x.1);
                while self.states.front().is_some_and(|x| x.1 < newest - s) {
                    states.extend(self.states.pop_front());
                }
            }
        }
        let mut m: BTreeSet<Key> = states.iter().map(|x| x.0).collect();
        if let Some(&(k, _)) = states.last() {
            if let Ok(p) = self.values.get::<Pose2>(k) {
                self.global.reference = Some((k, *p));
            }
        }
        // landmarks among the neighbours of the leaving states
        let mut candidates = BTreeSet::new();
        for k in &m {
            for id in self.adjacency.get(k).into_iter().flatten() {
                for key in self.factors[id].factor.keys() {
                    if self.landmarks.contains(key) {
                        candidates.insert(*key);
                    }
                }
            }
        }
        let is_kept_state =
            |k: &Key| !m.contains(k) && !self.landmarks.contains(k) && self.values.contains(*k);
        // a local variable leaves with the first state it shares a factor with; the others stay
        // while some remaining state observes them
        let leaving_landmarks: Vec<Key> = candidates
            .into_iter()
            .filter(|l| {
                self.local.contains(l)
                    || !self
                        .adjacency
                        .get(l)
                        .into_iter()
                        .flatten()
                        .any(|id| self.factors[id].factor.keys().iter().any(is_kept_state))
            })
            .collect();
        m.extend(leaving_landmarks);
        let retired = std::mem::take(&mut self.retired);
        m.extend(retired.into_iter().filter(|k| self.values.contains(*k)));
        m
    }

    /// Marginalise what left; returns the keys, sorted.
    fn marginalize_old(&mut self) -> Result<Vec<Key>, WindowError> {
        let m = self.leaving();
        if m.is_empty() {
            return Ok(Vec::new());
        }
        let ids: BTreeSet<u64> = m
            .iter()
            .flat_map(|k| self.adjacency.get(k).into_iter().flatten().copied())
            .collect();
        let removed: Vec<Entry> = ids.iter().filter_map(|&id| self.remove_entry(id)).collect();
        let factors: Vec<&dyn Factor> = removed.iter().map(|e| e.factor.as_ref()).collect();
        let (prior, stats) = marginalize(
            &m,
            &factors,
            self.prior.as_deref(),
            &self.values,
            &self.params.common.fixed,
            self.params.dense_prior_variables,
        )?;
        self.prior = prior.map(Arc::new);
        self.prior_stats = stats;
        // the boundary serves only to recentre the prior on the map when a solution is adopted
        let keep_boundary = self.params.adopt_global && self.params.anchor_late_factors;
        for &k in &m {
            if let Some(v) = self.values.remove(k) {
                if self.local.contains(&k) {
                    if keep_boundary {
                        self.local_left.set_boxed(k, v);
                    }
                } else {
                    self.global.values.set_boxed(k, v);
                }
            }
            self.landmarks.remove(&k);
            self.adjacency.remove(&k);
            self.left.insert(k);
        }
        if !keep_boundary {
            return Ok(m.into_iter().collect());
        }
        self.boundary
            .extend(removed.into_iter().map(|e| e.late.unwrap_or(e.factor)));
        let values = &self.values;
        self.boundary
            .retain(|f| f.keys().iter().any(|k| values.contains(*k)));
        if !self.local_left.is_empty() {
            // the left local values only the remaining boundary factors still read
            let needed: BTreeSet<Key> = self
                .boundary
                .iter()
                .flat_map(|f| f.keys().iter().copied())
                .filter(|k| self.local_left.contains(*k))
                .collect();
            let mut kept = flatsam_factors::Values::new();
            for k in needed {
                if let Some(v) = self.local_left.get_dyn(k) {
                    kept.set_boxed(k, v.clone_box());
                }
            }
            self.local_left = kept;
        }
        Ok(m.into_iter().collect())
    }
}
