//! Solving a [`Problem`] with a chosen optimizer.

use crate::problem::Problem;
use crate::robust::{AdaptiveDcs, RobustMethod, Robustness};
use flatsam_factors::{FactorGraph, Key, Pose2, Values};
use flatsam_solvers::certify::{
    chordal_initialization, solve_global, GlobalParams, GlobalSolution, PlanarPoseGraph,
};
use flatsam_solvers::{graduated_non_convexity, GncGroup, GncParams, GncStop};
use flatsam_solvers::{
    Dogleg, DoglegParams, GaussNewton, GaussNewtonParams, Hybrid, HybridParams, IterationRecord,
    LevenbergMarquardt, LevenbergMarquardtParams, NonlinearParams, Optimizer, Ordering,
    SolveReport, SolverError, Timings,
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
    /// Gauss-Newton's full steps on a nonmonotone rule, then Levenberg-Marquardt from the best
    /// estimate if they fail ([`flatsam_solvers::Hybrid`]): what `solve` runs by default.
    Auto,
    /// Gauss-Newton.
    #[cfg_attr(feature = "cli", value(name = "gn"))]
    GaussNewton,
    /// Powell's dogleg.
    Dogleg,
}

impl Method {
    /// The method's name on the command line (`lm`, `auto`, `gn`, `dogleg`).
    pub fn as_str(&self) -> &'static str {
        match self {
            Method::LevenbergMarquardt => "lm",
            Method::Auto => "auto",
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
    /// How `dcs` without a width chose its `Φ`.
    pub dcs: Option<DcsScale>,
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
    if let Some(r) = problem
        .robust
        .as_ref()
        .filter(|r| r.adaptive_kernels().next().is_some())
    {
        return solve_adaptive_dcs(problem, r, method, params, progress);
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
            dcs: None,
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
        dcs: None,
    })
}

/// `dcs` without a width ([`DcsScale`]): `method` with the doubted edges under DCS at `Φ = 1`
/// from the start; the covariances' scale read off that estimate gives `Φ`, solved from the
/// start (unless it is 1), from a max-mixture solution and from the problem's alternative start;
/// the clearly lower DCS cost wins. The report is the winner's solve (its start, errors and
/// stop), with every solve's iterations and timings.
fn solve_adaptive_dcs(
    problem: &Problem,
    robust: &Robustness,
    method: Method,
    params: NonlinearParams,
    mut progress: impl FnMut(&IterationRecord),
) -> Result<Solution, SolverError> {
    let kernels = || robust.adaptive_kernels();
    let (mut iterations, mut timings) = (0, Timings::default());
    let mut run = |from: &Values| {
        let (values, report) = optimize_graph(
            &problem.graph,
            from,
            &problem.fixed,
            method,
            params.clone(),
            &mut progress,
        )?;
        iterations += report.iterations;
        timings += report.timings;
        Ok::<_, SolverError>((values, report))
    };
    kernels().for_each(|k| k.set_phi(AdaptiveDcs::MIN_PHI));
    let narrow = run(&problem.values)?;
    let chi2_per_dof = chi2_per_dof(problem, robust, &narrow.0)?;
    let set = || kernels().for_each(|k| k.set_phi(k.phi_at_scale(chi2_per_dof)));
    set();
    let from_start = if kernels().all(|k| k.phi() == AdaptiveDcs::MIN_PHI) {
        narrow
    } else {
        run(&problem.values)?
    };
    kernels().for_each(|k| k.set_mixture());
    let (mixture, _) = run(&problem.values)?;
    set();
    let mut others = vec![(DcsStart::MaxMixture, run(&mixture)?)];
    if let Some(alt) = &problem.alternative_start {
        others.push((DcsStart::Chordal, run(alt)?));
    }
    // another start must win by more than one doubted edge at its threshold, ½ c̄²: two
    // minima that close differ by the map bending to an edge or not, which the cost alone
    // cannot tell apart on pessimistic covariances
    let margin = 0.5 * kernels().map(|k| k.threshold()).fold(0.0, f64::max);
    let (mut start, mut best) = (DcsStart::Initial, from_start);
    for (s, candidate) in others {
        if candidate.1.final_error < best.1.final_error - margin {
            (start, best) = (s, candidate);
        }
    }
    let (values, mut report) = best;
    report.iterations = iterations;
    report.timings = timings;
    Ok(Solution {
        values,
        report,
        gnc: None,
        dcs: Some(DcsScale {
            chi2_per_dof,
            phi: robust.width(),
            start,
        }),
    })
}

/// Where the solution of `dcs` without a width started ([`DcsScale`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DcsStart {
    /// The problem's initial estimate.
    Initial,
    /// The max-mixture solution.
    MaxMixture,
    /// The chordal estimate ([`Problem::alternative_start`]).
    Chordal,
}

impl DcsStart {
    /// The name in reports (as in JSON).
    pub fn as_str(&self) -> &'static str {
        match self {
            DcsStart::Initial => "initial",
            DcsStart::MaxMixture => "max-mixture",
            DcsStart::Chordal => "chordal",
        }
    }
}

/// How `dcs` without a width chose its `Φ`.
///
/// DCS gives an edge of χ² `e²` the weight `min(1, 4Φ²/(Φ + e²)²)`. With honest covariances a
/// right closure's χ² follows `χ²_d`, and `Φ = c̄²` (a family-wise quantile of it) leaves them
/// all at full weight; `Φ = 1` would halve the weight of those beyond 1.8, and on real SLAM
/// graphs it lands in another minimum (flatsam's own Intel graph: +245 % on the right edges'
/// error). Where the covariances are pessimistic — the classic simulated graphs, χ² ≈ 0.02
/// per degree of freedom at the optimum — a wrong closure bends the map for a χ² of a few
/// units, well within `c̄²`, and only a `Φ` near 1 resists it (M3500 with 100 random false
/// closures: `Φ = c̄²` ends +1.2 %, `Φ = 1` +0.00 %). So DCS is solved at `Φ = 1` first, and
/// the covariances' scale `ŝ` measured at its estimate: the χ² per degree of freedom of the
/// edges it keeps (the trusted ones and the doubted ones within `c̄²`), over the residuals'
/// dimension less the estimated variables'. It is about 1 for honest covariances, 0.02 on
/// M3500, intel and city10000. The threshold scales with it: `Φ = max(1, c̄² · min(1, ŝ))`
/// ([`AdaptiveDcs::phi_at_scale`]), floored at g2o's classic 1 (the pessimistic graphs' right
/// closures spread over a factor 20 in χ², and a narrower `Φ` would cut them). If that is not
/// 1 the graph is solved again from the start (not from the first solution, which may be the
/// other minimum); with no degree of freedom to measure `ŝ`, `Φ = c̄²`.
///
/// DCS is local: from a drifted start it can settle where a group of wrong closures that agree
/// with one another holds the map (city10000 with 1,000 grouped false closures: 1,741 rejected,
/// a DCS cost of 2,889). Max-mixture, also local, decides each closure by a hard switch and
/// settles elsewhere; DCS from its solution finds the right map there (cost 1,756, the clean
/// optimum). So DCS at `Φ` also runs from the max-mixture solution and, on a pose graph, from
/// the chordal estimate ([`Problem::alternative_start`]: it trusts every closure, but on a clean
/// graph it is the right basin where a dead-reckoned start is not — kitti_02 from its odometry
/// loses all 43 closures, from the chordal estimate none), and the lowest cost — one
/// objective, several starts — is the answer, provided another start's is lower than the
/// initial one's by more than one doubted edge at its threshold (`½ c̄²`). Closer minima
/// differ by the map bending to a closure or not; on pessimistic covariances the bent one can
/// cost less (M3500 with 1,000 grouped false closures: 1,568.4 from the start, 1,568.7 from
/// max-mixture, with +0.05 % and +5.7 % on the right edges' error), and the start's is kept.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct DcsScale {
    /// `ŝ`: the kept edges' χ² per degree of freedom at the `Φ = 1` estimate (`NaN`: no degree
    /// of freedom).
    pub chi2_per_dof: f64,
    /// The `Φ` chosen for pose edges.
    pub phi: f64,
    /// Where the solution kept started.
    pub start: DcsStart,
}

/// The χ² per degree of freedom at `values` of the factors of `problem` that DCS keeps: the
/// trusted ones and the doubted ones within their threshold `c̄²` (their adaptive kernels are
/// set to none for it, and left so).
/// The degrees of freedom are those of a least-squares fit, the kept residuals' dimension less
/// the estimated variables' (a bare odometry chain has none: it fits exactly); without any
/// the scale is unknown, `NaN`.
fn chi2_per_dof(
    problem: &Problem,
    robust: &Robustness,
    values: &Values,
) -> Result<f64, SolverError> {
    // the plain χ² of every edge: Φ = ∞ is no kernel
    robust
        .adaptive_kernels()
        .for_each(|k| k.set_phi(f64::INFINITY));
    let doubted: BTreeSet<usize> = problem.doubted.iter().map(|d| d.factor).collect();
    let (mut sum, mut rows) = (0.0f64, 0usize);
    for (n, f) in problem.graph.iter().enumerate() {
        let c2 = 2.0
            * f.error(values)
                .map_err(|source| SolverError::Factor { index: n, source })?;
        if !doubted.contains(&n) || c2 <= robust.threshold(f.dim()) {
            (sum, rows) = (sum + c2, rows + f.dim());
        }
    }
    let estimated: usize = values
        .keys()
        .filter(|k| !problem.fixed.contains(k))
        .filter_map(|k| values.dim(k))
        .sum();
    Ok(match rows.checked_sub(estimated) {
        Some(dof) if dof > 0 => sum / dof as f64,
        _ => f64::NAN,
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
        Method::Auto => {
            let mut p = HybridParams::default();
            p.common = params;
            Box::new(Hybrid::new(graph, init, p)?)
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
