//! Load a g2o file, solve it with Levenberg-Marquardt and write the result.
//!
//! `cargo run --release --example solve_g2o -- tests/data/intel.g2o /tmp/intel-solved.g2o`

use flatsam::io::{read_graph, write_atomically, write_g2o, ReadOptions};
use flatsam::prelude::*;
use flatsam::solve::optimize;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let input = args.next().unwrap_or_else(|| "tests/data/intel.g2o".into());
    let doc = read_graph(input.as_ref(), &ReadOptions::default())?;
    let problem = build_problem(&doc, &ProblemOptions::default())?;
    for note in &problem.notes {
        println!("note: {note}");
    }
    let (values, report) = optimize(
        &problem,
        Method::LevenbergMarquardt,
        NonlinearParams::default(),
        |r| println!("iteration {}: error {:.6}", r.iteration, r.error),
    )?;
    println!(
        "{}: {} poses, error {:.6} -> {:.6} ({}, {:.1} ms)",
        input,
        doc.pose_ids().len(),
        report.initial_error,
        report.final_error,
        report.stop_reason,
        report.timings.total().as_secs_f64() * 1e3
    );
    if let Some(out) = args.next() {
        write_atomically(out.as_ref(), |w| write_g2o(w, &doc, &values))?;
        println!("wrote {out}");
    }
    Ok(())
}
