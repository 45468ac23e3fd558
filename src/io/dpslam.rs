//! DP-SLAM logs (Eliazar & Parr's sample format): an `Odometry x y θ` line before each
//! `Laser n r_1 … r_n` line, ranges in metres over 180° from −90°, no timestamps.
//!
//! Without time in the file, the scans are stamped with their record number (seconds), which keeps
//! them in order; [`LaserLog::synthetic_stamps`] says so. A SICK in its 8 m mode reports "no
//! return" as 8.191 m (8191 mm, its largest code): readings at or above [`NO_RETURN`] are
//! marked invalid.

use super::laser_log::{numbered_lines, LaserLog, LogOptions, StampedOdometry, StampedScan};
use super::IoError;
use flatsam_factors::{LaserScan, Pose2};
use std::f64::consts::PI;

/// Readings at or beyond this (metres) are "no return".
pub const NO_RETURN: f64 = 8.19;

/// Whether `text` looks like a DP-SLAM log (its first record is `Odometry` or `Laser`).
pub fn is_dpslam(text: &str) -> bool {
    text.lines()
        .map(str::trim_start)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .is_some_and(|l| l.starts_with("Odometry ") || l.starts_with("Laser "))
}

/// Parse a DP-SLAM log (unsorted; the caller finishes it).
pub(crate) fn parse_dpslam(
    text: &str,
    file_name: &str,
    opts: &LogOptions,
) -> Result<LaserLog, IoError> {
    let mut log = LaserLog::new(file_name);
    log.synthetic_stamps = true;
    let err = |line: usize, message: String| IoError::Parse {
        file: file_name.to_string(),
        line,
        message,
    };
    let mut odom: Option<Pose2> = None;
    for (line, raw, cut) in numbered_lines(text) {
        let toks: Vec<&str> = raw.split_ascii_whitespace().collect();
        let Some(&tag) = toks.first() else { continue };
        if tag.starts_with('#') {
            continue;
        }
        let nums: Result<Vec<f64>, _> = toks[1..].iter().map(|t| t.parse::<f64>()).collect();
        let parsed: Result<(), String> = match (tag, nums) {
            (_, Err(e)) => Err(format!("{tag}: a field is not a number ({e})")),
            ("Odometry", Ok(v)) => {
                if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
                    Err(format!(
                        "Odometry: expected 3 finite numbers x y θ, got {}",
                        v.len()
                    ))
                } else {
                    let p = Pose2::new(v[0], v[1], v[2]);
                    log.odometry.push(StampedOdometry {
                        stamp: log.scans.len() as f64,
                        pose: p,
                        velocity: None,
                        source_index: line,
                    });
                    odom = Some(p);
                    Ok(())
                }
            }
            ("Laser", Ok(v)) => {
                let n = v.first().copied().unwrap_or(-1.0);
                if !(n >= 2.0 && n.fract() == 0.0) || v.len() != n as usize + 1 {
                    Err(format!(
                        "Laser: the count {n} does not match the {} readings that follow",
                        v.len().saturating_sub(1)
                    ))
                } else {
                    let n = n as usize;
                    let step = PI / (n - 1) as f64;
                    let scan =
                        LaserScan::try_uniform(-PI / 2.0, step, v[1..].to_vec(), 0.0, NO_RETURN)
                            .map_err(|e| e.to_string());
                    scan.map(|scan| {
                        log.scans.push(StampedScan {
                            stamp: log.scans.len() as f64,
                            scan,
                            odom,
                            laser_offset: Pose2::identity(),
                            source_index: line,
                        })
                    })
                }
            }
            (other, Ok(_)) => {
                *log.other_records.entry(other.to_string()).or_insert(0) += 1;
                Ok(())
            }
        };
        if let Err(message) = parsed {
            if cut {
                log.anomalies.truncated_lines += 1;
            } else if opts.lenient {
                log.anomalies.skipped_lines += 1;
            } else {
                return Err(err(line, message));
            }
        }
    }
    Ok(log)
}
