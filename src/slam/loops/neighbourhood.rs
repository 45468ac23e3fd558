//! A candidate keyframe's surroundings: the likelihood field the search scores and the local map
//! the refining match uses, built from the current estimate and cached by keyframe.

use super::{Estimate, LoopDetector};
use flatsam_factors::loop_closure::{LikelihoodGrid, Verifier};
use flatsam_factors::scan_match::PreparedScan;
use flatsam_factors::{Point2, Pose2};
use rayon::prelude::*;
use std::sync::Arc;

/// A candidate's surroundings, in its sensor frame: the likelihood field the search scores, its
/// scan and the local map the refining match uses.
#[derive(Clone)]
pub(super) struct Neighbourhood {
    pub(super) grid: Arc<LikelihoodGrid>,
    pub(super) scan: Arc<PreparedScan>,
    pub(super) map: Option<Arc<PreparedScan>>,
}

impl LoopDetector {
    /// The likelihood field of keyframe `i`'s neighbourhood, and the local map the refining
    /// match uses (its scan joined with `refine_local_map` keyframes' on either side), both in
    /// its sensor frame and placed by `estimate`.
    fn build_neighbourhood(&self, i: usize, estimate: Estimate) -> Option<Neighbourhood> {
        let si = estimate(i).compose(&self.offset);
        let to_i = |j: usize| si.between(&estimate(j).compose(&self.offset));
        let around =
            |n: usize| i.saturating_sub(n)..=(i + n).min(self.scans.len().saturating_sub(1));
        let mut lines: Vec<Vec<Point2>> = Vec::new();
        for j in around(self.params.neighbourhood) {
            let Some(scan) = &self.scans[j] else { continue };
            lines.extend(Verifier::polylines(scan, &to_i(j)));
        }
        let grid = Arc::new(self.verifier.grid(&lines)?);
        let own = self.scans[i].clone()?;
        let map = (self.params.refine_local_map > 0).then(|| {
            // `i` first: the local map takes its surface variance and angular step
            let mut parts = vec![(own.as_ref(), Pose2::identity())];
            for j in around(self.params.refine_local_map).filter(|&j| j != i) {
                if let Some(scan) = &self.scans[j] {
                    parts.push((scan.as_ref(), to_i(j)));
                }
            }
            PreparedScan::merged(&parts).map(Arc::new)
        });
        Some(Neighbourhood {
            grid,
            scan: own,
            map: map.flatten(),
        })
    }

    /// The neighbourhoods of keyframes `refs`, in order: those in the cache from it, the others
    /// built (in parallel: each depends on the estimate alone) and cached in `refs`' order.
    pub(super) fn neighbourhoods(
        &mut self,
        refs: &[usize],
        estimate: Estimate,
    ) -> Vec<Option<Neighbourhood>> {
        // `None`: cached
        let built: Vec<Option<Option<Neighbourhood>>> = refs
            .par_iter()
            .map(|i| match self.grids.contains_key(i) {
                true => None,
                false => Some(self.build_neighbourhood(*i, estimate)),
            })
            .collect();
        refs.iter()
            .zip(built)
            .map(|(&i, b)| {
                if let Some(g) = self.grids.get(&i) {
                    return Some(g.clone());
                }
                // (cached when the others were built, and pushed out by them since)
                let n = b.unwrap_or_else(|| self.build_neighbourhood(i, estimate))?;
                self.grids.insert(i, n.clone());
                self.grid_order.push_back(i);
                while self.grid_order.len() > self.params.cache {
                    if let Some(old) = self.grid_order.pop_front() {
                        self.grids.remove(&old);
                    }
                }
                Some(n)
            })
            .collect()
    }
}
