//! Errors of the model layer.

use crate::Key;

/// What can go wrong when a factor or a noise model is built or evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FactorError {
    #[error("variable {0} is not in the values")]
    MissingVariable(Key),
    #[error("variable {key} holds a {found}, expected a {expected}")]
    WrongType {
        key: Key,
        expected: &'static str,
        found: &'static str,
    },
    #[error("variable {0} is already in the values")]
    DuplicateVariable(Key),
    #[error("dimension mismatch: expected {expected}, got {got}")]
    DimensionMismatch { expected: usize, got: usize },
    #[error("matrix is not symmetric positive definite")]
    NotPositiveDefinite,
    #[error("non-finite number in {0}")]
    NonFinite(&'static str),
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
}
