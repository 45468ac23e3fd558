//! The loop-closure query of one keyframe: candidates from geometry and appearance, verified in
//! parallel, then judged for consistency with the earlier closures.

use super::chain::Chain;
use flatsam_factors::loop_closure::bow::bag;
use flatsam_factors::loop_closure::consistency::cycle_distance2;
use flatsam_factors::loop_closure::keypoints::{keypoints, Keypoint};
use flatsam_factors::loop_closure::word_order::{word_order, RunWeight};
use flatsam_factors::loop_closure::{
    alignment, gate, Candidate, CandidateSource, ConsistencySet, Database, LoopClosure,
    LoopClosureError, Rejection, Uncertain, Verification, Verifier, Vocabulary,
};
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::scan_match::{PreparedScan, ScanMatcher};
use flatsam_factors::{LaserScan, Point2, Pose2};
use flatsam_solvers::projection::ProjectionGraph;
use rayon::prelude::*;
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use super::records::rejection_name;
use neighbourhood::Neighbourhood;

mod doubt;
mod neighbourhood;
mod params;
pub use super::records::{ClosureRecord, LoopCounts, RejectionRecord, SourceCounts};
pub use params::{AppearanceParams, LoopParams};

/// The prediction of `x_i⁻¹ x_k` from the estimates of keyframes `k` and `i` and the covariance
/// `c` the projection gives for `x_k⁻¹ x_i` (its right tangent): the inverse, its covariance
/// carried by the adjoint.
fn prior(xk: &Pose2, xi: &Pose2, c: &Matrix3<f64>) -> Uncertain {
    let tki = xk.between(xi);
    let ad = tki.adjoint();
    Uncertain {
        pose: tki.inverse(),
        covariance: ad * c * ad.transpose(),
    }
}

/// The joint estimate of keyframe pairs `(reference, current)`: the relative pose
/// `x_reference⁻¹ x_current` with its covariance from the whole graph's marginal
/// ([`Uncertain::relative`]), `None` where it cannot be had.
pub type Marginal<'a> = &'a dyn Fn(&[(usize, usize)]) -> Vec<Option<Uncertain>>;

/// Finds loop closures keyframe by keyframe.
pub struct LoopDetector {
    params: LoopParams,
    verifier: Verifier,
    vocabulary: Option<Arc<Vocabulary>>,
    scans: Vec<Option<Arc<PreparedScan>>>,
    offset: Pose2,
    words: Vec<Vec<(usize, Keypoint)>>,
    database: Database,
    grids: BTreeMap<usize, Neighbourhood>,
    grid_order: VecDeque<usize>,
    consistency: ConsistencySet,
    /// Every verified closure, in order.
    pub closures: Vec<ClosureRecord>,
    /// Every candidate the verification refused, in order.
    pub rejections: Vec<RejectionRecord>,
    /// The counts.
    pub counts: LoopCounts,
}

/// The estimate the detector reads: a keyframe's current pose.
pub type Estimate<'a> = &'a (dyn Fn(usize) -> Pose2 + Sync);

impl LoopDetector {
    /// A detector over the keyframes' prepared scans, the sensor mounted at `offset`, refining
    /// with `matcher`, with appearance when `vocabulary` is given.
    pub fn try_new(
        params: LoopParams,
        matcher: Box<dyn ScanMatcher>,
        scans: Vec<Option<Arc<PreparedScan>>>,
        offset: Pose2,
        vocabulary: Option<Arc<Vocabulary>>,
    ) -> Result<Self, LoopClosureError> {
        let verifier = Verifier::try_new(params.verify.clone(), matcher)?;
        let mut params = params;
        // the scanner's field of view, for the gate
        if let Some(s) = scans.iter().flatten().next() {
            let n = s.len();
            if n >= 2 {
                let fov = (s.bearing(n - 1) - s.bearing(0)).abs() + s.angular_step();
                params.gate.field_of_view = fov.min(2.0 * std::f64::consts::PI);
            }
        }
        Ok(LoopDetector {
            params,
            verifier,
            vocabulary,
            scans,
            offset,
            words: Vec::new(),
            database: Database::new(),
            grids: BTreeMap::new(),
            grid_order: VecDeque::new(),
            consistency: ConsistencySet::new(),
            closures: Vec::new(),
            rejections: Vec::new(),
            counts: LoopCounts::default(),
        })
    }

    /// The words of each keyframe's scan (computed in parallel, ahead of the queries: they
    /// depend on that scan alone).
    pub fn describe(&mut self, scans: &[&LaserScan]) {
        let Some(voc) = &self.vocabulary else {
            self.words = vec![Vec::new(); scans.len()];
            return;
        };
        let kp = &self.params.appearance.keypoints;
        self.words = scans
            .par_iter()
            .map(|s| {
                keypoints(s, kp)
                    .into_iter()
                    .filter(|k| k.descriptor.len() == voc.dimension())
                    .map(|k| (voc.quantize(&k.descriptor), k))
                    .collect()
            })
            .collect();
    }

    /// Candidates for keyframe `k` from geometry.
    fn geometric(
        &self,
        k: usize,
        estimate: Estimate,
        projection: &ProjectionGraph,
    ) -> Vec<(Candidate, f64)> {
        let p = &self.params;
        let mut out = Vec::new();
        if !p.geometric || k < p.recent {
            return out;
        }
        let cov = projection.project(k, p.max_projection);
        let xk = estimate(k);
        for i in 0..=(k - p.recent) {
            let (Some(c), Some(_)) = (cov.get(i).copied().flatten(), &self.scans[i]) else {
                continue;
            };
            let prior = prior(&xk, &estimate(i), &c);
            if gate(&prior, &p.gate).is_some() {
                // ranked by the predicted distance: the likeliest to overlap first
                let distance = prior.pose.t.norm();
                out.push((
                    Candidate {
                        reference: i,
                        current: k,
                        prior,
                        initial: None,
                        source: CandidateSource::Geometric,
                    },
                    distance,
                ));
            }
        }
        out
    }

    /// Candidates for keyframe `k` from appearance, with their prior from the projection.
    fn appearance(
        &mut self,
        k: usize,
        estimate: Estimate,
        projection: &ProjectionGraph,
    ) -> Vec<(Candidate, f64)> {
        let p = self.params.appearance.clone();
        let recent = self.params.recent;
        let mut out = Vec::new();
        if self.vocabulary.is_none() || k < recent {
            return out;
        }
        let query: Vec<usize> = self.words[k].iter().map(|w| w.0).collect();
        if query.len() < p.min_words {
            self.counts.few_words += 1;
            return out;
        }
        let found = self
            .database
            .query(&bag(&query), p.top, |i| i + recent <= k);
        if found.is_empty() {
            return out;
        }
        let cov = projection.project(k, f64::INFINITY);
        let xk = estimate(k);
        for m in found {
            let i = m.document;
            let cand: Vec<usize> = self.words[i].iter().map(|w| w.0).collect();
            let order = word_order(&query, &cand, RunWeight::Matches);
            if order.g < p.min_order_score || order.pairs.len() < p.min_matches {
                continue;
            }
            // interest points of i (its frame) and of k, matched in order
            let a: Vec<Point2> = order
                .pairs
                .iter()
                .map(|&(_, o)| self.words[i][o].1.point)
                .collect();
            let b: Vec<Point2> = order
                .pairs
                .iter()
                .map(|&(s, _)| self.words[k][s].1.point)
                .collect();
            let Some(al) = alignment::align(&a, &b, p.tolerance, p.min_matches) else {
                continue;
            };
            let Some(c) = cov.get(i).copied().flatten() else {
                continue;
            };
            let prior = prior(&xk, &estimate(i), &c);
            // the alignment is of sensor frames
            let robot = self
                .offset
                .compose(&al.pose)
                .compose(&self.offset.inverse());
            out.push((
                Candidate {
                    reference: i,
                    current: k,
                    prior,
                    initial: Some((robot, p.window.0, p.window.1)),
                    source: CandidateSource::Appearance,
                },
                m.similarity * order.g,
            ));
        }
        out
    }

    /// Look for closures of keyframe `k` and verify the best candidates (in parallel); the
    /// appearance closures are judged once more against `marginal`
    /// ([`LoopParams::max_appearance_marginal_chi2`]).
    pub fn query(
        &mut self,
        k: usize,
        estimate: Estimate,
        (projection, doubted): (&ProjectionGraph, Option<&ProjectionGraph>),
        marginal: Marginal,
    ) -> Vec<Verification> {
        let Some(current) = self.scans.get(k).cloned().flatten() else {
            return Vec::new();
        };
        let t = std::time::Instant::now();
        let geometric = self.geometric(k, estimate, projection);
        let appearance = self.appearance(k, estimate, projection);
        self.counts.candidate_seconds += t.elapsed().as_secs_f64();
        let ranked = self.choose(geometric, appearance);
        let t = std::time::Instant::now();
        let refs: Vec<usize> = ranked.iter().map(|c| c.0.reference).collect();
        let found = self.neighbourhoods(&refs, estimate);
        let jobs: Vec<(Candidate, Neighbourhood)> = ranked
            .into_iter()
            .zip(found)
            .filter_map(|((c, _, _), n)| Some((c, n?)))
            .collect();
        let points = self.query_points(k, estimate);
        self.counts.grid_seconds += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let results: Vec<(&Candidate, Result<Verification, Rejection>)> = jobs
            .par_iter()
            .map(|(c, n)| {
                let r = self.verifier.verify_with_map(
                    c,
                    &n.grid,
                    &n.scan,
                    n.map.as_deref(),
                    &points,
                    &current,
                    &self.offset,
                );
                (c, r)
            })
            .collect();
        let results = match doubted {
            Some(d) => self.retry_doubted(k, estimate, d, results, &jobs, &points, &current),
            None => results,
        };
        let results = self.against_marginals(results, marginal);
        self.counts.verify_seconds += t.elapsed().as_secs_f64();
        self.record(results)
    }

    /// The appearance closures among `results` refused where they disagree with the joint
    /// marginal of their two keyframes (see [`LoopParams::max_appearance_marginal_chi2`]).
    fn against_marginals<'c>(
        &mut self,
        mut results: Vec<(&'c Candidate, Result<Verification, Rejection>)>,
        marginal: Marginal,
    ) -> Vec<(&'c Candidate, Result<Verification, Rejection>)> {
        let bound = self.params.max_appearance_marginal_chi2;
        let judged = |c: &Candidate, r: &Result<Verification, Rejection>| {
            c.source == CandidateSource::Appearance && r.is_ok() && bound.is_finite()
        };
        let pairs: Vec<(usize, usize)> = results
            .iter()
            .filter(|(c, r)| judged(c, r))
            .map(|(c, _)| (c.reference, c.current))
            .collect();
        if pairs.is_empty() {
            return results;
        }
        let mut exact = marginal(&pairs).into_iter();
        for (c, r) in &mut results {
            if !judged(c, r) {
                continue;
            }
            let (Some(Some(rel)), Ok(v)) = (exact.next(), &*r) else {
                self.counts.marginal_unavailable += 1;
                continue;
            };
            let d2 = rel.innovation2(&Uncertain {
                pose: v.closure.measured,
                covariance: v.closure.covariance,
            });
            if d2 > bound {
                *r = Err(Rejection::InconsistentWithMarginal(d2));
            }
        }
        results
    }

    /// One candidate per reference keyframe (found by both, it keeps the geometric prior's window
    /// but counts as both), counted; the best few, apart from each other: found by both first,
    /// then the geometric by predicted distance (the closest first), then the appearance by score.
    fn choose(
        &mut self,
        geometric: Vec<(Candidate, f64)>,
        appearance: Vec<(Candidate, f64)>,
    ) -> Vec<(Candidate, f64, f64)> {
        // one candidate per reference keyframe; found by both, it keeps the geometric prior's
        // window but counts as both
        let mut by_ref: BTreeMap<usize, (Candidate, f64, f64)> = BTreeMap::new();
        for (c, d2) in geometric {
            by_ref.insert(c.reference, (c, d2, 0.0));
        }
        for (c, score) in appearance {
            match by_ref.get_mut(&c.reference) {
                Some(e) => {
                    e.0.source = CandidateSource::Both;
                    e.2 = score;
                }
                None => {
                    by_ref.insert(c.reference, (c, f64::INFINITY, score));
                }
            }
        }
        for (c, _, _) in by_ref.values() {
            self.counts.source(c.source).candidates += 1;
        }
        // the best few: found by both first, then the geometric by predicted distance (the
        // closest first), then the appearance by score
        let mut ranked: Vec<(Candidate, f64, f64)> = by_ref.into_values().collect();
        let rank = |c: &Candidate| match c.source {
            CandidateSource::Both => 0,
            CandidateSource::Geometric => 1,
            CandidateSource::Appearance => 2,
        };
        ranked.sort_by(|a, b| {
            rank(&a.0)
                .cmp(&rank(&b.0))
                .then(a.1.total_cmp(&b.1))
                .then(b.2.total_cmp(&a.2))
                .then(a.0.reference.cmp(&b.0.reference))
        });
        let mut chosen: Vec<(Candidate, f64, f64)> = Vec::new();
        for c in ranked {
            if chosen.len() == self.params.max_candidates {
                break;
            }
            let apart = chosen
                .iter()
                .all(|d| d.0.reference.abs_diff(c.0.reference) > self.params.candidate_separation);
            if apart {
                chosen.push(c);
            }
        }
        chosen
    }

    /// The query's points for the search grid: the current scan and those of the keyframes just
    /// before it, in its frame.
    fn query_points(&self, k: usize, estimate: Estimate) -> Vec<Point2> {
        // the query: the current scan and those of the keyframes just before it, in its frame
        let sk = estimate(k).compose(&self.offset);
        let query = (k.saturating_sub(self.params.query_keyframes)..=k).flat_map(|j| {
            let to_k = sk.between(&estimate(j).compose(&self.offset));
            self.scans[j]
                .iter()
                .flat_map(move |s| s.points().iter().map(move |p| to_k.transform_from(p)))
                .collect::<Vec<_>>()
        });
        self.verifier.search_points(query)
    }

    /// The verifications counted by source, the rejections by reason and recorded.
    fn record(
        &mut self,
        results: Vec<(&Candidate, Result<Verification, Rejection>)>,
    ) -> Vec<Verification> {
        let mut out = Vec::new();
        for (c, r) in results {
            self.counts.source(c.source).verified += 1;
            match r {
                Ok(v) => {
                    self.counts.source(c.source).closures += 1;
                    out.push(v);
                }
                Err(e) => {
                    let reason = rejection_name(&e);
                    *self.counts.rejected.entry(reason).or_insert(0) += 1;
                    self.rejections.push(RejectionRecord {
                        reference: c.reference,
                        current: c.current,
                        source: c.source,
                        reason,
                    });
                }
            }
        }
        out
    }

    /// Keyframe `k` is done: its words join the database (adjacent to `k − 1`).
    pub fn add_keyframe(&mut self, k: usize) {
        if self.vocabulary.is_none() {
            return;
        }
        let words: Vec<usize> = self
            .words
            .get(k)
            .map_or(Vec::new(), |w| w.iter().map(|x| x.0).collect());
        let neighbours: Vec<usize> = if k > 0 { vec![k - 1] } else { Vec::new() };
        self.database.add(&words, &neighbours);
    }

    /// Judge verified closures against the earlier ones (pairwise consistency through `chain`):
    /// the closures that enter the graph now.
    pub fn judge(&mut self, found: Vec<Verification>, chain: &Chain) -> Vec<LoopClosure> {
        let t = std::time::Instant::now();
        let mut enter = Vec::new();
        for v in found {
            let b = &v.closure;
            let zb = Uncertain {
                pose: b.measured,
                covariance: b.covariance,
            };
            // against the recent closures: far apart in time, the chain between two closures is
            // so uncertain that their cycle tells nothing, and the pairs would grow without bound
            let first = self
                .closures
                .len()
                .saturating_sub(self.params.consistency_window);
            let consistent: Vec<usize> = (first..self.closures.len())
                .filter(|&i| {
                    let a = &self.closures[i].closure;
                    let za = Uncertain {
                        pose: a.measured,
                        covariance: a.covariance,
                    };
                    let d2 = cycle_distance2(
                        &za,
                        &chain.between(a.current, b.current),
                        &zb,
                        &chain.between(b.reference, a.reference),
                    );
                    d2 <= self.params.consistency_chi2
                })
                .collect();
            self.closures.push(ClosureRecord {
                closure: v.closure.clone(),
                added: false,
                pruned: false,
                prediction_chi2: v.prediction_chi2,
            });
            let clique = self.consistency.add(&consistent);
            if clique.len() >= self.params.min_consistent {
                for c in clique {
                    let rec = &mut self.closures[c];
                    if !rec.added {
                        rec.added = true;
                        self.counts.source(rec.closure.source).accepted += 1;
                        enter.push(rec.closure.clone());
                    }
                }
            }
        }
        self.counts.consistency_seconds += t.elapsed().as_secs_f64();
        enter
    }
}
