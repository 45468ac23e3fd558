//! tinySLAM / CoreSLAM logs (`.dat`, Mines ParisTech): one line per scan, a timestamp in
//! microseconds, 23 more header fields (the 3rd and 4th are the left and right wheel encoder
//! counts), then the ranges of a Hokuyo URG-04LX in millimetres (0: no return, counted among the invalid
//! beams), 683 steps of
//! 360°/1024 centred on the sensor's axis (about 240°).
//!
//! The log has wheel ticks but no robot geometry, so it yields scans and [`WheelTicks`], no
//! odometry poses: scan odometry turns the ticks into motion with a differential-drive model whose
//! wheel radius, axle length and encoder resolution the caller supplies.

use super::laser_log::{numbered_lines, LaserLog, LogOptions, StampedScan, WheelTicks};
use super::IoError;
use flatsam_factors::{LaserScan, Pose2};
use std::f64::consts::PI;

/// Header fields before the ranges.
pub const HEADER_FIELDS: usize = 24;
/// Angle between steps of the URG-04LX.
pub const STEP: f64 = 2.0 * PI / 1024.0;
/// The URG-04LX's range limits (metres).
pub const RANGE_MIN: f64 = 0.02;
pub const RANGE_MAX: f64 = 5.6;

/// Whether `text` looks like a tinySLAM log: a first line of integers and decimals, with more than
/// the header's fields.
pub fn is_tinyslam(text: &str) -> bool {
    text.lines()
        .find(|l| !l.trim().is_empty())
        .is_some_and(|l| {
            let toks: Vec<&str> = l.split_ascii_whitespace().collect();
            toks.len() > HEADER_FIELDS + 2
                && toks[0].parse::<u64>().is_ok()
                && toks.iter().all(|t| t.parse::<f64>().is_ok())
        })
}

/// Parse a tinySLAM log (unsorted; the caller finishes it).
pub(crate) fn parse_tinyslam(
    text: &str,
    file_name: &str,
    opts: &LogOptions,
) -> Result<LaserLog, IoError> {
    let mut log = LaserLog::new(file_name);
    for (line, raw, cut) in numbered_lines(text) {
        if raw.trim().is_empty() {
            continue;
        }
        match record(raw, line) {
            Ok((scan, ticks)) => {
                log.scans.push(scan);
                log.wheel_ticks.push(ticks);
            }
            Err(_) if cut => log.anomalies.truncated_lines += 1,
            Err(_) if opts.lenient => log.anomalies.skipped_lines += 1,
            Err(message) => {
                return Err(IoError::Parse {
                    file: file_name.to_string(),
                    line,
                    message,
                })
            }
        }
    }
    Ok(log)
}

fn record(raw: &str, line: usize) -> Result<(StampedScan, WheelTicks), String> {
    let toks: Vec<&str> = raw.split_ascii_whitespace().collect();
    if toks.len() <= HEADER_FIELDS + 1 {
        return Err(format!(
            "expected {HEADER_FIELDS} header fields and the ranges, got {} fields",
            toks.len()
        ));
    }
    let int = |k: usize, what: &str| {
        toks[k]
            .parse::<i64>()
            .map_err(|e| format!("field {} ({what}) is not an integer: {e}", k + 1))
    };
    if let Some((k, t)) = toks[..HEADER_FIELDS]
        .iter()
        .enumerate()
        .find(|(_, t)| t.parse::<f64>().is_err())
    {
        return Err(format!("header field {} is not a number: {t:?}", k + 1));
    }
    let stamp = int(0, "timestamp, µs")? as f64 * 1e-6;
    let (left, right) = (int(2, "left encoder")?, int(3, "right encoder")?);
    let ranges = toks[HEADER_FIELDS..]
        .iter()
        .enumerate()
        .map(|(k, t)| {
            t.parse::<f64>()
                .map(|mm| mm * 1e-3)
                .map_err(|e| format!("range {} is not a number: {e}", k + 1))
        })
        .collect::<Result<Vec<f64>, String>>()?;
    let n = ranges.len();
    let angle_min = -((n - 1) as f64) / 2.0 * STEP;
    let scan = LaserScan::try_uniform(angle_min, STEP, ranges, RANGE_MIN, RANGE_MAX)
        .map_err(|e| e.to_string())?;
    Ok((
        StampedScan {
            stamp,
            scan,
            odom: None,
            laser_offset: Pose2::identity(),
            source_index: line,
        },
        WheelTicks {
            stamp,
            left,
            right,
            source_index: line,
        },
    ))
}
