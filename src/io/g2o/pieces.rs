//! Reading a large graph text in pieces of whole lines at once, joined in file order.
//!
//! A text cut at line boundaries into `k` pieces is read by `k` parsers on as many threads, each
//! told the file line its piece starts at, then joined left to right. The join gives what
//! reading line by line gives:
//! - the same graph: vertices and `FIX` lines merged, edges concatenated in file order;
//! - the same first error: a piece stops at its first bad line; a vertex an earlier piece
//!   declared and this piece declares again is a duplicate at the later line; of the two, the
//!   earlier line is the error, unless an earlier piece already failed.

use super::parse::{duplicate_vertex, GraphParser};
use super::ReadOptions;
use crate::io::{GraphFile, IoError};

/// Bytes per piece below which cutting does not pay (a thread's start costs about as much as
/// reading some kilobytes).
const PIECE_MIN_BYTES: usize = 64 * 1024;

/// How many pieces to read a text of `len` bytes in: one per available core, each of at least
/// [`PIECE_MIN_BYTES`].
pub(super) fn pieces_for(len: usize) -> usize {
    if len < 2 * PIECE_MIN_BYTES {
        return 1;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (len / PIECE_MIN_BYTES).clamp(1, cores)
}

/// `text` cut into at most `k` pieces of whole lines, each with the file line it starts at.
fn split(text: &str, k: usize) -> Vec<(&str, usize)> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(k.max(1));
    let (mut start, mut line) = (0, 1);
    for p in 1..k {
        let target = (text.len() * p / k).max(start);
        // the piece ends just after the first newline at or after its share
        let Some(nl) = bytes[target..].iter().position(|&b| b == b'\n') else {
            break;
        };
        let end = target + nl + 1;
        out.push((&text[start..end], line));
        line += bytes[start..end].iter().filter(|&&b| b == b'\n').count();
        start = end;
    }
    out.push((&text[start..], line));
    out
}

/// [`super::parse_graph`] in `k` pieces (one: line by line on this thread).
pub(super) fn parse_in_pieces(
    text: &str,
    name: &str,
    opts: &ReadOptions,
    k: usize,
) -> Result<GraphFile, IoError> {
    let err = |line: usize, message: String| IoError::Parse {
        file: name.to_string(),
        line,
        message,
    };
    let read = |&(piece, first): &(&str, usize)| {
        let mut p = GraphParser::new(name, opts);
        let failed = p.read(piece, first).err();
        (p, failed)
    };
    let pieces = split(text, k);
    // the first piece on this thread, whose reading the factors are built from next
    let parts: Vec<_> = std::thread::scope(|s| {
        let others: Vec<_> = pieces[1..]
            .iter()
            .map(|p| s.spawn(move || read(p)))
            .collect();
        let first = read(&pieces[0]);
        std::iter::once(first)
            .chain(
                others
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))),
            )
            .collect()
    });
    let mut parts = parts.into_iter().zip(&pieces);
    let ((mut whole, failed), _) = parts.next().expect("at least one piece");
    if let Some((line, m)) = failed {
        return Err(err(line, m));
    }
    for ((part, failed), &(piece, first)) in parts {
        let duplicate = first_duplicate(&whole, &part, piece, first);
        // a line either fails to read or declares a duplicate, never both: the earlier is first
        if let Some((line, m)) = [duplicate, failed]
            .into_iter()
            .flatten()
            .min_by_key(|e| e.0)
        {
            return Err(err(line, m));
        }
        absorb(&mut whole, part);
    }
    whole.finish(&err)
}

/// The first line of `part` (read from `piece`, which starts at file line `first`) declaring a
/// vertex `whole` declared already, with the message reading line by line gives there.
fn first_duplicate(
    whole: &GraphParser,
    part: &GraphParser,
    piece: &str,
    first: usize,
) -> Option<(usize, String)> {
    // ids usually grow through a file: then the pieces' ids cannot meet
    let (last, _) = whole.declared.last_key_value()?;
    let (lowest, _) = part.declared.first_key_value()?;
    if lowest > last {
        return None;
    }
    let (line, id, prev) = part
        .declared
        .iter()
        .filter_map(|(id, &line)| whole.declared.get(id).map(|&prev| (line, *id, prev)))
        .min()?;
    let tag = piece
        .lines()
        .nth(line - first)
        .and_then(|l| l.split_ascii_whitespace().next())
        .unwrap_or("VERTEX");
    Some((line, duplicate_vertex(tag, id, prev)))
}

/// `part`, read after `whole` and declaring none of its vertices, joined onto it.
fn absorb(whole: &mut GraphParser, mut part: GraphParser) {
    whole.declared.append(&mut part.declared);
    whole.doc.poses.append(&mut part.doc.poses);
    whole.doc.points.append(&mut part.doc.points);
    whole.doc.lines.append(&mut part.doc.lines);
    whole.doc.edges.append(&mut part.doc.edges);
    whole.fix_lines.append(&mut part.fix_lines);
    for (tag, n) in part.doc.skipped {
        *whole.doc.skipped.entry(tag).or_insert(0) += n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A graph of every record kind, with comments, blank lines and CRLF endings.
    const GRAPH: &str = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0.1\r\n# a comment\n\
        VERTEX_SE2 2 2 0 0.2\nVERTEX_XY 10 1 1\nEDGE_SE2 0 1 1 0 0.1 1 0 0 1 0 1\n\n\
        EDGE_SE2 1 2 1 0 0.1 1 0 0 1 0 1 # trailing\nEDGE_SE2_XY 1 10 0 1 1 0 1\n\
        VERTEX_XY 11 2 1\nEDGE_SE2_XY 2 11 0 1 1 0 1\nFIX 0\nVERTEX_SE2 3 3 0 0.3\n\
        EDGE_SE2 2 3 1 0 0.1 1 0 0 1 0 1\nEDGE_SE2 0 3 3 0 0.3 1 0 0 1 0 1\n";

    fn read(text: &str, k: usize, skip_unknown: bool) -> String {
        let opts = ReadOptions { skip_unknown };
        match parse_in_pieces(text, "g.g2o", &opts, k) {
            Ok(doc) => format!("{doc:?}"),
            Err(e) => format!("error: {e}"),
        }
    }

    #[test]
    fn pieces_cover_the_text_with_their_first_lines() {
        for k in 1..=20 {
            let pieces = split(GRAPH, k);
            assert!(pieces.len() <= k.max(1));
            assert_eq!(pieces.iter().map(|p| p.0).collect::<String>(), GRAPH);
            for (piece, first) in &pieces {
                let at = piece.as_ptr() as usize - GRAPH.as_ptr() as usize;
                let before = GRAPH[..at].matches('\n').count();
                assert_eq!(*first, before + 1, "k = {k}");
                assert!(at == 0 || GRAPH.as_bytes()[at - 1] == b'\n', "k = {k}");
            }
        }
    }

    #[test]
    fn any_number_of_pieces_reads_the_same_graph() {
        let whole = read(GRAPH, 1, false);
        assert!(whole.starts_with("GraphFile"), "{whole}");
        for k in 2..=20 {
            assert_eq!(read(GRAPH, k, false), whole, "k = {k}");
        }
    }

    /// Every single-line corruption of the graph, and a duplicate of each vertex line placed
    /// after every line: the error (or graph) is the line-by-line reader's for any cut.
    #[test]
    fn any_number_of_pieces_reports_the_first_error() {
        let lines: Vec<&str> = GRAPH.split_inclusive('\n').collect();
        let mut texts = Vec::new();
        for (n, l) in lines.iter().enumerate() {
            for bad in [
                "EDGE_SE2 0 1 x\n",
                "BOGUS 1\n",
                "FIX 99\n",
                "VERTEX_SE2 1 0 0 0\n",
            ] {
                let mut t = lines.clone();
                t.insert(n, bad);
                texts.push(t.concat());
            }
            if l.starts_with("VERTEX") {
                for at in n + 1..=lines.len() {
                    let mut t = lines.clone();
                    t.insert(at, l);
                    // and a bad line after it, which the duplicate comes before
                    t.push("EDGE_SE2 0\n");
                    texts.push(t.concat());
                }
            }
        }
        for text in &texts {
            for skip in [false, true] {
                let whole = read(text, 1, skip);
                for k in 2..=12 {
                    assert_eq!(read(text, k, skip), whole, "k = {k} on\n{text}");
                }
            }
        }
    }
}
