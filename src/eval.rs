//! The relations metric of Kümmerle et al. (2009), "On measuring the accuracy of SLAM algorithms".
//!
//! A *relation* `(t₁, t₂, δ)` states the true displacement from the robot pose at `t₁` to the pose
//! at `t₂`, in the frame of the pose at `t₁`. For a trajectory estimate `x(t)`, the estimated
//! displacement is `δ̂ = x(t₁)⁻¹ · x(t₂)` and the relation's errors are
//!
//! ```text
//! translational  ‖trans(δ⁻¹ · δ̂)‖ = ‖t̂ − t‖          (metres)
//! rotational     |wrap(θ̂ − θ)|                        (reported in degrees)
//! ```
//!
//! reported as mean, population standard deviation, maximum and mean square over the relations.
//! Only relative poses enter, so the metric does not depend on the trajectory's global frame.
//!
//! Files:
//!
//! - relations: `t1 t2 x y z roll pitch yaw` per line (the Freiburg files; `z`, `roll` and `pitch`
//!   are read and ignored), `#` comments;
//! - trajectory: `t x y theta` per line, `#` comments; or a g2o file's `VERTEX_SE2` poses plus a
//!   stamps file with `<vertex id> <timestamp>` per line.
//!
//! `x(t)` is the trajectory pose whose stamp is within [`STAMP_TOLERANCE`] of `t` (exact); else,
//! inside the trajectory's time span, the interpolation between the bracketing poses `x_a`, `x_b`
//! on SE(2), `x_a · Exp(s · Log(x_a⁻¹ x_b))` with `s = (t − t_a)/(t_b − t_a)`; outside the span the
//! relation is skipped (counted).

use crate::io::{GraphFile, IoError};
use flatsam_factors::{wrap_angle, Pose2};
use std::collections::BTreeMap;
use std::path::Path;

/// Stamps closer than this (seconds) are the same instant.
pub const STAMP_TOLERANCE: f64 = 1e-6;

/// One ground-truth relation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relation {
    pub t1: f64,
    pub t2: f64,
    /// The displacement `x(t₁)⁻¹ · x(t₂)`.
    pub delta: Pose2,
    /// The line it came from.
    pub line: usize,
}

/// A time-stamped trajectory, sorted by stamp.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    stamps: Vec<f64>,
    poses: Vec<Pose2>,
}

/// Where a trajectory pose came from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lookup {
    Exact(Pose2),
    Interpolated(Pose2),
    OutOfRange,
}

impl Trajectory {
    /// From `(stamp, pose)` pairs in any order (a stable sort: for equal stamps the first wins).
    pub fn new(mut samples: Vec<(f64, Pose2)>) -> Self {
        samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (stamps, poses) = samples.into_iter().unzip();
        Trajectory { stamps, poses }
    }
    pub fn len(&self) -> usize {
        self.stamps.len()
    }
    pub fn is_empty(&self) -> bool {
        self.stamps.is_empty()
    }
    pub fn stamps(&self) -> &[f64] {
        &self.stamps
    }
    pub fn poses(&self) -> &[Pose2] {
        &self.poses
    }

    /// The pose at `t`: exact within [`STAMP_TOLERANCE`], else interpolated, else out of range.
    pub fn pose_at(&self, t: f64) -> Lookup {
        // first index with stamp >= t - tol
        let i = self.stamps.partition_point(|&s| s < t - STAMP_TOLERANCE);
        match self.stamps.get(i) {
            Some(&s) if (s - t).abs() <= STAMP_TOLERANCE => Lookup::Exact(self.poses[i]),
            Some(&tb) if i > 0 => {
                let ta = self.stamps[i - 1];
                let (a, b) = (self.poses[i - 1], self.poses[i]);
                let s = (t - ta) / (tb - ta);
                Lookup::Interpolated(a.interpolate(&b, s))
            }
            _ => Lookup::OutOfRange,
        }
    }
}

/// Mean, population standard deviation, maximum and mean square of some errors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ErrorStats {
    pub mean: f64,
    pub std: f64,
    pub max: f64,
    pub mean_squared: f64,
}

impl ErrorStats {
    /// All zero for no errors.
    pub fn of(errors: &[f64]) -> Self {
        if errors.is_empty() {
            return ErrorStats::default();
        }
        let n = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / n;
        let var = errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n;
        ErrorStats {
            mean,
            std: var.sqrt(),
            max: errors.iter().cloned().fold(0.0, f64::max),
            mean_squared: errors.iter().map(|e| e * e).sum::<f64>() / n,
        }
    }
}

/// The metric over a set of relations.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RelationErrors {
    /// Relations evaluated.
    pub used: usize,
    /// …of which both ends matched a trajectory stamp.
    pub exact: usize,
    /// …of which at least one end was interpolated.
    pub interpolated: usize,
    /// Relations with an end outside the trajectory's time span.
    pub skipped: usize,
    /// Translational errors (metres).
    pub translation: ErrorStats,
    /// Rotational errors (degrees; `mean_squared` in degrees²).
    pub rotation_deg: ErrorStats,
    /// Per used relation: `(index in the input, translational m, rotational deg)`.
    pub per_relation: Vec<(usize, f64, f64)>,
}

/// Evaluate `trajectory` against `relations`.
pub fn evaluate(trajectory: &Trajectory, relations: &[Relation]) -> RelationErrors {
    let mut out = RelationErrors::default();
    let (mut te, mut re) = (Vec::new(), Vec::new());
    for (k, r) in relations.iter().enumerate() {
        let (a, b) = (trajectory.pose_at(r.t1), trajectory.pose_at(r.t2));
        let (xa, xb, exact) = match (a, b) {
            (Lookup::Exact(a), Lookup::Exact(b)) => (a, b, true),
            (
                Lookup::Exact(a) | Lookup::Interpolated(a),
                Lookup::Exact(b) | Lookup::Interpolated(b),
            ) => (a, b, false),
            _ => {
                out.skipped += 1;
                continue;
            }
        };
        let est = xa.between(&xb);
        let t = (est.t - r.delta.t).norm();
        let th = wrap_angle(est.theta() - r.delta.theta()).abs().to_degrees();
        te.push(t);
        re.push(th);
        out.per_relation.push((k, t, th));
        out.used += 1;
        if exact {
            out.exact += 1;
        } else {
            out.interpolated += 1;
        }
    }
    out.translation = ErrorStats::of(&te);
    out.rotation_deg = ErrorStats::of(&re);
    out
}

fn read_text(path: &Path) -> Result<String, IoError> {
    std::fs::read_to_string(path).map_err(|source| IoError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The numeric fields of each non-comment line, with the line number. Every line must have `n`
/// fields, all finite numbers; `what` names them for messages.
fn numeric_lines(
    text: &str,
    name: &str,
    n: usize,
    what: &str,
) -> Result<Vec<(usize, Vec<f64>)>, IoError> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let content = raw.split('#').next().unwrap_or("");
        let toks: Vec<&str> = content.split_ascii_whitespace().collect();
        if toks.is_empty() {
            continue;
        }
        let err = |message: String| IoError::Parse {
            file: name.to_string(),
            line: i + 1,
            message,
        };
        if toks.len() != n {
            return Err(err(format!(
                "expected {n} fields ({what}), found {}",
                toks.len()
            )));
        }
        let mut v = Vec::with_capacity(n);
        for (k, s) in toks.iter().enumerate() {
            match s.parse::<f64>() {
                Ok(x) if x.is_finite() => v.push(x),
                _ => return Err(err(format!("field {} '{s}' is not a finite number", k + 1))),
            }
        }
        out.push((i + 1, v));
    }
    Ok(out)
}

/// Parse a relations file (`t1 t2 x y z roll pitch yaw`).
pub fn parse_relations(text: &str, name: &str) -> Result<Vec<Relation>, IoError> {
    let rows = numeric_lines(text, name, 8, "t1 t2 x y z roll pitch yaw")?;
    if rows.is_empty() {
        return Err(IoError::Invalid {
            file: name.to_string(),
            message: "no relations".into(),
        });
    }
    Ok(rows
        .into_iter()
        .map(|(line, v)| Relation {
            t1: v[0],
            t2: v[1],
            delta: Pose2::new(v[2], v[3], v[7]),
            line,
        })
        .collect())
}

pub fn read_relations(path: &Path) -> Result<Vec<Relation>, IoError> {
    parse_relations(&read_text(path)?, &path.display().to_string())
}

/// Parse a `t x y theta` trajectory.
pub fn parse_trajectory(text: &str, name: &str) -> Result<Trajectory, IoError> {
    let rows = numeric_lines(text, name, 4, "t x y theta")?;
    if rows.is_empty() {
        return Err(IoError::Invalid {
            file: name.to_string(),
            message: "no poses".into(),
        });
    }
    Ok(Trajectory::new(
        rows.into_iter()
            .map(|(_, v)| (v[0], Pose2::new(v[1], v[2], v[3])))
            .collect(),
    ))
}

pub fn read_trajectory(path: &Path) -> Result<Trajectory, IoError> {
    parse_trajectory(&read_text(path)?, &path.display().to_string())
}

/// Parse a stamps file (`<vertex id> <timestamp>` per line): id → (stamp, line).
pub fn parse_stamps(text: &str, name: &str) -> Result<BTreeMap<u64, (f64, usize)>, IoError> {
    let mut out = BTreeMap::new();
    for (line, v) in numeric_lines(text, name, 2, "vertex id and timestamp")? {
        let err = |message: String| IoError::Parse {
            file: name.to_string(),
            line,
            message,
        };
        let id = v[0];
        if id < 0.0 || id.fract() != 0.0 || id >= 2f64.powi(56) {
            return Err(err(format!(
                "vertex id {id} is not a non-negative integer id"
            )));
        }
        if let Some((_, first)) = out.insert(id as u64, (v[1], line)) {
            return Err(err(format!(
                "vertex {id} stamped twice (first at line {first})"
            )));
        }
    }
    Ok(out)
}

/// The trajectory of a graph's `VERTEX_SE2` poses at the stamps of `stamps` (from
/// [`parse_stamps`]); every stamped id must be a pose of the graph. Unstamped poses are left out.
pub fn trajectory_from_graph(
    doc: &GraphFile,
    stamps: &BTreeMap<u64, (f64, usize)>,
    stamps_name: &str,
) -> Result<Trajectory, IoError> {
    let mut samples = Vec::with_capacity(stamps.len());
    for (id, &(t, line)) in stamps {
        let Some(p) = doc.poses.get(id) else {
            return Err(IoError::Parse {
                file: stamps_name.to_string(),
                line,
                message: format!("vertex {id} is not a VERTEX_SE2 pose of {}", doc.name),
            });
        };
        samples.push((t, *p));
    }
    if samples.is_empty() {
        return Err(IoError::Invalid {
            file: stamps_name.to_string(),
            message: "no stamps".into(),
        });
    }
    Ok(Trajectory::new(samples))
}
