//! Large pose graphs: a synthetic city (a seeded random walk on a street grid, a loop closure at
//! nearly every pose), solved by `solve`'s default optimizer (or Levenberg-Marquardt) from its
//! default start
//! ([`Init::Best`], here the chordal estimate, whose linear systems follow
//! [`LinearSolver::Auto`]) by sparse Cholesky under each elimination ordering and by
//! multigrid-preconditioned conjugate gradients, one after the other in one run: factor (or
//! hierarchy) non-zeros, iterations, conjugate-gradient iterations, time (the start's and the
//! factorisation's or hierarchies' shares) and final error.
//!
//! `cargo bench --bench scale [-- N ...] [amd|nd|auto|multigrid ...] [hybrid|lm ...]` (default
//! 10000 100000, the three orderings and multigrid, `solve`'s default optimizer: hybrid). `SCALE_WRITE=DIR` also writes each graph as
//! `DIR/city-N.g2o` for `benches/gtsam` to run the same files.

use flatsam::io::{write_g2o, Edge, EdgeKind, GraphFile};
use flatsam::prelude::*;
use flatsam::solve::{solve_problem, Method};
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::testing::Rng;
use flatsam_solvers::{Layout, LinearSolver, MultigridParams, NonlinearParams, Ordering};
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

/// One solve as `flatsam solve` runs it, by Cholesky under `ordering` or by multigrid (`None`):
/// the row of the table after the size.
fn solve(doc: &GraphFile, ordering: Option<Ordering>, method: Method) -> String {
    let t = Instant::now();
    let mut opts = ProblemOptions::default();
    opts.init = Init::Best;
    let problem = build_problem(doc, &opts).expect("the city builds");
    let start = t.elapsed().as_secs_f64();
    let mut params = NonlinearParams::default();
    let mut order_secs = 0.0;
    match &ordering {
        Some(o) => {
            let layout =
                Layout::new(&problem.graph, &problem.values, &problem.fixed).expect("laid out");
            let t_order = Instant::now();
            o.block_order(&layout, &problem.graph).expect("ordered");
            order_secs = t_order.elapsed().as_secs_f64();
            params.ordering = o.clone();
            params.linear_solver = LinearSolver::Cholesky;
        }
        None => params.linear_solver = LinearSolver::Multigrid(MultigridParams::default()),
    }
    let t_solve = Instant::now();
    // as `flatsam solve` runs it: the start's order reused under `Auto`
    let r = solve_problem(&problem, method, params, |_| {})
        .expect("the solve runs")
        .report;
    let name = ordering.map_or("multigrid".to_string(), |o| format!("cholesky, {o:?}"));
    let cg = r
        .iterative
        .as_ref()
        .map_or("–".to_string(), |it| it.iterations.to_string());
    format!(
        "{name} | {} | {} | {} | {cg} | {:.2} | {start:.2} | {order_secs:.2} | {:.2} | {:.10e} |",
        method.as_str(),
        r.factor_nnz,
        r.iterations,
        start + t_solve.elapsed().as_secs_f64(),
        r.timings.factorize.as_secs_f64(),
        r.final_error,
    )
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut sizes: Vec<usize> = args.iter().filter_map(|a| a.parse().ok()).collect();
    if sizes.is_empty() {
        sizes = vec![10_000, 100_000];
    }
    let mut solvers: Vec<Option<Ordering>> = args
        .iter()
        .filter_map(|a| match a.as_str() {
            "amd" => Some(Some(Ordering::Amd)),
            "nd" => Some(Some(Ordering::NestedDissection)),
            "auto" => Some(Some(Ordering::Auto)),
            "multigrid" => Some(None),
            _ => None,
        })
        .collect();
    if solvers.is_empty() {
        solvers = vec![
            Some(Ordering::Amd),
            Some(Ordering::NestedDissection),
            Some(Ordering::Auto),
            None,
        ];
    }
    let mut methods: Vec<Method> = args
        .iter()
        .filter_map(|a| match a.as_str() {
            "hybrid" => Some(Method::Auto),
            "lm" => Some(Method::LevenbergMarquardt),
            _ => None,
        })
        .collect();
    if methods.is_empty() {
        methods = vec![Method::Auto];
    }
    println!("| poses | edges | linear solver | optimizer | factor / hierarchy non-zeros | iterations | CG iterations | total (s) | start (s) | ordering (s) | factorize / hierarchies (s) | final error |");
    println!("|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for n in sizes {
        let doc = city(n, &mut Rng::new(n as u64));
        if let Ok(dir) = std::env::var("SCALE_WRITE") {
            let path = std::path::Path::new(&dir).join(format!("city-{n}.g2o"));
            let problem = build_problem(&doc, &ProblemOptions::default()).expect("builds");
            let mut f = std::io::BufWriter::new(std::fs::File::create(&path).expect("writable"));
            write_g2o(&mut f, &doc, &problem.values).expect("written");
        }
        for solver in &solvers {
            for &method in &methods {
                println!(
                    "| {n} | {} | {}",
                    doc.edges.len(),
                    solve(&doc, solver.clone(), method)
                );
            }
        }
    }
}
