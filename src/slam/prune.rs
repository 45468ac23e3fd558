//! The final solve, and the edges it rejects taken out of the graph.
//!
//! The final solve is robust: a scan-match or loop-closure edge enters it through its kernel
//! (dynamic covariance scaling), whose IRLS weight `w(e) = 4Φ² / (Φ + e²)²` falls as the edge's
//! χ² `e²` grows beyond `Φ`. An edge the solution leaves at a weight below `prune_weight` is one
//! the rest of the graph contradicts: a match that jumped to another basin, a closure that the
//! verification let through. Left in the graph it changes nothing in the map (its weight is
//! almost nil), but the written graph then holds it at full information: a plain least-squares
//! solve of that file (another tool's, or `flatsam solve` without a kernel) bends the map to it,
//! and its χ² stands among the edges' as if the covariances were wrong. So such edges are
//! dropped, counted, and the graph solved again without them, until none is left (a few rounds).
//! Odometry edges are never dropped: they hold the chain together where matches fail. Line
//! observations are judged the same way under their kernel (an association the solution
//! contradicts).
//! With `Φ = 11.34` and a weight of 0.05 the cut is at `e² = (2Φ/√0.05) − Φ ≈ 90`.

use super::SlamError;
use crate::keyframes::{EdgeOrigin, EdgeSource, KeyframeGraph, PoseEdge};
use crate::keys::pose_key;
use crate::problem::{build_problem, Init, ProblemOptions};
use crate::robust::{verdicts, Robustness};
use crate::solve::{solve_problem, Method};
use flatsam_factors::{Chart, Pose2, RobustKernel, Values};
use flatsam_solvers::{
    LevenbergMarquardt, LevenbergMarquardtParams, NonlinearParams, Optimizer, SolveReport,
};
use std::sync::Arc;

/// Rounds of dropping and solving again, at most.
const MAX_ROUNDS: usize = 4;

/// Edges the final solve dropped.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Pruned {
    /// Scan-match edges (consecutive and to earlier keyframes).
    pub scan_match: usize,
    /// Loop-closure edges.
    pub loop_closure: usize,
    /// Line observations (pose-line edges).
    pub lines: usize,
    /// The `(reference, current)` keyframes of the dropped closures.
    #[serde(skip)]
    pub closures: Vec<(usize, usize)>,
}

/// The kernels of the final solve, by edge class.
pub(super) struct Kernels {
    pub scan_match: Option<Arc<dyn RobustKernel>>,
    pub loop_closure: Option<Arc<dyn RobustKernel>>,
    pub line: Option<Arc<dyn RobustKernel>>,
}

impl Kernels {
    fn of(&self, e: &PoseEdge) -> Option<Arc<dyn RobustKernel>> {
        match e.source {
            EdgeSource::Odometry => None,
            EdgeSource::ScanMatch => self.scan_match.clone(),
            EdgeSource::LoopClosure => self.loop_closure.clone(),
        }
    }
}

/// Judge the doubted edges of `graph` by `robust` (graduated non-convexity, switchable
/// constraints… over the whole graph, from its values) and drop the scan-match and closure edges
/// and the line observations it finds to be outliers; odometry edges stay whatever it says. The graph keeps the method's
/// solution, for the final solve to start from.
pub(super) fn drop_outliers(
    graph: &mut KeyframeGraph,
    robust: &Robustness,
    iterations: usize,
) -> Result<Pruned, SlamError> {
    let (doc, origins) = graph.document_with_origins("slam");
    let opts = ProblemOptions {
        init: Init::Vertices,
        robust: Some(robust.clone()),
        ..Default::default()
    };
    let problem = build_problem(&doc, &opts).map_err(|e| SlamError::Robust(e.to_string()))?;
    let mut p = NonlinearParams::default();
    p.max_iterations = iterations;
    let solution = solve_problem(&problem, Method::LevenbergMarquardt, p, |_| {})?;
    let verdicts = verdicts(&problem, &doc.edges, &solution.values, Chart::Log);
    let mut drop = vec![false; graph.edges.len()];
    let mut drop_lines = vec![false; graph.line_edges.len()];
    for v in verdicts.iter().filter(|v| v.outlier) {
        match origins.get(v.edge) {
            Some(&EdgeOrigin::Pose(n)) => drop[n] = graph.edges[n].source != EdgeSource::Odometry,
            Some(&EdgeOrigin::Line(n)) => drop_lines[n] = true,
            None => {}
        }
    }
    let mut values = graph.values().clone();
    for (k, x) in solution.values.iter_typed::<Pose2>() {
        values.set(k, *x);
    }
    graph.set_values(&values);
    let mut pruned = remove(graph, &drop);
    pruned.lines += remove_lines(graph, &drop_lines);
    Ok(pruned)
}

/// Take the line observations marked in `drop` out of `graph` (and the lines left unseen);
/// how many.
fn remove_lines(graph: &mut KeyframeGraph, drop: &[bool]) -> usize {
    let mut keep = drop.iter().map(|d| !d);
    let before = graph.line_edges.len();
    graph.line_edges.retain(|_| keep.next().unwrap_or(true));
    graph.drop_orphan_lines();
    before - graph.line_edges.len()
}

/// Take the edges marked in `drop` out of `graph`, counted.
fn remove(graph: &mut KeyframeGraph, drop: &[bool]) -> Pruned {
    let mut pruned = Pruned::default();
    let mut keep = drop.iter().map(|d| !d);
    let edges = std::mem::take(&mut graph.edges);
    for e in edges {
        if keep.next().unwrap_or(true) {
            graph.edges.push(e);
            continue;
        }
        match e.source {
            EdgeSource::ScanMatch => pruned.scan_match += 1,
            EdgeSource::LoopClosure => {
                pruned.loop_closure += 1;
                pruned
                    .closures
                    .push((e.i.index() as usize, e.j.index() as usize));
            }
            EdgeSource::Odometry => {}
        }
    }
    pruned
}

impl Pruned {
    /// Both counts and lists together.
    pub(super) fn add(&mut self, o: Pruned) {
        self.scan_match += o.scan_match;
        self.loop_closure += o.loop_closure;
        self.lines += o.lines;
        self.closures.extend(o.closures);
    }
}

/// Whether an edge of χ² `chi2` weighs below `prune_weight` under `kernel`.
fn rejected(
    chi2: Result<f64, flatsam_factors::FactorError>,
    kernel: &Arc<dyn RobustKernel>,
    prune_weight: f64,
) -> bool {
    chi2.is_ok_and(|c2| kernel.weight(c2.max(0.0).sqrt()) < prune_weight)
}

/// Solve `graph` from its values, drop the edges the solution weighs below `prune_weight` (0:
/// none) and solve again, until no edge is dropped; the graph keeps the solution.
pub(super) fn solve_and_prune(
    graph: &mut KeyframeGraph,
    kernels: &Kernels,
    iterations: usize,
    prune_weight: f64,
) -> Result<(Values, SolveReport, Pruned), SlamError> {
    let mut pruned = Pruned::default();
    let mut round = 0;
    loop {
        let factors = graph.factor_graph(|e| kernels.of(e), kernels.line.as_ref())?;
        let mut p = LevenbergMarquardtParams::default();
        p.common.max_iterations = iterations;
        p.common.fixed.insert(pose_key(0));
        let mut lm = LevenbergMarquardt::new(&factors, graph.values().clone(), p)?;
        let report = lm.optimize()?;
        let values = lm.into_values();
        graph.set_values(&values);
        round += 1;
        let drop: Vec<bool> = graph
            .edges
            .iter()
            .map(|e| {
                let Some(kernel) = kernels.of(e) else {
                    return false;
                };
                rejected(e.chi2(graph.values()), &kernel, prune_weight)
            })
            .collect();
        let drop_lines: Vec<bool> = match &kernels.line {
            Some(kernel) => graph
                .line_edges
                .iter()
                .map(|e| rejected(e.chi2(graph.values()), kernel, prune_weight))
                .collect(),
            None => vec![false; graph.line_edges.len()],
        };
        if round > MAX_ROUNDS || !(drop.contains(&true) || drop_lines.contains(&true)) {
            return Ok((values, report, pruned));
        }
        pruned.add(remove(graph, &drop));
        pruned.lines += remove_lines(graph, &drop_lines);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use flatsam_factors::nalgebra::{Matrix3, Vector3};
    use flatsam_factors::{Dcs, Pose2};

    /// A straight line of keyframes 1 m apart with loose odometry and tight matches, one of them
    /// (from keyframe 2 to 4) a metre and 20° off, and the estimate started a little off.
    fn line_with_a_wrong_match() -> (KeyframeGraph, Vec<Pose2>) {
        let truth: Vec<Pose2> = (0..8).map(|k| Pose2::new(k as f64, 0.0, 0.0)).collect();
        let mut g = KeyframeGraph::default();
        for (k, p) in truth.iter().enumerate() {
            let start = Pose2::new(p.x() + 0.05 * k as f64, 0.02 * k as f64, 0.01 * k as f64);
            g.add_pose(pose_key(k as u64), start, k as f64);
        }
        let edge = |i: usize, j: usize, z: Pose2, sigma: f64, source| PoseEdge {
            i: pose_key(i as u64),
            j: pose_key(j as u64),
            measured: z,
            covariance: Matrix3::from_diagonal(&Vector3::new(sigma * sigma, sigma * sigma, 1e-4)),
            source,
        };
        for k in 1..truth.len() {
            let z = truth[k - 1].between(&truth[k]);
            g.edges.push(edge(k - 1, k, z, 0.1, EdgeSource::Odometry));
            g.edges.push(edge(k - 1, k, z, 0.01, EdgeSource::ScanMatch));
            if k >= 2 {
                let z2 = truth[k - 2].between(&truth[k]);
                g.edges
                    .push(edge(k - 2, k, z2, 0.01, EdgeSource::ScanMatch));
            }
        }
        let wrong = Pose2::new(3.0, 0.3, 0.35);
        g.edges.push(edge(2, 5, wrong, 0.01, EdgeSource::ScanMatch));
        (g, truth)
    }

    fn kernels() -> Kernels {
        Kernels {
            scan_match: Some(Arc::new(Dcs(11.34))),
            loop_closure: Some(Arc::new(Dcs(11.34))),
            line: Some(Arc::new(Dcs(11.34))),
        }
    }

    #[test]
    fn the_edge_the_solve_rejects_is_dropped_and_the_rest_kept() {
        let (mut g, truth) = line_with_a_wrong_match();
        let n = g.edges.len();
        let (values, _, pruned) = solve_and_prune(&mut g, &kernels(), 50, 0.05).unwrap();
        assert_eq!(pruned.scan_match, 1);
        assert_eq!(pruned.loop_closure, 0);
        assert_eq!(g.edges.len(), n - 1);
        assert!(!g
            .edges
            .iter()
            .any(|e| e.i == pose_key(2) && e.j == pose_key(5)));
        for (k, t) in truth.iter().enumerate() {
            let x = values.get::<Pose2>(pose_key(k as u64)).unwrap();
            assert!(t.between(x).t.norm() < 1e-3, "keyframe {k} at {x:?}");
        }
        // what is left is consistent: every edge's χ² is small
        for e in &g.edges {
            assert!(e.chi2(g.values()).unwrap() < 1.0);
        }
    }

    #[test]
    fn with_a_weight_of_zero_every_edge_stays() {
        let (mut g, _) = line_with_a_wrong_match();
        let n = g.edges.len();
        let (_, _, pruned) = solve_and_prune(&mut g, &kernels(), 50, 0.0).unwrap();
        assert_eq!(pruned, Pruned::default());
        assert_eq!(g.edges.len(), n);
        let wrong = g.edges.last().unwrap();
        assert!(wrong.chi2(g.values()).unwrap() > 90.0);
    }

    /// GNC over the whole keyframe graph finds the wrong match, and only it, from the online
    /// estimate; the final solve then has nothing left to drop.
    #[test]
    fn a_robust_method_drops_the_wrong_match_before_the_final_solve() {
        use crate::robust::{RobustMethod, RobustOn};
        let (mut g, truth) = line_with_a_wrong_match();
        let n = g.edges.len();
        let r = Robustness::new(RobustMethod::Gnc, RobustOn::Loops, None).unwrap();
        let judged = drop_outliers(&mut g, &r, 50).unwrap();
        assert_eq!((judged.scan_match, judged.loop_closure), (1, 0));
        assert_eq!(g.edges.len(), n - 1);
        let (values, _, pruned) = solve_and_prune(&mut g, &kernels(), 50, 0.05).unwrap();
        assert_eq!(pruned, Pruned::default());
        for (k, t) in truth.iter().enumerate() {
            let x = values.get::<Pose2>(pose_key(k as u64)).unwrap();
            assert!(t.between(x).t.norm() < 1e-3, "keyframe {k} at {x:?}");
        }
    }
}
