//! Global optimality for planar pose graphs: relaxation, verification, global solve.
//!
//! Pose-graph optimisation on SE(2) is non-convex and local solvers stop in local minima. Following
//! SE-Sync (Rosen et al.) and its complex-number form for the plane (CPL-SLAM, Fan et al.), this
//! module works with the cost in SE-Sync's form ([`relaxation`]): translations enter
//! quadratically and can be eliminated, leaving a quadratic form `½ cᵀ Q c` over the rotation
//! columns `c_i ∈ S¹`. Its semidefinite relaxation is usually tight, and a candidate can be
//! **certified** globally optimal by a dual matrix `S = Q − Λ ⪰ 0` ([`verify()`]), tested by a
//! sparse Cholesky factorisation — never forming anything dense.
//!
//! [`solve_global`] climbs a Riemannian staircase of rank-restricted relaxations until a
//! certificate holds, then rounds to rotations. Chordal and LAGO initialisations
//! ([`chordal_initialization`], [`lago_initialization`]) are the usual starting points.
//!
//! The certificate is for the relaxed cost (isotropic weights `κ`, `τ` per edge); a final local
//! refinement in the full cost (the between factors with their full information) is the caller's
//! step, and lands in the same basin on the datasets tried.

mod ambient;
pub mod init;
mod local;
pub mod relaxation;
#[cfg(feature = "sdp")]
pub mod sdp;
mod sphere;
mod staircase;
mod verify;

pub use init::{
    chordal_initialization, chordal_initialization_ordered, lago_initialization,
    lago_initialization_ordered,
};
pub use relaxation::{PlanarEdge, PlanarPoseGraph};
pub use sphere::SphereVec;
pub use staircase::{solve_global, verify, GlobalParams, GlobalSolution};
pub use verify::{Certificate, CertifyParams};
