//! What an ordering costs, before any factorisation: the column counts of the Cholesky factor.
//!
//! Eliminating in the order `p` gives the factor `L` of `P H Pᵀ`. Column `j` of `L` holds `c_j`
//! non-zeros (its own diagonal included), and eliminating it costs about `c_j²` multiply-adds, so
//! `Σ c_j` is the factor's size and `Σ c_j²` its flop count, up to constants. The counts come
//! from the elimination tree, walking each row's subtree once, in `O(nnz(L))` (faer's
//! `prefactorize_symbolic_cholesky`), far cheaper than the factorisation it predicts. On the block
//! graph the counts are in blocks: for variables of one dimension `d`, `d² Σ c_j` scalars and
//! `d³ Σ c_j²` flops.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::simplicial;
use faer::sparse::SymbolicSparseColMatRef;

/// The factor's size and flops for one ordering, in blocks (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FillCost {
    /// `Σ c_j`: non-zero blocks of the factor, diagonal included.
    pub nnz: u64,
    /// `Σ c_j²`: the factorisation's multiply-adds, in block operations.
    pub flops: f64,
}

/// The cost of eliminating the variables of `graph` laid out by `layout` in `order` (block
/// indices of `layout`, first eliminated first, as [`crate::Ordering::block_order`] gives them).
pub fn graph_cost(
    layout: &crate::Layout,
    graph: &flatsam_factors::FactorGraph,
    order: &[usize],
) -> FillCost {
    let pairs = crate::hessian::lower_block_pairs(graph, layout);
    let (ptr, idx) = crate::hessian::adjacency_from_lower_pairs(layout.len(), &pairs);
    block_cost(&ptr, &idx, order)
}

/// The cost of eliminating the graph with symmetric adjacency `(ptr, idx)` (CSC, both
/// triangles, no diagonal) in `order` (first eliminated first; a permutation of its vertices).
pub fn block_cost(ptr: &[usize], idx: &[usize], order: &[usize]) -> FillCost {
    let n = ptr.len() - 1;
    let mut position = vec![0usize; n];
    for (i, &b) in order.iter().enumerate() {
        position[b] = i;
    }
    // the upper triangle of the permuted pattern: column position[c] holds rows position[r] < it
    let mut col_ptr = vec![0usize; n + 1];
    for c in 0..n {
        for &r in &idx[ptr[c]..ptr[c + 1]] {
            if position[r] < position[c] {
                col_ptr[position[c] + 1] += 1;
            }
        }
    }
    for j in 0..n {
        col_ptr[j + 1] += col_ptr[j];
    }
    let mut next = col_ptr.clone();
    let mut rows = vec![0usize; col_ptr[n]];
    for c in 0..n {
        for &r in &idx[ptr[c]..ptr[c + 1]] {
            if position[r] < position[c] {
                rows[next[position[c]]] = position[r];
                next[position[c]] += 1;
            }
        }
    }
    let upper = SymbolicSparseColMatRef::new_unsorted_checked(n, n, &col_ptr, None, &rows);
    let mut etree = vec![0isize; n];
    let mut counts = vec![0usize; n];
    let mut mem = MemBuffer::new(simplicial::prefactorize_symbolic_cholesky_scratch::<usize>(
        n,
        rows.len(),
    ));
    simplicial::prefactorize_symbolic_cholesky(
        &mut etree,
        &mut counts,
        upper,
        MemStack::new(&mut mem),
    );
    FillCost {
        nnz: counts.iter().map(|&c| c as u64).sum(),
        flops: counts.iter().map(|&c| (c as f64) * (c as f64)).sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The adjacency of an undirected edge list on `n` vertices.
    fn adjacency(n: usize, edges: &[(usize, usize)]) -> (Vec<usize>, Vec<usize>) {
        let mut lists = vec![Vec::new(); n];
        for &(a, b) in edges {
            lists[a].push(b);
            lists[b].push(a);
        }
        let mut ptr = vec![0];
        let mut idx = Vec::new();
        for l in &mut lists {
            l.sort_unstable();
            idx.extend_from_slice(l);
            ptr.push(idx.len());
        }
        (ptr, idx)
    }

    #[test]
    fn a_star_fills_when_its_centre_goes_first_and_not_last() {
        // centre 0 joined to 1..=4: eliminating the centre first makes the rest a clique
        let (ptr, idx) = adjacency(5, &[(0, 1), (0, 2), (0, 3), (0, 4)]);
        let first = block_cost(&ptr, &idx, &[0, 1, 2, 3, 4]);
        let last = block_cost(&ptr, &idx, &[1, 2, 3, 4, 0]);
        // centre first: columns of 5, 4, 3, 2, 1; centre last: 2, 2, 2, 2, 1
        assert_eq!(first.nnz, 15);
        assert_eq!(first.flops, 55.0);
        assert_eq!(last.nnz, 9);
        assert_eq!(last.flops, 17.0);
    }

    #[test]
    fn a_cycle_fills_one_column_per_vertex() {
        // eliminating a cycle of n in order leaves the fill of a chain tied back to its start
        let n = 6;
        let edges: Vec<_> = (0..n).map(|i| (i, (i + 1) % n)).collect();
        let (ptr, idx) = adjacency(n, &edges);
        let cost = block_cost(&ptr, &idx, &(0..n).collect::<Vec<_>>());
        // columns 0..n-3 hold themselves, their successor and vertex n-1; then 2 and 1
        assert_eq!(cost.nnz, 3 * (n as u64 - 2) + 2 + 1);
    }
}
