//! The Schur path's analysis: the independent prefix, each group's blocks of the rest, and the
//! block pattern of `S`.

use super::{Group, MIN_ELIMINATED_SHARE};
use crate::cholesky::blocked::uniform_blocks;

/// The prefix of `(col_ptr, row_idx)` made of independent small groups: each group of 1 to 3
/// columns holds a dense lower block and then the same rows, all at or past the prefix's end.
/// Returns the groups (start, size) and the prefix's length, at most `limit`.
fn independent_prefix(
    col_ptr: &[usize],
    row_idx: &[usize],
    limit: usize,
) -> (Vec<(usize, usize)>, usize) {
    let n = (col_ptr.len() - 1).min(limit);
    let column = |j: usize| &row_idx[col_ptr[j]..col_ptr[j + 1]];
    let (mut groups, mut m, mut reach) = (Vec::new(), 0, usize::MAX);
    let mut j = 0;
    while j < n {
        let first = column(j);
        if first.first() != Some(&j) {
            break;
        }
        // the largest group its next rows allow whose columns share them (a leading scalar
        // tied to the rest's first block would otherwise take that block's columns)
        let most = 1 + first[1..]
            .iter()
            .take(2)
            .enumerate()
            .take_while(|&(t, &r)| r == j + 1 + t && r < n)
            .count();
        // every group so far must reach past this one's end: none is tied to another
        let reach_with = |s: usize| reach.min(first.get(s).copied().unwrap_or(usize::MAX));
        let Some(size) = (1..=most)
            .rev()
            .find(|&s| (1..s).all(|t| column(j + t) == &first[t..]) && reach_with(s) >= j + s)
        else {
            break;
        };
        reach = reach_with(size);
        groups.push((j, size));
        j += size;
        m = j;
    }
    (groups, m)
}

/// Where the eliminated prefix ends and the rest begins.
pub(super) struct Split {
    /// The prefix's groups (start, size).
    pub(super) spans: Vec<(usize, usize)>,
    /// The prefix's length.
    pub(super) m: usize,
    /// The rest's own pattern, renumbered from 0.
    pub(super) rr_ptr: Vec<usize>,
    pub(super) rr_rows: Vec<usize>,
    /// The rest's block size.
    pub(super) d: usize,
}

impl Split {
    /// The independent prefix, when it is long enough and leaves a rest of whole `2 × 2` or
    /// `3 × 3` blocks (a last group may have taken columns of the rest's first block: the prefix
    /// is then searched again, shorter).
    pub(super) fn find(
        col_ptr: &[usize],
        row_idx: &[usize],
        min_eliminated: usize,
    ) -> Option<Split> {
        let n = col_ptr.len() - 1;
        let mut limit = n;
        // a group is at most 3 columns: two shorter searches give back what it can have taken
        for _ in 0..3 {
            let (spans, m) = independent_prefix(col_ptr, row_idx, limit);
            if m == n || m < min_eliminated || (m as f64) < MIN_ELIMINATED_SHARE * n as f64 {
                return None;
            }
            let rr_ptr: Vec<usize> = col_ptr[m..].iter().map(|p| p - col_ptr[m]).collect();
            let rr_rows: Vec<usize> = row_idx[col_ptr[m]..].iter().map(|r| r - m).collect();
            let d = uniform_blocks(&rr_ptr, &rr_rows);
            if d > 1 {
                return Some(Split {
                    spans,
                    m,
                    rr_ptr,
                    rr_rows,
                    d,
                });
            }
            limit = m - 1;
        }
        None
    }
}

/// Each group's blocks of the rest (its rows past the prefix `m`, in whole aligned blocks of
/// `d`), the blocks concatenated, and the sizes of the `Y` values and the block pairs; `None`
/// when some group's rows are not whole blocks.
#[allow(clippy::type_complexity)]
pub(super) fn group_blocks(
    spans: &[(usize, usize)],
    col_ptr: &[usize],
    row_idx: &[usize],
    m: usize,
    d: usize,
) -> Option<(Vec<Group>, Vec<u32>, usize, usize)> {
    let (mut groups, mut blocks) = (Vec::with_capacity(spans.len()), Vec::new());
    let (mut y, mut pairs) = (0, 0);
    for &(start, size) in spans {
        let rows = &row_idx[col_ptr[start] + size..col_ptr[start + 1]];
        if !rows.len().is_multiple_of(d) {
            return None;
        }
        let first = blocks.len();
        for g in rows.chunks(d) {
            let r = g[0] - m;
            if !r.is_multiple_of(d) || !g.iter().copied().eq(g[0]..g[0] + d) {
                return None;
            }
            blocks.push((r / d) as u32);
        }
        let count = blocks.len() - first;
        groups.push(Group {
            start,
            size,
            first,
            count,
            y,
            pairs,
        });
        y += size * count * d;
        pairs += count * (count + 1) / 2;
    }
    Some((groups, blocks, y, pairs))
}

/// The block pattern of `S` by block column (`nb` of them, rows ascending): the rest's own
/// blocks and every group's clique.
pub(super) fn s_columns(
    groups: &[Group],
    blocks: &[u32],
    rr_ptr: &[usize],
    rr_rows: &[usize],
    nb: usize,
    d: usize,
) -> Vec<Vec<u32>> {
    let mut columns: Vec<Vec<u32>> = vec![Vec::new(); nb];
    for (bj, column) in columns.iter_mut().enumerate() {
        let rows = &rr_rows[rr_ptr[bj * d]..rr_ptr[bj * d + 1]];
        column.extend(rows.iter().step_by(d).map(|&r| (r / d) as u32));
    }
    for g in groups {
        let own = &blocks[g.first..g.first + g.count];
        for (a, &ba) in own.iter().enumerate() {
            for &bb in &own[..=a] {
                columns[bb as usize].push(ba);
            }
        }
    }
    for c in columns.iter_mut() {
        c.sort_unstable();
        c.dedup();
    }
    columns
}

/// The scalar lower pattern of `S` from its block columns, and where each block lies in it.
pub(super) struct BlockLayout {
    pub(super) d: usize,
    /// The block rows of each block column, ascending.
    columns: Vec<Vec<u32>>,
    /// First block id of each block column.
    pub(super) first: Vec<usize>,
    pub(super) col_ptr: Vec<usize>,
    pub(super) row_idx: Vec<usize>,
    pub(super) base: Vec<usize>,
    pub(super) diag: Vec<bool>,
}

impl BlockLayout {
    /// `columns[bj]`: the block rows `bi ≥ bj` of block column `bj`, ascending, `bj` first.
    pub(super) fn new(columns: Vec<Vec<u32>>, d: usize) -> Self {
        let nb = columns.len();
        let mut first = Vec::with_capacity(nb + 1);
        let blocks: usize = columns.iter().map(Vec::len).sum();
        let (mut col_ptr, mut row_idx) = (vec![0], Vec::new());
        let (mut base, mut diag) = (vec![0; blocks * d], Vec::with_capacity(blocks));
        let mut id = 0;
        for (bj, rows) in columns.iter().enumerate() {
            first.push(id);
            debug_assert_eq!(rows.first(), Some(&(bj as u32)));
            for &bi in rows {
                diag.push(bi as usize == bj);
            }
            for c in 0..d {
                for (t, &bi) in rows.iter().enumerate() {
                    base[(id + t) * d + c] = row_idx.len();
                    let from = if bi as usize == bj { c } else { 0 };
                    row_idx.extend((from..d).map(|r| bi as usize * d + r));
                }
                col_ptr.push(row_idx.len());
            }
            id += rows.len();
        }
        first.push(id);
        BlockLayout {
            d,
            columns,
            first,
            col_ptr,
            row_idx,
            base,
            diag,
        }
    }

    /// The id of block `(bi, bj)`, `bi ≥ bj`, which the pattern holds.
    pub(super) fn block(&self, bi: u32, bj: u32) -> usize {
        let rows = &self.columns[bj as usize];
        let t = rows.binary_search(&bi).expect("a block of the pattern");
        self.first[bj as usize] + t
    }

    /// The position of entry `(r, c)` of block `id` (`r ≥ c` on the diagonal).
    pub(super) fn position(&self, id: usize, r: usize, c: usize) -> usize {
        let from = if self.diag[id] { c } else { 0 };
        self.base[id * self.d + c] + r - from
    }
}

/// The number of groups and the length of [`independent_prefix`], for the tests.
#[cfg(test)]
pub(in crate::cholesky) fn independent_prefix_for_tests(
    col_ptr: &[usize],
    row_idx: &[usize],
) -> (usize, usize) {
    let (groups, m) = independent_prefix(col_ptr, row_idx, usize::MAX);
    (groups.len(), m)
}
