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

mod gauge;
mod start;
use flatsam_factors::nalgebra::DMatrix;
use flatsam_factors::pose_line::pose_line;
use flatsam_factors::pose_point::pose_point;
use flatsam_factors::{
    switch_prior, BetweenFactor, Chart, Factor, FactorError, FactorGraph, Key, NoiseModel, Pose2,
    RobustKernel, Switchable, Values,
};
use flatsam_solvers::certify::{PlanarEdge, PlanarPoseGraph};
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

/// Edges from which [`build_problem`] computes the chordal start on a second thread while it
/// builds the factors. Measured side by side against the serial load: the overlap saves 2–4 ms
/// of load on intel and intel_slamcourse (2,512 and 4,830 edges) but the solve's setup then
/// takes 0.6–0.8 ms longer (measured; its cause not isolated), a net loss of up to 6%
/// on intel and a 1–4% gain on intel_slamcourse; from 5,000 edges the whole solve takes
/// 0.91–0.94 of the time.
pub const PARALLEL_START_MIN_EDGES: usize = 4096;

/// Edges from which [`build_problem`] computes the chordal start on the calling thread again.
/// The second thread's allocator arena keeps the memory the start freed, which the solve after
/// it cannot reuse: on the 1M-pose city (1.9M edges) the solve's peak resident memory was
/// 4.11M KiB with the start alongside against 3.67M KiB after it, for 2.4 s of load saved
/// (10.3 s against 12.7 s). On graphs this large the memory is the scarcer resource.
pub const PARALLEL_START_MAX_EDGES: usize = 1 << 18;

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
    // the chordal estimate that `Init::Best` weighs, on a second thread while this one builds
    // the factors (it needs the edges alone; the factors, which the solve reads next, stay in
    // this core's cache)
    let compares = start::compares_starts(doc, opts);
    let parallel =
        compares && (PARALLEL_START_MIN_EDGES..PARALLEL_START_MAX_EDGES).contains(&doc.edges.len());
    let build = || {
        let mut uf = gauge::UnionFind((0..verts.len()).collect());
        let mut has_edge = vec![false; verts.len()];
        for e in &doc.edges {
            let a = index[&(VertexKind::Pose, e.from)];
            let b = index[&(e.target(), e.to)];
            uf.union(a, b);
            has_edge[a] = true;
            has_edge[b] = true;
        }
        let mut graph = FactorGraph::new();
        add_edge_factors(doc, opts, &mut graph).map(|d| (uf, has_edge, graph, d))
    };
    let (built, speculative) = if parallel {
        std::thread::scope(|s| {
            let chordal = s.spawn(|| start::global_start(doc, Init::Chordal));
            let built = build();
            let chordal = chordal
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p));
            (built, Some(chordal))
        })
    } else {
        (build(), None)
    };
    let (uf, has_edge, graph, (doubted, robust)) = built?;

    let mut notes = Vec::new();
    let (init, values, ordering) =
        start::initial_values(doc, opts, &graph, &doubted, speculative, &mut notes)?;

    let (fixed, components) = gauge::components_and_gauge(doc, &verts, uf, &has_edge, &mut notes);
    let alternative_start = start::chordal_alternative(doc, robust.as_ref(), init, &values, &fixed);
    Ok(Problem {
        graph,
        ordering: ordering.and_then(|o| start::estimated_order(o, &values, &fixed)),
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
