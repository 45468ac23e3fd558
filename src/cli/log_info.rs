//! `flatsam log-info`: what a laser log holds.

use crate::*;
use flatsam::io::{read_laser_log, LaserLog, LogOptions};

/// Exit code for input that cannot be read.
const BAD_INPUT: u8 = 2;

pub(crate) fn log_info(a: LogInfoArgs) -> ExitCode {
    let opts = LogOptions { lenient: a.lenient };
    match read_laser_log(&a.log, &opts) {
        Ok(log) => {
            report(&a, &log);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(BAD_INPUT)
        }
    }
}

fn min_max(it: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    it.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

fn report(a: &LogInfoArgs, log: &LaserLog) {
    let beams = min_max(log.scans.iter().map(|s| s.scan.len() as f64));
    let range_max = min_max(log.scans.iter().map(|s| s.scan.range_max()));
    let (total, valid) = (log.total_beams(), log.valid_beams());
    let fov_deg = log.field_of_view().map(f64::to_degrees);
    let res_deg = log.angular_resolution().map(f64::to_degrees);
    let with_odom = log.scans_with_odometry();
    let first = log
        .scans
        .first()
        .map(|s| s.stamp)
        .or(log.odometry.first().map(|o| o.stamp));
    if a.json {
        let anomalies: BTreeMap<&str, usize> = log.anomalies.counts().into_iter().collect();
        println!(
            "{}",
            json!({
                "input": a.log.display().to_string(),
                "scans": log.scans.len(),
                "beams_per_scan": beams.map(|b| json!({"min": b.0 as usize, "max": b.1 as usize})),
                "total_beams": total,
                "valid_beams": valid,
                "field_of_view_deg": fov_deg,
                "angular_resolution_deg": res_deg,
                "range_max": range_max.map(|r| json!({"min": r.0, "max": r.1})),
                "first_stamp": first,
                "duration_s": log.duration(),
                "scan_rate_hz": log.scan_rate(),
                "has_odometry": log.has_odometry(),
                "odometry_records": log.odometry.len(),
                "scans_with_odometry": with_odom,
                "wheel_tick_records": log.wheel_ticks.len(),
                "synthetic_stamps": log.synthetic_stamps,
                "anomalies": anomalies,
                "other_records": log.other_records,
            })
        );
        return;
    }
    println!("input            {}", a.log.display());
    println!("scans            {}", log.scans.len());
    match beams {
        Some((lo, hi)) if lo == hi => println!("beams per scan   {lo}"),
        Some((lo, hi)) => println!("beams per scan   {lo} to {hi}"),
        None => println!("beams per scan   -"),
    }
    let pct = if total > 0 {
        100.0 * valid as f64 / total as f64
    } else {
        0.0
    };
    println!("beams            {total} total, {valid} valid ({pct:.1}%)");
    if let (Some(f), Some(r)) = (fov_deg, res_deg) {
        println!("field of view    {f:.2} deg, resolution {r:.3} deg");
    }
    match range_max {
        Some((lo, hi)) if lo == hi => println!("range max        {lo} m"),
        Some((lo, hi)) => println!("range max        {lo} to {hi} m"),
        None => {}
    }
    if let Some(t) = first {
        println!("first stamp      {t:.6} s");
    }
    if log.synthetic_stamps {
        println!("duration         - (the log has no timestamps: stamps are record numbers)");
    } else {
        println!("duration         {:.3} s", log.duration());
        println!("scan rate        {:.3} Hz", log.scan_rate());
    }
    if log.has_odometry() {
        println!(
            "odometry         yes: {} odometry records, {with_odom} scans carry an odometry pose",
            log.odometry.len()
        );
    } else if !log.wheel_ticks.is_empty() {
        println!(
            "odometry         wheel encoder counts only ({} records; scan-odometry needs the robot's geometry)",
            log.wheel_ticks.len()
        );
    } else {
        println!("odometry         none");
    }
    println!("anomalies");
    for (name, n) in log.anomalies.counts() {
        println!("  {:<22} {n}", name.replace('_', " "));
    }
    for (tag, n) in log.other_records.iter().take(20) {
        println!("other records    {n} {tag}");
    }
    if log.other_records.len() > 20 {
        println!(
            "other records    … and {} more kinds",
            log.other_records.len() - 20
        );
    }
}
