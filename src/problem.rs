//! From a graph document to an optimisation problem: factors, initial values and gauge.
//!
//! - **Initialisation.** Vertices from the file when it has them; otherwise (or on request) a
//!   breadth-first spanning tree over the pose edges from the first pose of each connected
//!   component, composing measurements (`x_j = x_i · z` forwards, `x_i = x_j · z⁻¹` backwards).
//!   Points without a vertex start at their first observation.
//! - **Gauge.** A pose graph is invariant to a rigid motion of each connected component. A
//!   component with a `FIX` vertex is anchored by it; any other component has its first pose (its
//!   smallest id) held fixed, and the problem's notes say so.

use crate::io::{Edge, EdgeKind, GraphFile, PoseOrder, VertexKind};
use crate::keys::{line_key, point_key, pose_key};
use crate::robust::{Doubted, RobustMethod, Robustness};
use flatsam_factors::nalgebra::DMatrix;
use flatsam_factors::pose_line::pose_line;
use flatsam_factors::pose_point::pose_point;
use flatsam_factors::{
    switch, switch_prior, BetweenFactor, Chart, Factor, FactorError, FactorGraph, Key, Line2,
    NoiseModel, Point2, Pose2, RobustKernel, Switchable, Values,
};
use flatsam_solvers::certify::{
    chordal_initialization_ordered, lago_initialization_ordered, PlanarEdge, PlanarPoseGraph,
};
use flatsam_solvers::tree::spanning_forest_preferring;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

/// How to obtain the initial estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Init {
    /// The file's vertices if it has any, else the spanning tree.
    #[default]
    Auto,
    /// The file's vertices (an error if it has none).
    Vertices,
    /// Breadth-first spanning tree over the edges.
    Tree,
    /// Chordal relaxation: orientations by linear least squares on rotation columns, then
    /// positions (pose graphs only).
    Chordal,
    /// LAGO: orientations by linear least squares on angles with the wraps resolved along a
    /// spanning tree, then positions (pose graphs only).
    Lago,
    /// The better start of the file's vertices and the chordal estimate (what `solve` does by
    /// default): the chordal estimate, unless the vertices have the lower error *and* already
    /// explain the measurements (a mean χ² per residual of at most [`CONSISTENT_CHI2`]). A
    /// file's vertices far from consistent are a dead-reckoned chain, whose error says little
    /// about the basin it lies in (on intel_carlone they start below the chordal estimate's
    /// error and end, after 100 iterations, at 35,000 where the chordal start reaches 107.9).
    /// Files without vertices, with landmarks, or solved robustly (the chordal estimate would
    /// trust every loop closure) start as with `auto`.
    Best,
}

/// The mean χ² per residual under which [`Init::Best`] takes a file's vertices for a solution
/// already (1 for consistent covariances at the optimum; 3 leaves room for covariances off by a
/// factor of a few).
pub const CONSISTENT_CHI2: f64 = 3.0;

impl Init {
    /// The name on the command line (`auto`, `vertices`, `tree`, `chordal`, `lago`).
    pub fn as_str(&self) -> &'static str {
        match self {
            Init::Auto => "auto",
            Init::Vertices => "vertices",
            Init::Tree => "tree",
            Init::Chordal => "chordal",
            Init::Lago => "lago",
            Init::Best => "best",
        }
    }
}

/// The factor of one file edge: a between factor (in `chart`) or a pose-point factor, with the
/// edge's information, under `robust` when given.
pub fn edge_factor(
    e: &Edge,
    chart: Chart,
    robust: Option<&Arc<dyn RobustKernel>>,
) -> Result<Box<dyn Factor>, FactorError> {
    let noise = |info: &[f64], dim: usize| {
        let n = NoiseModel::from_information(DMatrix::from_column_slice(dim, dim, info))?;
        Ok::<_, FactorError>(match robust {
            Some(k) => n.robust_shared(k.clone()),
            None => n,
        })
    };
    Ok(match &e.kind {
        EdgeKind::Pose {
            measured,
            information,
        } => Box::new(
            BetweenFactor::new(
                pose_key(e.from),
                pose_key(e.to),
                *measured,
                noise(information.as_slice(), 3)?,
            )?
            .with_chart(chart),
        ),
        EdgeKind::Point {
            measured,
            information,
        } => Box::new(pose_point(
            pose_key(e.from),
            point_key(e.to),
            *measured,
            noise(information.as_slice(), 2)?,
        )?),
        EdgeKind::Line {
            measured,
            information,
        } => Box::new(pose_line(
            pose_key(e.from),
            line_key(e.to),
            *measured,
            noise(information.as_slice(), 2)?,
        )?),
    })
}

/// Options for [`build_problem`].
#[derive(Clone, Debug, Default)]
#[non_exhaustive]
pub struct ProblemOptions {
    /// The chart of the between residuals.
    pub chart: Chart,
    /// How to obtain the initial estimate.
    pub init: Init,
    /// The edges to doubt and how (for graphs that may hold wrong loop closures); the error
    /// reported is then the robust cost.
    pub robust: Option<Robustness>,
}

/// A connected component of the graph.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Component {
    /// Pose vertices in the component.
    pub poses: usize,
    /// Point vertices in the component.
    pub points: usize,
    /// Line vertices in the component.
    pub lines: usize,
    /// The vertex ids holding its gauge.
    pub anchors: Vec<u64>,
    /// True when the anchor was chosen by the gauge rule rather than by `FIX` (an isolated vertex
    /// without edges gets no anchor: it is left for the solver to report as unconstrained).
    #[serde(skip)]
    pub auto_anchor: bool,
}

/// An optimisation problem built from a file.
#[derive(Debug)]
pub struct Problem {
    /// One factor per edge, in file order.
    pub graph: FactorGraph,
    /// The initial estimate.
    pub values: Values,
    /// Variables held fixed: the `FIX` vertices and the gauge anchors.
    pub fixed: BTreeSet<Key>,
    /// The connected components of the graph.
    pub components: Vec<Component>,
    /// The initialisation used: `vertices` or `tree`.
    pub init: Init,
    /// Human-readable notes about choices made (gauge, initialisation).
    pub notes: Vec<String>,
    /// The doubted edges (none without [`ProblemOptions::robust`]).
    pub doubted: Vec<Doubted>,
    /// The robustness the problem was built with.
    pub robust: Option<Robustness>,
    /// An elimination order of the estimated variables already computed for this graph, when a
    /// chordal or LAGO start solved linear systems of its pattern: what [`Ordering::Auto`] would
    /// choose again, so a solver given it as [`Ordering::Custom`] skips that work.
    ///
    /// [`Ordering::Auto`]: flatsam_solvers::Ordering::Auto
    /// [`Ordering::Custom`]: flatsam_solvers::Ordering::Custom
    pub ordering: Option<Vec<Key>>,
    /// Another start for a method that compares starts by its cost (`dcs` without a width):
    /// the chordal estimate of a connected pose graph with one anchor, moved rigidly so that
    /// the anchor keeps its initial value.
    pub alternative_start: Option<Values>,
}

/// Errors building a problem.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProblemError {
    /// An edge whose factor cannot be built (e.g. its information is not positive definite).
    #[error("{file}:{line}: {source}")]
    Edge {
        /// The file's name.
        file: String,
        /// The edge's line.
        line: usize,
        /// Why the factor cannot be built.
        #[source]
        source: FactorError,
    },
    /// [`Init::Vertices`] on a file without vertices; the payload is the file's name.
    #[error("{0}: the file has no vertices to initialise from")]
    NoVertices(String),
    /// The global solve or certification asked of a graph with landmarks.
    #[error(
        "{file}: certification covers pose graphs only; this graph has {edges} pose-landmark edges"
    )]
    HasLandmarks {
        /// The file's name.
        file: String,
        /// Number of pose-point and pose-line edges.
        edges: usize,
    },
    /// A chordal or LAGO initialisation, or the pose graph for the global solve, failed.
    #[error("{file}: {source}")]
    Solver {
        /// The file's name.
        file: String,
        /// The solver's error.
        #[source]
        source: flatsam_solvers::SolverError,
    },
}

struct UnionFind(Vec<usize>);

impl UnionFind {
    fn find(&mut self, mut i: usize) -> usize {
        while self.0[i] != i {
            self.0[i] = self.0[self.0[i]];
            i = self.0[i];
        }
        i
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // keep the smaller index as root: deterministic
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            self.0[hi] = lo;
        }
    }
}

/// Build the factor graph, initial values and gauge for `doc`.
pub fn build_problem(doc: &GraphFile, opts: &ProblemOptions) -> Result<Problem, ProblemError> {
    let pose_ids = doc.pose_ids();
    let point_ids = doc.point_ids();
    let line_ids = doc.line_ids();
    // one index space over poses, then points, then lines, each sorted
    let mut index: BTreeMap<(VertexKind, u64), usize> = BTreeMap::new();
    let mut verts: Vec<(VertexKind, u64)> = Vec::new();
    for (kind, ids) in [
        (VertexKind::Pose, &pose_ids),
        (VertexKind::Point, &point_ids),
        (VertexKind::Line, &line_ids),
    ] {
        for &id in ids {
            index.insert((kind, id), verts.len());
            verts.push((kind, id));
        }
    }
    let mut uf = UnionFind((0..verts.len()).collect());
    let mut has_edge = vec![false; verts.len()];
    let mut graph = FactorGraph::new();
    for e in &doc.edges {
        let a = index[&(VertexKind::Pose, e.from)];
        let b = index[&(e.target(), e.to)];
        uf.union(a, b);
        has_edge[a] = true;
        has_edge[b] = true;
    }
    let (doubted, robust) = add_edge_factors(doc, opts, &mut graph)?;

    let mut notes = Vec::new();
    let has_vertices = doc.has_vertices();
    let mut chordal = None;
    let mut ordering = None;
    let init = match opts.init {
        Init::Best
            if has_vertices
                && opts.robust.is_none()
                && doc.pose_edge_count() == doc.edges.len() =>
        {
            let (init, v, order) = best_start(doc, &graph, &mut notes);
            chordal = v;
            ordering = order;
            init
        }
        Init::Auto | Init::Best if has_vertices => Init::Vertices,
        Init::Auto | Init::Best => Init::Tree,
        Init::Vertices if !has_vertices => return Err(ProblemError::NoVertices(doc.name.clone())),
        other => other,
    };
    let mut values = Values::new();
    for d in &doubted {
        if let Some(k) = d.switch {
            values.set(k, switch(1.0));
        }
    }
    match init {
        Init::Vertices => {
            for (&id, p) in &doc.poses {
                values.set(pose_key(id), *p);
            }
            for (&id, p) in &doc.points {
                values.set(point_key(id), *p);
            }
            for (&id, v) in &doc.lines {
                values.set(line_key(id), v.line);
            }
        }
        Init::Chordal | Init::Lago => {
            let v = match chordal.take() {
                Some(v) => v,
                None => {
                    let (v, order) = global_start(doc, init)?;
                    ordering = Some(order);
                    v
                }
            };
            for (k, p) in v.iter_typed::<Pose2>() {
                values.set(k, *p);
            }
            if opts.init != Init::Best {
                notes.push(format!(
                    "initialised by {} over the pose edges",
                    init.as_str()
                ));
            }
        }
        _ => {
            spanning_tree(doc, &pose_ids, &mut values);
            notes.push(
                "initialised by a breadth-first spanning tree, sequential edges first".to_string(),
            );
        }
    }
    // landmarks not yet initialised: first observation from an initialised pose
    for e in &doc.edges {
        let Ok(x) = values.get::<Pose2>(pose_key(e.from)).copied() else {
            continue;
        };
        match &e.kind {
            EdgeKind::Point { measured, .. } if !values.contains(point_key(e.to)) => {
                values.set(point_key(e.to), x.transform_from(measured));
            }
            EdgeKind::Line { measured, .. } if !values.contains(line_key(e.to)) => {
                values.set(line_key(e.to), measured.transform_from(&x));
            }
            _ => {}
        }
    }
    // anything still missing (isolated vertices) sits at the origin
    for &id in &pose_ids {
        if !values.contains(pose_key(id)) {
            values.set(pose_key(id), Pose2::identity());
        }
    }
    for &id in &point_ids {
        if !values.contains(point_key(id)) {
            values.set(point_key(id), Point2::zeros());
        }
    }
    for &id in &line_ids {
        if !values.contains(line_key(id)) {
            values.set(line_key(id), Line2::new(0.0, 1.0));
        }
    }
    // each line anchored where its first observer sees it: the tangent of a line far from the
    // origin is then well conditioned (see `Line2`)
    let mut anchored = BTreeSet::new();
    for e in &doc.edges {
        if !matches!(e.kind, EdgeKind::Line { .. }) || !anchored.insert(e.to) {
            continue;
        }
        if let (Ok(x), Ok(l)) = (
            values.get::<Pose2>(pose_key(e.from)).copied(),
            values.get::<Line2>(line_key(e.to)).copied(),
        ) {
            values.set(line_key(e.to), l.anchored_at(&x.t));
        }
    }

    // components and gauge
    let mut members: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for i in 0..verts.len() {
        let r = uf.find(i);
        members.entry(r).or_default().push(i);
    }
    let key_of = |i: usize| verts[i].0.key(verts[i].1);
    // a fixed vertex no edge touches (the end points of line landmarks) is held where it is and
    // takes no part in the solve: it is no component of the graph
    let (alone, members): (Vec<Vec<usize>>, Vec<Vec<usize>>) = members
        .into_values()
        .partition(|m| m.len() == 1 && !has_edge[m[0]] && doc.fixed.contains(&verts[m[0]].1));
    let mut fixed: BTreeSet<Key> = alone.iter().map(|m| key_of(m[0])).collect();
    let mut components = Vec::new();
    let several = members.len() > 1;
    for (ci, m) in members.iter().enumerate() {
        let count = |k: VertexKind| m.iter().filter(|&&i| verts[i].0 == k).count();
        let (poses, points, lines) = (
            count(VertexKind::Pose),
            count(VertexKind::Point),
            count(VertexKind::Line),
        );
        let anchors: Vec<u64> = m
            .iter()
            .map(|&i| verts[i].1)
            .filter(|id| doc.fixed.contains(id))
            .collect();
        let auto_anchor = anchors.is_empty();
        let isolated = m.len() == 1 && !has_edge[m[0]];
        let anchors = if isolated && auto_anchor {
            // nothing observes it: leave it free, so the solver reports it unconstrained
            notes.push(format!(
                "{} {} has no edges",
                verts[m[0]].0.as_str(),
                verts[m[0]].1
            ));
            Vec::new()
        } else if auto_anchor {
            // members are sorted: poses first, by id
            let first = m[0];
            let comp = if several {
                format!(" of component {}", ci + 1)
            } else {
                String::new()
            };
            notes.push(format!(
                "gauge: nothing is fixed, holding {} {} fixed (first vertex{comp}, {poses} poses, {points} points, {lines} lines)",
                verts[first].0.as_str(),
                verts[first].1,
            ));
            fixed.insert(key_of(first));
            vec![verts[first].1]
        } else {
            for &i in m {
                if doc.fixed.contains(&verts[i].1) {
                    fixed.insert(key_of(i));
                }
            }
            anchors
        };
        components.push(Component {
            poses,
            points,
            lines,
            anchors,
            auto_anchor,
        });
    }
    if several {
        notes.push(format!(
            "the graph has {} disconnected components, each anchored on its own",
            components.len()
        ));
    }
    if !alone.is_empty() {
        notes.push(format!(
            "{} fixed vertices without edges (such as the end points of line landmarks) stay where they are",
            alone.len()
        ));
    }
    let alternative_start = chordal_alternative(doc, robust.as_ref(), init, &values, &fixed);
    Ok(Problem {
        graph,
        ordering: ordering.and_then(|o| estimated_order(o, &values, &fixed)),
        alternative_start,
        values,
        fixed,
        components,
        init,
        notes,
        doubted,
        robust,
    })
}

/// The chordal estimate as [`Problem::alternative_start`]: for `dcs` without a width on a pose
/// graph that does not start from it already, connected, with one anchor; `None` otherwise or
/// if it cannot be computed. It trusts every closure, wrong ones too, which is why it is only
/// ever a candidate start that a robust cost must prefer.
fn chordal_alternative(
    doc: &GraphFile,
    robust: Option<&Robustness>,
    init: Init,
    values: &Values,
    fixed: &BTreeSet<Key>,
) -> Option<Values> {
    let adaptive = robust.is_some_and(|r| r.adaptive_kernels().next().is_some());
    let pose_graph = doc.pose_edge_count() == doc.edges.len();
    let anchor = match fixed.iter().collect::<Vec<_>>()[..] {
        [k] => *k,
        _ => return None,
    };
    if !adaptive || !pose_graph || matches!(init, Init::Chordal) {
        return None;
    }
    let (chordal, _) = global_start(doc, Init::Chordal).ok()?;
    let (from, to) = (
        chordal.get::<Pose2>(anchor).ok()?,
        values.get::<Pose2>(anchor).ok()?,
    );
    // the rigid motion taking the chordal anchor onto the initial one
    let t = to.compose(&from.inverse());
    let mut alt = values.clone();
    for (k, p) in chordal.iter_typed::<Pose2>() {
        alt.set(k, t.compose(p));
    }
    Some(alt)
}

/// `order` without the fixed keys, if that is an order of exactly the estimated variables
/// (it is not when the graph has landmarks or poses without edges, which the pose graph of a
/// chordal start leaves out).
fn estimated_order(order: Vec<Key>, values: &Values, fixed: &BTreeSet<Key>) -> Option<Vec<Key>> {
    let order: Vec<Key> = order.into_iter().filter(|k| !fixed.contains(k)).collect();
    let estimated = values.keys().filter(|k| !fixed.contains(k)).count();
    (order.len() == estimated && order.iter().all(|k| values.contains(*k))).then_some(order)
}

/// The chordal or LAGO estimate of the poses of `doc`, and the elimination order of the pose
/// keys its linear systems used.
fn global_start(doc: &GraphFile, init: Init) -> Result<(Values, Vec<Key>), ProblemError> {
    let g = planar_pose_graph(doc)?;
    let anchor = first_pose(doc, &g);
    if init == Init::Lago {
        lago_initialization_ordered(&g, &anchor)
    } else {
        chordal_initialization_ordered(&g, &anchor)
    }
    .map_err(|source| ProblemError::Solver {
        file: doc.name.clone(),
        source,
    })
}

/// [`Init::Best`] on a pose graph with vertices: the choice, the chordal estimate when it was
/// chosen, and the elimination order its linear systems used when it was computed.
fn best_start(
    doc: &GraphFile,
    graph: &FactorGraph,
    notes: &mut Vec<String>,
) -> (Init, Option<Values>, Option<Vec<Key>>) {
    let mut vertices = Values::new();
    for (&id, p) in &doc.poses {
        vertices.set(pose_key(id), *p);
    }
    let residuals = graph.iter().map(|f| f.dim()).sum::<usize>().max(1) as f64;
    let at_vertices = graph.error(&vertices).ok();
    let Ok((chordal, order)) = global_start(doc, Init::Chordal) else {
        notes.push("init best: the chordal estimate failed; the file's vertices".into());
        return (Init::Vertices, None, None);
    };
    let at_chordal = graph.error(&chordal).unwrap_or(f64::INFINITY);
    let (ev, mean) = match at_vertices {
        Some(e) => (e, 2.0 * e / residuals),
        None => (f64::INFINITY, f64::INFINITY),
    };
    if ev <= at_chordal && mean <= CONSISTENT_CHI2 {
        notes.push(format!(
            "init best: the file's vertices (error {ev:.4e}, mean chi2 per residual {mean:.2}; chordal {at_chordal:.4e})"
        ));
        (Init::Vertices, None, Some(order))
    } else {
        notes.push(format!(
            "init best: chordal (error {at_chordal:.4e}) rather than the file's vertices (error {ev:.4e}, mean chi2 per residual {mean:.3e})"
        ));
        (Init::Chordal, Some(chordal), Some(order))
    }
}

/// The key of the switch of the `n`-th doubted edge: `s{n}`.
pub fn switch_key(n: usize) -> Key {
    Key::symbol('s', n as u64)
}

/// One factor per edge, in file order, robust or switched where `opts.robust` doubts the edge;
/// then the switches' priors. Returns the doubted edges and the robustness prepared for their
/// counts.
fn add_edge_factors(
    doc: &GraphFile,
    opts: &ProblemOptions,
    graph: &mut FactorGraph,
) -> Result<(Vec<Doubted>, Option<Robustness>), ProblemError> {
    let edge_err = |line: usize, source: FactorError| ProblemError::Edge {
        file: doc.name.clone(),
        line,
        source,
    };
    let order = PoseOrder::of(doc);
    let mut prepared = opts.robust.clone();
    if let Some(r) = &mut prepared {
        let mut counts = [0usize; 2];
        for e in doc.edges.iter().filter(|e| r.doubts(e, &order)) {
            counts[crate::robust::slot(e.dim())] += 1;
        }
        r.prepare(counts);
    }
    let mut doubted = Vec::new();
    for (n, e) in doc.edges.iter().enumerate() {
        let robust = prepared.as_ref().filter(|r| r.doubts(e, &order));
        let Some(r) = robust else {
            graph.add_boxed(edge_factor(e, opts.chart, None).map_err(|s| edge_err(e.line, s))?);
            continue;
        };
        let plain =
            edge_factor(e, opts.chart, r.kernel(e.dim())).map_err(|s| edge_err(e.line, s))?;
        let switch = (r.method == RobustMethod::Switchable).then(|| switch_key(doubted.len()));
        let factor = match switch {
            Some(k) => graph.add(Switchable::new(plain, k)),
            None => graph.add_boxed(plain),
        };
        doubted.push(Doubted {
            edge: n,
            factor,
            switch,
        });
    }
    if let Some(r) = &prepared {
        for d in &doubted {
            if let Some(k) = d.switch {
                let e = &doc.edges[d.edge];
                graph.add(
                    switch_prior(k, r.switch_sigma(e.dim())).map_err(|s| edge_err(e.line, s))?,
                );
            }
        }
    }
    Ok((doubted, prepared))
}

/// Where the first pose of `g` starts: its vertex in `doc`, or the origin.
pub fn first_pose(doc: &GraphFile, g: &PlanarPoseGraph) -> Pose2 {
    g.keys()
        .first()
        .and_then(|k| doc.poses.get(&k.index()))
        .copied()
        .unwrap_or_default()
}

/// The pose graph of `doc` for the global solve and certification, which cover pose graphs
/// only: an error if `doc` has landmark edges.
pub fn pose_graph_only(doc: &GraphFile) -> Result<PlanarPoseGraph, ProblemError> {
    let landmark_edges = doc.point_edge_count() + doc.line_edge_count();
    if landmark_edges > 0 {
        return Err(ProblemError::HasLandmarks {
            file: doc.name.clone(),
            edges: landmark_edges,
        });
    }
    planar_pose_graph(doc)
}

/// The pose edges of `doc` as a planar pose graph for initialisation and certification.
pub fn planar_pose_graph(doc: &GraphFile) -> Result<PlanarPoseGraph, ProblemError> {
    let edges = doc
        .edges
        .iter()
        .filter_map(|e| match &e.kind {
            EdgeKind::Pose {
                measured,
                information,
            } => Some(PlanarEdge {
                i: pose_key(e.from),
                j: pose_key(e.to),
                measured: *measured,
                information: *information,
            }),
            EdgeKind::Point { .. } | EdgeKind::Line { .. } => None,
        })
        .collect();
    PlanarPoseGraph::new(edges).map_err(|source| ProblemError::Solver {
        file: doc.name.clone(),
        source,
    })
}

/// Breadth-first spanning tree over the pose edges, from the smallest unvisited id each time,
/// the sequential edges (between consecutive ids) before any loop ([`spanning_forest_preferring`]):
/// a wrong loop closure never places a pose the odometry chain reaches.
fn spanning_tree(doc: &GraphFile, pose_ids: &BTreeSet<u64>, values: &mut Values) {
    let ids: Vec<u64> = pose_ids.iter().copied().collect();
    let index: BTreeMap<u64, usize> = ids.iter().enumerate().map(|(n, &id)| (id, n)).collect();
    let mut pairs = Vec::new();
    let mut measured = Vec::new();
    let mut sequential = Vec::new();
    for e in &doc.edges {
        if let EdgeKind::Pose { measured: z, .. } = &e.kind {
            pairs.push((index[&e.from], index[&e.to]));
            measured.push(*z);
            sequential.push(index[&e.from].abs_diff(index[&e.to]) == 1);
        }
    }
    let (roots, steps) = spanning_forest_preferring(ids.len(), &pairs, |e| sequential[e]);
    let mut pose = vec![Pose2::identity(); ids.len()];
    for r in roots {
        pose[r] = Pose2::identity();
    }
    for s in steps {
        let z = measured[s.edge];
        pose[s.node] = pose[s.parent].compose(&if s.forward { z } else { z.inverse() });
    }
    for (n, id) in ids.iter().enumerate() {
        values.set(pose_key(*id), pose[n]);
    }
}
