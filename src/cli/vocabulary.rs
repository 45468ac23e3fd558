//! `flatsam vocabulary`: train a vocabulary of descriptor words on laser logs.

use super::{CliError, CliResult};
use flatsam::io::{read_laser_log, LogOptions, Outputs};
use flatsam_factors::loop_closure::keypoints::{keypoints, KeypointParams};
use flatsam_factors::loop_closure::{Vocabulary, VocabularyParams};
use rayon::prelude::*;
use std::path::PathBuf;

/// Arguments of `flatsam vocabulary`.
#[derive(clap::Args)]
pub struct VocabularyArgs {
    /// The logs to train on (not the ones the vocabulary will map: a vocabulary trained on a
    /// log recognises that log's places too easily).
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// The vocabulary file to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Children per node of the vocabulary tree.
    #[arg(long, default_value_t = 8)]
    pub branching: usize,
    /// Levels of the tree (up to branching^depth words).
    #[arg(long, default_value_t = 3)]
    pub depth: usize,
    /// Use every Nth scan of each log.
    #[arg(long, default_value_t = 3)]
    pub every: usize,
    /// Skip malformed log records instead of failing.
    #[arg(long)]
    pub lenient: bool,
    /// No progress on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

/// Run `flatsam vocabulary`.
pub fn run(a: VocabularyArgs) -> CliResult {
    let mut outputs = Outputs::new();
    for l in &a.logs {
        outputs.input(l);
    }
    outputs.output(&a.output)?;
    if a.every == 0 {
        return Err(CliError::input("--every must be at least 1"));
    }
    let params = KeypointParams::default();
    let mut descriptors: Vec<Vec<f32>> = Vec::new();
    let bar = super::progress_bar(a.quiet, "{spinner} {msg} ({elapsed})");
    for path in &a.logs {
        if let Some(b) = &bar {
            b.set_message(format!("describing {}", path.display()));
        }
        let log = read_laser_log(path, &LogOptions { lenient: a.lenient })?;
        let scans: Vec<_> = log.scans.iter().step_by(a.every).collect();
        let found: Vec<Vec<Vec<f32>>> = scans
            .par_iter()
            .map(|s| {
                keypoints(&s.scan, &params)
                    .into_iter()
                    .map(|k| k.descriptor)
                    .collect()
            })
            .collect();
        let before = descriptors.len();
        descriptors.extend(found.into_iter().flatten());
        let line = format!(
            "{}: {} scans, {} descriptors",
            path.display(),
            scans.len(),
            descriptors.len() - before
        );
        match &bar {
            Some(b) => b.suspend(|| eprintln!("{line}")),
            None => eprintln!("{line}"),
        }
    }
    let vp = VocabularyParams {
        branching: a.branching,
        depth: a.depth,
        ..VocabularyParams::default()
    };
    if let Some(b) = &bar {
        b.set_message(format!("k-means over {} descriptors", descriptors.len()));
    }
    let voc = Vocabulary::train(&descriptors, &vp).map_err(|e| CliError::input(e.to_string()))?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    eprintln!("{} words from {} descriptors", voc.len(), descriptors.len());
    outputs.stage(&a.output, |w| w.write_all(voc.to_text().as_bytes()))?;
    outputs.commit()?;
    Ok(())
}
