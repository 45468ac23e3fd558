//! Elimination orderings.
//!
//! The order in which variables are eliminated decides the fill-in of the Cholesky factor, and so
//! the cost of every solve. Orderings are computed on the **block** graph (one node per variable),
//! which is `d²` times smaller than the scalar graph and keeps each variable's coordinates together
//! (good for supernodes), then expanded to the scalar permutation the factorisation uses.
//! Every ordering is deterministic.

use crate::{Layout, SolverError};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::amd;
use faer::sparse::SymbolicSparseColMatRef;
use flatsam_factors::Key;

/// How to order the variables for elimination.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub enum Ordering {
    /// Key order.
    Natural,
    /// Approximate minimum degree on the variable graph (faer's AMD).
    #[default]
    Amd,
    /// Exactly these keys, first eliminated first: a permutation of the estimated variables.
    Custom(Vec<Key>),
}

impl Ordering {
    /// The elimination order of the layout's blocks, given the block adjacency of `graph`.
    pub fn block_order(
        &self,
        layout: &Layout,
        graph: &flatsam_factors::FactorGraph,
    ) -> Result<Vec<usize>, SolverError> {
        self.block_order_from_pairs(layout, || crate::hessian::lower_block_pairs(graph, layout))
    }

    /// [`Ordering::block_order`] from the lower block pattern (see
    /// [`crate::hessian::lower_block_pairs`]), computed only if the ordering needs it.
    pub(crate) fn block_order_from_pairs<P: AsRef<[u64]>>(
        &self,
        layout: &Layout,
        pairs: impl FnOnce() -> P,
    ) -> Result<Vec<usize>, SolverError> {
        let nb = layout.len();
        match self {
            Ordering::Natural => Ok((0..nb).collect()),
            Ordering::Custom(keys) => {
                let mut seen = vec![false; nb];
                let mut order = Vec::with_capacity(nb);
                for k in keys {
                    let b = layout.block(*k).ok_or_else(|| {
                        SolverError::Ordering(format!("{k} is not an estimated variable"))
                    })?;
                    if std::mem::replace(&mut seen[b], true) {
                        return Err(SolverError::Ordering(format!("{k} appears twice")));
                    }
                    order.push(b);
                }
                if let Some(b) = seen.iter().position(|s| !s) {
                    return Err(SolverError::Ordering(format!(
                        "{} is missing from the ordering",
                        layout.keys()[b]
                    )));
                }
                Ok(order)
            }
            Ordering::Amd => {
                if nb == 0 {
                    return Ok(Vec::new());
                }
                let (ptr, idx) = crate::hessian::adjacency_from_lower_pairs(nb, pairs().as_ref());
                let sym = SymbolicSparseColMatRef::new_checked(nb, nb, &ptr, None, &idx);
                let mut perm = vec![0usize; nb];
                let mut perm_inv = vec![0usize; nb];
                let mut mem = MemBuffer::new(amd::order_scratch::<usize>(nb, idx.len()));
                amd::order(
                    &mut perm,
                    &mut perm_inv,
                    sym,
                    amd::Control::default(),
                    MemStack::new(&mut mem),
                )
                .map_err(|e| SolverError::Ordering(format!("AMD failed: {e:?}")))?;
                Ok(perm)
            }
        }
    }
}
