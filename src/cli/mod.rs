//! The commands, one module each, and what they share: the error type with its exit code, and
//! reading and writing graph files.

pub mod certify;
mod choices;
pub mod eval;
pub mod info;
pub mod log_info;
pub mod online;
pub mod recording;
pub mod render;
pub mod scan_odometry;
pub mod slam;
pub mod solve;
pub mod vocabulary;

use flatsam::io::{
    read_graph, write_g2o, write_toro, Format, GraphFile, IoError, Outputs, ReadOptions,
};
use flatsam_factors::Values;
use std::path::Path;

/// Who is at fault when a command fails: the exit code.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// The input or the arguments (exit code 2).
    Input,
    /// The work itself (exit code 1).
    Work,
}

/// A command's failure: its message and who is at fault.
#[derive(Debug)]
pub struct CliError {
    fault: Fault,
    error: Box<dyn std::error::Error + Send + Sync>,
}

impl CliError {
    /// A failure of the input or the arguments.
    pub fn input(message: impl Into<String>) -> Self {
        CliError {
            fault: Fault::Input,
            error: message.into().into(),
        }
    }
    /// The process exit code.
    pub fn exit_code(&self) -> u8 {
        match self.fault {
            Fault::Input => 2,
            Fault::Work => 1,
        }
    }
}

impl std::fmt::Display for CliError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}

/// Errors of the library classify themselves: unreadable or malformed input, refused outputs and
/// invalid problems are the input's fault; the rest is the work's.
impl<E: Into<Box<dyn std::error::Error + Send + Sync>>> From<E> for CliError {
    fn from(e: E) -> Self {
        let error = e.into();
        let fault = if input_fault(error.as_ref()) {
            Fault::Input
        } else {
            Fault::Work
        };
        CliError { fault, error }
    }
}

fn input_fault(e: &(dyn std::error::Error + 'static)) -> bool {
    if let Some(io) = e.downcast_ref::<IoError>() {
        return !matches!(io, IoError::Write { .. });
    }
    e.is::<flatsam::problem::ProblemError>()
        || e.is::<flatsam::scan_odometry::ScanOdometryError>()
        || e.is::<flatsam_factors::scan_match::ScanMatchError>()
        || e.is::<flatsam_factors::FactorError>()
        || matches!(
            e.downcast_ref::<flatsam::slam::SlamError>(),
            Some(flatsam::slam::SlamError::ScanOdometry(_))
        )
}

/// A command's result.
pub type CliResult<T = ()> = Result<T, CliError>;

/// Read a graph file.
pub fn read(path: &Path, skip_unknown: bool) -> Result<GraphFile, IoError> {
    let mut opts = ReadOptions::default();
    opts.skip_unknown = skip_unknown;
    read_graph(path, &opts)
}

/// Stage `doc` with `values` as declared output `path` (g2o, or TORO for `.graph`).
pub fn stage_graph(
    outputs: &mut Outputs,
    path: &Path,
    doc: &GraphFile,
    values: &Values,
) -> Result<(), IoError> {
    match Format::from_path(path) {
        Format::G2o => outputs.stage(path, |w| write_g2o(w, doc, values)),
        Format::Toro => outputs.stage(path, |w| write_toro(w, doc, values)),
    }
}

/// Milliseconds of a duration.
pub fn ms(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Serialize a duration as seconds (for `#[serde(serialize_with)]`).
pub fn seconds<S: serde::Serializer>(d: &std::time::Duration, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(d.as_secs_f64())
}

/// Print `report` as one JSON line.
pub fn print_json(report: &impl serde::Serialize) -> CliResult {
    println!("{}", serde_json::to_string(report)?);
    Ok(())
}

/// Read a laser log, with a spinner on a terminal unless `quiet`.
pub fn read_log(path: &Path, lenient: bool, quiet: bool) -> Result<flatsam::io::LaserLog, IoError> {
    let spinner = progress_bar(quiet, "{spinner} reading {msg} ({elapsed})");
    if let Some(b) = &spinner {
        b.set_message(path.display().to_string());
    }
    let log = flatsam::io::read_laser_log(path, &flatsam::io::LogOptions { lenient });
    if let Some(b) = spinner {
        b.finish_and_clear();
    }
    log
}

/// A progress indicator on stderr, or `None` when `quiet` or when stderr is not a terminal (so
/// that piped and redirected output never holds one). `template` is indicatif's; a spinner when
/// it has no `{bar}`.
pub fn progress_bar(quiet: bool, template: &str) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if quiet || !std::io::stderr().is_terminal() {
        return None;
    }
    let style = indicatif::ProgressStyle::with_template(template)
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner());
    let b = if template.contains("{bar") {
        indicatif::ProgressBar::new(0)
    } else {
        indicatif::ProgressBar::new_spinner()
    };
    b.set_style(style);
    b.enable_steady_tick(std::time::Duration::from_millis(120));
    Some(b)
}

/// What writing a bag cost, for the reports.
#[derive(serde::Serialize)]
pub struct McapReport {
    /// Messages per topic.
    pub messages: std::collections::BTreeMap<String, u64>,
    /// Size (bytes).
    pub bytes: u64,
    /// Time to encode it (s).
    pub seconds: f64,
}

impl McapReport {
    /// One line for the text reports.
    pub fn describe(&self) -> String {
        let n: u64 = self.messages.values().sum();
        format!(
            "{n} messages on {} topics, {:.1} MB, {:.2} s",
            self.messages.len(),
            self.bytes as f64 / 1e6,
            self.seconds
        )
    }
}

/// Refuse a bag path that does not end in `.mcap` (a typo would otherwise overwrite, say, the
/// graph).
pub fn check_mcap_output(path: &Path) -> CliResult {
    if path.extension().and_then(|e| e.to_str()) != Some("mcap") {
        return Err(CliError::input(format!(
            "{}: the bag's name must end in .mcap",
            path.display()
        )));
    }
    if !cfg!(feature = "mcap") {
        return Err(CliError::input(
            "this flatsam was built without the `mcap` feature: rebuild with --features mcap",
        ));
    }
    Ok(())
}

/// Encode `scene` as a ROS 2 bag and stage it at `path`.
#[cfg(feature = "mcap")]
pub fn stage_mcap(
    outputs: &mut Outputs,
    path: &Path,
    scene: &flatsam::export::Scene<'_>,
) -> Result<McapReport, CliError> {
    let t = std::time::Instant::now();
    let (bytes, summary) = flatsam::export::mcap::to_mcap(scene)?;
    let seconds = t.elapsed().as_secs_f64();
    outputs.stage(path, |w| w.write_all(&bytes))?;
    Ok(McapReport {
        messages: summary.messages,
        bytes: summary.bytes,
        seconds,
    })
}

/// Without the `mcap` feature: refused (as [`check_mcap_output`] refuses it before any work).
#[cfg(not(feature = "mcap"))]
pub fn stage_mcap(
    _: &mut Outputs,
    path: &Path,
    _: &flatsam::export::Scene<'_>,
) -> Result<McapReport, CliError> {
    Err(CliError::input(format!(
        "{}: this flatsam was built without the `mcap` feature",
        path.display()
    )))
}

/// `items` joined by spaces, or the first `max` of them and how many there are in all.
pub fn abbreviated(items: &[String], max: usize) -> String {
    if items.len() <= max {
        items.join(" ")
    } else {
        format!("{} … ({} in all)", items[..max].join(" "), items.len())
    }
}
