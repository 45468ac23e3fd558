//! The window's parameters: its lag, its optimizer, and what it does with the global graph.

use crate::{LevenbergMarquardtParams, NonlinearParams};

/// How long a state stays in the window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lag {
    /// The newest `n` states stay active.
    Poses(usize),
    /// States with a timestamp at least the newest one minus this many seconds stay active.
    Seconds(f64),
}

/// The optimizer each [`Window::update`](super::Window::update) runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum WindowOptimizer {
    /// Gauss-Newton.
    #[cfg_attr(feature = "clap", value(name = "gn"))]
    GaussNewton,
    /// Levenberg-Marquardt.
    #[default]
    #[cfg_attr(feature = "clap", value(name = "lm"))]
    LevenbergMarquardt,
}

/// Parameters of a [`Window`](super::Window).
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct WindowParams {
    /// How long a state stays in the window.
    pub lag: Lag,
    /// The optimizer each update runs.
    pub optimizer: WindowOptimizer,
    /// Per-update iterations and stopping rule, ordering, and the fixed variables (held at their
    /// value; a fixed variable that leaves the window is conditioned on). Default: at most 3
    /// iterations, relative / absolute decrease 1e-5, [`NonlinearParams::model_convergence`] on
    /// (a loop closure is usually absorbed by one iteration, which the model then shows), one
    /// thread.
    pub common: NonlinearParams,
    /// Also give a late factor (one touching a variable that left) to the window, with the old
    /// variables held at their global estimate. On by default; off, the window ignores late factors
    /// until the global graph's correction re-anchors it (and its covariances stay conservative).
    pub anchor_late_factors: bool,
    /// When a global solution is applied, the active variables take the map's values (on by
    /// default: the window then starts from the map). Off, the window is only moved rigidly onto
    /// the map, keeping its own estimate of its variables: for a window that holds what the map
    /// does not (local factors,
    /// [`Window::add_local_factor`](super::Window::add_local_factor)), whose shape the map's
    /// values would undo.
    pub adopt_global: bool,
    /// A prior coupling at least this many variables with at least half of its information
    /// non-zero is reported dense ([`PriorStats::dense`](super::PriorStats::dense)).
    pub dense_prior_variables: usize,
    /// The global graph's solve: warm-started Levenberg-Marquardt, GTSAM's defaults.
    pub global: LevenbergMarquardtParams,
}

impl WindowParams {
    /// Defaults with the given lag.
    pub fn with_lag(lag: Lag) -> Self {
        let common = NonlinearParams {
            max_iterations: 3,
            model_convergence: true,
            threads: 1,
            ..Default::default()
        };
        WindowParams {
            lag,
            optimizer: WindowOptimizer::default(),
            common,
            anchor_late_factors: true,
            adopt_global: true,
            dense_prior_variables: 20,
            global: LevenbergMarquardtParams::default(),
        }
    }
}

impl Default for WindowParams {
    /// A lag of 100 poses.
    fn default() -> Self {
        Self::with_lag(Lag::Poses(100))
    }
}
