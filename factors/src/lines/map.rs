//! Line landmarks in the world frame: association of new segments, the tentative list, merging.

use super::segment::{difference_with_covariance, LineSegment};
use super::LinesError;
use crate::{Line2, Pose2};
use nalgebra::{Matrix2, Matrix3, Vector3};
use std::f64::consts::PI;

/// Gates and bookkeeping of a [`LineMap`].
#[derive(Clone, Debug, PartialEq)]
pub struct LineMapParams {
    /// χ² gate on `(α, ρ)` with both covariances: χ²₂(0.99).
    pub gate_chi2: f64,
    /// χ² gate on the gap between two segments along their line: χ²₁(0.99).
    pub overlap_chi2: f64,
    /// Pfister's probabilistic confidence: a pair is refused when a line placed at random within
    /// the sensor's range would pass the gate with at least this probability (the covariances are
    /// too wide for the match to mean anything).
    pub max_false_match: f64,
    /// The sensor's range for the confidence test (m).
    pub max_range: f64,
    /// Standard deviations `(x, y, θ)` of the pose a segment is seen from relative to the
    /// landmarks near it (m, m, rad): added to each segment's covariance in the world frame.
    pub pose_sigma: [f64; 3],
    /// A segment seen this many times (at distinct keyframes) becomes a landmark.
    pub confirm: usize,
    /// A tentative line not seen again within this many keyframes is forgotten.
    pub tentative_life: usize,
    /// A landmark is a candidate for association (and merging) only while it was seen within
    /// this many keyframes. Association runs at the current estimate, before any loop closure
    /// corrects it: after a long loop the estimate has drifted by more than the gates allow for,
    /// and an old landmark would meet whichever wall lies where the drift puts it. Revisits are
    /// the loop closures' to find; lines keep the map locally consistent.
    pub max_age: usize,
}

impl Default for LineMapParams {
    fn default() -> Self {
        LineMapParams {
            gate_chi2: 9.21,
            overlap_chi2: 6.63,
            max_false_match: 1e-3,
            max_range: 30.0,
            pose_sigma: [0.05, 0.05, 0.02],
            confirm: 3,
            tentative_life: 10,
            max_age: 30,
        }
    }
}

impl LineMapParams {
    /// `Err(InvalidParameter)` unless the gates and sigmas are positive and `confirm ≥ 1`.
    pub fn validate(&self) -> Result<(), LinesError> {
        let pos = |v: f64| v > 0.0 && v.is_finite();
        let ok = pos(self.gate_chi2)
            && pos(self.overlap_chi2)
            && pos(self.max_false_match)
            && pos(self.max_range)
            && self.pose_sigma.iter().all(|&s| s >= 0.0 && s.is_finite())
            && self.confirm >= 1
            && self.tentative_life >= 1
            && self.max_age >= 1;
        if ok {
            Ok(())
        } else {
            Err(LinesError::InvalidParameter(format!(
                "line map parameters must be positive, got {self:?}"
            )))
        }
    }
    fn pose_covariance(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::from(self.pose_sigma.map(|s| s * s)))
    }
}

/// Why a pair of segments is not one line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// The lines differ beyond the χ² gate.
    Gate,
    /// The lines agree but the segments lie apart along them.
    Overlap,
    /// The covariances are too wide for agreement to mean a match.
    Confidence,
}

/// The tests of one pair: `Ok(cost)` (the χ² of the lines plus that of the gap) or the first test
/// that refused it. Both are compared in the frame at `b`'s midpoint, where `ρ`'s variance is
/// `b`'s uncertainty across its own line and not a lever arm from the world's origin.
pub fn compare(a: &LineSegment, b: &LineSegment, p: &LineMapParams) -> Result<f64, Refusal> {
    let mid = b.midpoint();
    let frame = Pose2::new(mid.x, mid.y, 0.0);
    let (la, lb) = (a.transform_to(&frame), b.transform_to(&frame));
    let (d, s) = difference_with_covariance(&la.line, &la.covariance, &lb.line, &lb.covariance);
    let d2 = s
        .try_inverse()
        .map(|si| d.dot(&(si * d)))
        .unwrap_or(f64::INFINITY);
    if d2.is_nan() || d2 > p.gate_chi2 {
        return Err(Refusal::Gate);
    }
    let gap = overlap_chi2(a, b);
    if gap > p.overlap_chi2 {
        return Err(Refusal::Overlap);
    }
    let (da, dr) = (
        (p.gate_chi2 * s[(0, 0)]).sqrt(),
        (p.gate_chi2 * s[(1, 1)]).sqrt(),
    );
    if da / (2.0 * PI) * (dr / (2.0 * p.max_range)) > p.max_false_match {
        return Err(Refusal::Confidence);
    }
    Ok(d2 + gap)
}

/// Pfister's overlap test: `b`'s ends projected on `a`'s line; 0 when the extents overlap, else
/// the squared gap over the variance of the two ends that face each other.
pub fn overlap_chi2(a: &LineSegment, b: &LineSegment) -> f64 {
    let (eb, sb) = b.ends_along(&a.line);
    if eb[0] > a.extent[1] {
        (eb[0] - a.extent[1]).powi(2) / (a.end_sigma[1].powi(2) + sb[0].powi(2))
    } else if eb[1] < a.extent[0] {
        (a.extent[0] - eb[1]).powi(2) / (a.end_sigma[0].powi(2) + sb[1].powi(2))
    } else {
        0.0
    }
}

/// Pfister's endpoint test: the squared Mahalanobis distances of the two segments' ends along
/// `a`'s line, `[D²_a, D²_b]`. Ends that pass are one physical end (a corner, a door frame) and
/// are fused when the segments merge; the others stretch the extent.
pub fn endpoint_chi2(a: &LineSegment, b: &LineSegment) -> [f64; 2] {
    let (eb, sb) = b.ends_along(&a.line);
    [0, 1].map(|i| (a.extent[i] - eb[i]).powi(2) / (a.end_sigma[i].powi(2) + sb[i].powi(2)))
}

/// Fuse `b` into `a` (information form on `(α, ρ)`; ends that pass the endpoint test at `gate`
/// averaged by their variances, the others the union of both extents).
pub fn fuse(a: &LineSegment, b: &LineSegment, gate: f64) -> LineSegment {
    // b's covariance in a's form of the line (its cross terms flip with its form)
    let (d, pb) = difference_with_covariance(&a.line, &Matrix2::zeros(), &b.line, &b.covariance);
    let (Some(ia), Some(ib)) = (a.covariance.try_inverse(), pb.try_inverse()) else {
        return *a;
    };
    let Some(cov) = (ia + ib).try_inverse() else {
        return *a;
    };
    let step = cov * ib * d;
    // an additive step in (α, ρ), the coordinates the covariances are in
    let line = Line2::new(a.line.alpha() + step.x, a.line.rho() + step.y);
    let ends = endpoint_chi2(a, b);
    let (eb, sb) = b.ends_along(&a.line);
    let mut extent = a.extent;
    let mut end_sigma = a.end_sigma;
    for i in 0..2 {
        if ends[i] <= gate {
            let (wa, wb) = (1.0 / a.end_sigma[i].powi(2), 1.0 / sb[i].powi(2));
            extent[i] = (wa * a.extent[i] + wb * eb[i]) / (wa + wb);
            end_sigma[i] = (1.0 / (wa + wb)).sqrt();
        } else if (i == 0 && eb[0] < extent[0]) || (i == 1 && eb[1] > extent[1]) {
            extent[i] = eb[i];
            end_sigma[i] = sb[i];
        }
    }
    // the extent was measured along a's line; carry it to the fused line
    let on_a = LineSegment {
        extent,
        end_sigma,
        ..*a
    };
    let (extent, end_sigma) = on_a.ends_along(&line);
    LineSegment {
        line,
        covariance: cov,
        extent,
        end_sigma,
        points: a.points + b.points,
    }
}

/// The best of `candidates` for `w` by cost, and the refusals past the gate (overlap,
/// confidence).
fn best<'a>(
    p: &LineMapParams,
    w: &LineSegment,
    candidates: impl Iterator<Item = (usize, &'a LineSegment)>,
) -> (Option<usize>, [usize; 2]) {
    let mut best: Option<(f64, usize)> = None;
    let mut refused = [0, 0];
    for (i, c) in candidates {
        match compare(c, w, p) {
            Ok(cost) if best.is_none_or(|b| cost < b.0) => best = Some((cost, i)),
            Ok(_) | Err(Refusal::Gate) => {}
            Err(Refusal::Overlap) => refused[0] += 1,
            Err(Refusal::Confidence) => refused[1] += 1,
        }
    }
    (best.map(|b| b.1), refused)
}

/// A line landmark of the map.
#[derive(Clone, Debug, PartialEq)]
pub struct LineLandmark {
    /// Its line and extent in the world frame, with the fused covariance of its observations.
    pub segment: LineSegment,
    /// Observations so far.
    pub observations: usize,
    /// The keyframe it was last seen from.
    pub last_seen: usize,
    /// The landmark it was merged into, if it was.
    pub merged_into: Option<usize>,
}

/// What [`LineMap::observe`] did with the segments of one keyframe.
#[derive(Clone, Debug, PartialEq)]
pub enum LineEvent {
    /// Segment `segment` (its index in the input) is an observation of landmark `landmark`.
    Observed {
        /// The landmark.
        landmark: usize,
        /// The segment.
        segment: usize,
    },
    /// A tentative line was confirmed: landmark `landmark`, with every observation so far as
    /// `(keyframe, segment in that keyframe's frame)`, the current one last.
    Confirmed {
        /// The new landmark.
        landmark: usize,
        /// Its observations.
        observations: Vec<(usize, LineSegment)>,
    },
    /// Landmark `removed` was found to be landmark `kept` and merged into it.
    Merged {
        /// The landmark that stays.
        kept: usize,
        /// The landmark that goes.
        removed: usize,
    },
}

/// Counters of a [`LineMap`].
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct LineCounts {
    /// Segments given.
    pub segments: usize,
    /// Segments associated with a landmark.
    pub associated: usize,
    /// Tentative lines started.
    pub tentative: usize,
    /// Tentative lines confirmed as landmarks.
    pub confirmed: usize,
    /// Tentative lines forgotten.
    pub expired: usize,
    /// Candidate pairs that passed the χ² gate and were refused by the overlap test ...
    pub refused_overlap: usize,
    /// ... or by the confidence test.
    pub refused_confidence: usize,
    /// Landmarks merged into another.
    pub merged: usize,
}

struct Tentative {
    world: LineSegment,
    observations: Vec<(usize, LineSegment)>,
    last_seen: usize,
}

/// Line landmarks with their tentative list (Garulli et al.): a segment that matches no landmark
/// starts a tentative line; one seen at [`LineMapParams::confirm`] keyframes becomes a landmark.
/// Landmarks found to be one line (they pass every test) are merged.
pub struct LineMap {
    params: LineMapParams,
    landmarks: Vec<LineLandmark>,
    tentative: Vec<Tentative>,
    counts: LineCounts,
}

impl LineMap {
    /// An empty map.
    pub fn try_new(params: LineMapParams) -> Result<Self, LinesError> {
        params.validate()?;
        Ok(LineMap {
            params,
            landmarks: Vec::new(),
            tentative: Vec::new(),
            counts: LineCounts::default(),
        })
    }
    /// Every landmark, merged ones included (see [`LineLandmark::merged_into`]), by id.
    pub fn landmarks(&self) -> &[LineLandmark] {
        &self.landmarks
    }
    /// The counters.
    pub fn counts(&self) -> &LineCounts {
        &self.counts
    }
    /// The parameters.
    pub fn params(&self) -> &LineMapParams {
        &self.params
    }
    /// Replace landmark `id`'s line by an estimate from elsewhere (a solve), its extent carried
    /// over. Out-of-range ids are ignored.
    pub fn set_line(&mut self, id: usize, line: Line2) {
        if let Some(l) = self.landmarks.get_mut(id) {
            let s = &mut l.segment;
            (s.extent, s.end_sigma) = s.ends_along(&line);
            s.line = line;
        }
    }

    fn count_refusals(&mut self, refused: [usize; 2]) {
        self.counts.refused_overlap += refused[0];
        self.counts.refused_confidence += refused[1];
    }

    /// Take the segments seen from keyframe `keyframe` at `pose` (each in the robot frame):
    /// associate each with a landmark, else with a tentative line, else start one; confirm,
    /// forget and merge.
    pub fn observe(
        &mut self,
        keyframe: usize,
        pose: &Pose2,
        segments: &[LineSegment],
    ) -> Vec<LineEvent> {
        let q = self.params.pose_covariance();
        let mut events = Vec::new();
        let mut touched = Vec::new();
        for (si, seg) in segments.iter().enumerate() {
            self.counts.segments += 1;
            let w = seg.transform_from(pose, Some(&q));
            let age = self.params.max_age;
            let live = self
                .landmarks
                .iter()
                .enumerate()
                .filter(|(_, l)| l.merged_into.is_none() && l.last_seen + age >= keyframe)
                .map(|(i, l)| (i, &l.segment));
            let (found, refused) = best(&self.params, &w, live);
            self.count_refusals(refused);
            if let Some(id) = found {
                let l = &mut self.landmarks[id];
                l.segment = fuse(&l.segment, &w, self.params.overlap_chi2);
                l.observations += 1;
                l.last_seen = keyframe;
                self.counts.associated += 1;
                touched.push(id);
                events.push(LineEvent::Observed {
                    landmark: id,
                    segment: si,
                });
                continue;
            }
            let tent = self
                .tentative
                .iter()
                .enumerate()
                .filter(|(_, t)| t.last_seen != keyframe)
                .map(|(i, t)| (i, &t.world));
            let (found, refused) = best(&self.params, &w, tent);
            self.count_refusals(refused);
            match found {
                Some(ti) => {
                    let t = &mut self.tentative[ti];
                    t.world = fuse(&t.world, &w, self.params.overlap_chi2);
                    t.observations.push((keyframe, *seg));
                    t.last_seen = keyframe;
                    if t.observations.len() >= self.params.confirm {
                        let t = self.tentative.remove(ti);
                        let id = self.landmarks.len();
                        self.landmarks.push(LineLandmark {
                            segment: t.world,
                            observations: t.observations.len(),
                            last_seen: keyframe,
                            merged_into: None,
                        });
                        self.counts.confirmed += 1;
                        touched.push(id);
                        events.push(LineEvent::Confirmed {
                            landmark: id,
                            observations: t.observations,
                        });
                    }
                }
                None => {
                    self.counts.tentative += 1;
                    self.tentative.push(Tentative {
                        world: w,
                        observations: vec![(keyframe, *seg)],
                        last_seen: keyframe,
                    });
                }
            }
        }
        let life = self.params.tentative_life;
        let before = self.tentative.len();
        self.tentative.retain(|t| t.last_seen + life >= keyframe);
        self.counts.expired += before - self.tentative.len();
        touched.sort_unstable();
        touched.dedup();
        for id in touched {
            events.extend(self.merge_with_another(id, keyframe));
        }
        events
    }

    /// If landmark `id` passes every test with another live landmark seen within
    /// [`LineMapParams::max_age`], merge the younger of the two into the older.
    fn merge_with_another(&mut self, id: usize, keyframe: usize) -> Option<LineEvent> {
        if self.landmarks[id].merged_into.is_some() {
            return None;
        }
        let me = self.landmarks[id].segment;
        let age = self.params.max_age;
        let others = self
            .landmarks
            .iter()
            .enumerate()
            .filter(|(i, l)| *i != id && l.merged_into.is_none() && l.last_seen + age >= keyframe)
            .map(|(i, l)| (i, &l.segment));
        let other = best(&self.params, &me, others).0?;
        let (kept, removed) = (other.min(id), other.max(id));
        let fused = fuse(
            &self.landmarks[kept].segment,
            &self.landmarks[removed].segment,
            self.params.overlap_chi2,
        );
        let r = &self.landmarks[removed];
        let (obs, seen) = (r.observations, r.last_seen);
        let k = &mut self.landmarks[kept];
        k.segment = fused;
        k.observations += obs;
        k.last_seen = k.last_seen.max(seen);
        self.landmarks[removed].merged_into = Some(kept);
        self.counts.merged += 1;
        Some(LineEvent::Merged { kept, removed })
    }
}
