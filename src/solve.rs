//! Solving a [`Problem`] with a chosen optimizer.

use crate::problem::Problem;
use crate::robust::RobustMethod;
use flatsam_factors::{FactorGraph, Key, Pose2, Values};
use flatsam_solvers::certify::{
    chordal_initialization, solve_global, GlobalParams, GlobalSolution, PlanarPoseGraph,
};
use flatsam_solvers::{graduated_non_convexity, GncGroup, GncParams, GncStop};
use flatsam_solvers::{
    Dogleg, DoglegParams, GaussNewton, GaussNewtonParams, IterationRecord, LevenbergMarquardt,
    LevenbergMarquardtParams, NonlinearParams, Optimizer, Ordering, SolveReport, SolverError,
};
use std::collections::BTreeSet;

/// Which optimizer to run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Method {
    /// Levenberg-Marquardt.
    #[default]
    #[cfg_attr(feature = "cli", value(name = "lm"))]
    LevenbergMarquardt,
    /// Gauss-Newton.
    #[cfg_attr(feature = "cli", value(name = "gn"))]
    GaussNewton,
    /// Powell's dogleg.
    Dogleg,
}

impl Method {
    /// The method's name on the command line (`lm`, `gn`, `dogleg`).
    pub fn as_str(&self) -> &'static str {
        match self {
            Method::LevenbergMarquardt => "lm",
            Method::GaussNewton => "gn",
            Method::Dogleg => "dogleg",
        }
    }
}

/// Optimise `problem` from its initial values with the problem's fixed set added to `params`.
/// `progress` sees every iteration. A problem built for graduated non-convexity is solved by it
/// ([`solve_problem`]).
pub fn optimize(
    problem: &Problem,
    method: Method,
    params: NonlinearParams,
    progress: impl FnMut(&IterationRecord),
) -> Result<(Values, SolveReport), SolverError> {
    solve_problem(problem, method, params, progress).map(|s| (s.values, s.report))
}

/// The result of [`solve_problem`].
#[derive(Clone, Debug)]
pub struct Solution {
    /// The estimate.
    pub values: Values,
    /// The solve (GNC: its last solve, with the initial error and timings of all).
    pub report: SolveReport,
    /// GNC's account, when the problem was built for it.
    pub gnc: Option<GncSummary>,
}

/// What graduated non-convexity did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct GncSummary {
    /// Solves run, the least-squares one included.
    pub steps: usize,
    /// Levenberg-Marquardt iterations over all of them.
    pub inner_iterations: usize,
    /// Why it stopped.
    pub stop: GncStop,
}

/// Optimise `problem`: with `method`, or by graduated non-convexity (Levenberg-Marquardt inside,
/// whatever `method`) when the problem's robustness is `gnc` / `gnc-gm`. Under
/// [`Ordering::Auto`] the elimination order the problem's start already computed
/// ([`Problem::ordering`]) is reused.
pub fn solve_problem(
    problem: &Problem,
    method: Method,
    mut params: NonlinearParams,
    progress: impl FnMut(&IterationRecord),
) -> Result<Solution, SolverError> {
    if let (Ordering::Auto, Some(keys)) = (&params.ordering, &problem.ordering) {
        params.ordering = Ordering::Custom(keys.clone());
    }
    let gnc = problem
        .robust
        .as_ref()
        .filter(|r| matches!(r.method, RobustMethod::Gnc | RobustMethod::GncGm));
    let Some(robust) = gnc else {
        let (values, report) = optimize_graph(
            &problem.graph,
            &problem.values,
            &problem.fixed,
            method,
            params,
            progress,
        )?;
        return Ok(Solution {
            values,
            report,
            gnc: None,
        });
    };
    let mut groups: Vec<GncGroup> = Vec::new();
    for dim in [3, 2] {
        let Some(kernel) = robust.gnc_kernel(dim) else {
            continue;
        };
        let factors: Vec<usize> = problem
            .doubted
            .iter()
            .filter(|d| problem.graph.get(d.factor).is_some_and(|f| f.dim() == dim))
            .map(|d| d.factor)
            .collect();
        groups.push(GncGroup {
            kernel: kernel.clone(),
            factors,
        });
    }
    params.fixed.extend(problem.fixed.iter().copied());
    let mut p = GncParams::default();
    p.inner.common = params;
    let r = graduated_non_convexity(&problem.graph, problem.values.clone(), &groups, &p)?;
    Ok(Solution {
        values: r.values,
        report: r.report,
        gnc: Some(GncSummary {
            steps: r.steps,
            inner_iterations: r.inner_iterations,
            stop: r.stop,
        }),
    })
}

/// Optimise `graph` from `initial`, holding `fixed` (added to `params.fixed`) at their values.
pub fn optimize_graph(
    graph: &FactorGraph,
    initial: &Values,
    fixed: &BTreeSet<Key>,
    method: Method,
    mut params: NonlinearParams,
    mut progress: impl FnMut(&IterationRecord),
) -> Result<(Values, SolveReport), SolverError> {
    params.fixed.extend(fixed.iter().copied());
    let init = initial.clone();
    let mut opt: Box<dyn Optimizer + '_> = match method {
        Method::LevenbergMarquardt => {
            let mut p = LevenbergMarquardtParams::default();
            p.common = params;
            Box::new(LevenbergMarquardt::new(graph, init, p)?)
        }
        Method::GaussNewton => {
            let mut p = GaussNewtonParams::default();
            p.common = params;
            Box::new(GaussNewton::new(graph, init, p)?)
        }
        Method::Dogleg => {
            let mut p = DoglegParams::default();
            p.common = params;
            Box::new(Dogleg::new(graph, init, p)?)
        }
    };
    loop {
        let rec = opt.iterate()?;
        if rec.iteration > 0 {
            progress(&rec);
        }
        if rec.stop.is_some() {
            break;
        }
    }
    Ok((opt.values().clone(), opt.report()))
}

/// Where the global solve starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum GlobalStart {
    /// The chordal relaxation of the pose graph.
    #[default]
    Chordal,
    /// The problem's initial values.
    Initial,
}

/// The result of [`solve_global_then_refine`].
#[derive(Clone, Debug)]
pub struct GlobalRun {
    /// The refined estimate.
    pub values: Values,
    /// The refinement in the full cost.
    pub report: SolveReport,
    /// The global solve of the relaxation, with its certificate.
    pub global: GlobalSolution,
}

/// The global pipeline of `flatsam solve --global`: the pose graph's relaxation solved by the
/// Riemannian staircase from `start` and certified, then `method` in the full cost from the
/// rounded solution. `graph` is the problem's pose graph ([`crate::problem::pose_graph_only`]).
pub fn solve_global_then_refine(
    problem: &Problem,
    graph: &PlanarPoseGraph,
    start: GlobalStart,
    global: &GlobalParams,
    method: Method,
    params: NonlinearParams,
    progress: impl FnMut(&IterationRecord),
) -> Result<GlobalRun, SolverError> {
    let start_values = match start {
        GlobalStart::Chordal => {
            let first = graph
                .keys()
                .first()
                .and_then(|k| problem.values.get::<Pose2>(*k).ok())
                .copied()
                .unwrap_or_default();
            chordal_initialization(graph, &first)?
        }
        GlobalStart::Initial => problem.values.clone(),
    };
    let solution = solve_global(graph, &start_values, global)?;
    let mut refined = problem.values.clone();
    for (k, p) in solution.poses.iter_typed::<Pose2>() {
        refined.set(k, *p);
    }
    let (values, report) = optimize_graph(
        &problem.graph,
        &refined,
        &problem.fixed,
        method,
        params,
        progress,
    )?;
    Ok(GlobalRun {
        values,
        report,
        global: solution,
    })
}
