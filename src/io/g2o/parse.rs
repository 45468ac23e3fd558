//! Reading g2o and TORO text: one record per line, checked field by field, then the checks
//! that need the whole file.

use super::{ReadOptions, MAX_ID};
use crate::io::document::{Edge, EdgeKind, GraphFile, LineVertex, VertexKind};
use crate::io::IoError;
use flatsam_factors::nalgebra::{Matrix2, Matrix3};
use flatsam_factors::{Line2, Point2, Pose2};
use std::collections::BTreeMap;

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
    fn end(&mut self) -> Result<(), String> {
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
        Some(prev) => Err(duplicate_vertex(tag, id, prev)),
        None => Ok(()),
    }
}

/// The message for vertex `id` declared again on a `tag` line, first declared at line `prev`.
pub(super) fn duplicate_vertex(tag: &str, id: u64, prev: usize) -> String {
    format!("{tag}: duplicate vertex id {id} (first declared at line {prev})")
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

/// Parse g2o / TORO text; `name` is used in messages. Large texts are read in pieces of whole
/// lines (one per core, at least 64 KiB each) on as many threads and joined in file order: the
/// graph, and the first error in file order, are those of reading it line by line.
pub fn parse_graph(text: &str, name: &str, opts: &ReadOptions) -> Result<GraphFile, IoError> {
    super::pieces::parse_in_pieces(text, name, opts, super::pieces::pieces_for(text.len()))
}

/// The graph read so far, with where each vertex was declared and each FIX line.
pub(super) struct GraphParser {
    pub(super) doc: GraphFile,
    pub(super) declared: BTreeMap<u64, usize>,
    pub(super) fix_lines: Vec<(u64, usize)>,
    skip_unknown: bool,
}

impl GraphParser {
    /// Nothing read yet, of the file `name`.
    pub(super) fn new(name: &str, opts: &ReadOptions) -> Self {
        GraphParser {
            doc: GraphFile {
                name: name.to_string(),
                ..Default::default()
            },
            declared: BTreeMap::new(),
            fix_lines: Vec::new(),
            skip_unknown: opts.skip_unknown,
        }
    }

    /// Read the lines of `text`, the first being line `first_line` of the file; stops at the
    /// first bad line, with its number and what is wrong.
    pub(super) fn read(&mut self, text: &str, first_line: usize) -> Result<(), (usize, String)> {
        for (i, raw) in text.lines().enumerate() {
            let line_no = first_line + i;
            let content = match raw.find('#') {
                Some(p) => &raw[..p],
                None => raw,
            };
            let mut it = content.split_ascii_whitespace();
            let Some(tag) = it.next() else { continue };
            let mut f = Fields { it, tag, n: 0 };
            self.record(&mut f, line_no).map_err(|m| (line_no, m))?;
        }
        Ok(())
    }

    /// One line's record, by its tag.
    fn record(&mut self, f: &mut Fields, line_no: usize) -> Result<(), String> {
        match f.tag {
            "VERTEX_SE2" | "VERTEX2" | "VERTEX_XY" | "VERTEX_LINE2D" => self.vertex(f, line_no),
            "EDGE_SE2_LINE2D" | "EDGE_SE2" | "EDGE2" | "EDGE_SE2_XY" => {
                let edge = edge(f, line_no)?;
                self.doc.edges.push(edge);
                Ok(())
            }
            "FIX" => {
                let first = f.id("id")?;
                self.fix_lines.push((first, line_no));
                for s in f.it.by_ref() {
                    let id: u64 = s
                        .parse()
                        .map_err(|_| format!("FIX: id '{s}' is not a non-negative integer id"))?;
                    self.fix_lines.push((id, line_no));
                }
                Ok(())
            }
            tag if self.skip_unknown => {
                *self.doc.skipped.entry(tag.to_string()).or_insert(0) += 1;
                Ok(())
            }
            tag => Err(format!(
                "unknown tag '{tag}' (use --skip-unknown to skip such lines)"
            )),
        }
    }

    /// A vertex line.
    fn vertex(&mut self, f: &mut Fields, line_no: usize) -> Result<(), String> {
        let tag = f.tag;
        let id = f.id("id")?;
        match tag {
            "VERTEX_XY" => {
                let [x, y] = f.nums::<2>("position")?;
                f.end()?;
                declare(&mut self.declared, id, line_no, tag)?;
                self.doc.points.insert(id, Point2::new(x, y));
            }
            "VERTEX_LINE2D" => {
                let [theta, rho] = f.nums::<2>("line")?;
                let ends = [f.end_id("first end point")?, f.end_id("second end point")?];
                f.end()?;
                declare(&mut self.declared, id, line_no, tag)?;
                let vertex = LineVertex {
                    line: Line2::new(theta, rho),
                    endpoints: ends,
                };
                self.doc.lines.insert(id, vertex);
            }
            _ => {
                let [x, y, th] = f.nums::<3>("pose")?;
                f.end()?;
                declare(&mut self.declared, id, line_no, tag)?;
                self.doc.poses.insert(id, Pose2::new(x, y, th));
            }
        }
        Ok(())
    }

    /// The checks that need the whole file: something in it, every edge's ends, every line's
    /// end points, every FIX.
    pub(super) fn finish(
        self,
        err: &dyn Fn(usize, String) -> IoError,
    ) -> Result<GraphFile, IoError> {
        let GraphParser {
            mut doc,
            declared,
            fix_lines,
            ..
        } = self;
        doc.edges.shrink_to_fit(); // kept through the solve: no spare capacity
        if doc.edges.is_empty() && !doc.has_vertices() {
            return Err(IoError::Invalid {
                file: doc.name.clone(),
                message: "no vertices or edges".into(),
            });
        }
        check_references(&doc, err)?;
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
        let pose_ids = doc.pose_ids();
        for (id, line) in fix_lines {
            if !doc.poses.contains_key(&id)
                && !doc.points.contains_key(&id)
                && !doc.lines.contains_key(&id)
                && !pose_ids.contains(&id)
            {
                return Err(err(line, format!("FIX: unknown vertex {id}")));
            }
            doc.fixed.insert(id);
        }
        Ok(doc)
    }
}

/// An edge line.
fn edge(f: &mut Fields, line_no: usize) -> Result<Edge, String> {
    let tag = f.tag;
    let (from, to, kind) = match tag {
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
            let measured = Line2::new(theta, rho);
            (
                from,
                to,
                EdgeKind::Line {
                    measured,
                    information,
                },
            )
        }
        "EDGE_SE2_XY" => {
            let from = f.id("pose id")?;
            let to = f.id("point id")?;
            let [dx, dy] = f.nums::<2>("measurement")?;
            let v = f.nums::<3>("information")?;
            f.end()?;
            let information = Matrix2::new(v[0], v[1], v[1], v[2]);
            check_information2(&information, tag)?;
            let measured = Point2::new(dx, dy);
            (
                from,
                to,
                EdgeKind::Point {
                    measured,
                    information,
                },
            )
        }
        _ => {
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
            let measured = Pose2::new(dx, dy, dth);
            (
                from,
                to,
                EdgeKind::Pose {
                    measured,
                    information,
                },
            )
        }
    };
    not_a_loop(from, to, tag)?;
    Ok(Edge {
        from,
        to,
        kind,
        line: line_no,
    })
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
