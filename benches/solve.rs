//! Batch solves of real pose graphs with LM and GN (`cargo bench --bench solve`).
//! Reads `../shared/data/g2o` when present, else the bundled `tests/data` (intel only).
//! For the side-by-side comparison with GTSAM see `benches/gtsam/`.

use flatsam::io::{read_graph, ReadOptions};
use flatsam::prelude::*;
use flatsam::solve::optimize;
use std::path::PathBuf;

fn main() {
    divan::main();
}

fn dataset(name: &str) -> Option<Problem> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let candidates = [
        root.join("../shared/data/g2o").join(name),
        root.join("tests/data").join(name),
    ];
    let path = candidates.into_iter().find(|p| p.exists())?;
    let doc = read_graph(&path, &ReadOptions::default()).ok()?;
    build_problem(&doc, &ProblemOptions::default()).ok()
}

const DATASETS: &[&str] = &["intel.g2o", "manhattan.g2o", "city10000.g2o"];

#[divan::bench(args = DATASETS, sample_count = 10, sample_size = 1)]
fn lm(bencher: divan::Bencher, name: &str) {
    let Some(problem) = dataset(name) else { return };
    bencher.bench_local(|| {
        optimize(
            &problem,
            Method::LevenbergMarquardt,
            NonlinearParams::default(),
            |_| {},
        )
        .unwrap()
        .1
        .final_error
    });
}

#[divan::bench(args = DATASETS, sample_count = 10, sample_size = 1)]
fn gn(bencher: divan::Bencher, name: &str) {
    let Some(problem) = dataset(name) else { return };
    bencher.bench_local(|| {
        optimize(
            &problem,
            Method::GaussNewton,
            NonlinearParams::default(),
            |_| {},
        )
        .unwrap()
        .1
        .final_error
    });
}
