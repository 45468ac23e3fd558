//! g2o and TORO graph files.
//!
//! | tag | fields | information order |
//! |---|---|---|
//! | `VERTEX_SE2` / `VERTEX2` | `id x y θ` | |
//! | `VERTEX_XY` | `id x y` | |
//! | `EDGE_SE2` | `i j dx dy dθ` + 6 | upper triangle `I11 I12 I13 I22 I23 I33` over `(x, y, θ)` |
//! | `EDGE2` (TORO) | `i j dx dy dθ` + 6 | `xx xy yy tt xt yt` |
//! | `EDGE_SE2_XY` | `pose point dx dy` + 3 | `I11 I12 I22` |
//! | `VERTEX_LINE2D` | `id θ ρ p1 p2` | end points as point ids, `-1` for none |
//! | `EDGE_SE2_LINE2D` | `pose line θ ρ` + 3 | `I11 I12 I22` over `(θ, ρ)` |
//! | `FIX` | `id…` | |
//!
//! A line is g2o's: the points `p` with `(cos θ, sin θ)·p = ρ`, the measured one in the pose's
//! frame. g2o lets `ρ` be negative; a line read is made canonical (`ρ ≥ 0`, `θ + π`), the sign of
//! its information's cross term flipped with it, which is the same line and the same
//! measurement.
//!
//! Comments (`#` to the end of the line), blank lines and repeated whitespace are ignored. Edges may
//! run backwards (`from > to`) and may repeat; both are kept as written. A file without vertex lines
//! implies its vertices from its edges. Every problem is reported as `file:line: what is wrong`.

use super::document::{EdgeKind, GraphFile};
use super::IoError;
use crate::keys::{line_key, point_key, pose_key};
use flatsam_factors::{Line2, Point2, Pose2, Values};
use std::io::Write;
use std::path::Path;

mod parse;
mod pieces;
pub use parse::parse_graph;

/// Ids must fit a [`flatsam_factors::Key`] index.
const MAX_ID: u64 = (1 << 56) - 1;

/// Options for reading graph files.
#[derive(Clone, Debug, Default)]
#[non_exhaustive]
pub struct ReadOptions {
    /// Skip lines with unknown tags (counted per tag) instead of failing.
    pub skip_unknown: bool,
}

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// g2o: `VERTEX_SE2`, `VERTEX_XY`, `VERTEX_LINE2D`, `EDGE_SE2`, `EDGE_SE2_XY`,
    /// `EDGE_SE2_LINE2D`, `FIX`.
    G2o,
    /// TORO: `VERTEX2`, `EDGE2`; poses only.
    Toro,
}

impl Format {
    /// TORO for `.graph` and `.toro`, g2o otherwise.
    pub fn from_path(p: &Path) -> Format {
        match p.extension().and_then(|e| e.to_str()) {
            Some("graph") | Some("toro") => Format::Toro,
            _ => Format::G2o,
        }
    }
}

/// Read a g2o or TORO file.
pub fn read_graph(path: &Path, opts: &ReadOptions) -> Result<GraphFile, IoError> {
    let bytes = std::fs::read(path).map_err(|source| IoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let name = path.display().to_string();
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        let line = 1 + bytes[..e.valid_up_to()]
            .iter()
            .filter(|b| **b == b'\n')
            .count();
        IoError::Parse {
            file: name.clone(),
            line,
            message: "not UTF-8 text".into(),
        }
    })?;
    parse_graph(text, &name, opts)
}

fn pose_of(values: &Values, id: u64) -> std::io::Result<Pose2> {
    values
        .get::<Pose2>(pose_key(id))
        .copied()
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string()))
}

fn invalid(e: impl ToString) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string())
}

/// Write a g2o file: every vertex with its value in `values` (landmarks without one at the
/// file's own), the `FIX` ids, and the edges as read.
pub fn write_g2o(w: &mut dyn Write, doc: &GraphFile, values: &Values) -> std::io::Result<()> {
    for id in doc.pose_ids() {
        let p = pose_of(values, id)?;
        writeln!(w, "VERTEX_SE2 {id} {} {} {}", p.x(), p.y(), p.theta())?;
    }
    for id in doc.point_ids() {
        let p = match (values.get::<Point2>(point_key(id)), doc.points.get(&id)) {
            (Ok(p), _) | (Err(_), Some(p)) => p,
            (Err(e), None) => return Err(invalid(e)),
        };
        writeln!(w, "VERTEX_XY {id} {} {}", p.x, p.y)?;
    }
    for id in doc.line_ids() {
        let l = match (values.get::<Line2>(line_key(id)), doc.lines.get(&id)) {
            (Ok(l), _) => l,
            (Err(_), Some(v)) => &v.line,
            (Err(e), None) => return Err(invalid(e)),
        };
        let ends = doc
            .lines
            .get(&id)
            .map(|v| v.endpoints)
            .unwrap_or_default()
            .map(|e| e.map_or(-1, |p| p as i64));
        writeln!(
            w,
            "VERTEX_LINE2D {id} {} {} {} {}",
            l.alpha(),
            l.rho(),
            ends[0],
            ends[1]
        )?;
    }
    if !doc.fixed.is_empty() {
        write!(w, "FIX")?;
        for id in &doc.fixed {
            write!(w, " {id}")?;
        }
        writeln!(w)?;
    }
    for e in &doc.edges {
        match &e.kind {
            EdgeKind::Pose {
                measured: z,
                information: m,
            } => writeln!(
                w,
                "EDGE_SE2 {} {} {} {} {} {} {} {} {} {} {}",
                e.from,
                e.to,
                z.x(),
                z.y(),
                z.theta(),
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(1, 1)],
                m[(1, 2)],
                m[(2, 2)]
            )?,
            EdgeKind::Point {
                measured: z,
                information: m,
            } => writeln!(
                w,
                "EDGE_SE2_XY {} {} {} {} {} {} {}",
                e.from,
                e.to,
                z.x,
                z.y,
                m[(0, 0)],
                m[(0, 1)],
                m[(1, 1)]
            )?,
            EdgeKind::Line {
                measured: z,
                information: m,
            } => writeln!(
                w,
                "EDGE_SE2_LINE2D {} {} {} {} {} {} {}",
                e.from,
                e.to,
                z.alpha(),
                z.rho(),
                m[(0, 0)],
                m[(0, 1)],
                m[(1, 1)]
            )?,
        }
    }
    Ok(())
}

/// Write a TORO file (`VERTEX2`, `EDGE2`). TORO has no point landmarks: an error if there are any.
pub fn write_toro(w: &mut dyn Write, doc: &GraphFile, values: &Values) -> std::io::Result<()> {
    if doc.point_edge_count() > 0 || !doc.points.is_empty() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "TORO files cannot hold point landmarks (VERTEX_XY / EDGE_SE2_XY)",
        ));
    }
    if doc.line_edge_count() > 0 || !doc.lines.is_empty() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "TORO files cannot hold line landmarks (VERTEX_LINE2D / EDGE_SE2_LINE2D)",
        ));
    }
    for id in doc.pose_ids() {
        let p = pose_of(values, id)?;
        writeln!(w, "VERTEX2 {id} {} {} {}", p.x(), p.y(), p.theta())?;
    }
    for e in &doc.edges {
        if let EdgeKind::Pose {
            measured: z,
            information: m,
        } = &e.kind
        {
            writeln!(
                w,
                "EDGE2 {} {} {} {} {} {} {} {} {} {} {}",
                e.from,
                e.to,
                z.x(),
                z.y(),
                z.theta(),
                m[(0, 0)],
                m[(0, 1)],
                m[(1, 1)],
                m[(2, 2)],
                m[(0, 2)],
                m[(1, 2)]
            )?;
        }
    }
    Ok(())
}
