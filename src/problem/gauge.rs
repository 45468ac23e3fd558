//! Connected components and the gauge: each component anchored by its `FIX` vertices, or by its
//! first vertex when it has none.

use super::Component;
use crate::io::{GraphFile, VertexKind};
use flatsam_factors::Key;
use std::collections::{BTreeMap, BTreeSet};

pub(super) struct UnionFind(pub(super) Vec<usize>);

impl UnionFind {
    pub(super) fn find(&mut self, mut i: usize) -> usize {
        while self.0[i] != i {
            self.0[i] = self.0[self.0[i]];
            i = self.0[i];
        }
        i
    }
    pub(super) fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // keep the smaller index as root: deterministic
            let (lo, hi) = (ra.min(rb), ra.max(rb));
            self.0[hi] = lo;
        }
    }
}

/// The fixed keys and the components of the graph whose vertices are `verts` (joined in `uf`;
/// `has_edge` for each), with what was chosen in `notes`.
pub(super) fn components_and_gauge(
    doc: &GraphFile,
    verts: &[(VertexKind, u64)],
    mut uf: UnionFind,
    has_edge: &[bool],
    notes: &mut Vec<String>,
) -> (BTreeSet<Key>, Vec<Component>) {
    // components and gauge
    let mut members: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for i in 0..verts.len() {
        let r = uf.find(i);
        members.entry(r).or_default().push(i);
    }
    let key_of = |i: usize| verts[i].0.key(verts[i].1);
    // a fixed vertex no edge touches (the end points of line landmarks) is held where it is and
    // takes no part in the solve: it is no component of the graph
    let (alone, members): (Vec<Vec<usize>>, Vec<Vec<usize>>) = members
        .into_values()
        .partition(|m| m.len() == 1 && !has_edge[m[0]] && doc.fixed.contains(&verts[m[0]].1));
    let mut fixed: BTreeSet<Key> = alone.iter().map(|m| key_of(m[0])).collect();
    let mut components = Vec::new();
    let several = members.len() > 1;
    for (ci, m) in members.iter().enumerate() {
        let count = |k: VertexKind| m.iter().filter(|&&i| verts[i].0 == k).count();
        let (poses, points, lines) = (
            count(VertexKind::Pose),
            count(VertexKind::Point),
            count(VertexKind::Line),
        );
        let anchors: Vec<u64> = m
            .iter()
            .map(|&i| verts[i].1)
            .filter(|id| doc.fixed.contains(id))
            .collect();
        let auto_anchor = anchors.is_empty();
        let isolated = m.len() == 1 && !has_edge[m[0]];
        let anchors = if isolated && auto_anchor {
            // nothing observes it: leave it free, so the solver reports it unconstrained
            notes.push(format!(
                "{} {} has no edges",
                verts[m[0]].0.as_str(),
                verts[m[0]].1
            ));
            Vec::new()
        } else if auto_anchor {
            // members are sorted: poses first, by id
            let first = m[0];
            let comp = if several {
                format!(" of component {}", ci + 1)
            } else {
                String::new()
            };
            notes.push(format!(
                "gauge: nothing is fixed, holding {} {} fixed (first vertex{comp}, {poses} poses, {points} points, {lines} lines)",
                verts[first].0.as_str(),
                verts[first].1,
            ));
            fixed.insert(key_of(first));
            vec![verts[first].1]
        } else {
            for &i in m {
                if doc.fixed.contains(&verts[i].1) {
                    fixed.insert(key_of(i));
                }
            }
            anchors
        };
        components.push(Component {
            poses,
            points,
            lines,
            anchors,
            auto_anchor,
        });
    }
    if several {
        notes.push(format!(
            "the graph has {} disconnected components, each anchored on its own",
            components.len()
        ));
    }
    if !alone.is_empty() {
        notes.push(format!(
            "{} fixed vertices without edges (such as the end points of line landmarks) stay where they are",
            alone.len()
        ));
    }
    (fixed, components)
}
