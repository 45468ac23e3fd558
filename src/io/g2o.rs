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

use super::document::{Edge, EdgeKind, GraphFile, LineVertex, VertexKind};
use super::IoError;
use crate::keys::{line_key, point_key, pose_key};
use flatsam_factors::nalgebra::{Matrix2, Matrix3};
use flatsam_factors::{Line2, Point2, Pose2, Values};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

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

struct Fields<'a> {
    it: std::str::SplitAsciiWhitespace<'a>,
    tag: &'a str,
    n: usize,
}

impl<'a> Fields<'a> {
    fn next(&mut self, what: &str) -> Result<&'a str, String> {
        self.n += 1;
        self.it
            .next()
            .ok_or_else(|| format!("{}: missing field {} ({what})", self.tag, self.n))
    }
    fn id(&mut self, what: &str) -> Result<u64, String> {
        let s = self.next(what)?;
        let v: u64 = s.parse().map_err(|_| {
            format!(
                "{}: {what} '{s}' is not a non-negative integer id",
                self.tag
            )
        })?;
        if v > MAX_ID {
            return Err(format!(
                "{}: {what} {v} is too large (ids must be below 2^56)",
                self.tag
            ));
        }
        Ok(v)
    }
    fn num(&mut self, what: &str) -> Result<f64, String> {
        let s = self.next(what)?;
        let v: f64 = s
            .parse()
            .map_err(|_| format!("{}: {what} '{s}' is not a number", self.tag))?;
        if !v.is_finite() {
            return Err(format!("{}: {what} is {s}, not a finite number", self.tag));
        }
        Ok(v)
    }
    fn nums<const N: usize>(&mut self, what: &str) -> Result<[f64; N], String> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.num(what)?;
        }
        Ok(out)
    }
    /// A vertex id, or `-1` for none.
    fn end_id(&mut self, what: &str) -> Result<Option<u64>, String> {
        let s = self.next(what)?;
        match s.parse::<i64>() {
            Ok(-1) => Ok(None),
            Ok(v) if v >= 0 && (v as u64) <= MAX_ID => Ok(Some(v as u64)),
            _ => Err(format!(
                "{}: {what} '{s}' is neither a vertex id nor -1",
                self.tag
            )),
        }
    }
    fn end(mut self) -> Result<(), String> {
        match self.it.next() {
            None => Ok(()),
            Some(s) => Err(format!("{}: unexpected extra field '{s}'", self.tag)),
        }
    }
}

/// Record vertex `id` as declared at `line`; a second declaration is an error.
fn declare(
    declared: &mut BTreeMap<u64, usize>,
    id: u64,
    line: usize,
    tag: &str,
) -> Result<(), String> {
    match declared.insert(id, line) {
        Some(prev) => Err(format!(
            "{tag}: duplicate vertex id {id} (first declared at line {prev})"
        )),
        None => Ok(()),
    }
}

/// An edge must join two vertices.
fn not_a_loop(from: u64, to: u64, tag: &str) -> Result<(), String> {
    if from == to {
        return Err(format!("{tag}: edge from vertex {from} to itself"));
    }
    Ok(())
}

fn check_information3(m: &Matrix3<f64>, tag: &str) -> Result<(), String> {
    if m.cholesky().is_none() {
        return Err(format!(
            "{tag}: information matrix is not positive definite"
        ));
    }
    Ok(())
}

fn check_information2(m: &Matrix2<f64>, tag: &str) -> Result<(), String> {
    if m.cholesky().is_none() {
        return Err(format!(
            "{tag}: information matrix is not positive definite"
        ));
    }
    Ok(())
}

/// Parse g2o / TORO text; `name` is used in messages.
pub fn parse_graph(text: &str, name: &str, opts: &ReadOptions) -> Result<GraphFile, IoError> {
    let err = |line: usize, message: String| IoError::Parse {
        file: name.to_string(),
        line,
        message,
    };
    let mut doc = GraphFile {
        name: name.to_string(),
        ..Default::default()
    };
    // where each vertex was declared, and each FIX line
    let mut declared: BTreeMap<u64, usize> = BTreeMap::new();
    let mut fix_lines: Vec<(u64, usize)> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let content = match raw.find('#') {
            Some(p) => &raw[..p],
            None => raw,
        };
        let mut it = content.split_ascii_whitespace();
        let Some(tag) = it.next() else { continue };
        let mut f = Fields { it, tag, n: 0 };
        let res: Result<(), String> = (|| {
            match tag {
                "VERTEX_SE2" | "VERTEX2" => {
                    let id = f.id("id")?;
                    let [x, y, th] = f.nums::<3>("pose")?;
                    f.end()?;
                    declare(&mut declared, id, line_no, tag)?;
                    doc.poses.insert(id, Pose2::new(x, y, th));
                }
                "VERTEX_XY" => {
                    let id = f.id("id")?;
                    let [x, y] = f.nums::<2>("position")?;
                    f.end()?;
                    declare(&mut declared, id, line_no, tag)?;
                    doc.points.insert(id, Point2::new(x, y));
                }
                "VERTEX_LINE2D" => {
                    let id = f.id("id")?;
                    let [theta, rho] = f.nums::<2>("line")?;
                    let ends = [f.end_id("first end point")?, f.end_id("second end point")?];
                    f.end()?;
                    declare(&mut declared, id, line_no, tag)?;
                    let vertex = LineVertex {
                        line: Line2::new(theta, rho),
                        endpoints: ends,
                    };
                    doc.lines.insert(id, vertex);
                }
                "EDGE_SE2_LINE2D" => {
                    let from = f.id("pose id")?;
                    let to = f.id("line id")?;
                    let [theta, rho] = f.nums::<2>("measurement")?;
                    let v = f.nums::<3>("information")?;
                    f.end()?;
                    // the canonical form (ρ ≥ 0) flips ρ, and with it the cross term
                    let cross = if rho < 0.0 { -v[1] } else { v[1] };
                    let information = Matrix2::new(v[0], cross, cross, v[2]);
                    check_information2(&information, tag)?;
                    not_a_loop(from, to, tag)?;
                    doc.edges.push(Edge {
                        from,
                        to,
                        kind: EdgeKind::Line {
                            measured: Line2::new(theta, rho),
                            information,
                        },
                        line: line_no,
                    });
                }
                "EDGE_SE2" | "EDGE2" => {
                    let from = f.id("from id")?;
                    let to = f.id("to id")?;
                    let [dx, dy, dth] = f.nums::<3>("measurement")?;
                    let v = f.nums::<6>("information")?;
                    f.end()?;
                    let information = if tag == "EDGE_SE2" {
                        Matrix3::new(v[0], v[1], v[2], v[1], v[3], v[4], v[2], v[4], v[5])
                    } else {
                        // TORO: xx xy yy tt xt yt
                        Matrix3::new(v[0], v[1], v[4], v[1], v[2], v[5], v[4], v[5], v[3])
                    };
                    check_information3(&information, tag)?;
                    not_a_loop(from, to, tag)?;
                    doc.edges.push(Edge {
                        from,
                        to,
                        kind: EdgeKind::Pose {
                            measured: Pose2::new(dx, dy, dth),
                            information,
                        },
                        line: line_no,
                    });
                }
                "EDGE_SE2_XY" => {
                    let from = f.id("pose id")?;
                    let to = f.id("point id")?;
                    let [dx, dy] = f.nums::<2>("measurement")?;
                    let v = f.nums::<3>("information")?;
                    f.end()?;
                    let information = Matrix2::new(v[0], v[1], v[1], v[2]);
                    check_information2(&information, tag)?;
                    not_a_loop(from, to, tag)?;
                    doc.edges.push(Edge {
                        from,
                        to,
                        kind: EdgeKind::Point {
                            measured: Point2::new(dx, dy),
                            information,
                        },
                        line: line_no,
                    });
                }
                "FIX" => {
                    let first = f.id("id")?;
                    fix_lines.push((first, line_no));
                    for s in f.it.by_ref() {
                        let id: u64 = s.parse().map_err(|_| {
                            format!("FIX: id '{s}' is not a non-negative integer id")
                        })?;
                        fix_lines.push((id, line_no));
                    }
                }
                _ => {
                    if opts.skip_unknown {
                        *doc.skipped.entry(tag.to_string()).or_insert(0) += 1;
                    } else {
                        return Err(format!(
                            "unknown tag '{tag}' (use --skip-unknown to skip such lines)"
                        ));
                    }
                }
            }
            Ok(())
        })();
        res.map_err(|m| err(line_no, m))?;
    }
    if doc.edges.is_empty() && !doc.has_vertices() {
        return Err(IoError::Invalid {
            file: name.to_string(),
            message: "no vertices or edges".into(),
        });
    }
    check_references(&doc, &err)?;
    for (id, v) in &doc.lines {
        for p in v.endpoints.iter().flatten() {
            if !doc.points.contains_key(p) {
                return Err(err(
                    declared.get(id).copied().unwrap_or(0),
                    format!("VERTEX_LINE2D: end point {p} of line {id} is not a point vertex"),
                ));
            }
        }
    }
    for (id, line) in fix_lines {
        if !doc.poses.contains_key(&id)
            && !doc.points.contains_key(&id)
            && !doc.lines.contains_key(&id)
            && !doc.pose_ids().contains(&id)
        {
            return Err(err(line, format!("FIX: unknown vertex {id}")));
        }
        doc.fixed.insert(id);
    }
    Ok(doc)
}

/// Every edge must connect vertices of the right type: declared ones if the file declares any.
fn check_references(
    doc: &GraphFile,
    err: &dyn Fn(usize, String) -> IoError,
) -> Result<(), IoError> {
    let declared = doc.has_vertices();
    let kind_of = |id: u64| {
        if doc.poses.contains_key(&id) {
            Some(VertexKind::Pose)
        } else if doc.points.contains_key(&id) {
            Some(VertexKind::Point)
        } else if doc.lines.contains_key(&id) {
            Some(VertexKind::Line)
        } else {
            None
        }
    };
    // For vertex-less files, the type of every id is implied by its first use.
    let mut implied: BTreeMap<u64, (VertexKind, usize)> = BTreeMap::new();
    for e in &doc.edges {
        let tag = match e.kind {
            EdgeKind::Pose { .. } => "EDGE_SE2",
            EdgeKind::Point { .. } => "EDGE_SE2_XY",
            EdgeKind::Line { .. } => "EDGE_SE2_LINE2D",
        };
        for (id, want) in [(e.from, VertexKind::Pose), (e.to, e.target())] {
            if declared {
                match kind_of(id) {
                    Some(k) if k == want => {}
                    Some(_) => {
                        return Err(err(
                            e.line,
                            format!("{tag}: vertex {id} is not a {}", want.as_str()),
                        ))
                    }
                    None => {
                        return Err(err(
                            e.line,
                            format!("{tag}: edge refers to unknown vertex {id}"),
                        ))
                    }
                }
            } else if let Some(&(k, first)) = implied.get(&id) {
                if k != want {
                    return Err(err(
                        e.line,
                        format!(
                            "{tag}: vertex {id} is used as a {} here but not at line {first}",
                            want.as_str()
                        ),
                    ));
                }
            } else {
                implied.insert(id, (want, e.line));
            }
        }
    }
    Ok(())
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
