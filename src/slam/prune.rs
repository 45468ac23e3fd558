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
//! Odometry edges are never dropped: they hold the chain together where matches fail.
//! With `Φ = 11.34` and a weight of 0.05 the cut is at `e² = (2Φ/√0.05) − Φ ≈ 90`.

use super::SlamError;
use crate::keyframes::{EdgeSource, KeyframeGraph, PoseEdge};
use crate::keys::pose_key;
use flatsam_factors::{RobustKernel, Values};
use flatsam_solvers::{LevenbergMarquardt, LevenbergMarquardtParams, Optimizer, SolveReport};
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
    /// The `(reference, current)` keyframes of the dropped closures.
    #[serde(skip)]
    pub closures: Vec<(usize, usize)>,
}

/// The kernels of the final solve, by edge class.
pub(super) struct Kernels {
    pub scan_match: Option<Arc<dyn RobustKernel>>,
    pub loop_closure: Option<Arc<dyn RobustKernel>>,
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
        let factors = graph.factor_graph(|e| kernels.of(e))?;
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
                e.chi2(graph.values())
                    .is_ok_and(|c2| kernel.weight(c2.max(0.0).sqrt()) < prune_weight)
            })
            .collect();
        if round > MAX_ROUNDS || !drop.contains(&true) {
            return Ok((values, report, pruned));
        }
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
    }
}
