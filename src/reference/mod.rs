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
mod closures;
pub use agreement::{
    arbitrate, scan_agreement, Arbitration, ScanAgreement, AGREEMENT_RADIUS, AGREEMENT_RANGE,
};
pub use closures::{
    closure_scores, within, ClosureCheck, ClosureScores, SourceScores, WrongClosure,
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

/// Revisit errors by the passes' headings ([`Reference::revisit_errors_by_heading`]).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RevisitsByHeading {
    /// The two passes within 60° of each other.
    pub same_way: PairErrors,
    /// Between 60° and 120°.
    pub across: PairErrors,
    /// Beyond 120°.
    pub opposite: PairErrors,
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
        let errors: Vec<(f64, f64)> = self
            .revisits(estimate, min_gap, radius)
            .map(|(_, e)| e)
            .collect();
        PairErrors::of(&errors)
    }

    /// [`Reference::revisit_errors`] by the two passes' headings in the reference: the same way
    /// (within 60°), across (60° to 120°) and opposite (beyond 120°). A scanner that sees 180°
    /// shares little of a place with itself passing the other way, so the opposite passes are
    /// joined through the rest of the map rather than by a closure of their own.
    pub fn revisit_errors_by_heading(
        &self,
        estimate: &Trajectory,
        min_gap: f64,
        radius: f64,
    ) -> RevisitsByHeading {
        let mut by: [Vec<(f64, f64)>; 3] = Default::default();
        for (turn, e) in self.revisits(estimate, min_gap, radius) {
            let third = std::f64::consts::FRAC_PI_3;
            by[((turn / third) as usize).min(2)].push(e);
        }
        RevisitsByHeading {
            same_way: PairErrors::of(&by[0]),
            across: PairErrors::of(&by[1]),
            opposite: PairErrors::of(&by[2]),
        }
    }

    /// The revisit pairs (see [`Reference::revisit_errors`]): the absolute heading change between
    /// the two passes in the reference (radians) and the estimate's error.
    fn revisits<'a>(
        &'a self,
        estimate: &'a Trajectory,
        min_gap: f64,
        radius: f64,
    ) -> impl Iterator<Item = (f64, (f64, f64))> + 'a {
        let s = &self.samples;
        (0..s.len()).flat_map(move |a| {
            (a + 1..s.len()).filter_map(move |b| {
                if s[b].1 - s[a].1 < min_gap || (s[b].2.t - s[a].2.t).norm() > radius {
                    return None;
                }
                let turn = flatsam_factors::wrap_angle(s[b].2.theta() - s[a].2.theta()).abs();
                Some((
                    turn,
                    pair_error(estimate, &s[a].2, &s[b].2, s[a].1, s[b].1)?,
                ))
            })
        })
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
