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
