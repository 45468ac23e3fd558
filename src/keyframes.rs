//! A keyframe pose graph as the pipelines build it: poses with their stamps, and relative-pose
//! edges that remember where they came from.
//!
//! The pipelines ([`crate::scan_odometry`], and `slam`) produce a [`KeyframeGraph`]; it turns
//! into what the solvers take ([`KeyframeGraph::factor_graph`], [`KeyframeGraph::values`]) and,
//! only to be written, into a graph document ([`KeyframeGraph::document`]) and a stamps table
//! ([`KeyframeGraph::stamps_text`]).

use crate::io::{Edge, EdgeKind, GraphFile, LineVertex};
use flatsam_factors::nalgebra::{DMatrix, Matrix2, Matrix3, SMatrix};
use flatsam_factors::pose_line::{pose_line, PoseLineFactor};
use flatsam_factors::{BetweenFactor, FactorError, FactorGraph, Key, NoiseModel, Pose2, Values};
use flatsam_factors::{Line2, Point2, RobustKernel, Variable};
use std::collections::BTreeMap;
use std::sync::Arc;

/// The inverse of a covariance, symmetrised; `None` when it is singular.
fn information<const N: usize>(cov: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    let w = cov.try_inverse()?;
    Some((w + w.transpose()) * 0.5)
}

/// What measured an edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EdgeSource {
    /// Wheel odometry, preintegrated between keyframes.
    Odometry,
    /// A scan match between keyframes close in sequence.
    ScanMatch,
    /// A verified loop closure.
    LoopClosure,
}

impl EdgeSource {
    /// The name used in reports.
    pub fn as_str(&self) -> &'static str {
        match self {
            EdgeSource::Odometry => "odometry",
            EdgeSource::ScanMatch => "scan_match",
            EdgeSource::LoopClosure => "loop_closure",
        }
    }
}

/// A relative-pose measurement `x_i⁻¹ x_j` with its covariance (right tangent of `measured`).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseEdge {
    /// The pose the measurement is taken from.
    pub i: Key,
    /// The pose measured.
    pub j: Key,
    /// The measured relative pose `z = x_i⁻¹ x_j`.
    pub measured: Pose2,
    /// Covariance of `z` in its right-perturbation tangent `(v_x, v_y, ω)`.
    pub covariance: Matrix3<f64>,
    /// What measured the edge.
    pub source: EdgeSource,
}

impl PoseEdge {
    /// The edge's information (the inverse covariance, symmetrised); `None` when the covariance
    /// is singular.
    pub fn information(&self) -> Option<Matrix3<f64>> {
        information(&self.covariance)
    }

    /// Its between factor, under `robust` when given.
    pub fn factor(
        &self,
        robust: Option<&Arc<dyn RobustKernel>>,
    ) -> Result<BetweenFactor, FactorError> {
        let c = &self.covariance;
        let mut noise = NoiseModel::from_covariance(DMatrix::from_fn(3, 3, |a, b| c[(a, b)]))?;
        if let Some(k) = robust {
            noise = noise.robust_shared(k.clone());
        }
        BetweenFactor::new(self.i, self.j, self.measured, noise)
    }

    /// `χ² = rᵀ Σ⁻¹ r` of the edge at `values`, `r = Log(z⁻¹ x_i⁻¹ x_j)`.
    pub fn chi2(&self, values: &Values) -> Result<f64, FactorError> {
        let xi = values.get::<Pose2>(self.i)?;
        let xj = values.get::<Pose2>(self.j)?;
        let r = self.measured.inverse().compose(&xi.between(xj)).log();
        let w = self
            .information()
            .ok_or(FactorError::NonFinite("edge covariance"))?;
        Ok(r.dot(&(w * r)))
    }
}

/// A line landmark seen from a keyframe: the line in the keyframe's frame with its covariance
/// over `(α, ρ)`.
#[derive(Clone, Debug, PartialEq)]
pub struct LineEdge {
    /// The keyframe.
    pub pose: Key,
    /// The line landmark.
    pub line: Key,
    /// The line as seen from the keyframe (canonical, `ρ ≥ 0`).
    pub measured: Line2,
    /// Covariance of `(α, ρ)`.
    pub covariance: Matrix2<f64>,
    /// The ends of the segment seen, in the keyframe's frame.
    pub ends: [Point2; 2],
}

impl LineEdge {
    /// The information (inverse covariance, symmetrised); `None` when singular.
    pub fn information(&self) -> Option<Matrix2<f64>> {
        information(&self.covariance)
    }
    /// The factor of this edge, under `robust` when given.
    pub fn factor(
        &self,
        robust: Option<&Arc<dyn RobustKernel>>,
    ) -> Result<PoseLineFactor, FactorError> {
        let info = self
            .information()
            .ok_or(FactorError::NonFinite("line covariance"))?;
        let mut noise =
            NoiseModel::from_information(DMatrix::from_column_slice(2, 2, info.as_slice()))?;
        if let Some(k) = robust {
            noise = noise.robust_shared(k.clone());
        }
        pose_line(self.pose, self.line, self.measured, noise)
    }
    /// `rᵀ Σ⁻¹ r` at `values`.
    pub fn chi2(&self, values: &Values) -> Result<f64, FactorError> {
        // without a kernel the factor's error is ½ rᵀ Σ⁻¹ r
        Ok(2.0 * flatsam_factors::Factor::error(&self.factor(None)?, values)?)
    }
}

/// Where an edge of [`KeyframeGraph::document_with_origins`]'s document comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EdgeOrigin {
    /// `edges[n]`.
    Pose(usize),
    /// `line_edges[n]`.
    Line(usize),
}

/// Poses with stamps, and edges between them; line landmarks and the keyframes' observations of
/// them when the pipeline maps lines.
#[derive(Clone, Debug, Default)]
pub struct KeyframeGraph {
    /// Keyframe keys in order, with their stamps (seconds).
    pub keyframes: Vec<(Key, f64)>,
    /// The estimate of every keyframe (and line landmark).
    pub values: Values,
    /// The measurements between keyframes.
    pub edges: Vec<PoseEdge>,
    /// The observations of line landmarks.
    pub line_edges: Vec<LineEdge>,
}

impl KeyframeGraph {
    /// Add keyframe `key` at `pose`, stamped `stamp`.
    pub fn add_pose(&mut self, key: Key, pose: Pose2, stamp: f64) {
        self.keyframes.push((key, stamp));
        self.values.set(key, pose);
    }

    /// The current estimates.
    pub fn values(&self) -> &Values {
        &self.values
    }

    /// One between factor per edge (edges with a singular covariance are left out), robust where
    /// `robust(edge)` gives a kernel; one pose-line factor per line edge, under `line_robust`.
    pub fn factor_graph(
        &self,
        robust: impl Fn(&PoseEdge) -> Option<Arc<dyn RobustKernel>>,
        line_robust: Option<&Arc<dyn RobustKernel>>,
    ) -> Result<FactorGraph, FactorError> {
        let mut g = FactorGraph::new();
        for e in &self.edges {
            if e.information().is_none() {
                continue;
            }
            g.add(e.factor(robust(e).as_ref())?);
        }
        for e in &self.line_edges {
            if e.information().is_some() {
                g.add(e.factor(line_robust)?);
            }
        }
        Ok(g)
    }

    /// Line landmark `removed` is `kept`: its observations move to `kept`, and it leaves the
    /// graph.
    pub fn merge_line(&mut self, removed: Key, kept: Key) {
        for e in &mut self.line_edges {
            if e.line == removed {
                e.line = kept;
            }
        }
        self.values.remove(removed);
    }

    /// Remove the line landmarks no edge observes any more.
    pub fn drop_orphan_lines(&mut self) {
        let seen: std::collections::BTreeSet<Key> =
            self.line_edges.iter().map(|e| e.line).collect();
        let orphans: Vec<Key> = self
            .values
            .iter_typed::<Line2>()
            .map(|(k, _)| k)
            .filter(|k| !seen.contains(k))
            .collect();
        for k in orphans {
            self.values.remove(k);
        }
    }

    /// Each line landmark's segment at the current estimate: the ends of every observation
    /// carried to the world by its keyframe's pose and projected on the line; the segment spans
    /// them all.
    pub fn line_segments(&self) -> BTreeMap<Key, [Point2; 2]> {
        let mut span: BTreeMap<Key, (f64, f64)> = BTreeMap::new();
        for e in &self.line_edges {
            let (Ok(x), Ok(l)) = (
                self.values.get::<Pose2>(e.pose),
                self.values.get::<Line2>(e.line),
            ) else {
                continue;
            };
            let d = l.direction();
            for p in &e.ends {
                let s = d.dot(&x.transform_from(p));
                let r = span.entry(e.line).or_insert((s, s));
                *r = (r.0.min(s), r.1.max(s));
            }
        }
        span.into_iter()
            .filter_map(|(k, (a, b))| {
                let l = self.values.get::<Line2>(k).ok()?;
                let (n, d) = (l.normal() * l.rho(), l.direction());
                Some((k, [n + d * a, n + d * b]))
            })
            .collect()
    }

    /// The graph as a document to write (g2o / TORO): a vertex per keyframe at its estimate, an
    /// edge per edge with its information. `name` is the document's file name.
    pub fn document(&self, name: &str) -> GraphFile {
        self.document_with_origins(name).0
    }

    /// [`KeyframeGraph::document`], with the origin of each of its edges (edges with a
    /// singular covariance, and observations of lines without an estimate, are left out of the
    /// document).
    pub fn document_with_origins(&self, name: &str) -> (GraphFile, Vec<EdgeOrigin>) {
        let mut origins = Vec::new();
        let mut doc = GraphFile {
            name: name.to_string(),
            ..GraphFile::default()
        };
        for (k, _) in &self.keyframes {
            if let Ok(p) = self.values.get::<Pose2>(*k) {
                doc.poses.insert(k.index(), *p);
            }
        }
        for (n, e) in self.edges.iter().enumerate() {
            let Some(information) = e.information() else {
                continue;
            };
            origins.push(EdgeOrigin::Pose(n));
            doc.edges.push(Edge {
                from: e.i.index(),
                to: e.j.index(),
                kind: EdgeKind::Pose {
                    measured: e.measured,
                    information,
                },
                line: 0,
            });
        }
        self.add_lines(&mut doc, &mut origins);
        (doc, origins)
    }

    /// Line landmarks as `VERTEX_LINE2D` after the poses' ids, their ends as fixed `VERTEX_XY`
    /// after those, and the observations as `EDGE_SE2_LINE2D`.
    fn add_lines(&self, doc: &mut GraphFile, origins: &mut Vec<EdgeOrigin>) {
        if self.line_edges.is_empty() {
            return;
        }
        let mut next = doc.poses.keys().next_back().map_or(0, |m| m + 1);
        let mut ids = BTreeMap::new();
        for (k, line) in self.values.iter_typed::<Line2>() {
            ids.insert(k, next);
            doc.lines.insert(
                next,
                LineVertex {
                    line: *line,
                    endpoints: [None, None],
                },
            );
            next += 1;
        }
        for (k, ends) in &self.line_segments() {
            let Some(v) = ids.get(k).and_then(|id| doc.lines.get_mut(id)) else {
                continue;
            };
            for (slot, p) in v.endpoints.iter_mut().zip(ends) {
                doc.points.insert(next, *p);
                doc.fixed.insert(next);
                *slot = Some(next);
                next += 1;
            }
        }
        for (n, e) in self.line_edges.iter().enumerate() {
            let (Some(information), Some(&to)) = (e.information(), ids.get(&e.line)) else {
                continue;
            };
            origins.push(EdgeOrigin::Line(n));
            doc.edges.push(Edge {
                from: e.pose.index(),
                to,
                kind: EdgeKind::Line {
                    measured: e.measured,
                    information,
                },
                line: 0,
            });
        }
    }

    /// `vertex stamp` lines for the keyframes (the format `flatsam eval --stamps` reads).
    pub fn stamps_text(&self) -> String {
        let mut s = String::from("# flatsam keyframe stamps: vertex_id timestamp_seconds\n");
        for (k, t) in &self.keyframes {
            s.push_str(&format!("{} {t:.6}\n", k.index()));
        }
        s
    }

    /// `t x y θ` lines (the trajectory format of `flatsam eval` and of common trajectory tools).
    pub fn trajectory_text(&self) -> String {
        let mut s = String::from("# flatsam keyframe trajectory: t x y theta\n");
        for (k, t) in &self.keyframes {
            if let Ok(p) = self.values.get::<Pose2>(*k) {
                s.push_str(&format!(
                    "{t:.6} {:.6} {:.6} {:.6}\n",
                    p.t.x,
                    p.t.y,
                    p.theta()
                ));
            }
        }
        s
    }

    /// χ² of every edge at the current estimate, with its source (edges with a singular
    /// covariance are left out).
    pub fn edge_chi2(&self) -> Vec<(EdgeSource, f64)> {
        self.edges
            .iter()
            .filter_map(|e| Some((e.source, e.chi2(&self.values).ok()?)))
            .collect()
    }

    /// Copy the poses (and lines) of `solved` into the graph's estimates.
    pub fn set_values(&mut self, solved: &Values) {
        for (k, _) in &self.keyframes {
            if let Ok(p) = solved.get::<Pose2>(*k) {
                self.values.set(*k, *p);
            }
        }
        let lines: Vec<Key> = self.values.iter_typed::<Line2>().map(|(k, _)| k).collect();
        for k in lines {
            if let Ok(l) = solved.get::<Line2>(k) {
                self.values.set(k, *l);
            }
        }
    }

    /// χ² of every line edge at the current estimate.
    pub fn line_chi2(&self) -> Vec<f64> {
        self.line_edges
            .iter()
            .filter_map(|e| e.chi2(&self.values).ok())
            .collect()
    }

    /// The dimension of every edge's residual (a pose: 3).
    pub const EDGE_DIM: usize = Pose2::DIM;
}
