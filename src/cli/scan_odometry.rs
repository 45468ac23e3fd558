//! `flatsam scan-odometry`: a laser log into a keyframe pose graph.

use crate::*;
use flatsam::eval::read_relations;
use flatsam::io::{read_laser_log, LogOptions};
use flatsam::scan_odometry::{scan_odometry as run, MatcherKind, ScanOdometry, ScanOdometryParams};
use flatsam_factors::odometry::{DiffDriveParams, KeyframeSelector};
use flatsam_factors::scan_match::RangeBearingNoise;

pub(crate) fn scan_odometry(a: ScanOdometryArgs) -> CliResult {
    let t0 = Instant::now();
    let log = read_laser_log(&a.log, &LogOptions { lenient: a.lenient })?;
    let read_seconds = t0.elapsed().as_secs_f64();
    let mut params = ScanOdometryParams {
        matcher: match a.matcher {
            MatcherArg::Wlsm => MatcherKind::Wlsm,
            MatcherArg::Icp => MatcherKind::Icp,
        },
        keyframes: KeyframeSelector::new(a.keyframe_distance, a.keyframe_rotation, None)?,
        sensor_noise: RangeBearingNoise::try_new(a.sigma_range, a.sigma_bearing_deg.to_radians())?,
        max_disagreement: a.max_disagreement,
        extra_neighbors: a.extra_neighbors,
        ..ScanOdometryParams::default()
    };
    if let (Some(r), Some(b), Some(n)) = (a.wheel_radius, a.axle_length, a.ticks_per_rev) {
        let mut w = DiffDriveParams::symmetric(r, b);
        w.ticks_per_revolution = Some(n);
        params.wheels = Some(w);
    }
    if let Some(rel) = &a.keyframes_at {
        params.forced_stamps = read_relations(rel)?
            .iter()
            .flat_map(|r| [r.t1, r.t2])
            .collect();
    }
    let t1 = Instant::now();
    let so = run(&log, &params)?;
    let process_seconds = t1.elapsed().as_secs_f64();
    let doc = so.graph(&a.output.display().to_string());
    let mut values = flatsam_factors::Values::new();
    for (k, kf) in so.keyframes.iter().enumerate() {
        values.insert(flatsam::keys::pose_key(k as u64), kf.pose)?;
    }
    let stamps = a
        .stamps
        .clone()
        .unwrap_or_else(|| a.output.with_extension("stamps"));
    write_atomically(&stamps, |w| w.write_all(so.stamps_text().as_bytes()))?;
    write_graph(&a.output, &doc, &values)?;
    let total = t0.elapsed().as_secs_f64();
    let duration = log.duration();
    if a.json {
        println!(
            "{}",
            report_json(
                &a,
                &so,
                &log.source,
                duration,
                log.synthetic_stamps,
                read_seconds,
                process_seconds,
                total,
                &stamps
            )
        );
    } else {
        println!(
            "log: {} ({} scans over {:.1} s)",
            log.source,
            log.scans.len(),
            duration
        );
        println!(
            "keyframes: {} ({} scans too sparse to use)",
            so.keyframes.len(),
            so.sparse_scans
        );
        println!(
            "matcher: {}; matches used {}, failed {}, rejected against odometry {}",
            so.matcher,
            so.used_matches(),
            so.failed_matches(),
            so.rejected_matches()
        );
        println!(
            "matches to earlier keyframes: used {}, dropped {}",
            so.extra.len(),
            so.extra_dropped
        );
        let speed = if log.synthetic_stamps {
            "the log has no timestamps".to_string()
        } else {
            format!("{:.0}x real time", duration / total)
        };
        println!(
            "time: read {read_seconds:.2} s, prepare {:.2} s, match {:.2} s, total {total:.2} s ({speed})",
            so.prepare_seconds, so.match_seconds
        );
        println!("wrote {} and {}", a.output.display(), stamps.display());
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn report_json(
    a: &ScanOdometryArgs,
    so: &ScanOdometry,
    source: &str,
    duration: f64,
    synthetic: bool,
    read_seconds: f64,
    process_seconds: f64,
    total: f64,
    stamps: &Path,
) -> serde_json::Value {
    let n = so.links.len().max(1) as f64;
    json!({
        "log": source,
        "duration_seconds": duration,
        "keyframes": so.keyframes.len(),
        "sparse_scans": so.sparse_scans,
        "matcher": so.matcher,
        "matches_used": so.used_matches(),
        "matches_failed": so.failed_matches(),
        "matches_rejected": so.rejected_matches(),
        "extra_matches_used": so.extra.len(),
        "extra_matches_dropped": so.extra_dropped,
        "seconds": {
            "read": read_seconds,
            "process": process_seconds,
            "prepare": so.prepare_seconds,
            "match": so.match_seconds,
            "total": total,
            "mean_match_ms": 1e3 * so.match_seconds / n,
        },
        "real_time_factor": if synthetic { None } else { Some(duration / total) },
        "output": a.output.display().to_string(),
        "stamps": stamps.display().to_string(),
    })
}
