//! Progress on stderr: shown when stderr is a terminal (a pseudo-terminal from `script`, where
//! the machine has it), never in piped output, never with `-q`; the JSON on stdout the same
//! either way.

mod common;
use common::laser::laser;
use common::{data, flatsam, temp_dir};
use std::process::Command;

/// The long commands, each with the word its progress shows.
fn commands(dir: &std::path::Path) -> Vec<(Vec<String>, &'static str)> {
    let log = laser("aces-head.clf").display().to_string();
    let ring = data("ring.g2o").display().to_string();
    let out = |n: &str| dir.join(n).display().to_string();
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    vec![
        (
            s(&["scan-odometry", &log, "-o", &out("so.g2o"), "--json"]),
            "scan matches made",
        ),
        (
            s(&["slam", &log, "-o", &out("slam.g2o"), "--json"]),
            "keyframes",
        ),
        (
            s(&["online", &ring, "-o", &out("online.g2o"), "--json"]),
            "poses",
        ),
    ]
}

fn has_progress(stderr: &str, word: &str) -> bool {
    stderr.contains(word) && stderr.contains("\x1b[")
}

#[test]
fn piped_output_never_holds_progress() {
    let dir = temp_dir("progress-piped");
    for (args, word) in commands(&dir) {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = flatsam(&args);
        assert!(o.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!has_progress(&err, word), "{args:?}: {err}");
        assert!(
            !err.contains("\x1b["),
            "{args:?}: escape codes in piped stderr"
        );
        let _: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is JSON");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

/// Run `args` with stdin, stdout and stderr on a pseudo-terminal; what it wrote there. `None`
/// when the machine has no `script` (util-linux).
fn on_a_terminal(args: &[String]) -> Option<String> {
    let bin = env!("CARGO_BIN_EXE_flatsam");
    let mut line = bin.to_string();
    for a in args {
        line.push(' ');
        line.push_str(&format!("'{a}'"));
    }
    let o = Command::new("script")
        .args(["-qec", &line, "/dev/null"])
        .output()
        .ok()?;
    assert!(o.status.success(), "{line}");
    Some(String::from_utf8_lossy(&o.stdout).into_owned())
}

#[test]
fn a_terminal_sees_progress_unless_quiet() {
    let dir = temp_dir("progress-tty");
    for (mut args, word) in commands(&dir) {
        args.retain(|a| a != "--json");
        let Some(shown) = on_a_terminal(&args) else {
            eprintln!("no `script` on this machine: skipped");
            return;
        };
        assert!(has_progress(&shown, word), "{args:?}: {shown}");
        args.push("-q".into());
        let quiet = on_a_terminal(&args).unwrap();
        assert!(!has_progress(&quiet, word), "{args:?} -q: {quiet}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}
