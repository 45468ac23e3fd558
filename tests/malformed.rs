//! Every file in tests/malformed fails with its exact `file:line: what is wrong` message.

use flatsam::io::{read_graph, ReadOptions};
use flatsam::problem::{build_problem, ProblemOptions};
use std::path::PathBuf;

#[test]
fn malformed_corpus() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/malformed");
    let expected = std::fs::read_to_string(dir.join("expected.txt")).unwrap();
    let mut checked = 0;
    for line in expected
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let (file, want) = line.split_once('\t').unwrap();
        let path = dir.join(file);
        let err = match read_graph(&path, &ReadOptions::default()) {
            Err(e) => e.to_string(),
            Ok(doc) => match build_problem(&doc, &ProblemOptions::default()) {
                Err(e) => e.to_string(),
                Ok(_) => panic!("{file}: accepted"),
            },
        };
        let prefix = format!("{}/", dir.display());
        assert_eq!(err.replace(&prefix, ""), want, "{file}");
        checked += 1;
    }
    assert!(checked >= 20, "only {checked} cases");
    // and the corpus has no file without an expectation
    let files = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "g2o")
        })
        .count();
    assert_eq!(files, checked);
}

#[test]
fn skip_unknown_counts_tags() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/malformed");
    let mut opts = ReadOptions::default();
    opts.skip_unknown = true;
    let doc = read_graph(&dir.join("unknown_tag.g2o"), &opts).unwrap();
    assert_eq!(doc.skipped.get("VERTEX_SE3:QUAT"), Some(&1));
    assert_eq!(doc.poses.len(), 1);
}
