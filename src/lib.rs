//! # flatsam
//!
//! Factor-graph optimisation for planar (SE(2)) laser SLAM, in one engine.
//!
//! - [`factors`] (crate `flatsam-factors`): the model — geometry, values, noise, factors.
//! - [`solvers`] (crate `flatsam-solvers`): the numerics — sparse assembly, Cholesky, optimizers.
//! - this crate: graph files and laser logs ([`io`]), problems built from them ([`problem`]), the
//!   relations metric ([`eval`]), and the `flatsam` command line.
//!
//! ```no_run
//! use flatsam::prelude::*;
//!
//! let doc = flatsam::io::read_graph("intel.g2o".as_ref(), &ReadOptions::default())?;
//! let problem = build_problem(&doc, &ProblemOptions::default())?;
//! let (values, report) = flatsam::solve::optimize(&problem, Method::LevenbergMarquardt,
//!     NonlinearParams::default(), |_| {})?;
//! println!("error {} -> {} in {} iterations", report.initial_error, report.final_error,
//!     report.iterations);
//! # let _ = values;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! See `flatsam_factors` for the conventions (retraction, residual charts, cost).

#![warn(missing_docs)]

pub use flatsam_factors as factors;
pub use flatsam_factors::nalgebra;
pub use flatsam_solvers as solvers;

pub mod corrected;
pub mod eval;
pub mod export;
pub mod io;
pub mod judge;
pub mod keyframes;
pub mod keys;
pub mod map;
pub mod online;
pub mod problem;
pub mod reference;
pub mod refine;
pub mod render;
pub mod robust;
pub mod scan_odometry;
pub mod slam;
pub mod solve;
pub mod trajectory;

/// The names most programs need.
pub mod prelude {
    pub use crate::io::{read_graph, GraphFile, ReadOptions};
    pub use crate::problem::{build_problem, Init, Problem, ProblemOptions};
    pub use crate::solve::Method;
    pub use flatsam_factors::{
        BetweenFactor, Chart, Factor, Factor1, Factor2, FactorGraph, Key, Line2, LinearizedFactor,
        NoiseModel, Point2, Pose2, PriorFactor, Residual1, Residual2, RobustKernel, Rot2, Values,
        Variable,
    };
    pub use flatsam_solvers::{
        Dogleg, DoglegParams, GaussNewton, GaussNewtonParams, LevenbergMarquardt,
        LevenbergMarquardtParams, Marginals, NonlinearParams, Optimizer, Ordering, SolveReport,
        StopReason,
    };
}
