//! Breadth-first spanning forests: the scaffold of tree initialisations (compose the edges'
//! measurements from each root outwards) and of LAGO's angle unwrapping.

use std::collections::VecDeque;

/// One edge of a spanning forest: `node` reached from `parent` through edge `edge`, which runs
/// `parent → node` when `forward` (else `node → parent`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TreeStep {
    /// The node reached.
    pub node: usize,
    /// The node it is reached from, visited earlier.
    pub parent: usize,
    /// Index of the edge taken, in the `edges` given.
    pub edge: usize,
    /// Whether the edge runs `parent → node` (`false`: `node → parent`).
    pub forward: bool,
}

/// A breadth-first spanning forest of the graph on nodes `0..n` with edges `(i, j)`.
///
/// Roots are taken in increasing order among the nodes not yet reached; from each node, edges
/// are followed in their given order, so an edge earlier in `edges` is preferred (put trusted
/// edges first, e.g. odometry before loop closures). Returns the roots and the steps in visiting
/// order (a node's parent is always visited before it). Self-loops and edges with an end out of
/// range are ignored.
pub fn spanning_forest(n: usize, edges: &[(usize, usize)]) -> (Vec<usize>, Vec<TreeStep>) {
    spanning_forest_preferring(n, edges, |_| true)
}

/// As [`spanning_forest`], but an edge that is not `preferred` is taken only when no preferred
/// edge reaches a new node from the part of the component already visited: each component is
/// grown over preferred edges (odometry) as far as they go, and the others (loop closures, which
/// may be wrong) only bridge what the preferred ones leave apart, in the order they were met.
pub fn spanning_forest_preferring(
    n: usize,
    edges: &[(usize, usize)],
    preferred: impl Fn(usize) -> bool,
) -> (Vec<usize>, Vec<TreeStep>) {
    let mut adjacency: Vec<Vec<(usize, usize, bool)>> = vec![Vec::new(); n];
    for (e, &(i, j)) in edges.iter().enumerate() {
        if i < n && j < n && i != j {
            adjacency[i].push((j, e, true));
            adjacency[j].push((i, e, false));
        }
    }
    let mut seen = vec![false; n];
    let (mut roots, mut steps) = (Vec::new(), Vec::with_capacity(n));
    for root in 0..n {
        if seen[root] {
            continue;
        }
        seen[root] = true;
        roots.push(root);
        let mut queue = VecDeque::from([root]);
        // other edges met from visited nodes, in the order they were met
        let mut deferred: VecDeque<TreeStep> = VecDeque::new();
        loop {
            while let Some(parent) = queue.pop_front() {
                for &(node, edge, forward) in &adjacency[parent] {
                    if seen[node] {
                        continue;
                    }
                    let step = TreeStep {
                        node,
                        parent,
                        edge,
                        forward,
                    };
                    if preferred(edge) {
                        visit(step, &mut seen, &mut steps, &mut queue);
                    } else {
                        deferred.push_back(step);
                    }
                }
            }
            let Some(step) = deferred.pop_front() else {
                break;
            };
            if !seen[step.node] {
                visit(step, &mut seen, &mut steps, &mut queue);
            }
        }
    }
    (roots, steps)
}

/// Reach `step.node`: mark it, record the step, and queue it for its own edges.
fn visit(
    step: TreeStep,
    seen: &mut [bool],
    steps: &mut Vec<TreeStep>,
    queue: &mut VecDeque<usize>,
) {
    seen[step.node] = true;
    steps.push(step);
    queue.push_back(step.node);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain 0-1-2-3-4 with a shortcut 0-4 listed first: the plain forest reaches 4 through
    /// the shortcut, the preferring one along the chain; a second chain 5-6 joined to the
    /// first only by a loop is bridged by it.
    #[test]
    fn preferred_edges_are_followed_first() {
        let edges = [(0, 4), (0, 1), (1, 2), (2, 3), (3, 4), (5, 6), (2, 6)];
        let (_, plain) = spanning_forest(7, &edges);
        assert!(plain.iter().any(|s| s.edge == 0));
        let (roots, steps) = spanning_forest_preferring(7, &edges, |e| e != 0 && e != 6);
        assert_eq!(roots, vec![0]);
        assert!(!steps.iter().any(|s| s.edge == 0));
        let to6 = steps.iter().find(|s| s.node == 6).unwrap();
        assert_eq!((to6.edge, to6.parent), (6, 2));
        let to5 = steps.iter().find(|s| s.node == 5).unwrap();
        assert_eq!((to5.edge, to5.parent, to5.forward), (5, 6, false));
        assert_eq!(steps.len(), 6);
    }
}
