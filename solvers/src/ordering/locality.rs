//! An order for locality: Cuthill-McKee, breadth-first from a pseudo-peripheral block.
//!
//! An iterative solver eliminates nothing, so fill does not matter; what does is that the
//! blocks a product reads together lie close in memory. Numbered breadth-first, the blocks of a
//! planar graph's neighbourhood fall within one or two levels of the search, `O(√n)` apart
//! rather than anywhere: on a million-pose city the products of the multigrid cycle stream
//! their vector instead of missing the cache at each loop closure.

/// The Cuthill-McKee order of the symmetric adjacency `(ptr, idx)` (no diagonal): each
/// component breadth-first from a pseudo-peripheral block (George and Liu's search from its
/// lowest-degree block), neighbours by increasing degree, ties by index.
pub(crate) fn cuthill_mckee(ptr: &[usize], idx: &[usize]) -> Vec<usize> {
    let n = ptr.len() - 1;
    let degree = |u: usize| ptr[u + 1] - ptr[u];
    let mut by_degree: Vec<usize> = (0..n).collect();
    by_degree.sort_by_key(|&u| (degree(u), u));
    let mut placed = vec![false; n];
    let mut order = Vec::with_capacity(n);
    let mut level = vec![usize::MAX; n];
    for &seed in &by_degree {
        if placed[seed] {
            continue;
        }
        let start = peripheral(ptr, idx, seed, &mut level);
        let first = order.len();
        order.push(start);
        placed[start] = true;
        let mut head = first;
        let mut next = Vec::new();
        while head < order.len() {
            let u = order[head];
            head += 1;
            next.clear();
            next.extend(
                idx[ptr[u]..ptr[u + 1]]
                    .iter()
                    .copied()
                    .filter(|&v| !placed[v]),
            );
            next.sort_by_key(|&v| (degree(v), v));
            for &v in &next {
                placed[v] = true;
                order.push(v);
            }
        }
    }
    order
}

/// A block of the component of `seed` far from the others: the last level's lowest-degree
/// block of a breadth-first search, repeated while the search deepens (five rounds at most).
fn peripheral(ptr: &[usize], idx: &[usize], seed: usize, level: &mut [usize]) -> usize {
    let degree = |u: usize| ptr[u + 1] - ptr[u];
    let (mut start, mut depth) = (seed, 0);
    for _ in 0..5 {
        let visited = bfs(ptr, idx, start, level);
        let last = visited.iter().map(|&u| level[u]).max().unwrap_or(0);
        let far = visited
            .iter()
            .copied()
            .filter(|&u| level[u] == last)
            .min_by_key(|&u| (degree(u), u))
            .unwrap_or(start);
        visited.iter().for_each(|&u| level[u] = usize::MAX);
        if last <= depth && depth > 0 {
            break;
        }
        (start, depth) = (far, last);
    }
    start
}

/// Breadth-first levels from `s` (written into `level`); the blocks visited.
fn bfs(ptr: &[usize], idx: &[usize], s: usize, level: &mut [usize]) -> Vec<usize> {
    let mut queue = vec![s];
    level[s] = 0;
    let mut head = 0;
    while head < queue.len() {
        let u = queue[head];
        head += 1;
        for &v in &idx[ptr[u]..ptr[u + 1]] {
            if level[v] == usize::MAX {
                level[v] = level[u] + 1;
                queue.push(v);
            }
        }
    }
    queue
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path numbered in a scrambled order is renumbered end to end.
    #[test]
    fn a_scrambled_path_is_numbered_along_it() {
        let n = 50;
        let label = |k: usize| (k * 17) % n; // position k on the path has this index
        let mut adj = vec![Vec::new(); n];
        for k in 0..n - 1 {
            adj[label(k)].push(label(k + 1));
            adj[label(k + 1)].push(label(k));
        }
        let mut ptr = vec![0];
        let mut idx = Vec::new();
        for a in &mut adj {
            a.sort_unstable();
            idx.extend_from_slice(a);
            ptr.push(idx.len());
        }
        let order = cuthill_mckee(&ptr, &idx);
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..n).collect::<Vec<_>>());
        // consecutive blocks of the order are neighbours on the path
        for w in order.windows(2) {
            assert!(adj[w[0]].contains(&w[1]), "{order:?}");
        }
    }
}
