//! The numerical choices `solve` offers on its command line.

use flatsam_solvers::{LinearSolver, Ordering};

/// The elimination orderings a command line chooses from (see [`Ordering`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OrderingChoice {
    Auto,
    Amd,
    Nd,
    Natural,
}

impl OrderingChoice {
    /// The solver's ordering.
    pub fn ordering(self) -> Ordering {
        match self {
            OrderingChoice::Auto => Ordering::Auto,
            OrderingChoice::Amd => Ordering::Amd,
            OrderingChoice::Nd => Ordering::NestedDissection,
            OrderingChoice::Natural => Ordering::Natural,
        }
    }
}

/// The linear solvers a command line chooses from (see [`LinearSolver`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LinearSolverChoice {
    Auto,
    Cholesky,
    Multigrid,
}

impl LinearSolverChoice {
    /// The solver's choice.
    pub fn solver(self) -> LinearSolver {
        match self {
            LinearSolverChoice::Auto => LinearSolver::Auto,
            LinearSolverChoice::Cholesky => LinearSolver::Cholesky,
            LinearSolverChoice::Multigrid => LinearSolver::Multigrid(Default::default()),
        }
    }
}
