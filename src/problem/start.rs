//! The initial estimate: the file's vertices, the chordal or LAGO estimate, or a spanning tree,
//! and the landmarks from their first observation.

use super::{first_pose, planar_pose_graph, Init, ProblemError, ProblemOptions, CONSISTENT_CHI2};
use crate::io::{EdgeKind, GraphFile};
use crate::keys::{line_key, point_key, pose_key};
use crate::robust::{Doubted, Robustness};
use flatsam_factors::{switch, FactorGraph, Key, Line2, Point2, Pose2, Values};
use flatsam_solvers::certify::{chordal_initialization_ordered, lago_initialization_ordered};
use flatsam_solvers::tree::spanning_forest_preferring;
use std::collections::{BTreeMap, BTreeSet};

/// The start [`ProblemOptions::init`] asks for (resolved: `Auto` and `Best` become what they
/// chose), its values, and the elimination order its linear systems used when it was computed.
/// `speculative` is the chordal estimate when [`compares_starts`], computed while the factors
/// were built.
pub(super) fn initial_values(
    doc: &GraphFile,
    opts: &ProblemOptions,
    graph: &FactorGraph,
    doubted: &[Doubted],
    speculative: Option<ChordalStart>,
    notes: &mut Vec<String>,
) -> Result<(Init, Values, Option<Vec<Key>>), ProblemError> {
    let has_vertices = doc.has_vertices();
    let mut chordal = None;
    let mut ordering = None;
    let init = match opts.init {
        Init::Best if compares_starts(doc, opts) => {
            let computed = speculative.unwrap_or_else(|| global_start(doc, Init::Chordal));
            let (init, v, order) = best_start(doc, graph, computed, notes);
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
    for d in doubted {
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
            spanning_tree(doc, &doc.pose_ids(), &mut values);
            notes.push(
                "initialised by a breadth-first spanning tree, sequential edges first".to_string(),
            );
        }
    }
    fill_landmarks(doc, &mut values);
    Ok((init, values, ordering))
}

/// Landmarks without a value from their first observation by a placed pose, anything still
/// missing at the origin, and each line anchored where its first observer sees it.
fn fill_landmarks(doc: &GraphFile, values: &mut Values) {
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
    for id in doc.pose_ids() {
        if !values.contains(pose_key(id)) {
            values.set(pose_key(id), Pose2::identity());
        }
    }
    for id in doc.point_ids() {
        if !values.contains(point_key(id)) {
            values.set(point_key(id), Point2::zeros());
        }
    }
    for id in doc.line_ids() {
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
}

/// The chordal estimate as [`Problem::alternative_start`]: for `dcs` without a width on a pose
/// graph that does not start from it already, connected, with one anchor; `None` otherwise or
/// if it cannot be computed. It trusts every closure, wrong ones too, which is why it is only
/// ever a candidate start that a robust cost must prefer.
pub(super) fn chordal_alternative(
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
pub(super) fn estimated_order(
    order: Vec<Key>,
    values: &Values,
    fixed: &BTreeSet<Key>,
) -> Option<Vec<Key>> {
    let order: Vec<Key> = order.into_iter().filter(|k| !fixed.contains(k)).collect();
    let estimated = values.keys().filter(|k| !fixed.contains(k)).count();
    (order.len() == estimated && order.iter().all(|k| values.contains(*k))).then_some(order)
}

/// Whether [`Init::Best`] compares the file's vertices with the chordal estimate on `doc`: a
/// pose graph with vertices, solved without robust costs.
pub(super) fn compares_starts(doc: &GraphFile, opts: &ProblemOptions) -> bool {
    opts.init == Init::Best
        && doc.has_vertices()
        && opts.robust.is_none()
        && doc.pose_edge_count() == doc.edges.len()
}

/// A chordal or LAGO estimate of the poses and the elimination order of the pose keys its
/// linear systems used.
pub(super) type ChordalStart = Result<(Values, Vec<Key>), ProblemError>;

/// The chordal or LAGO estimate of the poses of `doc`, and the elimination order of the pose
/// keys its linear systems used.
pub(super) fn global_start(doc: &GraphFile, init: Init) -> ChordalStart {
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
    computed: ChordalStart,
    notes: &mut Vec<String>,
) -> (Init, Option<Values>, Option<Vec<Key>>) {
    let mut vertices = Values::new();
    for (&id, p) in &doc.poses {
        vertices.set(pose_key(id), *p);
    }
    let residuals = graph.iter().map(|f| f.dim()).sum::<usize>().max(1) as f64;
    let at_vertices = graph.error(&vertices).ok();
    let Ok((chordal, order)) = computed else {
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
