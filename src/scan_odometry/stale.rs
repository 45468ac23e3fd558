//! Stale odometry readings: a reading that repeats the one before it bit for bit, bridged by
//! interpolation between the fresh readings on either side.
//!
//! Wheel encoders never give the same 64-bit pose twice while the robot moves, so a reading
//! equal to the one before it is the old reading again: the driver sent nothing new and the
//! logger wrote down what it last had. Where the robot stands still that is also the truth, but
//! where the odometry stream stalls while the robot moves it is wrong, and the whole motion of
//! the stall arrives at once with the first fresh reading. The raw MIT-CSAIL log stalls three
//! times for 0.86 s (four scans) each, and then jumps by 49.7°, 7.6° and 85.5° between two scans
//! 0.21 s apart. Read as they are, those readings say that the robot stood still while its scans
//! turned by 20° a scan (the scan matches then disagree with the odometry's zero motion at
//! d² of 10⁴–10⁵ and are dropped), and that it then turned 85° in one scan.
//!
//! The readings of a run `i + 1 ..= j` that repeat reading `i` carry no news, so the odometry
//! there is what it is between two fresh readings, `p_i` at `t_i` and `p_{j+1}` at `t_{j+1}`:
//!
//! ```text
//! p_m = p_i · Exp(s_m Log(p_i⁻¹ p_{j+1})),   s_m = (t_m − t_i) / (t_{j+1} − t_i),   i < m ≤ j,
//! ```
//!
//! the constant-velocity path between them. Where the robot did stand still, the next fresh
//! reading is one reading's motion away, and the bridge moves the run by no more than that
//! motion: within the reading's own latency. A run at the end of the log has no fresh reading
//! after it and is held; a run whose stamps do not increase (`s_m` outside `[0, 1]`) is held
//! too.

use flatsam_factors::Pose2;

/// `readings[m] = (t_m, p_m)` in log order, each repeat of the reading before it replaced by the
/// bridge of the module notes. `None` readings are left alone and end a run.
pub(super) fn bridge_stale(readings: &mut [(f64, Option<Pose2>)]) {
    let mut i = 0;
    while i < readings.len() {
        let (ta, Some(a)) = readings[i] else {
            i += 1;
            continue;
        };
        let mut j = i;
        while readings.get(j + 1).is_some_and(|r| r.1 == Some(a)) {
            j += 1;
        }
        if let Some(&(tb, Some(b))) = readings.get(j + 1) {
            for r in &mut readings[i + 1..=j] {
                let s = (r.0 - ta) / (tb - ta);
                if (0.0..=1.0).contains(&s) {
                    r.1 = Some(a.interpolate(&b, s));
                }
            }
        }
        i = j + 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, y: f64, theta: f64) -> Option<Pose2> {
        Some(Pose2::new(x, y, theta))
    }

    #[test]
    fn a_stall_is_bridged_at_constant_velocity() {
        // fresh at t = 0 and t = 1, three repeats in between: a turn in place of 80°
        let a = pose(1.0, 2.0, 0.1);
        let b = pose(1.0, 2.0, 0.1 + 80f64.to_radians());
        let mut r = vec![(0.0, a), (0.25, a), (0.5, a), (0.75, a), (1.0, b)];
        bridge_stale(&mut r);
        for (k, (t, p)) in r.iter().enumerate() {
            let p = p.unwrap();
            let want = 0.1 + 80f64.to_radians() * t;
            assert!(
                (p.theta() - want).abs() < 1e-12,
                "reading {k}: {}",
                p.theta()
            );
            assert!((p.t.x - 1.0).abs() < 1e-12 && (p.t.y - 2.0).abs() < 1e-12);
        }
    }

    #[test]
    fn fresh_readings_and_unbridgeable_runs_are_kept() {
        let a = pose(0.0, 0.0, 0.0);
        let b = pose(1.0, 0.0, 0.0);
        // fresh readings only: untouched
        let mut fresh = vec![(0.0, a), (1.0, b), (2.0, pose(2.0, 0.0, 0.0))];
        let before = fresh.clone();
        bridge_stale(&mut fresh);
        assert_eq!(fresh, before);
        // a run at the end of the log, one broken by a missing reading, and one whose stamps go
        // back: held
        let mut end = vec![(0.0, b), (1.0, a), (2.0, a)];
        let mut broken = vec![(0.0, a), (1.0, a), (2.0, None), (3.0, b)];
        let mut back = vec![(0.0, a), (-1.0, a), (1.0, b)];
        for r in [&mut end, &mut broken, &mut back] {
            let before = r.clone();
            bridge_stale(r);
            assert_eq!(*r, before);
        }
    }

    #[test]
    fn a_stall_moves_each_repeat_along_the_straight_line() {
        let a = pose(0.0, 0.0, 0.0);
        let b = pose(0.9, 0.0, 0.0);
        let mut r = vec![(10.0, a), (10.1, a), (10.3, a), (10.9, b)];
        bridge_stale(&mut r);
        let x: Vec<f64> = r.iter().map(|p| p.1.unwrap().t.x).collect();
        for (got, want) in x.iter().zip([0.0, 0.1, 0.3, 0.9]) {
            assert!((got - want).abs() < 1e-12, "{x:?}");
        }
    }
}
