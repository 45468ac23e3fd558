//! The line plugin: extraction on simulated scans, the covariance against Monte Carlo,
//! association and merging on a hand-built sequence.

use flatsam_factors::lines::{
    compare, fit_line, line_difference, Incremental, LineExtractionParams, LineExtractor, LineMap,
    LineMapParams, LineSegment, Refusal, SplitAndMerge,
};
use flatsam_factors::nalgebra::{Matrix2, Vector2};
use flatsam_factors::scan_match::RangeBearingNoise;
use flatsam_factors::testing::scan::{Room, Sensor};
use flatsam_factors::testing::Rng;
use flatsam_factors::{LaserScan, Line2, Point2, Pose2};

/// A wall from `a` to `b` (world frame).
type Wall = (Point2, Point2);

/// A 361-beam, 180° scan from `pose` with the LMS noise times `noise` (0: exact).
fn scan(pose: &Pose2, walls: &[Wall], noise: f64, rng: &mut Rng) -> LaserScan {
    let lms = Sensor::lms();
    let sensor = Sensor {
        beams: 361,
        sigma_range: lms.sigma_range * noise,
        sigma_bearing: lms.sigma_bearing * noise,
        ..lms
    };
    Room {
        walls: walls.to_vec(),
    }
    .scan(pose, &sensor, rng)
}

fn p(x: f64, y: f64) -> Point2 {
    Point2::new(x, y)
}

/// Walls `truth` matched by extracted segments (same line within 2° and 5 cm at the truth's
/// middle, seen from the sensor).
fn matched(seg: &LineSegment, truth: &[Wall], pose: &Pose2) -> Option<usize> {
    truth.iter().position(|(a, b)| {
        let (a, b) = (pose.transform_to(a), pose.transform_to(b));
        let l = Line2::through(&a, &b).unwrap();
        let d = line_difference(&l, &seg.line);
        let mid = seg.midpoint();
        d.x.abs() < 2f64.to_radians() && l.signed_distance(&mid).abs() < 0.05
    })
}

fn extractors() -> Vec<Box<dyn LineExtractor>> {
    vec![
        Box::new(SplitAndMerge::default()),
        Box::new(Incremental::default()),
    ]
}

#[test]
fn a_corner_gives_two_lines_meeting_at_it() {
    let walls = [(p(4.0, -3.0), p(4.0, 2.0)), (p(4.0, 2.0), p(-1.0, 2.0))];
    let pose = Pose2::new(0.0, 0.0, 0.3);
    let s = scan(&pose, &walls, 0.0, &mut Rng::new(1));
    for x in extractors() {
        let segs = x.extract(&s);
        assert_eq!(segs.len(), 2, "{}: {segs:?}", x.name());
        for (seg, wall) in segs.iter().zip(&walls) {
            let want = Line2::through(&pose.transform_to(&wall.0), &pose.transform_to(&wall.1));
            let d = line_difference(&want.unwrap(), &seg.line);
            // exact readings: the line itself, but for the reading at the corner, on both walls
            assert!(d.x.abs() < 1e-3 && d.y.abs() < 3e-3, "{}: {d}", x.name());
        }
        // the two segments end within two reading spacings of the corner (the reading at the
        // corner goes to neither; one spacing on the wall seen at 63° incidence is 9 cm)
        let corner = pose.transform_to(&p(4.0, 2.0));
        for s in &segs {
            let d = s.endpoints().map(|q| (q - corner).norm());
            assert!(d[0].min(d[1]) < 0.2, "{}: {d:?}", x.name());
        }
    }
}

#[test]
fn a_gap_splits_one_line_into_two_segments() {
    // one wall line with a 1 m doorway, and an obstacle pillar far behind it
    let walls = [(p(3.0, -4.0), p(3.0, -0.5)), (p(3.0, 0.5), p(3.0, 4.0))];
    let pose = Pose2::identity();
    let s = scan(&pose, &walls, 1.0, &mut Rng::new(2));
    for x in extractors() {
        let segs = x.extract(&s);
        assert_eq!(segs.len(), 2, "{}: {segs:?}", x.name());
        for seg in &segs {
            assert!((seg.line.rho() - 3.0).abs() < 0.02 && seg.line.alpha().abs() < 0.01);
            assert!(
                seg.extent[0] >= 0.4 || seg.extent[1] <= -0.4,
                "{:?}",
                seg.extent
            );
        }
    }
}

#[test]
fn a_noisy_corridor_is_found_by_both_extractors() {
    // a corridor 2.4 m wide with a side opening, seen from several poses
    let walls = [
        (p(-10.0, 1.2), p(3.0, 1.2)),
        (p(4.5, 1.2), p(20.0, 1.2)),
        (p(-10.0, -1.2), p(20.0, -1.2)),
        (p(20.0, -1.2), p(20.0, 1.2)),
        (p(3.0, 1.2), p(3.0, 5.0)),
        (p(4.5, 1.2), p(4.5, 5.0)),
    ];
    let mut rng = Rng::new(3);
    for x in extractors() {
        let (mut found, mut visible, mut extracted, mut right) = (0, 0, 0, 0);
        for k in 0..20 {
            let pose = Pose2::new(
                -5.0 + k as f64 * 0.8,
                0.2 * (k as f64).sin(),
                0.1 * (k as f64).cos(),
            );
            let s = scan(&pose, &walls, 1.0, &mut rng);
            let segs = x.extract(&s);
            extracted += segs.len();
            right += segs
                .iter()
                .filter(|g| matched(g, &walls, &pose).is_some())
                .count();
            // visible walls: at least 0.5 m of them in front, within range (the two long ones
            // and the end wall always are)
            visible += 3;
            found += [0usize, 2, 3]
                .iter()
                .filter(|&&w| segs.iter().any(|g| matched(g, &walls, &pose) == Some(w)))
                .count();
        }
        let precision = right as f64 / extracted as f64;
        let recall = found as f64 / visible as f64;
        assert!(precision > 0.97, "{}: precision {precision}", x.name());
        assert!(recall > 0.9, "{}: recall {recall}", x.name());
    }
}

#[test]
fn the_line_covariance_agrees_with_monte_carlo() {
    // readings of one wall at several distances and incidences; NEES of (α, ρ) over trials
    let noise = RangeBearingNoise::default();
    let mut rng = Rng::new(4);
    for (dist, incidence) in [(1.5, 0.0), (4.0, 0.5), (8.0, 0.9), (3.0, 1.2)] {
        let truth = Line2::new(incidence, dist);
        let trials = 2000;
        let mut nees = 0.0;
        for _ in 0..trials {
            let (mut pts, mut covs) = (Vec::new(), Vec::new());
            for i in 0..40 {
                let along = (i as f64 - 20.0) * 0.05;
                let q =
                    truth.normal() * dist + Vector2::new(-incidence.sin(), incidence.cos()) * along;
                let (d, a) = (q.norm(), q.y.atan2(q.x));
                let (d, a) = (
                    d + noise.sigma_range * rng.normal(),
                    a + noise.sigma_bearing * rng.normal(),
                );
                pts.push(Point2::new(d * a.cos(), d * a.sin()));
                covs.push(noise.point_covariance(d, a));
            }
            let f = fit_line(&pts, &covs, 0.0).unwrap();
            let e = line_difference(&truth, &f.line);
            nees += e.dot(&(f.covariance.try_inverse().unwrap() * e));
        }
        let mean = nees / trials as f64;
        assert!(
            (mean - 2.0).abs() < 0.4,
            "d {dist} incidence {incidence}: NEES {mean}"
        );
    }
}

fn seg(line: Line2, extent: [f64; 2], sigma: f64) -> LineSegment {
    LineSegment {
        line,
        covariance: Matrix2::new(sigma * sigma * 0.1, 0.0, 0.0, sigma * sigma),
        extent,
        end_sigma: [0.05, 0.05],
        points: 30,
    }
}

#[test]
fn the_tests_refuse_what_they_should() {
    let p = LineMapParams::default();
    let a = seg(Line2::new(0.0, 3.0), [-1.0, 1.0], 0.02);
    assert!(compare(&a, &seg(Line2::new(0.005, 3.01), [0.5, 2.0], 0.02), &p).is_ok());
    let far = seg(Line2::new(0.0, 3.3), [-1.0, 1.0], 0.02);
    assert_eq!(compare(&a, &far, &p), Err(Refusal::Gate));
    let beyond = seg(Line2::new(0.0, 3.0), [2.0, 3.0], 0.02);
    assert_eq!(compare(&a, &beyond, &p), Err(Refusal::Overlap));
    let vague = seg(Line2::new(0.0, 3.0), [-1.0, 1.0], 2.0);
    assert_eq!(compare(&a, &vague, &p), Err(Refusal::Confidence));
}

#[test]
fn a_hand_built_sequence_confirms_associates_and_merges() {
    let params = LineMapParams {
        confirm: 2,
        ..LineMapParams::default()
    };
    let mut map = LineMap::try_new(params).unwrap();
    // the wall x = 3 (world), seen as the robot drives along y; the robot frame is the world's
    // shifted by the pose
    let wall = Line2::new(0.0, 3.0);
    let at = |y: f64, extent: [f64; 2]| {
        let pose = Pose2::new(0.0, y, 0.0);
        let local = seg(wall.transform_to(&pose), extent, 0.01);
        (pose, local)
    };
    let (x0, s0) = at(0.0, [-1.0, 1.0]);
    let ev = map.observe(0, &x0, &[s0]);
    assert!(ev.is_empty() && map.landmarks().is_empty());
    let (x1, s1) = at(0.5, [-1.0, 1.0]);
    let ev = map.observe(1, &x1, &[s1]);
    assert!(
        matches!(&ev[..], [flatsam_factors::lines::LineEvent::Confirmed { landmark: 0, observations }] if observations.len() == 2)
    );
    let (x2, s2) = at(1.0, [-1.0, 1.0]);
    let ev = map.observe(2, &x2, &[s2]);
    assert!(matches!(
        &ev[..],
        [flatsam_factors::lines::LineEvent::Observed {
            landmark: 0,
            segment: 0
        }]
    ));
    let l = &map.landmarks()[0];
    assert!(line_difference(&wall, &l.segment.line).norm() < 1e-6);
    assert!(
        (l.segment.extent[0] + 1.0).abs() < 1e-6 && (l.segment.extent[1] - 2.0).abs() < 1e-6,
        "{:?}",
        l.segment.extent
    );
    // a second landmark on the same wall, far along it, confirmed on its own ...
    let (x3, s3) = at(6.0, [-1.0, 1.0]);
    let (x4, s4) = at(6.2, [-1.0, 1.0]);
    map.observe(3, &x3, &[s3]);
    map.observe(4, &x4, &[s4]);
    assert_eq!(map.landmarks().len(), 2);
    // ... and the wall between seen at last: it joins one, which then merges with the other
    let (x5, s5) = at(3.5, [-2.0, 2.0]);
    let ev = map.observe(5, &x5, &[s5]);
    assert!(
        ev.iter().any(|e| matches!(
            e,
            flatsam_factors::lines::LineEvent::Merged {
                kept: 0,
                removed: 1
            }
        )),
        "{ev:?}"
    );
    assert_eq!(map.landmarks()[1].merged_into, Some(0));
    let e = map.landmarks()[0].segment.extent;
    assert!(
        (e[0] + 1.0).abs() < 1e-6 && (e[1] - 7.2).abs() < 1e-6,
        "{e:?}"
    );
    assert_eq!(map.counts().merged, 1);
    // a parallel wall 0.5 m behind never joins it
    let other = seg(Line2::new(0.0, 3.5), [-1.0, 1.0], 0.01);
    let ev = map.observe(6, &Pose2::identity(), &[other]);
    assert!(ev.is_empty());
    assert!(LineMap::try_new(LineMapParams {
        confirm: 0,
        ..LineMapParams::default()
    })
    .is_err());
    assert!(SplitAndMerge::try_new(LineExtractionParams {
        min_points: 1,
        ..LineExtractionParams::default()
    })
    .is_err());
}
