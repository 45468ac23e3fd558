//! Large pose graphs: a synthetic city (a seeded random walk on a street grid, a loop closure at
//! nearly every pose), solved by Levenberg-Marquardt from the odometry chain: factor non-zeros,
//! iterations, time (the factorisation's share) and final error.
//!
//! `cargo bench --bench scale [-- N ...]` (default 10000 100000). `SCALE_WRITE=DIR` also writes
//! each graph as `DIR/city-N.g2o` for `benches/gtsam` to run the same files.

use flatsam::io::{write_g2o, Edge, EdgeKind, GraphFile};
use flatsam::prelude::*;
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::testing::Rng;
use flatsam_solvers::{LevenbergMarquardt, LevenbergMarquardtParams, Optimizer, Ordering};
use std::collections::HashMap;
use std::time::Instant;

/// The city: `n` poses walking a grid of `side × side` intersections 1 m apart, turning left or
/// right at random; odometry between consecutive poses and a closure to the last visit of an
/// intersection, both with noise (σ 2 cm, 2 cm, 0.5°). Vertices at the odometry chain.
fn city(n: usize, rng: &mut Rng) -> GraphFile {
    let side = ((n as f64 / 8.0).sqrt().ceil() as i64).max(4);
    let sig = [0.02, 0.02, 0.5f64.to_radians()];
    let info = Matrix3::from_diagonal(&sig.map(|s| 1.0 / (s * s)).into());
    let noisy = |d: &Pose2, rng: &mut Rng| {
        Pose2::new(
            d.x() + sig[0] * rng.normal(),
            d.y() + sig[1] * rng.normal(),
            d.theta() + sig[2] * rng.normal(),
        )
    };
    let mut doc = GraphFile {
        name: format!("city-{n}"),
        ..GraphFile::default()
    };
    let (mut x, mut y, mut dir) = (side / 2, side / 2, 0i64);
    let mut truth: Vec<Pose2> = Vec::with_capacity(n);
    let mut last: HashMap<(i64, i64), usize> = HashMap::new();
    let mut chain = Pose2::identity();
    for i in 0..n {
        let p = Pose2::new(x as f64, y as f64, dir as f64 * std::f64::consts::FRAC_PI_2);
        if i > 0 {
            let z = noisy(&truth[i - 1].between(&p), rng);
            chain = chain.compose(&z);
            doc.edges.push(Edge {
                from: i as u64 - 1,
                to: i as u64,
                kind: EdgeKind::Pose {
                    measured: z,
                    information: info,
                },
                line: 0,
            });
        }
        if let Some(&j) = last.get(&(x, y)) {
            if j + 1 < i {
                let z = noisy(&truth[j].between(&p), rng);
                doc.edges.push(Edge {
                    from: j as u64,
                    to: i as u64,
                    kind: EdgeKind::Pose {
                        measured: z,
                        information: info,
                    },
                    line: 0,
                });
            }
        }
        last.insert((x, y), i);
        doc.poses.insert(i as u64, chain);
        truth.push(p);
        // turn left or right now and then, never off the grid
        let r = rng.uniform();
        dir =
            (dir + if r < 0.2 {
                1
            } else if r < 0.4 {
                3
            } else {
                0
            }) % 4;
        for _ in 0..4 {
            let (dx, dy) = [(1, 0), (0, 1), (-1, 0), (0, -1)][dir as usize];
            if (0..side).contains(&(x + dx)) && (0..side).contains(&(y + dy)) {
                x += dx;
                y += dy;
                break;
            }
            dir = (dir + 1) % 4;
        }
    }
    doc
}

fn solve(doc: &GraphFile) -> (usize, usize, f64, f64, f64) {
    let problem = build_problem(doc, &ProblemOptions::default()).expect("the city builds");
    let t = Instant::now();
    let mut p = LevenbergMarquardtParams::default();
    p.common.fixed = problem.fixed.clone();
    p.common.ordering = Ordering::Amd;
    p.common.max_iterations = 100;
    let mut lm = LevenbergMarquardt::new(&problem.graph, problem.values.clone(), p)
        .expect("the solver starts");
    let r = lm.optimize().expect("the solve runs");
    (
        r.factor_nnz,
        r.iterations,
        t.elapsed().as_secs_f64(),
        r.timings.factorize.as_secs_f64(),
        r.final_error,
    )
}

fn main() {
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let sizes = if sizes.is_empty() {
        vec![10_000, 100_000]
    } else {
        sizes
    };
    println!("| poses | edges | factor non-zeros | iterations | solve (s) | factorize (s) | final error |");
    println!("|---:|---:|---:|---:|---:|---:|---:|");
    for n in sizes {
        let doc = city(n, &mut Rng::new(n as u64));
        if let Ok(dir) = std::env::var("SCALE_WRITE") {
            let path = std::path::Path::new(&dir).join(format!("city-{n}.g2o"));
            let problem = build_problem(&doc, &ProblemOptions::default()).expect("builds");
            let mut f = std::io::BufWriter::new(std::fs::File::create(&path).expect("writable"));
            write_g2o(&mut f, &doc, &problem.values).expect("written");
        }
        let (nnz, it, secs, fact, err) = solve(&doc);
        println!(
            "| {n} | {} | {nnz} | {it} | {secs:.2} | {fact:.2} | {err:.6e} |",
            doc.edges.len()
        );
    }
}
