//! Reference trajectories from corrected logs, linked to a raw log by scan content.
//!
//! A corrected CARMEN log (Stachniss' "corrected logs") holds a subset of a raw log's scans with
//! the SLAM-corrected pose of each; its time stamps are not the raw log's. Each of its scans equals
//! a raw scan range for range once both are rounded to centimetres, and the scans come in the same
//! order. So each corrected scan is linked to the first raw scan after the previous link whose
//! rounded ranges are the same; the reference pose then stands at that raw scan's stamp.

use crate::io::LaserLog;
use crate::trajectory::Trajectory;
use flatsam_factors::{LaserScan, Pose2};
use std::collections::HashMap;

mod agreement;
pub use agreement::{
    arbitrate, scan_agreement, Arbitration, ScanAgreement, AGREEMENT_RADIUS, AGREEMENT_RANGE,
};

/// A scan's ranges rounded to centimetres (the key two copies of one scan share).
fn range_key(scan: &LaserScan) -> Vec<i64> {
    scan.ranges()
        .iter()
        .map(|r| {
            if r.is_finite() {
                (r * 100.0).round() as i64
            } else {
                i64::MIN
            }
        })
        .collect()
}

/// For each scan of `corrected`, the index of the raw scan it is (or `None`): equal rounded ranges,
/// in order.
pub fn link_scans(raw: &LaserLog, corrected: &LaserLog) -> Vec<Option<usize>> {
    let mut by_key: HashMap<Vec<i64>, Vec<usize>> = HashMap::new();
    for (i, s) in raw.scans.iter().enumerate() {
        by_key.entry(range_key(&s.scan)).or_default().push(i);
    }
    let mut last: Option<usize> = None;
    corrected
        .scans
        .iter()
        .map(|c| {
            let found = by_key
                .get(&range_key(&c.scan))
                .and_then(|list| list.iter().copied().find(|&i| last.is_none_or(|l| i > l)));
            if found.is_some() {
                last = found;
            }
            found
        })
        .collect()
}

/// A corrected log's poses at the stamps of the raw scans they are linked to.
#[derive(Clone, Debug)]
pub struct Reference {
    /// `(raw scan index, raw stamp, reference pose)` in raw order.
    pub samples: Vec<(usize, f64, Pose2)>,
    /// Corrected scans that matched no raw scan.
    pub unlinked: usize,
}

impl Reference {
    /// Link `corrected` to `raw`. The reference pose of a corrected scan is its laser pose (the
    /// FLASER `x y θ`, which corrected logs set to the corrected pose).
    pub fn link(raw: &LaserLog, corrected: &LaserLog) -> Reference {
        let links = link_scans(raw, corrected);
        let mut samples = Vec::new();
        let mut unlinked = 0;
        for (c, l) in corrected.scans.iter().zip(&links) {
            match l {
                Some(i) => {
                    let pose = c.odom.unwrap_or_default().compose(&c.laser_offset);
                    samples.push((*i, raw.scans[*i].stamp, pose));
                }
                None => unlinked += 1,
            }
        }
        Reference { samples, unlinked }
    }

    /// The reference as a time-stamped trajectory (raw stamps).
    pub fn trajectory(&self) -> Trajectory {
        Trajectory::new(self.samples.iter().map(|&(_, t, p)| (t, p)).collect())
    }
}

/// Errors of relative poses between pairs of instants.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PairErrors {
    /// Pairs scored.
    pub pairs: usize,
    /// Translational errors (metres).
    pub translation: crate::eval::ErrorStats,
    /// Rotational errors (degrees).
    pub rotation_deg: crate::eval::ErrorStats,
}

impl PairErrors {
    fn of(errors: &[(f64, f64)]) -> Self {
        let t: Vec<f64> = errors.iter().map(|e| e.0).collect();
        let r: Vec<f64> = errors.iter().map(|e| e.1).collect();
        PairErrors {
            pairs: errors.len(),
            translation: crate::eval::ErrorStats::of(&t),
            rotation_deg: crate::eval::ErrorStats::of(&r),
        }
    }
}

/// The estimate's relative pose `x(ta)⁻¹ x(tb)`, when it spans both instants.
fn relative(estimate: &Trajectory, ta: f64, tb: f64) -> Option<Pose2> {
    let (ea, eb) = (estimate.pose_at(ta).pose()?, estimate.pose_at(tb).pose()?);
    Some(ea.between(&eb))
}

/// The error of the estimated relative pose between `ta` and `tb` against the reference's.
fn pair_error(
    estimate: &Trajectory,
    ra: &Pose2,
    rb: &Pose2,
    ta: f64,
    tb: f64,
) -> Option<(f64, f64)> {
    let e = ra
        .between(rb)
        .inverse()
        .compose(&relative(estimate, ta, tb)?);
    Some((
        e.t.norm(),
        flatsam_factors::wrap_angle(e.theta()).abs().to_degrees(),
    ))
}

/// The errors at one span of time.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SpanErrors {
    /// Seconds between the two instants (at least).
    pub span: f64,
    /// The errors.
    #[serde(flatten)]
    pub errors: PairErrors,
}

impl Reference {
    /// Relations-style errors of `estimate` at each span: every reference sample paired with the
    /// first one at least `span` seconds later (both inside the estimate's time span).
    pub fn span_errors(&self, estimate: &Trajectory, spans: &[f64]) -> Vec<SpanErrors> {
        let s = &self.samples;
        spans
            .iter()
            .map(|&span| {
                let mut errors = Vec::new();
                for a in 0..s.len() {
                    let b = s.partition_point(|x| x.1 < s[a].1 + span);
                    if b >= s.len() {
                        break;
                    }
                    if let Some(e) = pair_error(estimate, &s[a].2, &s[b].2, s[a].1, s[b].1) {
                        errors.push(e);
                    }
                }
                SpanErrors {
                    span,
                    errors: PairErrors::of(&errors),
                }
            })
            .collect()
    }

    /// Errors on revisits: pairs of reference samples at least `min_gap` seconds apart whose
    /// reference positions are within `radius` metres (the same place, seen again).
    pub fn revisit_errors(&self, estimate: &Trajectory, min_gap: f64, radius: f64) -> PairErrors {
        let s = &self.samples;
        let mut errors = Vec::new();
        for a in 0..s.len() {
            for b in a + 1..s.len() {
                if s[b].1 - s[a].1 < min_gap || (s[b].2.t - s[a].2.t).norm() > radius {
                    continue;
                }
                if let Some(e) = pair_error(estimate, &s[a].2, &s[b].2, s[a].1, s[b].1) {
                    errors.push(e);
                }
            }
        }
        PairErrors::of(&errors)
    }

    /// The reference pose at stamp `t`: the nearest reference sample within `max_gap` seconds,
    /// moved to `t` by the estimate's own motion between the two instants.
    pub fn pose_at(&self, estimate: &Trajectory, t: f64, max_gap: f64) -> Option<Pose2> {
        let s = &self.samples;
        let i = s.partition_point(|x| x.1 < t);
        let near = [i.checked_sub(1), (i < s.len()).then_some(i)]
            .into_iter()
            .flatten()
            .min_by(|&a, &b| (s[a].1 - t).abs().total_cmp(&(s[b].1 - t).abs()))?;
        let (ta, ra) = (s[near].1, s[near].2);
        if (ta - t).abs() > max_gap {
            return None;
        }
        let motion = estimate
            .pose_at(ta)
            .pose()?
            .between(&estimate.pose_at(t).pose()?);
        Some(ra.compose(&motion))
    }
}

/// A loop closure to judge: keyframe stamps and the measured relative pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClosureCheck {
    /// The earlier keyframe's stamp.
    pub reference_stamp: f64,
    /// The current keyframe's stamp.
    pub current_stamp: f64,
    /// `x_reference⁻¹ x_current`, measured.
    pub measured: Pose2,
    /// Whether it entered the graph.
    pub in_graph: bool,
}

/// Precision of loop closures against the reference (Hess et al.'s test) and recall of the
/// places seen again.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct ClosureScores {
    /// Closures in the graph the reference could judge.
    pub judged: usize,
    /// ... of which within the tolerances.
    pub correct: usize,
    /// `correct / judged`.
    pub precision: f64,
    /// Keyframes that revisit a place (an earlier keyframe within `revisit_radius` of the
    /// reference, at least `min_gap` seconds before).
    pub revisits: usize,
    /// ... of which have a closure in the graph (to any earlier keyframe).
    pub revisits_closed: usize,
    /// `revisits_closed / revisits`.
    pub recall: f64,
    /// The judged closures outside the tolerances, in the order given.
    pub wrong: Vec<WrongClosure>,
    /// ... of which within the translation tolerance, outside only in rotation.
    pub wrong_in_rotation_only: usize,
    /// Mean signed rotation error of the judged closures (degrees): a bias of the measurements
    /// or of the reference between the places it joins.
    pub mean_rotation_error_deg: f64,
    /// Mean absolute rotation error of the judged closures (degrees).
    pub mean_abs_rotation_error_deg: f64,
    /// The same test applied to the estimate's relative pose between each judged closure's two
    /// keyframes instead of its measurement: the share within the tolerances. What the final map
    /// says of the pair, after every other edge had its say.
    pub estimate_precision: f64,
    /// The same test applied to the estimate's relative pose between consecutive keyframes (a
    /// fraction of a metre apart, matched directly): the share within the tolerances. A floor for
    /// what the reference can certify: where it falls short of 1, the reference and the
    /// estimate disagree even where the estimate is surest.
    pub sequential_precision: f64,
    /// Consecutive keyframe pairs the reference could judge.
    pub sequential_judged: usize,
    /// The consecutive pairs outside the tolerances, the estimate's relative pose as the
    /// measurement.
    #[serde(skip)]
    pub sequential_wrong: Vec<WrongClosure>,
}

/// A judged closure outside the tolerances.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct WrongClosure {
    /// The earlier keyframe's stamp.
    pub reference_stamp: f64,
    /// The current keyframe's stamp.
    pub current_stamp: f64,
    /// Its translation error against the reference (metres).
    pub translation: f64,
    /// Its rotation error (degrees, signed).
    pub rotation_deg: f64,
    /// Its measurement, `x_reference⁻¹ x_current`.
    #[serde(skip)]
    pub measured: Pose2,
    /// The reference's relative pose between its keyframes.
    #[serde(skip)]
    pub reference_delta: Pose2,
}

impl WrongClosure {
    /// The pair stamped `reference_stamp`, `current_stamp` with its measurement and the
    /// reference's relative pose, and the error between the two.
    fn of(
        reference_stamp: f64,
        current_stamp: f64,
        measured: Pose2,
        reference_delta: Pose2,
    ) -> Self {
        let e = reference_delta.inverse().compose(&measured);
        WrongClosure {
            reference_stamp,
            current_stamp,
            translation: e.t.norm(),
            rotation_deg: flatsam_factors::wrap_angle(e.theta()).to_degrees(),
            measured,
            reference_delta,
        }
    }
}

/// Score `closures` of the keyframes stamped `stamps` with the estimate `estimate`: a closure is
/// correct when it agrees with the reference within `tolerance` (metres, degrees).
pub fn closure_scores(
    reference: &Reference,
    estimate: &Trajectory,
    stamps: &[f64],
    closures: &[ClosureCheck],
    tolerance: (f64, f64),
    min_gap: f64,
    revisit_radius: f64,
) -> ClosureScores {
    let mut out = ClosureScores::default();
    let max_gap = 2.0;
    let within = |e: &Pose2| {
        e.t.norm() <= tolerance.0
            && flatsam_factors::wrap_angle(e.theta()).to_degrees().abs() <= tolerance.1
    };
    let mut estimate_correct = 0usize;
    for c in closures.iter().filter(|c| c.in_graph) {
        let (Some(ra), Some(rb)) = (
            reference.pose_at(estimate, c.reference_stamp, max_gap),
            reference.pose_at(estimate, c.current_stamp, max_gap),
        ) else {
            continue;
        };
        out.judged += 1;
        let truth = ra.between(&rb);
        let by_estimate = relative(estimate, c.reference_stamp, c.current_stamp);
        estimate_correct +=
            by_estimate.is_some_and(|z| within(&truth.inverse().compose(&z))) as usize;
        let w = WrongClosure::of(c.reference_stamp, c.current_stamp, c.measured, truth);
        out.mean_rotation_error_deg += w.rotation_deg;
        out.mean_abs_rotation_error_deg += w.rotation_deg.abs();
        if within(&truth.inverse().compose(&c.measured)) {
            out.correct += 1;
        } else {
            out.wrong_in_rotation_only += (w.translation <= tolerance.0) as usize;
            out.wrong.push(w);
        }
    }
    let judged = out.judged.max(1) as f64;
    out.precision = out.correct as f64 / judged;
    out.mean_rotation_error_deg /= judged;
    out.mean_abs_rotation_error_deg /= judged;
    out.estimate_precision = estimate_correct as f64 / judged;
    let refs: Vec<Option<Pose2>> = stamps
        .iter()
        .map(|&t| reference.pose_at(estimate, t, max_gap))
        .collect();
    let mut sequential_correct = 0usize;
    for k in 1..stamps.len() {
        let (Some(ra), Some(rb)) = (refs[k - 1], refs[k]) else {
            continue;
        };
        let Some(z) = relative(estimate, stamps[k - 1], stamps[k]) else {
            continue;
        };
        out.sequential_judged += 1;
        let truth = ra.between(&rb);
        if within(&truth.inverse().compose(&z)) {
            sequential_correct += 1;
        } else {
            let w = WrongClosure::of(stamps[k - 1], stamps[k], z, truth);
            out.sequential_wrong.push(w);
        }
    }
    out.sequential_precision = sequential_correct as f64 / out.sequential_judged.max(1) as f64;
    let closed: std::collections::BTreeSet<u64> = closures
        .iter()
        .filter(|c| c.in_graph)
        .map(|c| c.current_stamp.to_bits())
        .collect();
    for (k, rk) in refs.iter().enumerate() {
        let Some(rk) = rk else { continue };
        let revisit = (0..k).any(|i| {
            stamps[k] - stamps[i] >= min_gap
                && refs[i].is_some_and(|ri| (ri.t - rk.t).norm() <= revisit_radius)
        });
        if revisit {
            out.revisits += 1;
            if closed.contains(&stamps[k].to_bits()) {
                out.revisits_closed += 1;
            }
        }
    }
    out.recall = out.revisits_closed as f64 / out.revisits.max(1) as f64;
    out
}
