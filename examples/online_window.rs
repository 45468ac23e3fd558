//! Stream a g2o pose graph through the fixed-lag window, pose by pose, with the global pose graph
//! re-solved on a background thread whenever a loop closure to an old pose is pending: the
//! snapshot ([`Window::global_job`]) is solved on its own thread while the updates go on, and the
//! solution is applied ([`Window::apply_global`]) at the first update after it is ready.
//!
//! ```sh
//! cargo run --release --example online_window -- tests/data/intel.g2o 50
//! ```

use flatsam::io::EdgeKind;
use flatsam::prelude::*;
use flatsam_solvers::{Lag, Placement, Window, WindowParams};
use std::time::{Duration, Instant};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args.next().unwrap_or_else(|| "tests/data/intel.g2o".into());
    let lag: usize = args.next().map_or(Ok(50), |s| s.parse())?;
    let doc = read_graph(path.as_ref(), &ReadOptions::default())?;
    let problem = build_problem(&doc, &ProblemOptions::default())?;

    let mut params = WindowParams::with_lag(Lag::Poses(lag));
    params.common.fixed = problem.fixed.clone(); // the gauge: the first pose
    let mut window = Window::new(params)?;

    let ids: Vec<u64> = doc.pose_ids().into_iter().collect();
    let mut slowest = (Duration::ZERO, 0u64, String::new());
    let (mut in_window, mut to_global) = (0, 0);
    let mut running: Option<std::thread::JoinHandle<_>> = None;
    for (i, &id) in ids.iter().enumerate() {
        let t0 = Instant::now();
        // the new pose, predicted from the previous estimate and the file's relative offset
        let guess = match i {
            0 => *problem.values.get::<Pose2>(Key::pose(id))?,
            _ => {
                let prev = ids[i - 1];
                let rel = problem
                    .values
                    .get::<Pose2>(Key::pose(prev))?
                    .between(problem.values.get::<Pose2>(Key::pose(id))?);
                window.value::<Pose2>(Key::pose(prev))?.compose(&rel)
            }
        };
        window.add_pose(Key::pose(id), guess, None)?;
        // every pose edge whose two ends now exist
        for e in &doc.edges {
            let EdgeKind::Pose {
                measured,
                information,
            } = &e.kind
            else {
                continue;
            };
            if e.from.max(e.to) != id {
                continue;
            }
            let info = flatsam::nalgebra::DMatrix::from_column_slice(3, 3, information.as_slice());
            let f = BetweenFactor::new(
                Key::pose(e.from),
                Key::pose(e.to),
                *measured,
                NoiseModel::from_information(info)?,
            )?;
            let odometry = e.from.abs_diff(e.to) == 1;
            match window.add_factor(f)? {
                Placement::Window if !odometry => in_window += 1,
                Placement::Global { .. } => to_global += 1,
                _ => {}
            }
        }
        let r = window.update()?;
        let dt = t0.elapsed();
        if dt > slowest.0 {
            slowest = (
                dt,
                id,
                format!(
                    "{} iterations, optimize {:.2} ms, marginalize {:.2} ms, {} states, {} factors, prior on {} variables",
                    r.iterations,
                    r.optimize_time.as_secs_f64() * 1e3,
                    r.marginalize_time.as_secs_f64() * 1e3,
                    r.active_states,
                    r.active_factors,
                    r.prior.variables
                ),
            );
        }
        if running.as_ref().is_some_and(|h| h.is_finished()) {
            let solution = running
                .take()
                .expect("checked")
                .join()
                .expect("solver thread")?;
            let c = window.apply_global(solution)?;
            println!(
                "pose {id:5}: global solve over {} factors, error {:.4}, {:.1} ms, correction ({:.3}, {:.3}, {:.4})",
                c.factors,
                c.error,
                c.elapsed.as_secs_f64() * 1e3,
                c.correction.x(),
                c.correction.y(),
                c.correction.theta()
            );
        }
        if running.is_none() && window.pending_late_factors() > 0 {
            let job = window.global_job();
            running = Some(std::thread::spawn(move || job.solve()));
        }
    }
    if let Some(h) = running {
        window.apply_global(h.join().expect("solver thread")?)?;
    }
    if window.pending_late_factors() > 0 {
        window.solve_global()?;
        window.update()?;
    }
    let estimate = window.estimate();
    println!(
        "{} poses, {} loop closures in the window, {} to the global graph",
        ids.len(),
        in_window,
        to_global
    );
    println!(
        "whole-trajectory error {:.6} (GTSAM convention, all edges)",
        problem.graph.error(&estimate)?
    );
    println!(
        "slowest update at pose {}: {:.2} ms ({})",
        slowest.1,
        slowest.0.as_secs_f64() * 1e3,
        slowest.2
    );
    let newest = Key::pose(*ids.last().ok_or("empty graph")?);
    println!(
        "marginal covariance of {newest}:\n{}",
        window.marginal_covariance(newest)?
    );
    Ok(())
}
