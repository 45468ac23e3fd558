//! A scan matcher written outside the crates, plugged into the factor and the scan-odometry
//! pipeline through the `ScanMatcher` trait.

mod common;
use common::laser::simulated_log;
use flatsam::scan_odometry::{scan_odometry_with, ScanOdometryParams};
use flatsam_factors::scan_match::{
    IcpParams, MatchResult, PointToLineIcp, PreparedScan, RangeBearingNoise, ScanMatchError,
    ScanMatchFactor, ScanMatcher, SurfaceParams,
};
use flatsam_factors::testing::check_factor_jacobians;
use flatsam_factors::testing::scan::{Rng, Room, Sensor};
use flatsam_factors::{Key, Pose2, Values};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Point-to-line ICP from several starting headings, keeping the result that pairs the most
/// points (then the lowest cost): a brute-force answer to a poor initial rotation.
struct MultiStart {
    icp: PointToLineIcp,
    offsets: Vec<f64>,
    calls: AtomicUsize,
}

impl MultiStart {
    fn new() -> Self {
        let mut p = IcpParams::default();
        // the built-in histogram search off: the starts do its job here
        p.matching.rotation_search = 0.0;
        MultiStart {
            icp: PointToLineIcp::try_new(p).unwrap(),
            offsets: vec![0.0, -0.4, 0.4],
            calls: AtomicUsize::new(0),
        }
    }
}

impl ScanMatcher for MultiStart {
    fn match_scans(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        initial: &Pose2,
    ) -> Result<MatchResult, ScanMatchError> {
        self.calls.fetch_add(1, Ordering::Relaxed);
        let mut best: Option<MatchResult> = None;
        let mut last_err = None;
        for &o in &self.offsets {
            let start = initial.compose(&Pose2::new(0.0, 0.0, o));
            match self.icp.match_scans(reference, current, &start) {
                Ok(r) => {
                    let better = best.as_ref().is_none_or(|b| {
                        (r.correspondences, -r.cost) > (b.correspondences, -b.cost)
                    });
                    if better {
                        best = Some(r);
                    }
                }
                Err(e) => last_err = Some(e),
            }
        }
        best.ok_or_else(|| last_err.expect("at least one start"))
    }
}

fn prepare(scan: &flatsam_factors::LaserScan) -> PreparedScan {
    PreparedScan::try_new(
        scan,
        &RangeBearingNoise::default(),
        &SurfaceParams::default(),
        20,
    )
    .unwrap()
}

#[test]
fn a_custom_matcher_recovers_a_poor_rotation_guess_and_feeds_a_factor() {
    let room = Room::office();
    let mut rng = Rng::new(8);
    let a = Pose2::new(-1.0, 0.5, 0.2);
    let b = a.compose(&Pose2::new(0.3, 0.1, 0.45));
    let truth = a.between(&b);
    let sensor = Sensor::lms();
    let (pa, pb) = (
        prepare(&room.scan(&a, &sensor, &mut rng)),
        prepare(&room.scan(&b, &sensor, &mut rng)),
    );
    let m = MultiStart::new();
    // Started 0.45 rad off in heading: one of the starts lands in the basin.
    let r = m.match_scans(&pa, &pb, &Pose2::identity()).unwrap();
    let e = truth.inverse().compose(&r.delta).log();
    assert!(e.xy().norm() < 0.02 && e.z.abs() < 0.01, "error {e:?}");
    // The result makes a factor like any built-in match.
    let f = ScanMatchFactor::try_new(Key::pose(0), Key::pose(1), &r).unwrap();
    let mut v = Values::new();
    v.insert(Key::pose(0), a).unwrap();
    v.insert(Key::pose(1), b).unwrap();
    check_factor_jacobians(&f, &v, 1e-6).unwrap();
}

#[test]
fn scan_odometry_runs_a_custom_matcher() {
    let (log, truth) = simulated_log();
    let m = MultiStart::new();
    let params = ScanOdometryParams {
        extra_neighbors: 2,
        ..ScanOdometryParams::default()
    };
    let so = scan_odometry_with(&log, &params, &m, "multi-start").unwrap();
    assert_eq!(so.matcher, "multi-start");
    // every consecutive pair and up to two earlier keyframes per keyframe went through it
    let n = so.links.len();
    assert_eq!(m.calls.load(Ordering::Relaxed), n + (n - 1) + (n - 2));
    assert_eq!(so.failed_matches(), 0);
    let last = so.keyframes.last().unwrap();
    let first = &so.keyframes[0];
    let drift = truth[first.scan]
        .between(&truth[last.scan])
        .inverse()
        .compose(&first.pose.between(&last.pose));
    assert!(drift.t.norm() < 0.2, "end-to-end drift {:?}", drift);
}
