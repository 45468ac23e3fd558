//! Raw logs rebuilt from corrected logs, so that logs published only in corrected form can be
//! mapped from their scans and odometry, and scored against their corrected poses.
//!
//! A corrected CARMEN log (Stachniss' "corrected logs") keeps a subset of a raw log's scans, sets
//! each laser record's poses to the SLAM-corrected pose `c_i`, and keeps the wheel odometry as
//! `ODOM` records re-anchored at every scan: right after scan `i` an `ODOM` record (stamped 0)
//! sets the chain to `c_i`, and the records up to scan `i + 1` carry on from there by the wheels'
//! own increments. The last of them, `o_i`, is where the wheels alone would put the robot at scan
//! `i + 1` starting from `c_i`, so the raw odometry increment between the two scans is
//!
//! ```text
//! u_i = c_i⁻¹ o_i          (the identity when no ODOM record but the anchor lies between them)
//! ```
//!
//! and the rebuilt log chains them, `x_0 = c_0`, `x_{i+1} = x_i u_i`, each scan carrying `x_i` as
//! its odometry pose and no odometry stream beside (the records' own poses serve). Nothing of the
//! corrected poses is left in it but the first. Corrected logs' stamps are often unusable (zero,
//! printed with six significant digits, running backwards): they are kept when they increase
//! strictly in file order, and replaced by the scan's index (one second per scan) otherwise.

use crate::io::{LaserLog, StampedScan};
use flatsam_factors::Pose2;

/// A raw log rebuilt from a corrected one.
#[derive(Clone, Debug)]
pub struct Rebuilt {
    /// The scans, each with the wheel odometry chained to it.
    pub log: LaserLog,
    /// The stamps are the scans' indices (the corrected log's did not increase).
    pub indexed_stamps: bool,
    /// Consecutive scans with no `ODOM` record between them but the anchor (no wheel motion
    /// recorded): their increment is taken as the
    /// identity (a log without wheel odometry, such as Örebro's, rebuilds into one that stands
    /// still).
    pub missing_increments: usize,
}

/// A raw log rebuilt from `corrected` (see the module notes).
pub fn raw_from_corrected(corrected: &LaserLog) -> Rebuilt {
    let mut scans: Vec<&StampedScan> = corrected.scans.iter().collect();
    scans.sort_by_key(|s| s.source_index);
    let mut odometry: Vec<(usize, Pose2)> = corrected
        .odometry
        .iter()
        .map(|o| (o.source_index, o.pose))
        .collect();
    odometry.sort_by_key(|o| o.0);
    let increasing = scans.windows(2).all(|w| w[1].stamp > w[0].stamp);
    let mut out = LaserLog::new(&corrected.source);
    let mut x = scans.first().and_then(|s| s.odom).unwrap_or_default();
    let mut missing_increments = 0;
    for (i, s) in scans.iter().enumerate() {
        if i > 0 {
            let prev = scans[i - 1];
            // the ODOM records between the two scans; the wheels moved the chain from the
            // anchor when one of them is not the anchor itself
            let begin = odometry.partition_point(|o| o.0 <= prev.source_index);
            let end = odometry.partition_point(|o| o.0 < s.source_index);
            let between = &odometry[begin..end.max(begin)];
            let c = prev.odom.unwrap_or_default();
            let moved = between.iter().any(|(_, o)| {
                let d = c.between(o);
                d.t.norm() > 1e-9 || d.theta().abs() > 1e-9
            });
            match (moved, between.last()) {
                (true, Some((_, o))) => x = x.compose(&c.between(o)),
                _ => missing_increments += 1,
            }
        }
        out.scans.push(StampedScan {
            stamp: if increasing { s.stamp } else { i as f64 },
            odom: Some(x),
            ..(*s).clone()
        });
    }
    out.synthetic_stamps = !increasing || corrected.synthetic_stamps;
    Rebuilt {
        log: out,
        indexed_stamps: !increasing,
        missing_increments,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::StampedOdometry;
    use flatsam_factors::LaserScan;

    #[test]
    fn the_increments_are_the_wheels_and_the_corrected_poses_are_gone() {
        // the robot's true path, the wheels' (a drifting copy) and the corrected poses (the
        // truth, as a SLAM result would be)
        let truth: Vec<Pose2> = (0..6)
            .map(|i| Pose2::new(0.5 * i as f64, 0.1 * (i * i) as f64, 0.3 * i as f64))
            .collect();
        let wheel = |a: &Pose2, b: &Pose2| {
            let d = a.between(b);
            Pose2::new(1.05 * d.x(), d.y() + 0.01, d.theta() * 1.02)
        };
        let scan =
            LaserScan::try_new(vec![-1.0, -0.5, 0.0, 0.5, 1.0], vec![1.0; 5], 0.0, 10.0).unwrap();
        let mut log = LaserLog::new("corrected");
        let mut line = 0;
        for (i, c) in truth.iter().enumerate() {
            line += 1;
            log.scans.push(StampedScan {
                stamp: 0.0,
                scan: scan.clone(),
                odom: Some(*c),
                laser_offset: Pose2::identity(),
                source_index: line,
            });
            // the anchor, then the wheels' way to the next scan in two records
            let mut push = |pose: Pose2, line: usize| {
                log.odometry.push(StampedOdometry {
                    stamp: 0.0,
                    pose,
                    velocity: None,
                    source_index: line,
                })
            };
            line += 1;
            push(*c, line);
            if let Some(next) = truth.get(i + 1) {
                let u = wheel(c, next);
                let half = Pose2::new(0.5 * u.x(), 0.5 * u.y(), 0.5 * u.theta());
                line += 1;
                push(c.compose(&half), line);
                line += 1;
                push(c.compose(&u), line);
            }
        }
        // a last scan with nothing but the anchor before it: no wheel odometry
        log.scans.push(StampedScan {
            stamp: 0.0,
            scan: scan.clone(),
            odom: Some(truth[4]),
            laser_offset: Pose2::identity(),
            source_index: line + 1,
        });
        let rebuilt = raw_from_corrected(&log);
        assert!(rebuilt.indexed_stamps, "stamps all 0: replaced by indices");
        assert_eq!(rebuilt.missing_increments, 1);
        let raw = rebuilt.log;
        assert!(raw.synthetic_stamps);
        assert_eq!(raw.scans.len(), 7);
        assert_eq!(raw.scans[6].odom, raw.scans[5].odom);
        assert!(raw.odometry.is_empty());
        for i in 1..6 {
            let (a, b) = (raw.scans[i - 1].odom.unwrap(), raw.scans[i].odom.unwrap());
            let d = wheel(&truth[i - 1], &truth[i]).between(&a.between(&b));
            assert!(d.t.norm() < 1e-12 && d.theta().abs() < 1e-12, "{i}: {d:?}");
            assert_eq!(raw.scans[i].stamp, i as f64);
        }
        // the wheels drift: the rebuilt chain leaves the corrected poses behind
        let last = truth[5].between(&raw.scans[5].odom.unwrap());
        assert!(last.t.norm() > 0.1, "{last:?}");
    }
}
