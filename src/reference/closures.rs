//! Loop closures judged against a reference trajectory, and against the map they ended in.
//!
//! Two tests, both Hess et al.'s tolerances (0.2 m and 1° by default), asked of different things:
//!
//! - **against the reference** ([`ClosureScores::precision`]): the closure's measurement
//!   `z = x_a⁻¹ x_b` against the reference's relative pose `r_a⁻¹ r_b` between its keyframes. A
//!   corrected log is a SLAM result, so its own errors count here as the closure's: where even
//!   consecutive keyframes, matched directly, fail the test against it
//!   ([`ClosureScores::sequential_precision`]), the test cannot certify closures beyond that;
//! - **against the map** ([`ClosureScores::map_precision`]): the measurement against the final
//!   estimate's relative pose between the two keyframes, Hess et al.'s own test ("after
//!   optimisation"). It needs no reference: a closure the rest of the graph contradicts, which
//!   the robust kernel then gave way to, fails it; one that pulled the map onto itself passes it,
//!   so it measures the closures' consistency with every other edge, not their truth.
//!
//! Both are also given per source of the candidate (geometry, appearance, both:
//! [`ClosureScores::by_source`]).

use super::{relative, Reference};
use crate::trajectory::Trajectory;
use flatsam_factors::loop_closure::CandidateSource;
use flatsam_factors::Pose2;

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
    /// Where its candidate came from, when known.
    pub source: Option<CandidateSource>,
}

/// The tests of the closures of one source ([`ClosureScores::by_source`]).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SourceScores {
    /// `geometric`, `appearance` or `both`.
    pub source: &'static str,
    /// Closures in the graph the reference could judge ...
    pub judged: usize,
    /// ... of which within the tolerances of the reference.
    pub correct: usize,
    /// Closures in the graph the estimate spans ...
    pub map_judged: usize,
    /// ... of which within the tolerances of the final estimate.
    pub map_correct: usize,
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
    /// Closures in the graph the final estimate spans (the reference need not) ...
    pub map_judged: usize,
    /// ... of which the measurement lies within the tolerances of the estimate's relative pose
    /// between the two keyframes: Hess et al.'s test, after the optimisation (module notes).
    pub map_correct: usize,
    /// `map_correct / map_judged`.
    pub map_precision: f64,
    /// Both tests per source of the candidates, in the order geometric, appearance, both; the
    /// closures of unknown source are left out.
    pub by_source: Vec<SourceScores>,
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

/// Whether the error `e` lies within `tolerance` (metres, degrees).
pub fn within(e: &Pose2, tolerance: (f64, f64)) -> bool {
    e.t.norm() <= tolerance.0
        && flatsam_factors::wrap_angle(e.theta()).to_degrees().abs() <= tolerance.1
}

/// A reference pose is read at most this far (seconds) from a reference sample.
const MAX_GAP: f64 = 2.0;

/// Score `closures` of the keyframes stamped `stamps` with the estimate `estimate`: a closure is
/// correct when it agrees with the reference within `tolerance` (metres, degrees), and agrees
/// with the map when its measurement agrees with the estimate within it (module notes).
pub fn closure_scores(
    reference: &Reference,
    estimate: &Trajectory,
    stamps: &[f64],
    closures: &[ClosureCheck],
    tolerance: (f64, f64),
    min_gap: f64,
    revisit_radius: f64,
) -> ClosureScores {
    let mut out = ClosureScores {
        by_source: CandidateSource::ALL
            .iter()
            .map(|s| SourceScores {
                source: s.as_str(),
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    };
    judge_closures(&mut out, reference, estimate, closures, tolerance);
    let refs: Vec<Option<Pose2>> = stamps
        .iter()
        .map(|&t| reference.pose_at(estimate, t, MAX_GAP))
        .collect();
    judge_sequence(&mut out, &refs, estimate, stamps, tolerance);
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

/// The closures in the graph against the estimate and the reference (overall and by source).
fn judge_closures(
    out: &mut ClosureScores,
    reference: &Reference,
    estimate: &Trajectory,
    closures: &[ClosureCheck],
    tolerance: (f64, f64),
) {
    let mut estimate_correct = 0usize;
    for c in closures.iter().filter(|c| c.in_graph) {
        let mut tally = c
            .source
            .and_then(|s| CandidateSource::ALL.iter().position(|&x| x == s))
            .map(|i| &mut out.by_source[i]);
        let by_estimate = relative(estimate, c.reference_stamp, c.current_stamp);
        if let Some(z) = by_estimate {
            let ok = within(&z.inverse().compose(&c.measured), tolerance) as usize;
            out.map_judged += 1;
            out.map_correct += ok;
            if let Some(t) = tally.as_deref_mut() {
                t.map_judged += 1;
                t.map_correct += ok;
            }
        }
        let (Some(ra), Some(rb)) = (
            reference.pose_at(estimate, c.reference_stamp, MAX_GAP),
            reference.pose_at(estimate, c.current_stamp, MAX_GAP),
        ) else {
            continue;
        };
        out.judged += 1;
        let truth = ra.between(&rb);
        estimate_correct +=
            by_estimate.is_some_and(|z| within(&truth.inverse().compose(&z), tolerance)) as usize;
        let w = WrongClosure::of(c.reference_stamp, c.current_stamp, c.measured, truth);
        out.mean_rotation_error_deg += w.rotation_deg;
        out.mean_abs_rotation_error_deg += w.rotation_deg.abs();
        let correct = within(&truth.inverse().compose(&c.measured), tolerance);
        if let Some(t) = tally {
            t.judged += 1;
            t.correct += correct as usize;
        }
        if correct {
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
    out.map_precision = out.map_correct as f64 / out.map_judged.max(1) as f64;
}

/// The estimate's relative poses between consecutive keyframes against the reference's
/// ([`ClosureScores::sequential_precision`]).
fn judge_sequence(
    out: &mut ClosureScores,
    refs: &[Option<Pose2>],
    estimate: &Trajectory,
    stamps: &[f64],
    tolerance: (f64, f64),
) {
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
        if within(&truth.inverse().compose(&z), tolerance) {
            sequential_correct += 1;
        } else {
            let w = WrongClosure::of(stamps[k - 1], stamps[k], z, truth);
            out.sequential_wrong.push(w);
        }
    }
    out.sequential_precision = sequential_correct as f64 / out.sequential_judged.max(1) as f64;
}
