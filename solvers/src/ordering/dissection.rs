//! Nested dissection through METIS's multilevel node bisection (`METIS_NodeND`).
//!
//! A separator `S` splits the graph into two halves `A` and `B` with no edge between them;
//! ordering `A`, then `B`, then `S` keeps all fill inside the diagonal blocks and the separator's
//! rows, and recursing on the halves gives `O(n log n)` fill and `O(n^{3/2})` flops on planar
//! graphs (George 1973), where minimum degree, a greedy local rule, has no such bound. Large pose
//! graphs with loop closures everywhere (a city, a campus) are near-planar, so they are where
//! dissection pays.
//!
//! METIS runs with its fixed default seed, so its order is deterministic. Its random-number state
//! is process-global, so calls are serialised by a lock.

use crate::SolverError;
use metis_sys as ms;
use std::sync::Mutex;

/// METIS's generator is a global: one call at a time keeps each call's result independent of
/// what runs beside it.
static METIS: Mutex<()> = Mutex::new(());

/// The nested-dissection order (first eliminated first) of the graph with symmetric adjacency
/// `(ptr, idx)` (CSC, both triangles, no diagonal).
pub(crate) fn order(ptr: &[usize], idx: &[usize]) -> Result<Vec<usize>, SolverError> {
    let n = ptr.len() - 1;
    let too_big =
        || SolverError::Ordering("the graph is too large for METIS's 32-bit indices".into());
    let mut nv = ms::idx_t::try_from(n).map_err(|_| too_big())?;
    let mut xadj = ptr
        .iter()
        .map(|&p| ms::idx_t::try_from(p).map_err(|_| too_big()))
        .collect::<Result<Vec<_>, _>>()?;
    // indices are below n, which fits
    let mut adj: Vec<ms::idx_t> = idx.iter().map(|&i| i as ms::idx_t).collect();
    let mut options = [0 as ms::idx_t; ms::METIS_NOPTIONS as usize];
    let mut perm = vec![0 as ms::idx_t; n];
    let mut iperm = vec![0 as ms::idx_t; n];
    let status = {
        let _one_at_a_time = METIS.lock().unwrap_or_else(|e| e.into_inner());
        // SAFETY: every pointer is to a live buffer of the length METIS reads: `options` has
        // METIS_NOPTIONS entries, `xadj` n + 1, `adj` xadj[n], `perm` and `iperm` n; a null vertex
        // weight means unit weights. METIS keeps no pointer after returning.
        unsafe {
            ms::METIS_SetDefaultOptions(options.as_mut_ptr());
            ms::METIS_NodeND(
                &mut nv,
                xadj.as_mut_ptr(),
                adj.as_mut_ptr(),
                std::ptr::null_mut(),
                options.as_mut_ptr(),
                perm.as_mut_ptr(),
                iperm.as_mut_ptr(),
            )
        }
    };
    if status != ms::rstatus_et_METIS_OK {
        return Err(SolverError::Ordering(format!(
            "METIS nested dissection failed (status {status})"
        )));
    }
    // METIS's `perm[i]` is the vertex at position i of the permuted matrix (A' = A(perm, perm))
    Ok(perm.into_iter().map(|p| p as usize).collect())
}
