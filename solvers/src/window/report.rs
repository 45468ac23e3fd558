//! What the window tells of itself: the account of each update and the counters over its life.

use super::PriorStats;
use crate::{StopReason, Timings};
use flatsam_factors::Key;
use std::time::Duration;

/// The account of one [`Window::update`](super::Window::update).
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct UpdateReport {
    /// Iterations run: 0 when the update had nothing to do (the last update converged and the new
    /// factors are met at the current estimate, as a new pose predicted by its odometry is).
    pub iterations: usize,
    /// The window's error (its factors and prior) before and after the iterations.
    pub initial_error: f64,
    /// The window's error after the iterations.
    pub error: f64,
    /// Why the iterations stopped ([`StopReason::AbsoluteDecrease`] when there was nothing to do).
    pub stop_reason: StopReason,
    /// Variables marginalised by this update, in key order.
    pub marginalized: Vec<Key>,
    /// The prior after this update.
    pub prior: PriorStats,
    /// Active states after the update.
    pub active_states: usize,
    /// Active landmarks after the update.
    pub active_landmarks: usize,
    /// Factors in the window after the update (the prior not counted).
    pub active_factors: usize,
    /// Time spent optimizing.
    pub optimize_time: Duration,
    /// Time spent marginalising.
    pub marginalize_time: Duration,
    /// The optimizer's stages within `optimize_time` (all zero when the update had nothing to do).
    pub timings: Timings,
}

/// Counters over the window's life.
#[derive(Clone, Debug, Default)]
#[non_exhaustive]
pub struct WindowStats {
    /// Updates run.
    pub updates: usize,
    /// Variables marginalised, summed over the updates.
    pub marginalized: usize,
    /// Factors whose variables were all active when added.
    pub window_factors: usize,
    /// Factors touching a variable that had left (they went to the global graph).
    pub late_factors: usize,
    /// Factors the window alone holds
    /// ([`Window::add_local_factor`](super::Window::add_local_factor)).
    pub local_factors: usize,
    /// Factors the global graph alone holds
    /// ([`Window::add_global_factor`](super::Window::add_global_factor)).
    pub global_only_factors: usize,
    /// Global solutions applied.
    pub global_solves: usize,
    /// Wall time of the applied global solves, summed.
    pub global_time: Duration,
    /// Wall time of the longest applied global solve.
    pub max_global_time: Duration,
    /// The largest prior so far.
    pub max_prior: PriorStats,
    /// Updates after which the prior was dense.
    pub dense_updates: usize,
    /// Updates that ran the optimizer (the others found the estimate still optimal).
    pub optimized_updates: usize,
    /// Optimizer iterations, summed over the updates.
    pub iterations: usize,
    /// Optimized updates whose graph had the previous optimized one's shape, so that the ordering
    /// and the symbolic factorisation were reused ([`crate::LinearSystem::reanalyze`]).
    pub reused_analyses: usize,
    /// The optimizer's stages, summed over the updates.
    pub timings: Timings,
    /// Time spent marginalising, summed.
    pub marginalize_time: Duration,
}
