//! Line landmarks in `slam` (`--landmarks lines`).
//!
//! Each keyframe's scan is cut into segments before the back end runs (in parallel: a
//! keyframe's segments depend on its scan alone), carried from the laser's frame to the robot's.
//! Then, keyframe by keyframe after the window's update, the segments go to a
//! [`LineMap`] at the keyframe's current estimate:
//! - an observation of a landmark becomes a pose-line factor, robust under the scan-match kernel
//!   (an association the gates let through wrongly is then down-weighted rather than followed),
//!   in the window, and through it in the global graph when the landmark has left the window;
//! - a tentative line confirmed becomes a landmark variable, with the factors of all its
//!   observations (those from keyframes that left the window go to the global graph);
//! - two landmarks found to be one are merged in the final graph: the observations of the one
//!   removed move to the one kept.
//!
//! The map's lines follow the window's estimate of the landmarks still in it.

use crate::io::LaserLog;
use crate::keyframes::{KeyframeGraph, LineEdge};
use crate::keys::{line_key, pose_key};
use crate::scan_odometry::ScanOdometry;
use flatsam_factors::lines::{
    Incremental, LineCounts, LineEvent, LineExtractionParams, LineExtractor, LineMap,
    LineMapParams, LineSegment, LinesError, SplitAndMerge,
};
use flatsam_factors::{Line2, Pose2, RobustKernel};
use flatsam_solvers::{Window, WindowError};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// Which extractor cuts the scans.
#[derive(Clone, Default)]
pub enum ExtractorChoice {
    /// [`SplitAndMerge`].
    #[default]
    SplitAndMerge,
    /// [`Incremental`] line tracking.
    Incremental,
    /// One of the caller's own (it is given the scan in the laser's frame, as logged).
    Custom(Arc<dyn LineExtractor>),
}

impl std::fmt::Debug for ExtractorChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ExtractorChoice::SplitAndMerge => f.write_str("SplitAndMerge"),
            ExtractorChoice::Incremental => f.write_str("Incremental"),
            ExtractorChoice::Custom(x) => write!(f, "Custom({})", x.name()),
        }
    }
}

/// Line landmarks' parameters: one default for every log.
#[derive(Clone, Debug, Default)]
pub struct LineParams {
    /// The extractor.
    pub extractor: ExtractorChoice,
    /// Its thresholds and the sensor noise.
    pub extraction: LineExtractionParams,
    /// Association and map management.
    pub map: LineMapParams,
}

impl LineParams {
    /// The extractor these parameters choose (the extraction thresholds apply to the built-in
    /// ones).
    pub fn build(&self) -> Result<Arc<dyn LineExtractor>, LinesError> {
        Ok(match &self.extractor {
            ExtractorChoice::SplitAndMerge => {
                Arc::new(SplitAndMerge::try_new(self.extraction.clone())?)
            }
            ExtractorChoice::Incremental => {
                self.extraction.validate()?;
                Arc::new(Incremental {
                    params: self.extraction.clone(),
                    ..Incremental::default()
                })
            }
            ExtractorChoice::Custom(x) => x.clone(),
        })
    }
}

/// The account of the line landmarks of a run.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct LineReport {
    /// The extractor's name.
    pub extractor: String,
    /// Segments extracted over all keyframes.
    pub segments: usize,
    /// Seconds spent extracting (all threads' work, as wall time).
    pub extraction_seconds: f64,
    /// Landmarks in the final graph (after merging).
    pub landmarks: usize,
    /// Observations of them (pose-line edges) in the final graph.
    pub observations: usize,
    /// The map's counters: associations, tentative lines, refusals, merges.
    pub counts: LineCounts,
    /// χ² per pose-line edge after the final solve: mean and median (2 for honest covariances
    /// before the solve).
    pub chi2_mean: f64,
    /// Median χ² per pose-line edge.
    pub chi2_median: f64,
}

/// The line landmarks of one run.
pub(super) struct LineMapper {
    map: LineMap,
    segments: Vec<Vec<LineSegment>>,
    extractor: String,
    extraction_seconds: f64,
}

impl LineMapper {
    /// Extract every keyframe's segments (in the robot frame).
    pub fn try_new(
        params: &LineParams,
        log: &LaserLog,
        front: &ScanOdometry,
    ) -> Result<Self, LinesError> {
        let extractor = params.build()?;
        let map = LineMap::try_new(params.map.clone())?;
        let t = Instant::now();
        let segments = front
            .keyframes
            .par_iter()
            .map(|kf| {
                let scan = &log.scans[kf.scan];
                extractor
                    .extract(&scan.scan)
                    .into_iter()
                    .map(|s| s.transform_from(&scan.laser_offset, None))
                    .collect()
            })
            .collect();
        Ok(LineMapper {
            map,
            segments,
            extractor: extractor.name().to_string(),
            extraction_seconds: t.elapsed().as_secs_f64(),
        })
    }

    /// Keyframe `k`'s segments into the map at its current estimate, and what follows into the
    /// window and the graph.
    pub fn keyframe(
        &mut self,
        k: usize,
        w: &mut Window,
        graph: &mut KeyframeGraph,
        kernel: &Option<Arc<dyn RobustKernel>>,
    ) -> Result<(), super::SlamError> {
        let active: Vec<_> = w.active_landmarks().collect();
        for key in active {
            if let Ok(l) = w.value::<Line2>(key) {
                self.map.set_line(key.index() as usize, *l);
            }
        }
        let pose = *w.value::<Pose2>(pose_key(k as u64))?;
        let segments = &self.segments[k];
        for event in self.map.observe(k, &pose, segments) {
            match event {
                LineEvent::Observed { landmark, segment } => {
                    add(w, graph, k, landmark, &segments[segment], kernel)?;
                }
                LineEvent::Confirmed {
                    landmark,
                    observations,
                } => {
                    let key = line_key(landmark as u64);
                    // anchored mid-segment: its tangent is then well conditioned however far
                    // the map reaches from the origin
                    let seen = &self.map.landmarks()[landmark].segment;
                    let line = seen.line.anchored_at(&seen.midpoint());
                    w.add_landmark(key, line)?;
                    graph.values.set(key, line);
                    for (j, s) in &observations {
                        add(w, graph, *j, landmark, s, kernel)?;
                    }
                }
                // applied to the final graph from the map's record (`apply_merges`)
                LineEvent::Merged { .. } => {}
            }
        }
        Ok(())
    }

    /// Merge, in `graph`, the landmarks the map found to be one (before the final solve).
    pub fn apply_merges(&self, graph: &mut KeyframeGraph) {
        // a landmark merged into one that was merged in turn ends in the last one kept
        let root = |mut id: usize| {
            while let Some(next) = self.map.landmarks()[id].merged_into {
                id = next;
            }
            id
        };
        for (removed, l) in self.map.landmarks().iter().enumerate() {
            if l.merged_into.is_some() {
                graph.merge_line(line_key(removed as u64), line_key(root(removed) as u64));
            }
        }
    }

    /// The account, from the final graph.
    pub fn report(&self, graph: &KeyframeGraph) -> LineReport {
        let mut chi2 = graph.line_chi2();
        chi2.sort_by(f64::total_cmp);
        let n = chi2.len();
        LineReport {
            extractor: self.extractor.clone(),
            segments: self.segments.iter().map(Vec::len).sum(),
            extraction_seconds: self.extraction_seconds,
            landmarks: graph.values.iter_typed::<Line2>().count(),
            observations: graph.line_edges.len(),
            counts: self.map.counts().clone(),
            chi2_mean: if n > 0 {
                chi2.iter().sum::<f64>() / n as f64
            } else {
                0.0
            },
            chi2_median: chi2.get(n / 2).copied().unwrap_or(0.0),
        }
    }
}

/// Segment `s` seen from keyframe `k` as an observation of landmark `landmark`.
fn add(
    w: &mut Window,
    graph: &mut KeyframeGraph,
    k: usize,
    landmark: usize,
    s: &LineSegment,
    kernel: &Option<Arc<dyn RobustKernel>>,
) -> Result<(), WindowError> {
    let e = LineEdge {
        pose: pose_key(k as u64),
        line: line_key(landmark as u64),
        measured: s.line,
        covariance: s.covariance,
        ends: s.endpoints(),
    };
    if e.information().is_none() {
        return Ok(());
    }
    let f = e.factor(kernel.as_ref()).map_err(WindowError::from)?;
    w.add_factor(f)?;
    graph.line_edges.push(e);
    Ok(())
}
