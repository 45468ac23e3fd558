//! CARMEN text out: scans with the poses a SLAM run gives them, as `ROBOTLASER1` records (which
//! carry the beams' angles, so any scan, from any log format, is written without loss), readable
//! by flatsam's own reader ([`super::carmen`]) and by the CARMEN tools.

use flatsam_factors::{LaserScan, Pose2};
use std::io::Write;

/// One scan to write: when, the ranges, the robot's pose and the sensor's mounting on it.
pub struct CarmenScan<'a> {
    /// Seconds (written as the record's `ipc_timestamp` and `logger_timestamp`).
    pub stamp: f64,
    /// The scan; its bearings must be evenly spaced.
    pub scan: &'a LaserScan,
    /// The robot's pose (written as `robot_x robot_y robot_θ`).
    pub robot: Pose2,
    /// The sensor's pose on the robot (the record's laser pose is `robot · laser_offset`).
    pub laser_offset: Pose2,
}

impl<'a> CarmenScan<'a> {
    /// A log's scan as it was recorded: its stamp, ranges and mounting, and the odometry pose
    /// its record carries (the identity when it carries none).
    pub fn recorded(s: &'a crate::io::StampedScan) -> CarmenScan<'a> {
        CarmenScan {
            stamp: s.stamp,
            scan: &s.scan,
            robot: s.odom.unwrap_or_default(),
            laser_offset: s.laser_offset,
        }
    }
}

/// Write `scans` as `ROBOTLASER1` records, after a `#` header line naming `what`. Ranges at or
/// beyond the scan's maximum are written as they are: a reader takes them as no return. Fails
/// (`InvalidInput`) on a scan whose bearings are not evenly spaced.
pub fn write_carmen<'a>(
    w: &mut dyn Write,
    what: &str,
    scans: impl IntoIterator<Item = CarmenScan<'a>>,
) -> std::io::Result<()> {
    writeln!(w, "# {what}")?;
    writeln!(
        w,
        "# ROBOTLASER1 laser_type start_angle fov angular_res max_range accuracy remission_mode n ranges... 0 laser_x laser_y laser_theta robot_x robot_y robot_theta tv rv forward_safety side_safety turn_axis ipc_timestamp ipc_hostname logger_timestamp"
    )?;
    for (k, s) in scans.into_iter().enumerate() {
        let a = s.scan.angles();
        let n = a.len();
        let res = if n > 1 {
            (a[n - 1] - a[0]) / (n - 1) as f64
        } else {
            0.0
        };
        let even = a
            .windows(2)
            .all(|p| ((p[1] - p[0]) - res).abs() <= 1e-9 * (1.0 + res.abs()));
        if !even {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("scan {k}: its bearings are not evenly spaced, which CARMEN cannot write"),
            ));
        }
        let fov = res * n as f64;
        let laser = s.robot.compose(&s.laser_offset);
        write!(
            w,
            "ROBOTLASER1 0 {} {} {} {} 0 0 {n}",
            a.first().copied().unwrap_or(0.0),
            fov,
            res,
            s.scan.range_max()
        )?;
        for r in s.scan.ranges() {
            write!(w, " {r:.5}")?;
        }
        writeln!(
            w,
            " 0 {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} 0 0 0 0 0 {:.6} flatsam {:.6}",
            laser.x(),
            laser.y(),
            laser.theta(),
            s.robot.x(),
            s.robot.y(),
            s.robot.theta(),
            s.stamp,
            s.stamp
        )?;
    }
    Ok(())
}
