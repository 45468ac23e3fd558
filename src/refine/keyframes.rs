//! Refinement inside `slam`: the keyframes after the final solve, and the maps before and after.

use super::crisp::{map_points, wall_thickness, WallThickness, RADIUS};
use super::{refine, RefineError, RefineParams, RefineReport};
use crate::io::LaserLog;
use crate::keyframes::KeyframeGraph;
use crate::keys::pose_key;
use crate::map::{MapParams, OccupancyGrid};
use crate::scan_odometry::ScanOdometry;
use flatsam_factors::{LaserScan, Pose2, Values};

/// How crisp one map is.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Crispness {
    /// The walls' thickness ([`super::crisp`]).
    pub walls: WallThickness,
    /// The occupancy grid's entropy (bits, [`OccupancyGrid::entropy`]).
    pub entropy_bits: f64,
    /// Its observed cells.
    pub observed_cells: usize,
}

/// The refinement's account, with the map's crispness before and after it.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct RefinementReport {
    /// What the refinement did.
    #[serde(flatten)]
    pub refine: RefineReport,
    /// The map from the final solve's poses and the measured ranges.
    pub before: Crispness,
    /// The map from the refined poses and ranges.
    pub after: Crispness,
}

/// `scan` with `ranges` (one per beam).
fn with_ranges(scan: &LaserScan, ranges: &[f64]) -> LaserScan {
    LaserScan::try_new(
        scan.angles().to_vec(),
        ranges.to_vec(),
        scan.range_min(),
        scan.range_max(),
    )
    .unwrap_or_else(|_| scan.clone())
}

/// The crispness of the map of `scans` seen by sensors at `sensors`.
pub fn crispness(sensors: &[Pose2], scans: &[&LaserScan], map: &MapParams) -> Crispness {
    let pairs = || sensors.iter().copied().zip(scans.iter().copied());
    let walls = wall_thickness(&map_points(pairs(), map.max_range), RADIUS);
    let (entropy_bits, observed_cells) = OccupancyGrid::build(pairs(), map).entropy();
    Crispness {
        walls,
        entropy_bits,
        observed_cells,
    }
}

/// Refine the keyframes of a `slam` run whose final solve gave `values`: the refined poses go
/// into `values` and `graph`; returns them, the keyframes' refined scans and the account.
pub fn refine_slam(
    log: &LaserLog,
    front: &ScanOdometry,
    graph: &mut KeyframeGraph,
    mut values: Values,
    map: &MapParams,
    params: &RefineParams,
) -> Result<(Values, Vec<LaserScan>, RefinementReport), RefineError> {
    let kf = &front.keyframes;
    let laser = kf
        .first()
        .map_or(Pose2::identity(), |k| log.scans[k.scan].laser_offset);
    if kf
        .iter()
        .any(|k| log.scans[k.scan].laser_offset.local(&laser).norm() > 1e-9)
    {
        return Err(RefineError::Invalid(
            "the laser's mounting changes along the log".into(),
        ));
    }
    let scans: Vec<&LaserScan> = kf.iter().map(|k| &log.scans[k.scan].scan).collect();
    let poses: Vec<Pose2> = (0..kf.len())
        .map(|k| {
            values
                .get::<Pose2>(pose_key(k as u64))
                .copied()
                .unwrap_or(kf[k].pose)
        })
        .collect();
    let sensors = |p: &[Pose2]| p.iter().map(|x| x.compose(&laser)).collect::<Vec<_>>();
    let before = crispness(&sensors(&poses), &scans, map);
    let out = refine(&scans, &laser, &poses, &graph.edges, params)?;
    let refined: Vec<LaserScan> = scans
        .iter()
        .zip(&out.ranges)
        .map(|(s, r)| with_ranges(s, r))
        .collect();
    let refined_refs: Vec<&LaserScan> = refined.iter().collect();
    let after = crispness(&sensors(&out.poses), &refined_refs, map);
    for (k, p) in out.poses.iter().enumerate() {
        values.set(pose_key(k as u64), *p);
    }
    graph.set_values(&values);
    Ok((
        values,
        refined,
        RefinementReport {
            refine: out.report,
            before,
            after,
        },
    ))
}
