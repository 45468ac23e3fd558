//! Solve a pose graph's semidefinite relaxation with clarabel and compare it with the staircase.
//!
//! `bash scripts/install-sdp-deps.sh && cargo run --release --features sdp --example sdp_relaxation -- tests/data/ring.g2o`
//!
//! The PSD cone has `2n × 2n` entries, so this is for graphs of up to a few hundred poses.

use flatsam::io::{read_graph, ReadOptions};
use flatsam::problem::{first_pose, planar_pose_graph};
use flatsam_solvers::certify::sdp::solve_sdp;
use flatsam_solvers::certify::{chordal_initialization, solve_global, GlobalParams};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let input = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "tests/data/ring.g2o".into());
    let doc = read_graph(input.as_ref(), &ReadOptions::default())?;
    let g = planar_pose_graph(&doc)?;
    let start = chordal_initialization(&g, &first_pose(&doc, &g))?;
    let stair = solve_global(&g, &start, &GlobalParams::default())?;
    println!(
        "staircase: relaxed cost {:.10}, certified {}, rank {}, {:.1} ms",
        stair.certificate.relaxed_cost,
        stair.certificate.certified,
        stair.rank,
        stair.time.as_secs_f64() * 1e3
    );
    let sdp = solve_sdp(&g)?;
    println!(
        "clarabel:  SDP value    {:.10}, {} iterations, {:.1} s; top eigenvalues of Z: {:?}",
        sdp.value,
        sdp.iterations,
        sdp.time.as_secs_f64(),
        &sdp.eigenvalues[..4.min(sdp.eigenvalues.len())]
    );
    println!(
        "relative difference {:.2e}",
        (stair.certificate.relaxed_cost - sdp.value).abs() / sdp.value
    );
    Ok(())
}
