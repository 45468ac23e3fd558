//! `--rerun FILE.rrd|URL` on the commands: a Rerun recording (feature `rerun`). A file is
//! recorded beside its destination and staged with the command's other outputs, so that it
//! appears only if the whole command succeeds; a URL streams to a running viewer.

use super::{CliError, CliResult};
use flatsam::io::Outputs;

/// The flag, shared by the commands.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct RerunArgs {
    /// Record the run for the Rerun viewer: an .rrd file, or a viewer's address
    /// (rerun+http://127.0.0.1:9876/proxy). Needs a flatsam built with `--features rerun`.
    #[arg(long, value_name = "FILE.rrd|URL")]
    pub rerun: Option<String>,
}

/// An open recording.
pub struct Recording {
    #[cfg(feature = "rerun")]
    rec: rerun::RecordingStream,
    /// The destination file and the temporary file being recorded, for a file target.
    #[cfg(feature = "rerun")]
    file: Option<(std::path::PathBuf, tempfile::TempPath)>,
    #[cfg(not(feature = "rerun"))]
    never: std::convert::Infallible,
}

impl RerunArgs {
    /// Open the recording the flag asks for (declaring its file among `outputs`), or `None`.
    pub fn open(&self, app: &'static str, outputs: &mut Outputs) -> CliResult<Option<Recording>> {
        let Some(target) = &self.rerun else {
            return Ok(None);
        };
        Recording::open(target, app, outputs).map(Some)
    }
}

#[cfg(not(feature = "rerun"))]
impl Recording {
    fn open(_: &str, _: &str, _: &mut Outputs) -> CliResult<Recording> {
        Err(CliError::input(
            "--rerun: this flatsam was built without the `rerun` feature \
             (cargo build --release --features rerun)",
        ))
    }
    /// Log a graph at an iteration.
    pub fn picture(&self, _: &flatsam::render::Picture<'_>, _: i64) -> CliResult {
        match self.never {}
    }
    /// Log the window's contents.
    pub fn window(&self, _: &flatsam_solvers::window::Window, _: usize) -> CliResult {
        match self.never {}
    }
    /// Flush, and stage the file with the other outputs; the file's size.
    pub fn finish(self, _: &mut Outputs) -> CliResult<Option<u64>> {
        match self.never {}
    }
    /// Log a solve, flush and stage it.
    pub fn record_solve(
        self,
        _: &flatsam::io::GraphFile,
        _: &flatsam_factors::Values,
        _: &flatsam_factors::Values,
        _: &flatsam_solvers::SolveReport,
        _: &mut Outputs,
    ) -> CliResult<Option<u64>> {
        match self.never {}
    }
    /// Log a mapping run, flush and stage it; what it cost.
    pub fn record_scene(
        self,
        _: &flatsam::export::Scene<'_>,
        _: &[f64],
        _: &mut Outputs,
    ) -> CliResult<RecordingReport> {
        match self.never {}
    }
}

#[cfg(feature = "rerun")]
impl Recording {
    fn open(target: &str, app: &'static str, outputs: &mut Outputs) -> CliResult<Recording> {
        use flatsam::export::rerun::{open, RerunTarget};
        match RerunTarget::parse(target) {
            RerunTarget::File(path) => {
                if path.extension().and_then(|e| e.to_str()) != Some("rrd") {
                    return Err(CliError::input(format!(
                        "{}: a Rerun recording's name must end in .rrd",
                        path.display()
                    )));
                }
                outputs.output(&path)?;
                let dir = match path.parent() {
                    Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
                    _ => std::path::PathBuf::from("."),
                };
                let temp = tempfile::Builder::new()
                    .prefix(".flatsam-rerun-")
                    .suffix(".rrd")
                    .tempfile_in(&dir)
                    .map_err(|source| flatsam::io::IoError::Io {
                        path: dir.clone(),
                        source,
                    })?
                    .into_temp_path();
                let rec = open(&RerunTarget::File(temp.to_path_buf()), app)?;
                Ok(Recording {
                    rec,
                    file: Some((path, temp)),
                })
            }
            viewer => Ok(Recording {
                rec: open(&viewer, app)?,
                file: None,
            }),
        }
    }
    /// Log a mapping run.
    fn scene(&self, scene: &flatsam::export::Scene<'_>, errors: &[f64]) -> CliResult {
        Ok(flatsam::export::rerun::log_scene(&self.rec, scene, errors)?)
    }
    /// Log a graph at an iteration.
    pub fn picture(&self, picture: &flatsam::render::Picture<'_>, iteration: i64) -> CliResult {
        Ok(flatsam::export::rerun::log_picture(
            &self.rec, picture, iteration,
        )?)
    }
    /// Log the errors per iteration.
    fn errors(&self, errors: &[f64]) -> CliResult {
        Ok(flatsam::export::rerun::log_errors(&self.rec, errors)?)
    }
    /// Log the window's contents.
    pub fn window(&self, window: &flatsam_solvers::window::Window, done: usize) -> CliResult {
        Ok(flatsam::export::rerun::log_window(&self.rec, window, done)?)
    }
    /// Log a solve (the graph at its start and at its end, the error per iteration), flush
    /// and stage it.
    pub fn record_solve(
        self,
        doc: &flatsam::io::GraphFile,
        initial: &flatsam_factors::Values,
        solution: &flatsam_factors::Values,
        report: &flatsam_solvers::SolveReport,
        outputs: &mut Outputs,
    ) -> CliResult<Option<u64>> {
        use flatsam::render::Picture;
        self.picture(&Picture::of_values(doc, initial), 0)?;
        self.picture(&Picture::of_values(doc, solution), report.iterations as i64)?;
        self.errors(&report.errors)?;
        self.finish(outputs)
    }
    /// Log a mapping run, flush and stage it; what it cost.
    pub fn record_scene(
        self,
        scene: &flatsam::export::Scene<'_>,
        errors: &[f64],
        outputs: &mut Outputs,
    ) -> CliResult<RecordingReport> {
        let t = std::time::Instant::now();
        self.scene(scene, errors)?;
        let bytes = self.finish(outputs)?;
        Ok(RecordingReport {
            bytes,
            seconds: t.elapsed().as_secs_f64(),
        })
    }
    /// Flush, and stage the file with the other outputs; the file's size.
    pub fn finish(self, outputs: &mut Outputs) -> CliResult<Option<u64>> {
        flatsam::export::rerun::finish(&self.rec)?;
        drop(self.rec);
        let Some((path, temp)) = self.file else {
            return Ok(None);
        };
        let bytes = std::fs::read(&temp).map_err(|source| flatsam::io::IoError::Io {
            path: temp.to_path_buf(),
            source,
        })?;
        outputs.stage(&path, |w| w.write_all(&bytes))?;
        Ok(Some(bytes.len() as u64))
    }
}

/// What recording cost, for the reports.
#[derive(serde::Serialize)]
pub struct RecordingReport {
    /// The file's size (bytes), when recorded to a file.
    pub bytes: Option<u64>,
    /// Time to log and write it (s).
    pub seconds: f64,
}

impl RecordingReport {
    /// One line for the text reports.
    pub fn describe(&self) -> String {
        match self.bytes {
            Some(b) => format!("{:.1} MB, {:.2} s", b as f64 / 1e6, self.seconds),
            None => format!("streamed in {:.2} s", self.seconds),
        }
    }
}
