//! Elimination orderings.
//!
//! The order in which variables are eliminated decides the fill-in of the Cholesky factor, and so
//! the cost of every solve. Orderings are computed on the **block** graph (one node per variable),
//! which is `d²` times smaller than the scalar graph and keeps each variable's coordinates together
//! (good for supernodes), then expanded to the scalar permutation the factorisation uses.
//! Every ordering is deterministic.
//!
//! Two fill-reducing orderings are built in, and the default picks between them per graph:
//! - **AMD** (approximate minimum degree) eliminates, greedily, the variable with the fewest
//!   neighbours. It is fast to compute and best on chains and small or sparsely looped graphs.
//! - **Nested dissection** (METIS's multilevel `NodeND`) splits the graph recursively by small
//!   separators, each eliminated after the two halves it separates, which keeps the fill inside
//!   the halves: `O(n log n)` fill and `O(n^{3/2})` flops on planar graphs (George 1973), where
//!   minimum degree has no such bound. On large graphs with loop closures everywhere its factor is
//!   much smaller: on a synthetic city of 100,000 poses, 42.5M non-zeros against AMD's 69.1M, and
//!   half the factorisation time. On the bundled graphs (at most 10,000 poses) computing it costs
//!   more than it saves.
//! - **Auto** computes both on graphs of at least [`AUTO_MIN_BLOCKS`] variables, concurrently, and
//!   keeps the one whose factorisation costs fewer flops, counted exactly from the column counts of
//!   the block elimination tree (`Σ_j c_j²`, see [`fill`]); smaller graphs take AMD.

mod dissection;
pub mod fill;
mod first;
pub(crate) mod locality;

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
    Amd,
    /// Nested dissection on the variable graph (METIS's `NodeND`).
    NestedDissection,
    /// AMD or nested dissection, whichever factorises in fewer flops (see the module docs).
    #[default]
    Auto,
    /// Exactly these keys, first eliminated first: a permutation of the estimated variables.
    Custom(Vec<Key>),
    /// These keys first, in this order, then the others by AMD on the graph their elimination
    /// leaves. When the keys are blocks no factor ties to one another (a scan's readings, each
    /// tied to poses only), eliminating them first is the Schur complement: the rest factorises
    /// `S = H_rr − H_rf H_ff⁻¹ H_fr` with `H_ff` block-diagonal, and each eliminated block is
    /// back-substituted on its own.
    EliminateFirst(Vec<Key>),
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
            Ordering::Amd
            | Ordering::NestedDissection
            | Ordering::Auto
            | Ordering::EliminateFirst(_) => {
                if nb == 0 {
                    return Ok(Vec::new());
                }
                let (ptr, idx) = crate::hessian::adjacency_from_lower_pairs(nb, pairs().as_ref());
                match self {
                    Ordering::EliminateFirst(keys) => first::order(layout, keys, &ptr, &idx),
                    Ordering::Amd => amd_order(&ptr, &idx),
                    Ordering::NestedDissection => dissection::order(&ptr, &idx),
                    _ => auto_order(&ptr, &idx),
                }
            }
        }
    }
}

/// [`Ordering::Auto`]'s order of the adjacency `(ptr, idx)` (both triangles, no diagonal): AMD
/// below [`AUTO_MIN_BLOCKS`] nodes, else AMD or nested dissection, whichever factorises in
/// fewer flops.
pub(crate) fn auto_order(ptr: &[usize], idx: &[usize]) -> Result<Vec<usize>, SolverError> {
    if ptr.len() - 1 < AUTO_MIN_BLOCKS {
        return amd_order(ptr, idx);
    }
    let (amd, nd) = rayon::join(|| amd_order(ptr, idx), || dissection::order(ptr, idx));
    let amd = amd?;
    let Ok(nd) = nd else { return Ok(amd) };
    let (cost_amd, cost_nd) = rayon::join(
        || fill::block_cost(ptr, idx, &amd),
        || fill::block_cost(ptr, idx, &nd),
    );
    Ok(if cost_nd.flops < cost_amd.flops {
        nd
    } else {
        amd
    })
}

/// Below this many variables [`Ordering::Auto`] takes AMD without computing nested dissection:
/// on small graphs the two factorise alike and dissection costs more than it saves.
pub const AUTO_MIN_BLOCKS: usize = 20_000;

/// faer's AMD order of the adjacency `(ptr, idx)`.
fn amd_order(ptr: &[usize], idx: &[usize]) -> Result<Vec<usize>, SolverError> {
    let nb = ptr.len() - 1;
    let sym = SymbolicSparseColMatRef::new_checked(nb, nb, ptr, None, idx);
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
