//! # flatsam-solvers — the numerics
//!
//! Sparse nonlinear least squares on the model of `flatsam-factors`.
//!
//! ## From nonlinear to linear
//!
//! At an estimate `x`, every factor is linearised ([`flatsam_factors::Factor::linearize`]) into
//! whitened blocks, giving the local model `F(x ⊕ δ) ≈ ½ ‖J δ + b‖²`. Its minimiser solves the
//! normal equations `H δ = −g`, `H = JᵀJ`, `g = Jᵀb`. This crate
//!
//! 1. lays the estimated variables out in one tangent vector ([`Layout`]);
//! 2. computes the block pattern of `H` once and, for each factor, where its products land
//!    ([`HessianPattern`]); every iteration refills the values in place;
//! 3. orders the variables to limit fill-in ([`Ordering`]: natural, AMD, METIS nested dissection, the
//!    cheaper of those two by their exact flop count, or custom), analyses the
//!    factorisation symbolically once, and refactorises numerically each iteration
//!    ([`SparseCholesky`]: in the variables' dense blocks when the factor is sparse, by the
//!    Schur complement when many small independent variables come first, by faer's supernodal
//!    factorisation when it is dense);
//! 4. steers the steps: [`GaussNewton`], [`LevenbergMarquardt`] (damping `λ I` or `λ diag(H)`),
//!    [`Dogleg`] (trust region), [`Hybrid`] (Gauss-Newton's steps on a nonmonotone rule,
//!    Levenberg-Marquardt from the best estimate if they fail), all behind [`Optimizer`] with
//!    `iterate()` / `optimize()` and a [`SolveReport`].
//!
//! A singular `H` (a variable or direction nothing constrains) does not abort: tiny pivots are
//! regularised so the step leaves those directions unchanged, and the report names the variables.
//!
//! [`gnc`] runs graduated non-convexity over the factors that may be outliers.
//!
//! [`Marginals`] gives covariances of chosen variables from the same factorisation.

#![warn(missing_docs)]

pub mod backend;
pub mod certify;
pub mod cholesky;
pub mod dogleg;
pub mod error;
pub mod gauss_newton;
pub mod gnc;
pub mod hessian;
pub mod hybrid;
pub mod layout;
pub mod levenberg_marquardt;
pub mod marginals;
pub mod multigrid;
pub mod optimizer;
pub mod ordering;
pub mod projection;
pub mod system;
mod timings;
pub mod tree;
pub mod window;

/// Durations serialize as seconds (`serde` feature).
#[cfg(feature = "serde")]
pub(crate) fn serialize_seconds<S: serde::Serializer>(
    d: &std::time::Duration,
    s: S,
) -> Result<S::Ok, S::Error> {
    s.serialize_f64(d.as_secs_f64())
}

pub use backend::{IterativeReport, LinearSolver};
pub use cholesky::SparseCholesky;
pub use dogleg::{Dogleg, DoglegParams};
pub use error::SolverError;
pub use gauss_newton::{GaussNewton, GaussNewtonParams};
pub use gnc::{
    chi2_quantile, graduated_non_convexity, GncGroup, GncParams, GncResult, GncStart, GncStop,
};
pub use hessian::HessianPattern;
pub use hybrid::{Hybrid, HybridParams};
pub use layout::Layout;
pub use levenberg_marquardt::{Damping, LevenbergMarquardt, LevenbergMarquardtParams};
pub use marginals::Marginals;
pub use multigrid::{Multigrid, MultigridParams, PcgOutcome};
pub use optimizer::{
    check_convergence, check_model_convergence, IterationRecord, NonlinearParams, Optimizer,
    SolveReport, StopReason,
};
pub use ordering::Ordering;
pub use system::{LinearSystem, Timings};
pub use window::{
    GlobalCorrection, GlobalJob, GlobalSolution, Lag, Placement, PriorStats, UpdateReport, Window,
    WindowError, WindowOptimizer, WindowParams, WindowStats,
};
