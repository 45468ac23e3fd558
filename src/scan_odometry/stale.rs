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
//!
//! The position can stall alone, while the heading is still read: raw MIT-CSAIL repeats the
//! position of scans 554, 1290 and 1599 for one or two readings as the robot drives at 1–1.5 m/s,
//! and then jumps 0.66–0.83 m in 0.21 s. A turn in place repeats the position bit for bit too,
//! and that repeat is the truth, so a run of repeated positions is bridged only when the step
//! after it catches up with a stall. At the robot's speed `v` (the fastest step within one run's
//! span before the run and after it), a stall's step covers the whole span,
//! `v (t_{j+1} − t_i)`, and a real stop's only the last interval, `v (t_{j+1} − t_j)`; the step
//! `Δ` is read as the one it is nearer to in ratio, a stall when
//! `|Δ|² > v² (t_{j+1} − t_i)(t_{j+1} − t_j)`. A stalled position is then moved along the
//! chord, `x_m = x_i + s_m (x_{j+1} − x_i)`, and its heading, fresh, is kept. On MIT-CSAIL
//! that bridges those three runs; on ACES and Intel, whose robots turn in place, 2 and 138
//! runs whose steps after are at most 1 and 6 mm; on the logs rebuilt from corrected logs (a
//! scan a metre, turns in place between), none.

use flatsam_factors::Pose2;

/// `readings[m] = (t_m, p_m)` in log order, each repeat of the reading before it replaced by the
/// bridge of the module notes, then each repeat of the translation alone moved along the chord.
/// `None` readings are left alone and end a run.
pub(super) fn bridge_stale(readings: &mut [(f64, Option<Pose2>)]) {
    bridge_runs(
        readings,
        |a, b| a == b,
        |_, _, _| true,
        |a, b, _, s| a.interpolate(b, s),
    );
    bridge_runs(
        readings,
        |a, b| a.t == b.t,
        catches_up,
        |a, b, p, s| {
            let d = b.t - a.t;
            Pose2::new(a.t.x + s * d.x, a.t.y + s * d.y, p.theta())
        },
    );
}

/// Each maximal run `i + 1 ..= j` of readings `same` as reading `i`, with a fresh reading `j + 1`
/// after it and `stale(readings, i, j)`, set to `bridge(p_i, p_{j+1}, p_m, s_m)`.
fn bridge_runs(
    readings: &mut [(f64, Option<Pose2>)],
    same: impl Fn(&Pose2, &Pose2) -> bool,
    stale: impl Fn(&[(f64, Option<Pose2>)], usize, usize) -> bool,
    bridge: impl Fn(&Pose2, &Pose2, &Pose2, f64) -> Pose2,
) {
    let mut i = 0;
    while i < readings.len() {
        let (ta, Some(a)) = readings[i] else {
            i += 1;
            continue;
        };
        let mut j = i;
        while readings
            .get(j + 1)
            .is_some_and(|r| r.1.is_some_and(|p| same(&a, &p)))
        {
            j += 1;
        }
        let fresh = readings.get(j + 1).and_then(|r| Some((r.0, r.1?)));
        if let Some((tb, b)) = fresh.filter(|_| j > i && stale(readings, i, j)) {
            for r in &mut readings[i + 1..=j] {
                let s = (r.0 - ta) / (tb - ta);
                if let (true, Some(p)) = ((0.0..=1.0).contains(&s), r.1) {
                    r.1 = Some(bridge(&a, &b, &p, s));
                }
            }
        }
        i = j + 1;
    }
}

/// Whether the translation of the fresh reading `j + 1` after the run `i + 1 ..= j` catches up
/// with a stall: its step from `p_j` is nearer (in ratio) to what the robot's speed `v` covers
/// over the whole run, `v (t_{j+1} − t_i)`, than over the last interval alone,
/// `v (t_{j+1} − t_j)`, i.e. `|Δ|² > v² (t_{j+1} − t_i)(t_{j+1} − t_j)`. The speed is the
/// fastest step within one run's span `t_{j+1} − t_i` before the run and after the reading (the
/// step next to each at least); without either the run is held.
fn catches_up(readings: &[(f64, Option<Pose2>)], i: usize, j: usize) -> bool {
    let speed = |k: usize| -> Option<f64> {
        let (ta, Some(a)) = *readings.get(k)? else {
            return None;
        };
        let (tb, Some(b)) = *readings.get(k + 1)? else {
            return None;
        };
        (tb > ta).then(|| (b.t - a.t).norm() / (tb - ta))
    };
    let (ti, tj, tb) = (readings[i].0, readings[j].0, readings[j + 1].0);
    let (Some(a), Some(b)) = (readings[i].1, readings[j + 1].1) else {
        return false;
    };
    let span = tb - ti;
    let before = (0..i)
        .rev()
        .take_while(|&k| k + 1 == i || readings[k].0 >= ti - span)
        .map_while(speed);
    let after = (j + 1..readings.len())
        .take_while(|&k| k == j + 1 || readings.get(k + 1).is_some_and(|r| r.0 <= tb + span))
        .map_while(speed);
    let Some(v) = before.chain(after).reduce(f64::max) else {
        return false;
    };
    tb > tj && (b.t - a.t).norm_squared() > v * v * span * (tb - tj)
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

    #[test]
    fn a_stalled_translation_is_moved_along_the_chord_and_its_headings_kept() {
        // the heading is read, the position is not: 1599–1600 of raw MIT-CSAIL, in miniature
        // the robot drives at 0.72 m/s before the stall; the step after it covers the whole run
        let a = pose(1.0, 2.0, 1.0);
        let b = pose(1.4, 2.6, 0.7);
        let mut r = vec![
            (-0.25, pose(0.9, 1.85, 1.1)),
            (0.0, a),
            (0.25, pose(1.0, 2.0, 0.9)),
            (0.5, pose(1.0, 2.0, 0.8)),
            (1.0, b),
        ];
        bridge_stale(&mut r);
        let want = [
            (1.0, 2.0, 1.0),
            (1.1, 2.15, 0.9),
            (1.2, 2.3, 0.8),
            (1.4, 2.6, 0.7),
        ];
        for ((_, p), (x, y, th)) in r[1..].iter().zip(want) {
            let p = p.unwrap();
            assert!(
                (p.t.x - x).abs() < 1e-12 && (p.t.y - y).abs() < 1e-12,
                "{p:?} against ({x}, {y})"
            );
            assert!((p.theta() - th).abs() < 1e-12, "{p:?}");
        }
    }

    #[test]
    fn a_turn_in_place_is_not_a_stall() {
        // a turn in place, then the robot drives off at the speed of its first step (10 cm/s),
        // or steps a metre at the metre a second it drove before (a log of one scan a metre)
        let mut slow: Vec<_> = (0..10)
            .map(|k| (0.1 * k as f64, pose(1.0, 2.0, 0.1 * k as f64)))
            .collect();
        slow.extend([(1.0, pose(1.01, 2.0, 1.0)), (1.1, pose(1.02, 2.0, 1.0))]);
        let sparse = vec![
            (0.0, pose(0.0, 2.0, 0.0)),
            (1.0, pose(1.0, 2.0, 0.0)),
            (2.0, pose(1.0, 2.0, 0.5)),
            (3.0, pose(1.0, 2.0, 1.0)),
            (4.0, pose(1.5, 2.8, 1.0)),
        ];
        for r in [slow, sparse] {
            let mut bridged = r.clone();
            bridge_stale(&mut bridged);
            assert_eq!(bridged, r);
        }
    }
}
