//! Rebuild a raw log from a corrected CARMEN log (its scans with the wheel odometry, the corrected
//! poses left out; see `flatsam::corrected`), written as a CARMEN log that `flatsam slam` reads.
//!
//! `cargo run --release --example raw_from_corrected -- CORRECTED.log.gz OUT.clf`

use flatsam::corrected::raw_from_corrected;
use flatsam::io::{read_laser_log, write_atomically, write_carmen, CarmenScan, LogOptions};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, output] = args.as_slice() else {
        return Err("usage: raw_from_corrected CORRECTED OUT.clf".into());
    };
    let corrected = read_laser_log(Path::new(input), &LogOptions { lenient: true })?;
    let rebuilt = raw_from_corrected(&corrected);
    let raw = &rebuilt.log;
    let scans = raw.scans.iter().map(CarmenScan::recorded);
    write_atomically(Path::new(output), |w| {
        write_carmen(w, &format!("rebuilt from {input}"), scans)
    })?;
    eprintln!(
        "{} scans{}, {} without odometry since the one before",
        raw.scans.len(),
        if rebuilt.indexed_stamps {
            ", stamped by index"
        } else {
            ""
        },
        rebuilt.missing_increments
    );
    Ok(())
}
