//! Errors of the numerics layer.

use flatsam_factors::{FactorError, Key};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SolverError {
    #[error("factor {index}: {source}")]
    Factor {
        index: usize,
        #[source]
        source: FactorError,
    },
    #[error("a factor touches variable {0}, which has no value")]
    MissingVariable(Key),
    #[error("ordering: {0}")]
    Ordering(String),
    #[error("sparse factorization: {0}")]
    Factorization(String),
    #[error("non-finite value in the linear system (a factor returned NaN or inf)")]
    NonFinite,
    #[error("certification: {0}")]
    Certification(String),
    #[error("variable {0} is not being estimated (fixed or absent)")]
    NotEstimated(Key),
}
