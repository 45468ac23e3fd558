//! Loop-closure precision and recall against exact truth, on simulated buildings.
//!
//! The corrected logs the `slam` bench scores against are SLAM results with errors of their own
//! (on ACES even consecutive keyframes, matched directly, fail Hess et al.'s 0.2 m / 1° test
//! against them 2.8% of the time), so they cannot certify a precision of 99%. Here the truth is
//! known: a floor of 4 × 3 blocks of offices with 2 m corridors between them, the blocks'
//! walls cluttered with boxes at random places; in the *twin* floors every block is a copy of one
//! (the same boxes at the same places), so every crossing and every corridor has look-alikes. A
//! robot tours the corridors at 0.5 m/s for a random walk of 60 legs over the crossings, with odometry that
//! drifts (5% scale noise, a heading bias of 0.02 rad/s and noise) and a SICK-class scanner
//! (181 beams over 180°, σ 1 cm, 0.1°, a surface error of 5 mm per wall and scan), 10 Hz.
//! `flatsam slam`'s defaults map it, with the shipped vocabulary; each closure's measurement is
//! judged against the true relative pose of its two keyframes.
//!
//! `cargo bench --bench closures [-- SEEDS]`: the floors of seeds `1..=SEEDS` (default 3), each
//! plain, twin and bare (no boxes at all: every crossing alike but for the outer walls, when in
//! range). Prints one row per floor and the totals, per source of the candidates:
//! closures in the graph within 0.2 m and 1° of the truth (and within 0.5 m and 5°), all the
//! verified ones (those the consistency test kept out included), recall (keyframes within 1 m of
//! an earlier one more than 30 s before, with a closure in the graph), and the revisit error of
//! the final map against the truth. `CLOSURES_APPEARANCE_PREDICTION=X` and
//! `CLOSURES_PREDICTION=X` set the prediction bounds of appearance closures and of the others
//! (`VerifyParams::max_appearance_prediction_chi2`, `max_prediction_chi2`),
//! `CLOSURES_APPEARANCE_MARGINAL=X` the bound under the joint marginal
//! (`LoopParams::max_appearance_marginal_chi2`, `inf` for none), `CLOSURES_SEED=N`
//! runs seed `N` alone, `CLOSURES_DEBUG=1` prints the first wrong closures of each floor.

use flatsam::io::{LaserLog, StampedScan};
use flatsam::reference::within;
use flatsam::slam::{run, Slam, SlamParams};
use flatsam_factors::loop_closure::CandidateSource;
use flatsam_factors::testing::scan::{polygon, Rng, Room, Sensor};
use flatsam_factors::{Point2, Pose2};

/// Block size (metres) and the corridors' width.
const BLOCK: (f64, f64) = (8.0, 6.0);
const CORRIDOR: f64 = 2.0;

/// Boxes along one block's walls: `(side, position along it in [0, 1], depth, width)`.
type Clutter = Vec<(usize, f64, f64, f64)>;

fn clutter(rng: &mut Rng) -> Clutter {
    let n = 3 + rng.below(4);
    (0..n)
        .map(|_| {
            (
                rng.below(4),
                0.1 + 0.8 * rng.uniform(),
                0.2 + 0.3 * rng.uniform(),
                0.3 + 0.6 * rng.uniform(),
            )
        })
        .collect()
}

fn rectangle(walls: &mut Vec<(Point2, Point2)>, x0: f64, y0: f64, x1: f64, y1: f64) {
    walls.extend(polygon(&[(x0, y0), (x1, y0), (x1, y1), (x0, y1)]));
}

/// How the blocks' walls are cluttered.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    /// Each block with boxes of its own.
    Plain,
    /// Every block with the same boxes at the same places.
    Twins,
    /// No boxes: every crossing alike but for the outer walls, when in range.
    Bare,
}

/// The floor's walls, and its corridors' crossings (column-major, `(nx + 1) × (ny + 1)`).
fn floor(nx: usize, ny: usize, seed: u64, kind: Kind) -> (Room, Vec<Point2>) {
    let mut rng = Rng::new(seed);
    let (bw, bh) = BLOCK;
    let pitch = (bw + CORRIDOR, bh + CORRIDOR);
    let mut walls = Vec::new();
    // the outer wall, a corridor's width outside the blocks
    let (w, h) = (nx as f64 * pitch.0, ny as f64 * pitch.1);
    rectangle(&mut walls, 0.0, 0.0, w + CORRIDOR, h + CORRIDOR);
    let shared = clutter(&mut rng);
    for i in 0..nx {
        for j in 0..ny {
            let (x0, y0) = (CORRIDOR + i as f64 * pitch.0, CORRIDOR + j as f64 * pitch.1);
            rectangle(&mut walls, x0, y0, x0 + bw, y0 + bh);
            let boxes = match kind {
                Kind::Plain => clutter(&mut rng),
                Kind::Twins => shared.clone(),
                Kind::Bare => Vec::new(),
            };
            for (side, at, depth, width) in boxes {
                // a box standing out of the block's wall into the corridor
                let (cx, cy, horizontal) = match side {
                    0 => (x0 + at * bw, y0, true),
                    1 => (x0 + bw, y0 + at * bh, false),
                    2 => (x0 + at * bw, y0 + bh, true),
                    _ => (x0, y0 + at * bh, false),
                };
                // outwards: −y below the block, +x right of it, +y above it, −x left of it
                let out = if side == 0 || side == 3 { -1.0 } else { 1.0 };
                if horizontal {
                    let (ya, yb) = (cy, cy + out * depth);
                    rectangle(
                        &mut walls,
                        cx - width / 2.0,
                        ya.min(yb),
                        cx + width / 2.0,
                        ya.max(yb),
                    );
                } else {
                    let (xa, xb) = (cx, cx + out * depth);
                    rectangle(
                        &mut walls,
                        xa.min(xb),
                        cy - width / 2.0,
                        xa.max(xb),
                        cy + width / 2.0,
                    );
                }
            }
        }
    }
    let crossings = (0..=nx)
        .flat_map(|i| {
            (0..=ny).map(move |j| {
                Point2::new(
                    CORRIDOR / 2.0 + i as f64 * pitch.0,
                    CORRIDOR / 2.0 + j as f64 * pitch.1,
                )
            })
        })
        .collect();
    (Room { walls }, crossings)
}

/// A random walk of `legs` legs over the crossings of an `(nx + 1) × (ny + 1)` grid, never
/// turning straight back.
fn tour(nx: usize, ny: usize, legs: usize, rng: &mut Rng) -> Vec<(usize, usize)> {
    let mut at = (0usize, 0usize);
    let mut from = at;
    let mut out = vec![at];
    for _ in 0..legs {
        let mut next: Vec<(usize, usize)> = Vec::new();
        let (i, j) = at;
        if i > 0 {
            next.push((i - 1, j));
        }
        if i < nx {
            next.push((i + 1, j));
        }
        if j > 0 {
            next.push((i, j - 1));
        }
        if j < ny {
            next.push((i, j + 1));
        }
        if next.len() > 1 {
            next.retain(|&n| n != from);
        }
        from = at;
        at = next[rng.below(next.len())];
        out.push(at);
    }
    out
}

/// The log of a drive through `room` along `waypoints` (see the module notes), and the true
/// pose of each scan.
fn drive(room: &Room, waypoints: &[Point2], seed: u64) -> (LaserLog, Vec<Pose2>) {
    let sensor = Sensor::lms().with_surface_error(0.005);
    let mut rng = Rng::new(seed);
    let mut truth = Pose2::new(waypoints[0].x, waypoints[0].y, 0.0);
    let mut odom = truth;
    let mut log = LaserLog {
        source: "simulated floor".into(),
        ..LaserLog::default()
    };
    let mut poses = Vec::new();
    for target in &waypoints[1..] {
        loop {
            let d = target - truth.t;
            if d.norm() < 0.3 {
                break;
            }
            let (s, c) = truth.theta().sin_cos();
            let bearing = (-s * d.x + c * d.y).atan2(c * d.x + s * d.y);
            let w = bearing.clamp(-0.1, 0.1);
            let v = if bearing.abs() < 0.3 { 0.05 } else { 0.01 };
            let step = Pose2::new(v, 0.0, w);
            truth = truth.compose(&step);
            let read = Pose2::new(
                v * (1.0 + 0.05 * rng.normal()),
                0.002 * rng.normal(),
                w + 0.002 + 0.003 * rng.normal(),
            );
            odom = odom.compose(&read);
            let k = poses.len();
            log.scans.push(StampedScan {
                stamp: 0.1 * k as f64,
                scan: room.scan(&truth, &sensor, &mut rng),
                odom: Some(odom),
                laser_offset: Pose2::identity(),
                source_index: k + 1,
            });
            poses.push(truth);
        }
    }
    (log, poses)
}

/// Closures judged against the truth: in the graph (right at 0.2 m / 1°, right at 0.5 m / 5°,
/// judged), and all verified ones (right at 0.2 m / 1°, judged).
#[derive(Clone, Copy, Default)]
struct Tally {
    right: usize,
    right_loose: usize,
    judged: usize,
    verified_right: usize,
    verified: usize,
}

impl Tally {
    fn add(&mut self, o: &Tally) {
        self.right += o.right;
        self.right_loose += o.right_loose;
        self.judged += o.judged;
        self.verified_right += o.verified_right;
        self.verified += o.verified;
    }
    fn cell(&self) -> String {
        if self.judged == 0 && self.verified == 0 {
            return "–".into();
        }
        let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
        format!(
            "{:.1}% ({} of {}), {:.1}%; all verified {:.1}% ({} of {})",
            pct(self.right, self.judged),
            self.right,
            self.judged,
            pct(self.right_loose, self.judged),
            pct(self.verified_right, self.verified),
            self.verified_right,
            self.verified
        )
    }
}

/// The closures of `slam` against the truth, per source.
fn judge(slam: &Slam, truth: &[Pose2]) -> [Tally; 3] {
    let mut out = [Tally::default(); 3];
    let pose = |k: usize| truth[slam.front.keyframes[k].scan];
    for c in &slam.closures {
        let s = CandidateSource::ALL
            .iter()
            .position(|&s| s == c.closure.source)
            .expect("a source");
        let t = &mut out[s];
        let z = &c.closure;
        let e = pose(z.reference)
            .between(&pose(z.current))
            .inverse()
            .compose(&z.measured);
        let right = within(&e, (0.2, 1.0));
        t.verified += 1;
        t.verified_right += right as usize;
        if c.added && !c.pruned {
            t.judged += 1;
            t.right += right as usize;
            t.right_loose += within(&e, (0.5, 5.0)) as usize;
        }
    }
    out
}

/// Recall (keyframes revisiting a place, and of those with a closure in the graph) and the mean
/// revisit error of the final map (keyframe pairs within 1 m, more than 30 s apart).
fn revisits(slam: &Slam, truth: &[Pose2]) -> (usize, usize, f64) {
    let kf = &slam.front.keyframes;
    let estimate = |k: usize| {
        let (key, _) = slam.graph.keyframes[k];
        slam.graph.values.get::<Pose2>(key).ok().copied()
    };
    let closed: std::collections::BTreeSet<usize> = slam
        .closures
        .iter()
        .filter(|c| c.added && !c.pruned)
        .map(|c| c.closure.current)
        .collect();
    let (mut revisiting, mut closed_n, mut err, mut pairs) = (0, 0, 0.0, 0usize);
    for b in 0..kf.len() {
        let tb = truth[kf[b].scan];
        let mut any = false;
        for a in 0..b {
            let ta = truth[kf[a].scan];
            if kf[b].stamp - kf[a].stamp <= 30.0 || (ta.t - tb.t).norm() > 1.0 {
                continue;
            }
            any = true;
            let (Some(ea), Some(eb)) = (estimate(a), estimate(b)) else {
                continue;
            };
            err += (ea.between(&eb).t - ta.between(&tb).t).norm();
            pairs += 1;
        }
        revisiting += any as usize;
        closed_n += (any && closed.contains(&b)) as usize;
    }
    (revisiting, closed_n, err / pairs.max(1) as f64)
}

/// The first wrong closures and the online estimate's error at their current keyframe.
fn debug(slam: &Slam, truth: &[Pose2]) {
    let kf = &slam.front.keyframes;
    let mut shown = 0;
    for c in &slam.closures {
        let z = &c.closure;
        let t = truth[kf[z.reference].scan].between(&truth[kf[z.current].scan]);
        let e = t.inverse().compose(&z.measured);
        if within(&e, (0.2, 1.0)) || shown >= 6 {
            continue;
        }
        shown += 1;
        // keyframes since the last closure in the graph before this one (by current keyframe)
        let last = slam
            .closures
            .iter()
            .filter(|o| o.added && o.closure.current < z.current)
            .map(|o| o.closure.current)
            .max();
        let travelled: f64 = last.map_or(f64::NAN, |l| {
            (l..z.current)
                .map(|k| (truth[kf[k + 1].scan].t - truth[kf[k].scan].t).norm())
                .sum()
        });
        eprintln!(
            "  since the last closure: {:?} keyframes, {travelled:.1} m",
            last.map(|l| z.current - l)
        );
        // the online estimate of the current keyframe against the truth, both relative to the
        // reference keyframe's
        let on = |k: usize| slam.online[k].1;
        let drift = truth[kf[z.reference].scan]
            .between(&truth[kf[z.current].scan])
            .inverse()
            .compose(&on(z.reference).between(&on(z.current)));
        eprintln!(
            "wrong {} -> {} {:?} added {} chi2 {:.2} score {:.3} err ({:.2} m, {:.1}°) measured {:?} truth {:?} online drift ({:.2} m, {:.1}°) sigma_t {:.3}",
            z.reference, z.current, z.source, c.added, c.prediction_chi2, z.score,
            e.t.norm(), e.theta().to_degrees(), z.measured.log(), t.log(),
            drift.t.norm(), drift.theta().to_degrees(), z.covariance[(0, 0)].sqrt()
        );
    }
}

/// The environment variable `name`, parsed (None when unset or malformed).
fn env<T: std::str::FromStr>(name: &str) -> Option<T> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let seeds: u64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(3);
    let voc = flatsam::slam::builtin_vocabulary();
    let mut params = SlamParams::default();
    let bounds: [(&str, &mut f64); 3] = [
        (
            "CLOSURES_PREDICTION",
            &mut params.loops.verify.max_prediction_chi2,
        ),
        (
            "CLOSURES_APPEARANCE_PREDICTION",
            &mut params.loops.verify.max_appearance_prediction_chi2,
        ),
        (
            "CLOSURES_APPEARANCE_MARGINAL",
            &mut params.loops.max_appearance_marginal_chi2,
        ),
    ];
    for (name, bound) in bounds {
        if let Some(v) = env(name) {
            *bound = v;
        }
    }
    println!("| floor | scans | keyframes | geometric: in the graph within 0.2 m 1°, 0.5 m 5° | appearance | both | recall | revisits (m) | time (s) |");
    println!("|---|---:|---:|---|---|---|---:|---:|---:|");
    let mut total = [Tally::default(); 3];
    let (mut rev, mut rev_closed) = (0, 0);
    for seed in env("CLOSURES_SEED").map_or(1..=seeds, |s: u64| s..=s) {
        for kind in [Kind::Plain, Kind::Twins, Kind::Bare] {
            let (nx, ny) = (4, 3);
            let (room, crossings) = floor(nx, ny, seed, kind);
            let mut rng = Rng::new(1000 + seed);
            let legs = tour(nx, ny, 60, &mut rng);
            let waypoints: Vec<Point2> = legs
                .iter()
                .map(|&(i, j)| crossings[i * (ny + 1) + j])
                .collect();
            let (log, truth) = drive(&room, &waypoints, 2000 + seed);
            let t = std::time::Instant::now();
            let slam = run(&log, &params, Some(voc.clone()), &|_| {}).expect("slam runs");
            let seconds = t.elapsed().as_secs_f64();
            let tallies = judge(&slam, &truth);
            if std::env::var_os("CLOSURES_DEBUG").is_some() {
                debug(&slam, &truth);
            }
            let (revisiting, closed, error) = revisits(&slam, &truth);
            for (t, o) in total.iter_mut().zip(&tallies) {
                t.add(o);
            }
            rev += revisiting;
            rev_closed += closed;
            println!(
                "| {seed} {kind:?} | {} | {} | {} | {} | {} | {:.1}% ({closed} of {revisiting}) | {error:.3} | {seconds:.1} |",
                log.scans.len(),
                slam.front.keyframes.len(),
                tallies[0].cell(),
                tallies[1].cell(),
                tallies[2].cell(),
                100.0 * closed as f64 / revisiting.max(1) as f64,
            );
        }
    }
    let mut all = Tally::default();
    for t in &total {
        all.add(t);
    }
    println!(
        "| total | | | {} | {} | {} | {:.1}% ({rev_closed} of {rev}) | | |",
        total[0].cell(),
        total[1].cell(),
        total[2].cell(),
        100.0 * rev_closed as f64 / rev.max(1) as f64
    );
    println!("\nall sources: {}", all.cell());
}
