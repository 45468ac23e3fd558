//! A fixed-lag smoother for online operation ([`Window`]), tied to a global pose graph so that no
//! measurement is lost.
//!
//! ## The window
//!
//! Variables and factors arrive incrementally. *States* (poses, added with a sequence position and
//! optionally a timestamp) are kept while they are within the lag — the newest `n` states
//! ([`Lag::Poses`]) or those younger than `t` seconds than the newest ([`Lag::Seconds`]).
//! *Landmarks* (points, lines) stay while some active state observes them. [`Window::update`] runs
//! a few Gauss-Newton or Levenberg-Marquardt iterations on the active variables, then marginalises
//! the variables that left: the factors touching them and the current prior are linearised, and
//! the Schur complement onto their Markov blanket becomes a new [`LinearPrior`] replacing the old
//! one, with first-estimate Jacobians (see the `marginalize` module's notes). Its size is reported
//! ([`PriorStats`]); when it grows dense, the report says so — it is never sparsified.
//!
//! ## The global graph
//!
//! Every factor also goes to a global graph, and every variable leaving the window keeps its
//! estimate there. A factor to a variable that already left (a loop closure to an old pose) cannot
//! enter the prior: it goes to the global graph, which the caller re-solves when it sees fit
//! ([`Window::solve_global`], or [`Window::global_job`] on another thread and
//! [`Window::apply_global`]); the correction is fed back by re-anchoring the window. With
//! [`WindowParams::anchor_late_factors`] (the default) such a factor also enters the window with
//! its old end held at the global estimate, so the window's estimate stays consistent with the map
//! between global solves. [`Window::estimate`] is one estimate of the whole trajectory: the global
//! graph's for the variables that left, the window's for the active ones.
//!
//! ## What the window keeps to itself
//!
//! Some measurements serve the window and not the map: a laser scan's readings as variables, tied
//! to the surfaces the neighbouring scans see, align the window's scans jointly, but a global
//! graph holding every reading of a long log would grow a hundredfold. *Local* variables and
//! factors ([`Window::add_local_variable`], [`Window::add_local_factor`]) live in the window
//! alone, and leave it by the Schur complement like any other variable: when the caller retires
//! them ([`Window::retire`]) or when a state they share a factor with leaves, whichever is first.
//! What they told about the states stays in the prior. The map then takes what the caller gives it
//! in their place ([`Window::add_global_factor`]: e.g. the pairwise matches of those scans), so no
//! measurement counts twice in either graph. Such a window should keep its own estimate when a
//! global solution lands, moved rigidly onto the map, rather than take the map's values, which
//! lack what it knows ([`WindowParams::adopt_global`]).

mod global;
mod local;
mod marginalize;
mod params;
mod report;
mod rigid;
mod shared;
mod update;

pub use global::{GlobalCorrection, GlobalJob, GlobalSolution};
pub use marginalize::PriorStats;
pub use params::{Lag, WindowOptimizer, WindowParams};
pub use report::{UpdateReport, WindowStats};

use crate::{LinearSystem, Marginals, SolverError};
use flatsam_factors::nalgebra::DMatrix;
use flatsam_factors::{
    Factor, FactorError, FactorGraph, Key, LinearPrior, Pose2, Values, Variable,
};
use global::GlobalGraph;
use shared::{AnchoredFactor, SharedFactor};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;

/// Errors of the window.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WindowError {
    /// The key was already added to the window (it may have left since).
    #[error("variable {0} was already added to the window")]
    DuplicateVariable(Key),
    /// A factor touches a key that was never added.
    #[error("a factor touches variable {0}, which was never added to the window")]
    UnknownVariable(Key),
    /// A state without a timestamp under a [`Lag::Seconds`] lag.
    #[error("state {0} has no timestamp, but the lag is in seconds")]
    MissingTimestamp(Key),
    /// A timestamp that is not finite or is older than the newest state's.
    #[error("timestamp {time} of state {key} is not finite or is older than the newest state's ({newest})")]
    BadTimestamp {
        /// The state being added.
        key: Key,
        /// Its timestamp (s).
        time: f64,
        /// The newest state's timestamp (s; −∞ before the first).
        newest: f64,
    },
    /// The variable is not (or no longer) active.
    #[error("variable {0} is not active in the window")]
    NotActive(Key),
    /// A factor for the global graph touches a variable the window keeps to itself.
    #[error("variable {0} is local to the window: only a local factor may touch it")]
    LocalVariable(Key),
    /// A parameter outside its domain; the payload says which.
    #[error("invalid window parameter: {0}")]
    InvalidParameter(String),
    /// A global solution taken before the last applied one, or by another window.
    #[error("the global solution was taken before the last applied one (or by another window)")]
    StaleSolution,
    /// A NaN or an infinity while marginalising.
    #[error("non-finite number while marginalising (a factor returned NaN or inf)")]
    NonFinite,
    /// A factor or a value failed.
    #[error(transparent)]
    Factor(#[from] FactorError),
    /// The optimizer or the linear solver failed.
    #[error(transparent)]
    Solver(#[from] SolverError),
}

/// Where [`Window::add_factor`] put a factor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Placement {
    /// Every variable is active: the window (and the global graph).
    Window,
    /// Some variable has left the window: the global graph; `anchored` when the window also holds
    /// it with the old variables at their global estimate.
    Global {
        /// Whether the window also holds the factor.
        anchored: bool,
    },
}

pub(crate) struct Entry {
    pub factor: Arc<dyn Factor>,
    /// For a late factor held with anchors: the factor itself.
    pub late: Option<Arc<dyn Factor>>,
}

/// A fixed-lag smoother with a global pose graph beside it. See the module notes.
pub struct Window {
    params: WindowParams,
    /// Estimates of the active variables.
    values: Values,
    /// Active states in arrival order, with their time (the sequence number without a timestamp).
    states: VecDeque<(Key, f64)>,
    landmarks: BTreeSet<Key>,
    /// Variables that have left.
    left: BTreeSet<Key>,
    /// The local variables, active or left.
    local: BTreeSet<Key>,
    /// Local variables to marginalise at the next update.
    retired: BTreeSet<Key>,
    /// The values of left local variables that a boundary factor still needs.
    local_left: Values,
    factors: BTreeMap<u64, Entry>,
    adjacency: BTreeMap<Key, BTreeSet<u64>>,
    next_factor: u64,
    prior: Option<Arc<LinearPrior>>,
    prior_stats: PriorStats,
    /// Factors folded into the prior that still touch an active variable.
    boundary: Vec<Arc<dyn Factor>>,
    global: GlobalGraph,
    sequence: u64,
    newest_time: Option<f64>,
    stats: WindowStats,
    /// Window factors added since the last update.
    fresh: Vec<u64>,
    /// The last update converged and nothing but fresh factors changed since.
    settled: bool,
    /// The window's error after the last update.
    last_error: f64,
    /// The last update's linear system, reused by the next.
    system: Option<LinearSystem>,
}

impl Window {
    /// An empty window. `Err(InvalidParameter)` on a lag of zero poses, or of a negative or
    /// non-finite number of seconds.
    pub fn new(params: WindowParams) -> Result<Self, WindowError> {
        match params.lag {
            Lag::Poses(0) => {
                return Err(WindowError::InvalidParameter(
                    "the lag must keep at least one pose".into(),
                ))
            }
            Lag::Seconds(s) if !(s.is_finite() && s >= 0.0) => {
                return Err(WindowError::InvalidParameter(format!("lag of {s} seconds")))
            }
            _ => {}
        }
        Ok(Window {
            params,
            values: Values::new(),
            states: VecDeque::new(),
            landmarks: BTreeSet::new(),
            left: BTreeSet::new(),
            local: BTreeSet::new(),
            retired: BTreeSet::new(),
            local_left: Values::new(),
            factors: BTreeMap::new(),
            adjacency: BTreeMap::new(),
            next_factor: 0,
            prior: None,
            prior_stats: PriorStats::default(),
            boundary: Vec::new(),
            global: GlobalGraph::new(),
            sequence: 0,
            newest_time: None,
            stats: WindowStats::default(),
            fresh: Vec::new(),
            settled: false,
            last_error: 0.0,
            system: None,
        })
    }
    /// The window's parameters.
    pub fn params(&self) -> &WindowParams {
        &self.params
    }

    fn check_new(&self, key: Key) -> Result<(), WindowError> {
        if self.values.contains(key) || self.left.contains(&key) {
            return Err(WindowError::DuplicateVariable(key));
        }
        Ok(())
    }

    /// Add a state (a pose, or any time-indexed variable); `timestamp` in seconds, required with a
    /// lag in seconds, non-decreasing.
    pub fn add_variable<V: Variable>(
        &mut self,
        key: Key,
        value: V,
        timestamp: Option<f64>,
    ) -> Result<(), WindowError> {
        self.check_new(key)?;
        let time = match (timestamp, self.params.lag) {
            (Some(t), _) => {
                let newest = self.newest_time.unwrap_or(f64::NEG_INFINITY);
                if !t.is_finite() || t < newest {
                    return Err(WindowError::BadTimestamp {
                        key,
                        time: t,
                        newest,
                    });
                }
                self.newest_time = Some(t);
                t
            }
            (None, Lag::Seconds(_)) => return Err(WindowError::MissingTimestamp(key)),
            (None, Lag::Poses(_)) => self.sequence as f64,
        };
        self.sequence += 1;
        self.values.insert(key, value)?;
        self.states.push_back((key, time));
        Ok(())
    }
    /// Add a pose state.
    pub fn add_pose(
        &mut self,
        key: Key,
        pose: Pose2,
        timestamp: Option<f64>,
    ) -> Result<(), WindowError> {
        self.add_variable(key, pose, timestamp)
    }
    /// Add a landmark: it stays active while a factor links it to an active state.
    pub fn add_landmark<V: Variable>(&mut self, key: Key, value: V) -> Result<(), WindowError> {
        self.check_new(key)?;
        self.values.insert(key, value)?;
        self.landmarks.insert(key);
        Ok(())
    }

    /// Add a factor on variables already added (active, or already left the window).
    pub fn add_factor(&mut self, factor: impl Factor + 'static) -> Result<Placement, WindowError> {
        self.add_factor_shared(Arc::new(factor))
    }
    /// [`Window::add_factor`] for a boxed factor.
    pub fn add_boxed_factor(&mut self, factor: Box<dyn Factor>) -> Result<Placement, WindowError> {
        self.add_factor_shared(Arc::from(factor))
    }
    /// For a factor of the global graph: whether it touches a variable that has left, and whether
    /// it touches an active one. `Err` on a local or an unknown variable.
    fn global_keys(&self, keys: &[Key]) -> Result<(bool, bool), WindowError> {
        let (mut late, mut any_active) = (false, false);
        for &k in keys {
            if self.local.contains(&k) {
                return Err(WindowError::LocalVariable(k));
            }
            if self.values.contains(k) {
                any_active = true;
            } else if self.left.contains(&k) {
                late = true;
            } else {
                return Err(WindowError::UnknownVariable(k));
            }
        }
        Ok((late, any_active))
    }
    fn add_factor_shared(&mut self, factor: Arc<dyn Factor>) -> Result<Placement, WindowError> {
        let (late, any_active) = self.global_keys(factor.keys())?;
        self.global.factors.push(factor.clone());
        if !late {
            self.insert_entry(Entry { factor, late: None });
            self.stats.window_factors += 1;
            return Ok(Placement::Window);
        }
        self.global.pending += 1;
        self.global.late += 1;
        self.stats.late_factors += 1;
        if !(self.params.anchor_late_factors && any_active) {
            return Ok(Placement::Global { anchored: false });
        }
        let anchored = self.anchor(&factor)?;
        self.insert_entry(Entry {
            factor: Arc::new(anchored),
            late: Some(factor),
        });
        Ok(Placement::Global { anchored: true })
    }
    /// The window's view of a late factor, its old variables at their global estimate.
    fn anchor(&self, factor: &Arc<dyn Factor>) -> Result<AnchoredFactor, WindowError> {
        let mut anchors = Values::new();
        for &k in factor.keys() {
            if !self.values.contains(k) {
                let v = self
                    .global
                    .values
                    .get_dyn(k)
                    .ok_or(WindowError::UnknownVariable(k))?;
                anchors.set_boxed(k, v.clone_box());
            }
        }
        Ok(AnchoredFactor::new(
            factor.clone(),
            |k| self.values.contains(k),
            anchors,
        )?)
    }
    fn insert_entry(&mut self, e: Entry) {
        let id = self.next_factor;
        self.next_factor += 1;
        self.fresh.push(id);
        for &k in e.factor.keys() {
            self.adjacency.entry(k).or_default().insert(id);
        }
        self.factors.insert(id, e);
    }
    pub(crate) fn remove_entry(&mut self, id: u64) -> Option<Entry> {
        let e = self.factors.remove(&id)?;
        for k in e.factor.keys() {
            if let Some(s) = self.adjacency.get_mut(k) {
                s.remove(&id);
                if s.is_empty() {
                    self.adjacency.remove(k);
                }
            }
        }
        Some(e)
    }

    /// The window's factors and prior as one graph.
    pub fn graph(&self) -> FactorGraph {
        let mut g = FactorGraph::new();
        for e in self.factors.values() {
            g.add_boxed(Box::new(SharedFactor(e.factor.clone())));
        }
        if let Some(p) = &self.prior {
            g.add_boxed(Box::new(SharedFactor(p.clone())));
        }
        g
    }
    /// Estimates of the active variables.
    pub fn values(&self) -> &Values {
        &self.values
    }
    /// One estimate of every variable but the local ones: the global graph's for those that left
    /// the window, the window's for the active ones.
    pub fn estimate(&self) -> Values {
        let mut v = self.global.values.clone();
        v.extend(self.shared_values());
        v
    }
    /// The active variables the global graph knows (all but the local ones).
    fn shared_values(
        &self,
    ) -> impl Iterator<Item = (Key, Box<dyn flatsam_factors::DynVariable>)> + '_ {
        self.values
            .iter()
            .filter(|(k, _)| !self.local.contains(k))
            .map(|(k, x)| (k, x.clone_box()))
    }
    /// The current estimate of one variable, active or not.
    pub fn value<V: Variable>(&self, key: Key) -> Result<&V, WindowError> {
        if self.values.contains(key) {
            Ok(self.values.get::<V>(key)?)
        } else {
            Ok(self.global.values.get::<V>(key)?)
        }
    }
    /// Whether `key` is an active variable (state or landmark).
    pub fn is_active(&self, key: Key) -> bool {
        self.values.contains(key)
    }
    /// Active states, oldest first.
    pub fn active_states(&self) -> impl Iterator<Item = Key> + '_ {
        self.states.iter().map(|(k, _)| *k)
    }
    /// Active landmarks, in key order.
    pub fn active_landmarks(&self) -> impl Iterator<Item = Key> + '_ {
        self.landmarks.iter().copied()
    }
    /// The marginal prior, if anything has left the window.
    pub fn prior(&self) -> Option<&LinearPrior> {
        self.prior.as_deref()
    }
    /// Size and fill of the current prior.
    pub fn prior_stats(&self) -> &PriorStats {
        &self.prior_stats
    }
    /// Counters over the window's life.
    pub fn stats(&self) -> &WindowStats {
        &self.stats
    }
    /// Late factors the last applied global solve did not include.
    pub fn pending_late_factors(&self) -> usize {
        self.global.pending
    }
    /// Factors in the global graph (all so far).
    pub fn global_factors(&self) -> usize {
        self.global.factors.len()
    }
    /// Marginal covariance of an active variable, from the window's factors and prior linearised
    /// at the current estimate (`dim × dim`, in the tangent space at the estimate).
    pub fn marginal_covariance(&self, key: Key) -> Result<DMatrix<f64>, WindowError> {
        if !self.values.contains(key) {
            return Err(WindowError::NotActive(key));
        }
        let graph = self.graph();
        let mut m = Marginals::new(&graph, &self.values, &self.params.common.fixed)?;
        Ok(m.marginal_covariance(key)?)
    }
}
