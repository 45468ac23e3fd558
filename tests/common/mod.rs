//! Helpers shared by the end-to-end tests.
#![allow(dead_code)]

pub mod laser;

use std::path::PathBuf;

pub fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// GTSAM 4.3.0's final error for `dataset` with `method` (`lm`, `gn`, `dogleg`, `lm-qr`…).
pub fn gtsam_error(dataset: &str, method: &str) -> f64 {
    let text = std::fs::read_to_string(data("gtsam-4.3.0.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["datasets"][dataset][method]["final_error"]
        .as_f64()
        .unwrap_or_else(|| panic!("no {dataset}/{method}"))
}

pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("flatsam-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Run the `flatsam` binary with `args`.
pub fn flatsam(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_flatsam"))
        .args(args)
        .output()
        .unwrap()
}

/// Width and height of a binary PGM (P5) image, from its header.
pub fn pgm_size(pgm: &[u8]) -> (usize, usize) {
    let header = String::from_utf8_lossy(&pgm[..pgm.len().min(64)]).to_string();
    let dims: Vec<usize> = header
        .lines()
        .find(|l| !l.starts_with('#') && l.contains(' '))
        .expect("a `width height` line")
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    (dims[0], dims[1])
}

/// The rows of numbers of a text file whose comment lines start with `#`.
pub fn numeric_rows(path: &std::path::Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect()
}
