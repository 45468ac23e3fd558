//! The methods that need the whole graph at once, run once an estimate is at hand.
//!
//! Graduated non-convexity re-weights every doubted edge together along its schedule, and
//! switchable constraints add a variable per closure: neither fits a fixed-lag window, which
//! holds a few poses and a linear prior of the rest. So `flatsam online --robust gnc` keeps a
//! kernel in the window — DCS — and hands the whole graph to the method once the replay is
//! done, starting from the window's estimate: a start near the answer, which these methods
//! want (`slam --robust` does the same with its keyframe graph before the final solve). The
//! verdicts are theirs, as in a batch `solve --robust`.

use crate::io::GraphFile;
use crate::problem::{build_problem, ProblemError, ProblemOptions};
use crate::robust::{verdicts, RobustMethod, Robustness, Verdict};
use crate::solve::{solve_problem, GncSummary, Method};
use flatsam_factors::{Chart, Values};
use flatsam_solvers::{NonlinearParams, SolveReport, SolverError};
use std::time::Instant;

/// Whether `method` needs the whole graph at once (graduated non-convexity, switchable
/// constraints) rather than a kernel a window can hold.
pub fn needs_whole_graph(method: RobustMethod) -> bool {
    matches!(
        method,
        RobustMethod::Gnc | RobustMethod::GncGm | RobustMethod::Switchable
    )
}

/// The result of [`judge_from`].
#[derive(Clone, Debug)]
pub struct Judged {
    /// The estimate after the method's solve (every vertex of the file, switches aside).
    pub values: Values,
    /// Its verdict on every doubted edge.
    pub verdicts: Vec<Verdict>,
    /// The solve (GNC: its last step, with every step's iterations and timings).
    pub report: SolveReport,
    /// GNC's account.
    pub gnc: Option<GncSummary>,
    /// Wall time of the problem's build and solve.
    pub seconds: f64,
}

/// Errors of [`judge_from`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum JudgeError {
    /// The problem could not be built.
    #[error(transparent)]
    Problem(#[from] ProblemError),
    /// The solve failed.
    #[error(transparent)]
    Solver(#[from] SolverError),
}

/// Solve `doc` under `robust` from `estimate` (the vertices it holds replace the problem's
/// start; switch variables start on) with Levenberg-Marquardt, and judge its doubted edges.
pub fn judge_from(
    doc: &GraphFile,
    robust: Robustness,
    chart: Chart,
    estimate: &Values,
) -> Result<Judged, JudgeError> {
    let t0 = Instant::now();
    let opts = ProblemOptions {
        chart,
        robust: Some(robust),
        ..Default::default()
    };
    let mut problem = build_problem(doc, &opts)?;
    let keys: Vec<_> = problem.values.keys().collect();
    for k in keys {
        if let Some(x) = estimate.get_dyn(k) {
            problem.values.set_boxed(k, x.clone_box());
        }
    }
    let s = solve_problem(
        &problem,
        Method::LevenbergMarquardt,
        NonlinearParams::default(),
        |_| {},
    )?;
    let verdicts = verdicts(&problem, &doc.edges, &s.values, chart);
    let mut values = s.values;
    let switches: Vec<_> = problem.doubted.iter().filter_map(|d| d.switch).collect();
    for k in switches {
        values.remove(k);
    }
    Ok(Judged {
        values,
        verdicts,
        report: s.report,
        gnc: s.gnc,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
