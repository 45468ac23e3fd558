//! The second verification of a geometric candidate whose window found no pose, over the window
//! of the projection that carries the front end's doubtful links
//! ([`LoopParams::doubt_chi2`](super::LoopParams::doubt_chi2)).

use super::neighbourhood::Neighbourhood;
use super::{prior, Estimate, LoopDetector};
use flatsam_factors::loop_closure::{Candidate, Rejection, Verification};
use flatsam_factors::scan_match::PreparedScan;
use flatsam_factors::Point2;
use flatsam_solvers::projection::ProjectionGraph;
use rayon::prelude::*;

impl LoopDetector {
    /// The geometric candidates among `results` that found no pose verified again over the window
    /// of the doubted projection, where it is wider.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn retry_doubted<'c>(
        &self,
        k: usize,
        estimate: Estimate,
        doubted: &ProjectionGraph,
        mut results: Vec<(&'c Candidate, Result<Verification, Rejection>)>,
        jobs: &[(Candidate, Neighbourhood)],
        points: &[Point2],
        current: &PreparedScan,
    ) -> Vec<(&'c Candidate, Result<Verification, Rejection>)> {
        let again = |c: &Candidate, r: &Result<Verification, Rejection>| {
            matches!(r, Err(Rejection::NoPose)) && c.initial.is_none()
        };
        if !results.iter().any(|(c, r)| again(c, r)) {
            return results;
        }
        let cov = doubted.project(k, self.params.max_projection);
        let xk = estimate(k);
        let retried: Vec<Option<Result<Verification, Rejection>>> = results
            .par_iter()
            .zip(jobs.par_iter())
            .map(|((c, r), (_, n))| {
                if !again(c, r) {
                    return None;
                }
                let d = cov.get(c.reference).copied().flatten()?;
                let wide = Candidate {
                    prior: prior(&xk, &estimate(c.reference), &d),
                    ..(*c).clone()
                };
                // the same window where no doubtful link lies on the path
                if wide.prior.covariance.trace() <= c.prior.covariance.trace() {
                    return None;
                }
                Some(self.verifier.verify_with_map(
                    &wide,
                    &n.grid,
                    &n.scan,
                    n.map.as_deref(),
                    points,
                    current,
                    &self.offset,
                ))
            })
            .collect();
        for ((_, r), again) in results.iter_mut().zip(retried) {
            if let Some(a) = again {
                *r = a;
            }
        }
        results
    }
}
