//! The graph document: vertices, edges and fixed ids exactly as a file stated them.

use flatsam_factors::nalgebra::{Matrix2, Matrix3};
use flatsam_factors::{Key, Line2, Point2, Pose2};
use std::collections::{BTreeMap, BTreeSet};

/// The three kinds of vertex a graph file holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum VertexKind {
    /// A pose (`VERTEX_SE2`).
    Pose,
    /// A point landmark (`VERTEX_XY`).
    Point,
    /// A line landmark (`VERTEX_LINE2D`).
    Line,
}

impl VertexKind {
    /// The key of vertex `id` of this kind: `x{id}`, `l{id}` or `L{id}`.
    pub fn key(self, id: u64) -> Key {
        match self {
            VertexKind::Pose => crate::keys::pose_key(id),
            VertexKind::Point => crate::keys::point_key(id),
            VertexKind::Line => crate::keys::line_key(id),
        }
    }
    /// Its name in messages.
    pub fn as_str(self) -> &'static str {
        match self {
            VertexKind::Pose => "pose",
            VertexKind::Point => "point",
            VertexKind::Line => "line",
        }
    }
}

/// A line vertex: the line in the world frame, and the point vertices that mark its ends
/// (g2o's `VERTEX_LINE2D id θ ρ p1 p2`, `-1` for no point).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineVertex {
    /// The line.
    pub line: Line2,
    /// The point vertices at its ends, if any.
    pub endpoints: [Option<u64>; 2],
}

/// What an edge measures.
#[derive(Clone, Debug, PartialEq)]
pub enum EdgeKind {
    /// Relative pose `from⁻¹ · to`, with its information over `(x, y, θ)`.
    Pose {
        /// The measured pose of `to` in the frame of `from`.
        measured: Pose2,
        /// Information matrix over `(x, y, θ)`.
        information: Matrix3<f64>,
    },
    /// Position of landmark `to` in the frame of pose `from`, with its information.
    Point {
        /// The measured position of `to` in the frame of `from` (m).
        measured: Point2,
        /// Information matrix over `(x, y)`.
        information: Matrix2<f64>,
    },
    /// Line landmark `to` in the frame of pose `from`, with its information over `(α, ρ)`.
    Line {
        /// The measured line in the frame of `from` (canonical, `ρ ≥ 0`).
        measured: Line2,
        /// Information matrix over `(α, ρ)`.
        information: Matrix2<f64>,
    },
}

/// One edge, with the line it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    /// Id of the pose the edge starts from.
    pub from: u64,
    /// Id of the pose or point it measures.
    pub to: u64,
    /// What the edge measures.
    pub kind: EdgeKind,
    /// 1-based line of the file it came from (0 for an edge not read from a file).
    pub line: usize,
}

impl Edge {
    /// The dimension of its residual: 3 for a pose edge, 2 for a pose-point or pose-line edge.
    pub fn dim(&self) -> usize {
        match self.kind {
            EdgeKind::Pose { .. } => 3,
            EdgeKind::Point { .. } | EdgeKind::Line { .. } => 2,
        }
    }
    /// The kind of vertex it measures.
    pub fn target(&self) -> VertexKind {
        match self.kind {
            EdgeKind::Pose { .. } => VertexKind::Pose,
            EdgeKind::Point { .. } => VertexKind::Point,
            EdgeKind::Line { .. } => VertexKind::Line,
        }
    }
}

/// Where each pose id stands in id order. An edge between poses next to each other in it is
/// sequential (odometry, a scan match in sequence); every other pose edge is a loop. Landmark ids
/// interleaved with the poses' (files that number both in one sequence) do not break the chain.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PoseOrder {
    rank: BTreeMap<u64, usize>,
}

impl PoseOrder {
    /// The order of `doc`'s pose ids.
    pub fn of(doc: &GraphFile) -> Self {
        let rank = doc.pose_ids().into_iter().zip(0..).collect();
        PoseOrder { rank }
    }
    /// Whether `a` and `b` are poses next to each other in id order.
    pub fn consecutive(&self, a: u64, b: u64) -> bool {
        match (self.rank.get(&a), self.rank.get(&b)) {
            (Some(i), Some(j)) => i.abs_diff(*j) == 1,
            _ => false,
        }
    }
    /// Whether `e` is a loop: a pose edge between poses that are not consecutive.
    pub fn is_loop(&self, e: &Edge) -> bool {
        matches!(e.kind, EdgeKind::Pose { .. }) && !self.consecutive(e.from, e.to)
    }
}

/// A graph file's contents. Pose and point ids share one id space, as in g2o.
#[derive(Clone, Debug, Default)]
pub struct GraphFile {
    /// The file's name, for messages.
    pub name: String,
    /// Pose vertices as given (`VERTEX_SE2` / `VERTEX2`).
    pub poses: BTreeMap<u64, Pose2>,
    /// Point vertices as given (`VERTEX_XY`).
    pub points: BTreeMap<u64, Point2>,
    /// Line vertices as given (`VERTEX_LINE2D`).
    pub lines: BTreeMap<u64, LineVertex>,
    /// Edges in file order.
    pub edges: Vec<Edge>,
    /// Ids declared fixed (`FIX`).
    pub fixed: BTreeSet<u64>,
    /// Lines skipped per unknown tag (with `skip_unknown`).
    pub skipped: BTreeMap<String, usize>,
}

/// The set of `declared` and `implied` ids, built at once from their sorted list (inserting the
/// implied ids one by one into the set took seconds on a graph of millions of edges).
fn ids_of(
    declared: impl Iterator<Item = u64>,
    implied: impl Iterator<Item = u64>,
) -> BTreeSet<u64> {
    let mut ids: Vec<u64> = declared.chain(implied).collect();
    let max = ids.iter().copied().max().unwrap_or(0);
    if max / 8 <= ids.len() as u64 {
        // ids dense enough for a bitmap of at most 8 bits per id: marked, then read in order
        let mut bits = vec![0u64; (max / 64 + 1) as usize];
        for &id in &ids {
            bits[(id / 64) as usize] |= 1 << (id % 64);
        }
        ids.clear();
        for (w, &word) in bits.iter().enumerate() {
            let mut rest = word;
            while rest != 0 {
                ids.push(w as u64 * 64 + u64::from(rest.trailing_zeros()));
                rest &= rest - 1;
            }
        }
    } else {
        ids.sort_unstable();
        ids.dedup();
    }
    ids.into_iter().collect()
}

impl GraphFile {
    /// Every pose id: declared, or implied by a pose edge (files without vertex lines).
    pub fn pose_ids(&self) -> BTreeSet<u64> {
        let implied = self.edges.iter().flat_map(|e| {
            let to = matches!(e.kind, EdgeKind::Pose { .. }).then_some(e.to);
            std::iter::once(e.from).chain(to)
        });
        ids_of(self.poses.keys().copied(), implied)
    }
    /// Every point id: declared or implied by a point edge.
    pub fn point_ids(&self) -> BTreeSet<u64> {
        let implied = self
            .edges
            .iter()
            .filter_map(|e| matches!(e.kind, EdgeKind::Point { .. }).then_some(e.to));
        ids_of(self.points.keys().copied(), implied)
    }
    /// Every line id: declared or implied by a line edge.
    pub fn line_ids(&self) -> BTreeSet<u64> {
        let implied = self
            .edges
            .iter()
            .filter_map(|e| matches!(e.kind, EdgeKind::Line { .. }).then_some(e.to));
        ids_of(self.lines.keys().copied(), implied)
    }
    /// Whether the file declares any vertex.
    pub fn has_vertices(&self) -> bool {
        !self.poses.is_empty() || !self.points.is_empty() || !self.lines.is_empty()
    }
    /// Number of pose-pose edges.
    pub fn pose_edge_count(&self) -> usize {
        self.edges
            .iter()
            .filter(|e| matches!(e.kind, EdgeKind::Pose { .. }))
            .count()
    }
    /// Number of pose-point edges.
    pub fn point_edge_count(&self) -> usize {
        self.edges
            .iter()
            .filter(|e| matches!(e.kind, EdgeKind::Point { .. }))
            .count()
    }
    /// Number of pose-line edges.
    pub fn line_edge_count(&self) -> usize {
        self.edges
            .iter()
            .filter(|e| matches!(e.kind, EdgeKind::Line { .. }))
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::ids_of;
    use std::collections::BTreeSet;

    #[test]
    fn the_id_set_is_every_id_once_in_order_dense_or_sparse() {
        let mut rng = flatsam_factors::testing::Rng::new(5);
        for spread in [10.0, 1e3, 1e6, 1e15] {
            let declared: Vec<u64> = (0..300).map(|_| (rng.uniform() * spread) as u64).collect();
            let implied: Vec<u64> = (0..900).map(|_| (rng.uniform() * spread) as u64).collect();
            let want: BTreeSet<u64> = declared.iter().chain(&implied).copied().collect();
            let got = ids_of(declared.into_iter(), implied.into_iter());
            assert_eq!(got, want, "spread {spread}");
        }
        assert!(ids_of(std::iter::empty(), std::iter::empty()).is_empty());
        assert_eq!(
            ids_of([u64::MAX >> 8].into_iter(), [0].into_iter()).len(),
            2
        );
    }
}
