//! Solving a [`Problem`] with a chosen optimizer.

use crate::problem::Problem;
use flatsam_factors::Values;
use flatsam_solvers::{
    Dogleg, DoglegParams, GaussNewton, GaussNewtonParams, IterationRecord, LevenbergMarquardt,
    LevenbergMarquardtParams, NonlinearParams, Optimizer, SolveReport, SolverError,
};

/// Which optimizer to run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Method {
    #[default]
    LevenbergMarquardt,
    GaussNewton,
    Dogleg,
}

impl Method {
    pub fn as_str(&self) -> &'static str {
        match self {
            Method::LevenbergMarquardt => "lm",
            Method::GaussNewton => "gn",
            Method::Dogleg => "dogleg",
        }
    }
}

/// Optimise `problem` from its initial values with the problem's fixed set added to `params`.
/// `progress` sees every iteration.
pub fn optimize(
    problem: &Problem,
    method: Method,
    mut params: NonlinearParams,
    mut progress: impl FnMut(&IterationRecord),
) -> Result<(Values, SolveReport), SolverError> {
    params.fixed.extend(problem.fixed.iter().copied());
    let init = problem.values.clone();
    let mut opt: Box<dyn Optimizer + '_> = match method {
        Method::LevenbergMarquardt => {
            let mut p = LevenbergMarquardtParams::default();
            p.common = params;
            Box::new(LevenbergMarquardt::new(&problem.graph, init, p)?)
        }
        Method::GaussNewton => {
            let mut p = GaussNewtonParams::default();
            p.common = params;
            Box::new(GaussNewton::new(&problem.graph, init, p)?)
        }
        Method::Dogleg => {
            let mut p = DoglegParams::default();
            p.common = params;
            Box::new(Dogleg::new(&problem.graph, init, p)?)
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
