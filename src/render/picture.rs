//! What a panel shows: poses, points and edges by class, in world coordinates, from a graph
//! file, a solution, or a keyframe graph.

use crate::io::{EdgeKind, GraphFile, PoseOrder};
use crate::keys::{point_key, pose_key};
use crate::map::OccupancyGrid;
use crate::problem::{build_problem, ProblemError, ProblemOptions};
use flatsam_factors::{Point2, Pose2, Values};
use std::collections::BTreeMap;

/// What an edge is, for its colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum EdgeClass {
    /// Between consecutive poses (odometry, sequential scan matches).
    Sequential,
    /// Between poses that are not consecutive.
    LoopClosure,
    /// From a pose to a landmark.
    Landmark,
}

/// One panel's contents, in world coordinates.
#[derive(Clone, Debug, Default)]
pub struct Picture<'a> {
    /// Poses by id; the trajectory is drawn through them in id order.
    pub poses: BTreeMap<u64, Pose2>,
    /// Point landmarks by id.
    pub points: BTreeMap<u64, Point2>,
    /// Line landmarks by id, as the segments between their ends.
    pub lines: BTreeMap<u64, [Point2; 2]>,
    /// Edges `(from, to, class)` between ids of `poses` / `points` / `lines` (a line at its
    /// segment's middle; others are skipped).
    pub edges: Vec<(u64, u64, EdgeClass)>,
    /// A grid drawn underneath, cell by cell (PNG only: an SVG would hold a shape per cell).
    pub grid: Option<&'a OccupancyGrid>,
}

impl Picture<'_> {
    /// A graph file's poses, points and edges; pose-pose edges between ids one apart are
    /// sequential, the other pose-pose edges loop closures.
    pub fn of_graph(doc: &GraphFile) -> Picture<'static> {
        Picture::with_poses(doc, doc.poses.clone(), doc.points.clone())
    }

    /// A graph file as `solve` would start it: its vertices, or, when some pose or point has
    /// none (files of edges only), the initial estimate `solve` builds (a spanning tree over
    /// the sequential edges first).
    pub fn of_graph_or_initial(doc: &GraphFile) -> Result<Picture<'static>, ProblemError> {
        let complete =
            doc.pose_ids().len() == doc.poses.len() && doc.point_ids().len() == doc.points.len();
        if complete {
            return Ok(Picture::of_graph(doc));
        }
        let problem = build_problem(doc, &ProblemOptions::default())?;
        Ok(Picture::of_values(doc, &problem.values))
    }

    /// A graph's edges at `values` (keyed as [`build_problem`] keys them; ids without a value
    /// are left out).
    pub fn of_values(doc: &GraphFile, values: &Values) -> Picture<'static> {
        let poses = doc
            .pose_ids()
            .into_iter()
            .filter_map(|id| values.get::<Pose2>(pose_key(id)).ok().map(|p| (id, *p)))
            .collect();
        let points = doc
            .point_ids()
            .into_iter()
            .filter_map(|id| values.get::<Point2>(point_key(id)).ok().map(|p| (id, *p)))
            .collect();
        Picture::with_poses(doc, poses, points)
    }

    /// A graph's edges over poses and points given apart (a solution, or an initial estimate of
    /// a file without vertices).
    pub fn with_poses(
        doc: &GraphFile,
        poses: BTreeMap<u64, Pose2>,
        points: BTreeMap<u64, Point2>,
    ) -> Picture<'static> {
        // Consecutive in the poses' id order, so that landmark ids interleaved among pose ids
        // do not make odometry look like closures.
        let order = PoseOrder::of(doc);
        let edges = doc
            .edges
            .iter()
            .map(|e| {
                let class = match e.kind {
                    EdgeKind::Point { .. } | EdgeKind::Line { .. } => EdgeClass::Landmark,
                    EdgeKind::Pose { .. } if order.consecutive(e.from, e.to) => {
                        EdgeClass::Sequential
                    }
                    EdgeKind::Pose { .. } => EdgeClass::LoopClosure,
                };
                (e.from, e.to, class)
            })
            .collect();
        // a line is drawn between the point vertices at its ends, projected on it
        let lines = doc
            .lines
            .iter()
            .filter_map(|(&id, v)| {
                let [Some(a), Some(b)] = v.endpoints else {
                    return None;
                };
                let (a, b) = (points.get(&a)?, points.get(&b)?);
                Some((id, [v.line.project(a), v.line.project(b)]))
            })
            .collect();
        Picture {
            poses,
            points,
            lines,
            edges,
            grid: None,
        }
    }

    /// Where pose or point `id` is, if the picture has it.
    pub fn position(&self, id: u64) -> Option<(f64, f64)> {
        self.poses
            .get(&id)
            .map(|p| (p.x(), p.y()))
            .or_else(|| self.points.get(&id).map(|p| (p.x, p.y)))
            .or_else(|| {
                let [a, b] = self.lines.get(&id)?;
                Some(((a.x + b.x) / 2.0, (a.y + b.y) / 2.0))
            })
    }

    /// The world box of everything drawn: `(x₀, y₀, x₁, y₁)`, or `None` when there is nothing.
    pub(super) fn bounds(&self) -> Option<(f64, f64, f64, f64)> {
        let mut b: Option<(f64, f64, f64, f64)> = None;
        let mut grow = |x: f64, y: f64| {
            if !(x.is_finite() && y.is_finite()) {
                return;
            }
            b = Some(match b {
                None => (x, y, x, y),
                Some((a, c, d, e)) => (a.min(x), c.min(y), d.max(x), e.max(y)),
            });
        };
        for p in self.poses.values() {
            grow(p.x(), p.y());
        }
        for p in self.points.values() {
            grow(p.x, p.y);
        }
        for p in self.lines.values().flatten() {
            grow(p.x, p.y);
        }
        if let Some(g) = self.grid {
            let (w, h) = g.size();
            let o = g.origin();
            grow(o.x, o.y);
            grow(
                o.x + w as f64 * g.resolution(),
                o.y + h as f64 * g.resolution(),
            );
        }
        b
    }
}
