//! Line extraction measured: precision and recall against simulated walls, speed on one core, and
//! the consistency (NEES) of the `(α, ρ)` covariance across distances and incidence angles.
//!
//! `cargo bench --bench lines` (about half a minute). Scans: 361 beams over 180°, σ_r = 1 cm,
//! σ_b = 0.1°, 30 m range, in three simulated buildings seen from random free poses.

use flatsam_factors::lines::{
    line_difference, Incremental, LineExtractionParams, LineExtractor, SplitAndMerge,
};
use flatsam_factors::nalgebra::Vector2;
use flatsam_factors::scan_match::RangeBearingNoise;
use flatsam_factors::testing::scan::polygon;
use flatsam_factors::testing::Rng;
use flatsam_factors::{LaserScan, Line2, Point2, Pose2};
use std::f64::consts::PI;
use std::time::Instant;

type Wall = (Point2, Point2);
/// A world: its name, walls, and the box robots stand in `(x₀, y₀, x₁, y₁)`.
type World = (&'static str, Vec<Wall>, (f64, f64, f64, f64));

fn p(x: f64, y: f64) -> Point2 {
    Point2::new(x, y)
}

fn boxes(walls: &mut Vec<Wall>, at: &[(f64, f64)], half: (f64, f64)) {
    for &(x, y) in at {
        walls.extend(polygon(&[
            (x - half.0, y - half.1),
            (x + half.0, y - half.1),
            (x + half.0, y + half.1),
            (x - half.0, y + half.1),
        ]));
    }
}

/// Three buildings: offices around a block, a hall with pillars, a corridor with doors.
fn worlds() -> Vec<World> {
    let mut block = polygon(&[(-10.0, -6.0), (10.0, -6.0), (10.0, 6.0), (-10.0, 6.0)]);
    block.extend(polygon(&[
        (-8.0, -4.0),
        (8.0, -4.0),
        (8.0, 4.0),
        (-8.0, 4.0),
    ]));
    boxes(
        &mut block,
        &[(-3.0, -5.8), (4.0, -4.2), (9.8, 1.0)],
        (0.25, 0.2),
    );
    let mut hall = polygon(&[(-12.0, -8.0), (12.0, -8.0), (12.0, 8.0), (-12.0, 8.0)]);
    boxes(
        &mut hall,
        &[
            (-6.0, -4.0),
            (0.0, -4.0),
            (6.0, -4.0),
            (-6.0, 4.0),
            (0.0, 4.0),
            (6.0, 4.0),
        ],
        (0.4, 0.4),
    );
    hall.extend(polygon(&[
        (-3.0, -0.5),
        (1.0, 0.7),
        (0.7, 1.2),
        (-3.3, 0.0),
    ]));
    let mut corridor = Vec::new();
    for k in 0..8 {
        let x = -20.0 + k as f64 * 5.0;
        corridor.push((p(x, 1.5), p(x + 4.0, 1.5)));
        corridor.push((p(x + 4.0, 1.5), p(x + 4.0, 4.0)));
        corridor.push((p(x + 5.0, 4.0), p(x + 5.0, 1.5)));
        corridor.push((p(x + 1.0, -1.5), p(x + 5.0, -1.5)));
    }
    corridor.push((p(-20.0, -1.5), p(-20.0, 1.5)));
    vec![
        ("block", block, (-9.0, -5.0, 9.0, 5.0)),
        ("hall", hall, (-11.0, -7.0, 11.0, 7.0)),
        ("corridor", corridor, (-18.0, -1.0, 18.0, 1.0)),
    ]
}

/// The nearest wall along a ray: (range, wall index).
fn cast(o: &Point2, u: &Vector2<f64>, walls: &[Wall]) -> Option<(f64, usize)> {
    let mut best: Option<(f64, usize)> = None;
    for (i, (a, b)) in walls.iter().enumerate() {
        let e = b - a;
        let den = -u.x * e.y + u.y * e.x;
        if den.abs() < 1e-12 {
            continue;
        }
        let r = a - o;
        let t = (-r.x * e.y + r.y * e.x) / den;
        let s = (u.x * r.y - u.y * r.x) / den;
        if t > 1e-9 && (0.0..=1.0).contains(&s) && best.is_none_or(|b| t < b.0) {
            best = Some((t, i));
        }
    }
    best
}

/// A noisy scan and the wall each beam hit.
fn scan(
    pose: &Pose2,
    walls: &[Wall],
    surface: f64,
    rng: &mut Rng,
) -> (LaserScan, Vec<Option<usize>>) {
    let n = 361;
    let offsets: Vec<f64> = (0..walls.len()).map(|_| surface * rng.normal()).collect();
    let angles: Vec<f64> = (0..n)
        .map(|i| -PI / 2.0 + i as f64 * PI / (n - 1) as f64)
        .collect();
    let mut hits = Vec::with_capacity(n);
    let ranges = angles
        .iter()
        .map(|a| {
            let b = pose.theta() + a + 0.1f64.to_radians() * rng.normal();
            let u = Vector2::new(b.cos(), b.sin());
            match cast(&pose.t, &u, walls) {
                Some((t, w)) if t < 30.0 => {
                    hits.push(Some(w));
                    // a wall displaced along its normal by its offset: the range grows by
                    // offset / cos(incidence)
                    let (a0, b0) = walls[w];
                    let d = b0 - a0;
                    let nrm = Vector2::new(-d.y, d.x).normalize();
                    let c = nrm.dot(&u).abs().max(0.2);
                    t + offsets[w] / c + 0.01 * rng.normal()
                }
                _ => {
                    hits.push(None);
                    30.0
                }
            }
        })
        .collect();
    (
        LaserScan::try_new(angles, ranges, 0.05, 30.0).unwrap(),
        hits,
    )
}

/// A free pose inside the world's box (not within 0.4 m of a wall).
fn free_pose(walls: &[Wall], area: (f64, f64, f64, f64), rng: &mut Rng) -> Pose2 {
    loop {
        let x = area.0 + (area.2 - area.0) * rng.uniform();
        let y = area.1 + (area.3 - area.1) * rng.uniform();
        let q = p(x, y);
        let clear = walls.iter().all(|(a, b)| {
            let d = b - a;
            let s = ((q - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
            (a + d * s - q).norm() > 0.4
        });
        if clear {
            return Pose2::new(x, y, rng.symmetric(PI));
        }
    }
}

#[derive(Default)]
struct Tally {
    extracted: usize,
    correct: usize,
    visible: usize,
    found: usize,
    seconds: f64,
    scans: usize,
}

impl Tally {
    fn add(&mut self, o: &Tally) {
        self.extracted += o.extracted;
        self.correct += o.correct;
        self.visible += o.visible;
        self.found += o.found;
        self.seconds += o.seconds;
        self.scans += o.scans;
    }
    fn row(&self, extractor: &str, world: &str) {
        println!(
            "| {extractor} | {world} | {} | {:.3} | {:.3} | {:.0} |",
            self.extracted,
            self.correct as f64 / self.extracted.max(1) as f64,
            self.found as f64 / self.visible.max(1) as f64,
            self.scans as f64 / self.seconds
        );
    }
}

fn measure(
    x: &dyn LineExtractor,
    scans: &[(Pose2, LaserScan, Vec<Option<usize>>)],
    walls: &[Wall],
    t: &mut Tally,
) {
    let start = Instant::now();
    let all: Vec<_> = scans.iter().map(|(_, s, _)| x.extract(s)).collect();
    t.seconds += start.elapsed().as_secs_f64();
    t.scans += scans.len();
    for ((pose, _, hits), segs) in scans.iter().zip(&all) {
        let local: Vec<(Line2, Point2, Point2)> = walls
            .iter()
            .map(|(a, b)| {
                let (a, b) = (pose.transform_to(a), pose.transform_to(b));
                (Line2::through(&a, &b).unwrap(), a, b)
            })
            .collect();
        let on = |w: usize, s: &flatsam_factors::lines::LineSegment| {
            let (l, a, b) = &local[w];
            let m = s.midpoint();
            line_difference(l, &s.line).x.abs() < 2f64.to_radians()
                && l.signed_distance(&m).abs() < 0.05
                && (m - a).dot(&(b - a)) >= -0.05
                && (m - b).dot(&(a - b)) >= -0.05
        };
        t.extracted += segs.len();
        t.correct += segs
            .iter()
            .filter(|s| (0..walls.len()).any(|w| on(w, s)))
            .count();
        // a wall is visible when at least 12 beams hit it over at least 0.5 m
        for w in 0..walls.len() {
            let pts: Vec<usize> = (0..hits.len()).filter(|&i| hits[i] == Some(w)).collect();
            if pts.len() < 12 {
                continue;
            }
            let (first, last) = (pts[0], pts[pts.len() - 1]);
            let ray = |i: usize| {
                let a = pose.theta() - PI / 2.0 + i as f64 * PI / 360.0;
                cast(&pose.t, &Vector2::new(a.cos(), a.sin()), walls).map(|h| h.0)
            };
            let (Some(r1), Some(r2)) = (ray(first), ray(last)) else {
                continue;
            };
            let a1 = -PI / 2.0 + first as f64 * PI / 360.0;
            let a2 = -PI / 2.0 + last as f64 * PI / 360.0;
            let span = (p(r1 * a1.cos(), r1 * a1.sin()) - p(r2 * a2.cos(), r2 * a2.sin())).norm();
            if span < 0.5 {
                continue;
            }
            t.visible += 1;
            if segs.iter().any(|s| on(w, s)) {
                t.found += 1;
            }
        }
    }
}

fn extraction() {
    println!("## Extraction: simulated buildings, 361 beams over 180°, 300 scans each\n");
    println!("| extractor | world | segments | precision | recall | scans/s (one core) |");
    println!("|---|---|---:|---:|---:|---:|");
    let extractors: Vec<Box<dyn LineExtractor>> = vec![
        Box::new(SplitAndMerge::default()),
        Box::new(Incremental::default()),
    ];
    let mut rng = Rng::new(2026);
    let worlds = worlds();
    let data: Vec<Vec<_>> = worlds
        .iter()
        .map(|(_, walls, area)| {
            (0..300)
                .map(|_| {
                    let pose = free_pose(walls, *area, &mut rng);
                    let (s, hits) = scan(&pose, walls, 0.0, &mut rng);
                    (pose, s, hits)
                })
                .collect()
        })
        .collect();
    for x in &extractors {
        let mut total = Tally::default();
        for ((name, walls, _), scans) in worlds.iter().zip(&data) {
            let mut t = Tally::default();
            // warm up, then time
            let _ = scans
                .iter()
                .take(20)
                .map(|(_, s, _)| x.extract(s).len())
                .sum::<usize>();
            measure(x.as_ref(), scans, walls, &mut t);
            t.row(x.name(), name);
            total.add(&t);
        }
        total.row(x.name(), "all");
    }
}

/// NEES of the extracted line of one wall, over trials, at a distance and an incidence angle.
fn nees(
    x: &dyn LineExtractor,
    dist: f64,
    incidence: f64,
    surface: f64,
    trials: usize,
) -> (f64, usize) {
    let mut rng = Rng::new((dist * 100.0 + incidence * 1000.0) as u64);
    // the wall: 6 m long, its middle `dist` straight ahead, its normal `incidence` from the beam
    // that meets it there
    let n = Vector2::new(incidence.cos(), incidence.sin());
    let d = Vector2::new(-n.y, n.x);
    let c = Vector2::new(dist, 0.0);
    let wall = [(c - d * 3.0, c + d * 3.0)];
    let truth = Line2::new(incidence, n.dot(&c));
    let (mut sum, mut used) = (0.0, 0);
    for _ in 0..trials {
        let (s, _) = scan(&Pose2::identity(), &wall, surface, &mut rng);
        let segs = x.extract(&s);
        let Some(seg) = segs.iter().max_by_key(|s| s.points) else {
            continue;
        };
        let e = line_difference(&truth, &seg.line);
        if let Some(i) = seg.covariance.try_inverse() {
            sum += e.dot(&(i * e));
            used += 1;
        }
    }
    (sum / used.max(1) as f64, used)
}

fn consistency() {
    println!("\n## Consistency: mean NEES of (α, ρ) over 500 scans of one 6 m wall, its middle at the distance and incidence given (2 is exact)\n");
    let exact = SplitAndMerge::try_new(LineExtractionParams {
        noise: RangeBearingNoise::try_new(0.01, 0.1f64.to_radians()).unwrap(),
        ..LineExtractionParams::default()
    })
    .unwrap();
    let with_surface = SplitAndMerge::default();
    println!("| distance (m) | incidence (°) | NEES, no surface error | NEES, surface offset σ_s = 1.5 cm (model: offset and tilt) |");
    println!("|---:|---:|---:|---:|");
    for dist in [1.0, 3.0, 6.0, 10.0] {
        for inc in [0.0f64, 30.0, 50.0, 65.0] {
            let a = inc.to_radians();
            let (e0, n0) = nees(&exact, dist, a, 0.0, 500);
            let (e1, n1) = nees(&with_surface, dist, a, 0.015, 500);
            println!("| {dist} | {inc} | {e0:.2} ({n0}) | {e1:.2} ({n1}) |");
        }
    }
}

fn main() {
    extraction();
    consistency();
}
