//! A vocabulary of descriptor words: a tree of cluster centres trained by hierarchical k-means
//! (Nistér & Stewénius 2006), its leaves the words.
//!
//! Descriptors are β-grids (non-negative, summing to 1); they are clustered in the Hellinger
//! embedding `√β`, where the Euclidean distance is close to the χ² distance the descriptors are
//! compared by, and where the mean of a cluster is a fair centre. Training is k-means++ seeded
//! from a fixed seed with Lloyd iterations, recursively on each cluster to `depth` levels with
//! `branching` children; a node with fewer than `2 · branching` descriptors becomes a leaf.
//! Quantising a descriptor descends from the root to the nearest child at each level: the word
//! is the leaf it reaches (`branching · depth` distance evaluations).
//!
//! The file format is text, versioned:
//!
//! ```text
//! flatsam-vocabulary 1 <dimension> <branching> <depth> <nodes>
//! <first child or -1> <children> <word or -1> <centre: dimension numbers>     (one line per node)
//! ```
//!
//! Node 0 is the root (its centre is unused); words are numbered in the order of their leaves.

use super::LoopClosureError;
use rand::{RngExt, SeedableRng};

/// Parameters of [`Vocabulary::train`].
#[derive(Clone, Debug, PartialEq)]
pub struct VocabularyParams {
    /// Children per node.
    pub branching: usize,
    /// Levels below the root.
    pub depth: usize,
    /// Lloyd iterations per node.
    pub iterations: usize,
    /// Seed of the k-means++ initialisation.
    pub seed: u64,
}

impl Default for VocabularyParams {
    fn default() -> Self {
        VocabularyParams {
            branching: 8,
            depth: 3,
            iterations: 25,
            seed: 2017,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
struct Node {
    /// Index of the first child (children are contiguous), if any.
    first_child: Option<usize>,
    children: usize,
    /// The word of a leaf.
    word: Option<usize>,
    centre: Vec<f32>,
}

/// A vocabulary tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Vocabulary {
    dimension: usize,
    branching: usize,
    depth: usize,
    nodes: Vec<Node>,
    words: usize,
}

fn hellinger(d: &[f32]) -> Vec<f32> {
    d.iter().map(|x| x.max(0.0).sqrt()).collect()
}

fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// k-means++ then Lloyd on `points` (indices into `data`): the centres and each point's cluster.
fn kmeans(
    data: &[Vec<f32>],
    points: &[usize],
    k: usize,
    iterations: usize,
    rng: &mut rand_pcg::Pcg64Mcg,
) -> (Vec<Vec<f32>>, Vec<usize>) {
    let dim = data[points[0]].len();
    let mut centres: Vec<Vec<f32>> = vec![data[points[rng.random_range(0..points.len())]].clone()];
    let mut d2: Vec<f32> = points
        .iter()
        .map(|&p| dist2(&data[p], &centres[0]))
        .collect();
    while centres.len() < k {
        let total: f64 = d2.iter().map(|&x| x as f64).sum();
        let pick = if total > 0.0 {
            let mut u = rng.random::<f64>() * total;
            let mut chosen = points.len() - 1;
            for (i, &x) in d2.iter().enumerate() {
                u -= x as f64;
                if u <= 0.0 {
                    chosen = i;
                    break;
                }
            }
            chosen
        } else {
            rng.random_range(0..points.len())
        };
        centres.push(data[points[pick]].clone());
        let c = centres.last().expect("just pushed");
        for (i, &p) in points.iter().enumerate() {
            d2[i] = d2[i].min(dist2(&data[p], c));
        }
    }
    let mut assign = vec![0usize; points.len()];
    for _ in 0..iterations {
        let mut changed = false;
        for (i, &p) in points.iter().enumerate() {
            let best = nearest(&centres, &data[p]);
            if best != assign[i] {
                assign[i] = best;
                changed = true;
            }
        }
        let mut sums = vec![vec![0f64; dim]; k];
        let mut counts = vec![0usize; k];
        for (i, &p) in points.iter().enumerate() {
            counts[assign[i]] += 1;
            for (s, x) in sums[assign[i]].iter_mut().zip(&data[p]) {
                *s += *x as f64;
            }
        }
        for c in 0..k {
            if counts[c] > 0 {
                centres[c] = sums[c]
                    .iter()
                    .map(|s| (s / counts[c] as f64) as f32)
                    .collect();
            }
        }
        if !changed {
            break;
        }
    }
    (centres, assign)
}

fn nearest(centres: &[Vec<f32>], x: &[f32]) -> usize {
    let mut best = (0, f32::INFINITY);
    for (c, centre) in centres.iter().enumerate() {
        let d = dist2(centre, x);
        if d < best.1 {
            best = (c, d);
        }
    }
    best.0
}

impl Vocabulary {
    /// Train on `descriptors` (β-grids of one dimension).
    pub fn train(
        descriptors: &[Vec<f32>],
        params: &VocabularyParams,
    ) -> Result<Self, LoopClosureError> {
        let dimension = descriptors.first().map_or(0, Vec::len);
        if dimension == 0 || descriptors.iter().any(|d| d.len() != dimension) {
            return Err(LoopClosureError::Vocabulary(
                "training needs descriptors of one non-zero dimension".into(),
            ));
        }
        if params.branching < 2 || params.depth == 0 {
            return Err(LoopClosureError::InvalidParameter(
                "a vocabulary needs branching >= 2 and depth >= 1".into(),
            ));
        }
        let data: Vec<Vec<f32>> = descriptors.iter().map(|d| hellinger(d)).collect();
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(params.seed);
        let mut voc = Vocabulary {
            dimension,
            branching: params.branching,
            depth: params.depth,
            nodes: vec![Node {
                first_child: None,
                children: 0,
                word: None,
                centre: vec![0.0; dimension],
            }],
            words: 0,
        };
        // breadth first: (node, its points, level)
        let mut queue = std::collections::VecDeque::from([(
            0usize,
            (0..data.len()).collect::<Vec<_>>(),
            0usize,
        )]);
        while let Some((node, points, level)) = queue.pop_front() {
            if level == params.depth || points.len() < 2 * params.branching {
                voc.nodes[node].word = Some(voc.words);
                voc.words += 1;
                continue;
            }
            let (centres, assign) = kmeans(
                &data,
                &points,
                params.branching,
                params.iterations,
                &mut rng,
            );
            let first = voc.nodes.len();
            voc.nodes[node].first_child = Some(first);
            voc.nodes[node].children = centres.len();
            for (c, centre) in centres.into_iter().enumerate() {
                voc.nodes.push(Node {
                    first_child: None,
                    children: 0,
                    word: None,
                    centre,
                });
                let members: Vec<usize> = points
                    .iter()
                    .zip(&assign)
                    .filter(|(_, &a)| a == c)
                    .map(|(&p, _)| p)
                    .collect();
                queue.push_back((first + c, members, level + 1));
            }
        }
        // words numbered in leaf order
        let mut w = 0;
        for n in &mut voc.nodes {
            if n.word.is_some() {
                n.word = Some(w);
                w += 1;
            }
        }
        Ok(voc)
    }

    /// Number of words.
    pub fn len(&self) -> usize {
        self.words
    }
    /// Whether there is no word.
    pub fn is_empty(&self) -> bool {
        self.words == 0
    }
    /// Descriptor dimension.
    pub fn dimension(&self) -> usize {
        self.dimension
    }

    /// The word of a descriptor.
    pub fn quantize(&self, descriptor: &[f32]) -> usize {
        let x = hellinger(descriptor);
        let mut node = 0;
        loop {
            let n = &self.nodes[node];
            match n.first_child {
                None => return n.word.unwrap_or(0),
                Some(first) => {
                    let mut best = (first, f32::INFINITY);
                    for c in first..first + n.children {
                        let d = dist2(&self.nodes[c].centre, &x);
                        if d < best.1 {
                            best = (c, d);
                        }
                    }
                    node = best.0;
                }
            }
        }
    }

    /// The vocabulary in its text format.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "flatsam-vocabulary 1 {} {} {} {}\n",
            self.dimension,
            self.branching,
            self.depth,
            self.nodes.len()
        );
        for n in &self.nodes {
            let first = n.first_child.map_or(-1, |c| c as i64);
            let word = n.word.map_or(-1, |w| w as i64);
            s.push_str(&format!("{first} {} {word}", n.children));
            for c in &n.centre {
                s.push_str(&format!(" {c:.5}"));
            }
            s.push('\n');
        }
        s
    }

    /// Read the text format; `name` is used in messages (`name:line: …`).
    pub fn from_text(text: &str, name: &str) -> Result<Self, LoopClosureError> {
        let err =
            |line: usize, m: String| LoopClosureError::Vocabulary(format!("{name}:{line}: {m}"));
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l))
            .filter(|(_, l)| !l.trim().is_empty());
        let (head_line, head) = lines.next().ok_or_else(|| err(1, "empty file".into()))?;
        let (dimension, branching, depth, count) =
            parse_header(head).map_err(|m| err(head_line, m))?;
        let mut nodes = Vec::with_capacity(count);
        let mut line_of = Vec::with_capacity(count);
        for (line_no, line) in lines {
            nodes.push(parse_node(line, dimension).map_err(|m| err(line_no, m))?);
            line_of.push(line_no);
        }
        if nodes.len() != count {
            return Err(err(
                head_line,
                format!(
                    "the header says {count} nodes, the file has {}",
                    nodes.len()
                ),
            ));
        }
        let words = leaves(&nodes).map_err(|i| {
            err(
                line_of[i],
                format!("node {i} is neither a proper inner node nor the next leaf"),
            )
        })?;
        Ok(Vocabulary {
            dimension,
            branching,
            depth,
            nodes,
            words,
        })
    }
}

/// The header `flatsam-vocabulary 1 DIMENSION BRANCHING DEPTH NODES`: its four counts.
fn parse_header(head: &str) -> Result<(usize, usize, usize, usize), String> {
    let h: Vec<&str> = head.split_ascii_whitespace().collect();
    if h.len() != 6 || h[0] != "flatsam-vocabulary" {
        return Err("not a flatsam vocabulary (no `flatsam-vocabulary` header)".into());
    }
    if h[1] != "1" {
        return Err(format!("format version {} is not supported (1 is)", h[1]));
    }
    let num = |s: &str, what: &str| -> Result<usize, String> {
        s.parse()
            .map_err(|_| format!("{what} '{s}' is not a count"))
    };
    let (dimension, branching, depth, count) = (
        num(h[2], "dimension")?,
        num(h[3], "branching")?,
        num(h[4], "depth")?,
        num(h[5], "nodes")?,
    );
    if dimension == 0 || count == 0 || count > 10_000_000 {
        return Err(format!("{count} nodes of dimension {dimension}"));
    }
    Ok((dimension, branching, depth, count))
}

/// A node's line: `FIRST_CHILD CHILDREN WORD` (−1 for none) and its centre's `dimension` values.
fn parse_node(line: &str, dimension: usize) -> Result<Node, String> {
    let t: Vec<&str> = line.split_ascii_whitespace().collect();
    if t.len() != 3 + dimension {
        return Err(format!(
            "expected {} fields, found {}",
            3 + dimension,
            t.len()
        ));
    }
    let int = |s: &str| {
        s.parse::<i64>()
            .map_err(|_| format!("'{s}' is not an integer"))
    };
    let (first, children, word) = (int(t[0])?, int(t[1])?, int(t[2])?);
    let centre = t[3..]
        .iter()
        .map(|s| {
            s.parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("'{s}' is not a finite number"))
        })
        .collect::<Result<Vec<f32>, _>>()?;
    Ok(Node {
        first_child: (first >= 0).then_some(first as usize),
        children: children.max(0) as usize,
        word: (word >= 0).then_some(word as usize),
        centre,
    })
}

/// The number of leaves when the tree is well formed (children in range and after their
/// parent, leaves numbered 0.. in order); else the first node that is not.
fn leaves(nodes: &[Node]) -> Result<usize, usize> {
    let mut words = 0;
    for (i, n) in nodes.iter().enumerate() {
        match (n.first_child, n.word) {
            (Some(f), None) if f > i && n.children > 0 && f + n.children <= nodes.len() => {}
            (None, Some(w)) if w == words => words += 1,
            _ => return Err(i),
        }
    }
    Ok(words)
}
