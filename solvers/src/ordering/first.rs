//! [`Ordering::EliminateFirst`](super::Ordering::EliminateFirst): some blocks first, the rest by
//! AMD on what their elimination leaves (the Schur complement's pattern).

use crate::{Layout, SolverError};
use flatsam_factors::Key;

/// The blocks of `first` in the given order, then the others in AMD order of the graph that
/// eliminating `first` leaves on them: each connected group of `first` blocks joins its other
/// neighbours into a clique, exactly the pattern of the Schur complement.
pub(super) fn order(
    layout: &Layout,
    first: &[Key],
    ptr: &[usize],
    idx: &[usize],
) -> Result<Vec<usize>, SolverError> {
    let nb = layout.len();
    let mut is_first = vec![false; nb];
    let mut order = Vec::with_capacity(nb);
    for k in first {
        let b = layout
            .block(*k)
            .ok_or_else(|| SolverError::Ordering(format!("{k} is not an estimated variable")))?;
        if std::mem::replace(&mut is_first[b], true) {
            return Err(SolverError::Ordering(format!("{k} appears twice")));
        }
        order.push(b);
    }
    // the rest, renumbered 0..m
    let rest: Vec<usize> = (0..nb).filter(|&b| !is_first[b]).collect();
    let mut position = vec![usize::MAX; nb];
    for (i, &b) in rest.iter().enumerate() {
        position[b] = i;
    }
    let mut lists: Vec<Vec<usize>> = vec![Vec::new(); rest.len()];
    for (i, &b) in rest.iter().enumerate() {
        lists[i].extend(
            idx[ptr[b]..ptr[b + 1]]
                .iter()
                .filter(|&&c| !is_first[c])
                .map(|&c| position[c]),
        );
    }
    // each connected group of first blocks: its other neighbours become a clique
    let mut seen = vec![false; nb];
    let mut stack = Vec::new();
    let mut rim = Vec::new();
    for &start in &order {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        rim.clear();
        while let Some(b) = stack.pop() {
            for &c in &idx[ptr[b]..ptr[b + 1]] {
                if is_first[c] {
                    if !std::mem::replace(&mut seen[c], true) {
                        stack.push(c);
                    }
                } else {
                    rim.push(position[c]);
                }
            }
        }
        rim.sort_unstable();
        rim.dedup();
        for &u in &rim {
            lists[u].extend(rim.iter().copied().filter(|&v| v != u));
        }
    }
    let mut rptr = vec![0usize; rest.len() + 1];
    let mut ridx = Vec::new();
    for (i, l) in lists.iter_mut().enumerate() {
        l.sort_unstable();
        l.dedup();
        ridx.extend_from_slice(l);
        rptr[i + 1] = ridx.len();
    }
    if !rest.is_empty() {
        let sub = super::amd_order(&rptr, &ridx)?;
        order.extend(sub.into_iter().map(|i| rest[i]));
    }
    Ok(order)
}
