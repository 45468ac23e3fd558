//! The loop-closure plugin's appearance parts (word order, tf-idf, keypoints, the vocabulary)
//! against hand-computed values and brute-force references.

use flatsam_factors::loop_closure::bow::{bag, Database};
use flatsam_factors::loop_closure::keypoints::{chi2_distance, keypoints, KeypointParams};
use flatsam_factors::loop_closure::word_order::{word_order, RunWeight};
use flatsam_factors::loop_closure::{CandidateSource, Vocabulary, VocabularyParams};
use flatsam_factors::testing::scan::{Room, Sensor};
use flatsam_factors::testing::Rng;
use flatsam_factors::{Point2, Pose2};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

// ---- word order (the examples of the design note, computed by hand) ----

#[test]
fn word_order_crossing_match_keeps_the_longer_ordered_run() {
    // query A B C D E F, candidate A B D E C Y: keep A,B,D,E and skip C (crossing) and Y (unknown)
    let (a, b, c, d, e, f, y) = (0, 1, 2, 3, 4, 5, 9);
    let w = word_order(&[a, b, c, d, e, f], &[a, b, d, e, c, y], RunWeight::Matches);
    assert_eq!(w.pairs, vec![(0, 0), (1, 1), (3, 2), (4, 3)]);
    let p: f64 = (1.0 / 6.0) * 0.183333333 * 0.225 * 0.416666667;
    assert!(
        close(w.log_probability, p.ln(), 1e-8),
        "{}",
        w.log_probability
    );
    assert!(close(w.score, 4.0 / 6.0, 1e-12));
    assert!(close(w.weight, 4.0 / 6.0, 1e-12));
    assert!(close(w.ratio, 0.5, 1e-12));
    assert!(close(w.g, 1.0 / 3.0, 1e-12));
    let runs = word_order(&[a, b, c, d, e, f], &[a, b, d, e, c, y], RunWeight::Runs);
    assert!(close(runs.weight, 2.0 / 6.0, 1e-12) && close(runs.g, 0.25, 1e-12));
}

#[test]
fn word_order_repeated_word_self_transition_and_ties() {
    // a word twice in the query: emission 1/2, the later state is the likelier start
    let w = word_order(&[0, 1, 0, 2], &[0, 2], RunWeight::Matches);
    assert_eq!(w.pairs, vec![(2, 0), (3, 1)]);
    assert!(close(w.log_probability, 0.09375f64.ln(), 1e-12));
    assert!(close(w.g, 0.5, 1e-12));
    // a self transition explains a repeated observation
    let w = word_order(&[0, 1], &[0, 0, 1], RunWeight::Matches);
    assert_eq!(w.pairs, vec![(0, 0), (0, 1), (1, 2)]);
    assert!(close(w.log_probability, 0.09375f64.ln(), 1e-12));
    assert!(close(w.g, 5.0 / 9.0, 1e-12));
    // equal counts: the likelier path (later states have fewer successors)
    let w = word_order(&[0, 1, 2, 3], &[2, 3, 0, 1], RunWeight::Matches);
    assert_eq!(w.pairs, vec![(2, 0), (3, 1)]);
    assert!(close(w.log_probability, 0.1875f64.ln(), 1e-12));
    // identical sequences: the diagonal
    let w = word_order(&[0, 1, 2, 3, 4], &[0, 1, 2, 3, 4], RunWeight::Matches);
    assert_eq!(w.pairs, (0..5).map(|k| (k, k)).collect::<Vec<_>>());
    assert!(close(w.log_probability, 4.10156250e-3f64.ln(), 1e-8));
    assert!(close(w.g, 0.8, 1e-12));
    // nothing in common
    assert!(word_order(&[0, 1], &[5, 6], RunWeight::Matches)
        .pairs
        .is_empty());
}

/// Longest common subsequence length (the reference for unique words).
fn lcs(a: &[usize], b: &[usize]) -> usize {
    let mut t = vec![vec![0; b.len() + 1]; a.len() + 1];
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            t[i][j] = if a[i - 1] == b[j - 1] {
                t[i - 1][j - 1] + 1
            } else {
                t[i - 1][j].max(t[i][j - 1])
            };
        }
    }
    t[a.len()][b.len()]
}

#[test]
fn word_order_matches_the_longest_common_subsequence_of_unique_words() {
    let mut rng = Rng::new(5);
    for _ in 0..300 {
        let pick = |rng: &mut Rng, n: usize| {
            let mut v: Vec<usize> = (0..15).collect();
            for i in (1..v.len()).rev() {
                v.swap(i, rng.below(i + 1));
            }
            v.truncate(n);
            v
        };
        let (n, m) = (1 + rng.below(10), 1 + rng.below(10));
        let (q, c) = (pick(&mut rng, n), pick(&mut rng, m));
        let w = word_order(&q, &c, RunWeight::Matches);
        assert_eq!(w.pairs.len(), lcs(&q, &c), "{q:?} {c:?}");
        // ordered in both sequences
        for k in 1..w.pairs.len() {
            assert!(w.pairs[k].0 > w.pairs[k - 1].0 && w.pairs[k].1 > w.pairs[k - 1].1);
        }
        for &(s, o) in &w.pairs {
            assert_eq!(q[s], c[o]);
        }
    }
}

// ---- bag of words ----

#[test]
fn tf_idf_cosine_and_adjacency_by_hand() {
    let mut db = Database::new();
    let d0 = db.add(&[1, 1, 2], &[]);
    let d1 = db.add(&[2, 3], &[d0]);
    let d2 = db.add(&[4, 5, 5], &[]);
    assert_eq!((d0, d1, d2), (0, 1, 2));
    // idf over the raw documents: word 2 in two of three, word 1 in one
    assert!(close(db.idf(2), (3.0f64 / 2.0).ln(), 1e-12));
    assert!(close(db.idf(1), 3.0f64.ln(), 1e-12));
    assert_eq!(db.idf(7), 0.0);
    // augmented counts of d0: its own and its neighbour d1's (3.11)
    assert_eq!(db.augmented(0), bag(&[1, 1, 2, 2, 3]));
    // a query of word 3 alone: d1 holds it, d0 through adjacency (adjacency is symmetric, so the
    // two augmented documents are equal: a tie, broken by id); d2 not at all
    let m = db.query(&bag(&[3]), 5, |_| true);
    assert_eq!(m.iter().map(|x| x.document).collect::<Vec<_>>(), vec![0, 1]);
    assert_eq!(m[0].similarity, m[1].similarity);
    // d1's augmented signature: counts {1:2, 2:2, 3:1} over 5, times idf; cosine with e_3
    let (i1, i2, i3) = (3.0f64.ln(), 1.5f64.ln(), 3.0f64.ln());
    let v = [0.4 * i1, 0.4 * i2, 0.2 * i3];
    let expect = v[2] / (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    assert!(
        close(m[0].similarity, expect, 1e-12),
        "{} {expect}",
        m[0].similarity
    );
    // excluded documents are not returned
    assert!(db.query(&bag(&[3]), 5, |j| j != 1 && j != 0).is_empty());
}

// ---- keypoints and descriptors ----

#[test]
fn keypoints_turn_and_move_with_the_scan() {
    let room = Room::office();
    let sensor = Sensor::lms().noise_free();
    let mut rng = Rng::new(1);
    let params = KeypointParams::default();
    let a = Pose2::new(-1.0, -1.0, 0.3);
    let b = a.compose(&Pose2::new(0.3, 0.2, 0.5));
    let ka = keypoints(&room.scan(&a, &sensor, &mut rng), &params);
    let kb = keypoints(&room.scan(&b, &sensor, &mut rng), &params);
    assert!(ka.len() >= 4, "{} interest points", ka.len());
    // the same corners from both poses, with similar descriptors
    let mut matched = 0;
    for p in &ka {
        let world = a.transform_from(&p.point);
        if let Some(q) = kb
            .iter()
            .find(|q| (b.transform_from(&q.point) - world).norm() < 0.25)
        {
            matched += 1;
            let dtheta = flatsam_factors::wrap_angle(
                (b.theta() + q.orientation) - (a.theta() + p.orientation),
            );
            assert!(dtheta.abs() < 0.3, "orientation differs by {dtheta}");
            assert!(chi2_distance(&p.descriptor, &q.descriptor) < 0.25);
        }
    }
    assert!(
        matched >= 3,
        "{matched} of {} corners found again",
        ka.len()
    );
    // and none where there is no corner: each interest point lies near a corner of the room
    let corners: Vec<Point2> = room.walls.iter().map(|w| w.0).collect();
    for p in ka.iter().chain(&kb) {
        let pose = if ka.contains(p) { a } else { b };
        let w = pose.transform_from(&p.point);
        let d = corners
            .iter()
            .map(|c| (c - w).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(
            d < 0.6,
            "interest point at {w:?} is {d} m from the nearest corner"
        );
    }
    // bearing order, normalised descriptors
    for w in ka.windows(2) {
        assert!(w[0].bearing <= w[1].bearing);
    }
    for k in &ka {
        let s: f32 = k.descriptor.iter().sum();
        assert!((s - 1.0).abs() < 1e-4);
    }
}

// ---- vocabulary ----

#[test]
fn vocabulary_trains_quantizes_and_round_trips() {
    let mut rng = Rng::new(31);
    // three clusters of 8-dimensional "descriptors"
    let centres = [
        [0.5f32, 0.3, 0.1, 0.1, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.1, 0.1, 0.4, 0.4, 0.0, 0.0],
        [0.1, 0.0, 0.0, 0.0, 0.0, 0.1, 0.4, 0.4],
    ];
    let data: Vec<Vec<f32>> = (0..300)
        .map(|k| {
            let c = &centres[k % 3];
            let v: Vec<f32> = c
                .iter()
                .map(|x| (x + 0.02 * rng.uniform() as f32).max(0.0))
                .collect();
            let s: f32 = v.iter().sum();
            v.iter().map(|x| x / s).collect()
        })
        .collect();
    let params = VocabularyParams {
        branching: 3,
        depth: 2,
        ..VocabularyParams::default()
    };
    let voc = Vocabulary::train(&data, &params).unwrap();
    assert!(voc.len() >= 3 && voc.len() <= 9, "{}", voc.len());
    // the same cluster's members share the top-level branch: words of different clusters differ
    let w: Vec<usize> = data.iter().map(|d| voc.quantize(d)).collect();
    for k in 3..300 {
        if k % 3 != (k - 1) % 3 {
            assert_ne!(w[k], w[k - 1]);
        }
    }
    // deterministic training, exact text round trip
    assert_eq!(Vocabulary::train(&data, &params).unwrap(), voc);
    let text = voc.to_text();
    let back = Vocabulary::from_text(&text, "v.voc").unwrap();
    assert_eq!(back.to_text(), text);
    for d in &data {
        assert_eq!(back.quantize(d), voc.quantize(d));
    }
    // malformed files are errors with a line
    for (bad, what) in [
        ("", "empty"),
        ("flatsam-vocabulary 2 8 3 2 1\n", "version"),
        ("something else\n", "header"),
        (
            &text.replace("flatsam-vocabulary 1 8", "flatsam-vocabulary 1 9"),
            "fields",
        ),
    ] {
        let e = Vocabulary::from_text(bad, "v.voc").unwrap_err().to_string();
        assert!(e.contains("v.voc:"), "{what}: {e}");
    }
    // the line named is the file's, blank lines counted: after a blank line the root (made its
    // own child) stands on line 3
    let lines: Vec<&str> = text.lines().collect();
    let (_, rest) = lines[1].split_once(' ').unwrap();
    let bad = format!("{}\n\n0 {rest}\n{}\n", lines[0], lines[2..].join("\n"));
    let e = Vocabulary::from_text(&bad, "v.voc")
        .unwrap_err()
        .to_string();
    assert!(e.contains("v.voc:3: node 0 is neither"), "{e}");
    let _ = CandidateSource::Both;
}
