//! Which of two relative poses the scans side with, where a closure and the reference disagree.
//!
//! A corrected log is a SLAM result, not ground truth: its poses carry their own errors, and a
//! closure outside Hess et al.'s tolerance (0.2 m, 1°) may be the reference's error as well as
//! the closure's. The two keyframes' scans can arbitrate. At the true relative pose the points of
//! the current scan lie on the surfaces the reference scan saw; a pose a degree off moves a point
//! 5 m away by 9 cm. [`scan_agreement`] is the share of the current scan's points (within
//! `max_range`) that lie within `radius` of a point of the reference scan, point to point: no
//! surface fit, no likelihood field, nothing the matchers score with, so it judges the closure
//! and the reference by a rule neither was made by. Both poses are scored on the same points
//! with the same radius, so the scans' sampling (a point every 9 cm at 5 m for a 1° scanner)
//! lowers both shares alike and the comparison stands.

use super::WrongClosure;
use crate::io::LaserLog;
use flatsam_factors::{LaserScan, Point2, Pose2};
use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;

/// The radius within which a point agrees with the reference scan (metres).
pub const AGREEMENT_RADIUS: f64 = 0.05;

/// Beams farther than this (metres) are left out: few, sparse and noisy.
pub const AGREEMENT_RANGE: f64 = 15.0;

/// A scan's points within range, in its sensor frame.
fn points(scan: &LaserScan, max_range: f64) -> Vec<Point2> {
    crate::refine::crisp::map_points(std::iter::once((Pose2::identity(), scan)), max_range)
}

/// Two scans ready to be compared at any number of relative poses: the reference scan's points
/// in a k-d tree, built once ([`scan_agreement`] at one pose).
pub struct ScanAgreement {
    tree: ImmutableKdTree<f64, u32, 2, 32>,
    query: Vec<Point2>,
    radius2: f64,
}

impl ScanAgreement {
    /// `reference` and `current` (points within `max_range`), agreeing within `radius`; `None`
    /// when either scan has no point in range.
    pub fn new(
        reference: &LaserScan,
        current: &LaserScan,
        radius: f64,
        max_range: f64,
    ) -> Option<Self> {
        let target: Vec<[f64; 2]> = points(reference, max_range)
            .iter()
            .map(|p| [p.x, p.y])
            .collect();
        let query = points(current, max_range);
        if target.is_empty() || query.is_empty() {
            return None;
        }
        Some(ScanAgreement {
            tree: ImmutableKdTree::new_from_slice(&target),
            query,
            radius2: radius * radius,
        })
    }

    /// The share of the current scan's points within the radius of a reference point when the
    /// current sensor is at `delta` in the reference's sensor frame.
    pub fn at(&self, delta: &Pose2) -> f64 {
        let near = self
            .query
            .iter()
            .filter(|p| {
                let q = delta.transform_from(p);
                self.tree
                    .nearest_one::<SquaredEuclidean>(&[q.x, q.y])
                    .distance
                    <= self.radius2
            })
            .count();
        near as f64 / self.query.len() as f64
    }
}

/// The share of `current`'s points (sensor frame, within `max_range`) that lie within `radius` of
/// a point of `reference` when `current`'s sensor is at `delta` in `reference`'s sensor frame;
/// `None` when either scan has no point in range.
pub fn scan_agreement(
    reference: &LaserScan,
    current: &LaserScan,
    delta: &Pose2,
    radius: f64,
    max_range: f64,
) -> Option<f64> {
    Some(ScanAgreement::new(reference, current, radius, max_range)?.at(delta))
}

/// The closures outside the tolerances, arbitrated by their scans ([`scan_agreement`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Arbitration {
    /// Closures whose two keyframes' scans were found in the raw log.
    pub judged: usize,
    /// ... of which the scans agree better at the closure's measurement ...
    pub measurement_favoured: usize,
    /// ... and better at the reference's relative pose.
    pub reference_favoured: usize,
    /// Mean agreement at the measurements.
    pub mean_measurement_agreement: f64,
    /// Mean agreement at the reference's relative poses.
    pub mean_reference_agreement: f64,
}

/// Arbitrate `wrong` (closures outside the tolerances, from [`super::closure_scores`]) by the
/// scans of `raw` at their keyframes' stamps.
pub fn arbitrate(raw: &LaserLog, wrong: &[WrongClosure]) -> Arbitration {
    let mut by_stamp: Vec<(f64, usize)> = raw
        .scans
        .iter()
        .enumerate()
        .map(|(i, s)| (s.stamp, i))
        .collect();
    by_stamp.sort_by(|a, b| a.0.total_cmp(&b.0));
    // keyframe stamps are written with microseconds
    let scan_at = |t: f64| {
        let k = by_stamp.partition_point(|s| s.0 < t - 1e-5);
        (k < by_stamp.len() && (by_stamp[k].0 - t).abs() <= 1e-5).then(|| &raw.scans[by_stamp[k].1])
    };
    let mut out = Arbitration::default();
    for w in wrong {
        let (Some(a), Some(b)) = (scan_at(w.reference_stamp), scan_at(w.current_stamp)) else {
            continue;
        };
        let Some(agreement) =
            ScanAgreement::new(&a.scan, &b.scan, AGREEMENT_RADIUS, AGREEMENT_RANGE)
        else {
            continue;
        };
        let agree =
            |z: &Pose2| agreement.at(&a.laser_offset.inverse().compose(z).compose(&b.laser_offset));
        let (m, r) = (agree(&w.measured), agree(&w.reference_delta));
        out.judged += 1;
        out.measurement_favoured += (m > r) as usize;
        out.reference_favoured += (r > m) as usize;
        out.mean_measurement_agreement += m;
        out.mean_reference_agreement += r;
    }
    let n = out.judged.max(1) as f64;
    out.mean_measurement_agreement /= n;
    out.mean_reference_agreement /= n;
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::StampedScan;
    use flatsam_factors::testing::scan::{Room, Sensor};
    use flatsam_factors::testing::Rng;

    /// Two scans of the office room, 0.6 m and 0.3 rad apart, arbitrate between their true
    /// relative pose and poses 1° or 5 cm off it, whichever way round the two are given.
    #[test]
    fn the_scans_side_with_the_true_relative_pose() {
        let room = Room::office();
        let sensor = Sensor::lms();
        let mut rng = Rng::new(11);
        let (a, b) = (Pose2::new(0.2, 0.1, 0.4), Pose2::new(0.7, -0.2, 0.7));
        let (sa, sb) = (
            room.scan(&a, &sensor, &mut rng),
            room.scan(&b, &sensor, &mut rng),
        );
        let truth = a.between(&b);
        let agree = |z: &Pose2| {
            scan_agreement(&sa, &sb, z, AGREEMENT_RADIUS, AGREEMENT_RANGE).expect("points")
        };
        let at_truth = agree(&truth);
        assert!(at_truth > 0.7, "agreement at the truth: {at_truth}");
        let turned = truth.compose(&Pose2::new(0.0, 0.0, 1f64.to_radians()));
        let shifted = truth.compose(&Pose2::new(0.05, 0.0, 0.0));
        for off in [turned, shifted] {
            assert!(
                agree(&off) < at_truth - 0.05,
                "{} vs {at_truth}",
                agree(&off)
            );
        }
        let mut log = LaserLog::new("two scans");
        for (k, scan) in [sa, sb].into_iter().enumerate() {
            log.scans.push(StampedScan {
                stamp: 10.0 + k as f64,
                scan,
                odom: None,
                laser_offset: Pose2::identity(),
                source_index: k,
            });
        }
        let closure = |measured: Pose2, reference_delta: Pose2| WrongClosure {
            reference_stamp: 10.0,
            current_stamp: 11.0,
            measured,
            reference_delta,
            ..WrongClosure::default()
        };
        let right = arbitrate(&log, &[closure(truth, turned), closure(truth, shifted)]);
        assert_eq!((right.judged, right.measurement_favoured), (2, 2));
        let wrong = arbitrate(&log, &[closure(turned, truth)]);
        assert_eq!((wrong.judged, wrong.reference_favoured), (1, 1));
        // a stamp with no scan is not judged
        let missing = WrongClosure {
            current_stamp: 12.0,
            ..closure(truth, turned)
        };
        assert_eq!(arbitrate(&log, &[missing]).judged, 0);
    }
}
