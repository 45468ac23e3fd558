//! The loop-closure plugin's geometric parts (the search, the gate, uncertain poses, consistency,
//! alignment) against hand-computed values, Monte Carlo and brute-force references.

use flatsam_factors::loop_closure::alignment::{align, fit};
use flatsam_factors::loop_closure::search::{branch_and_bound, Window};
use flatsam_factors::loop_closure::{gate, ConsistencySet, GateParams, LikelihoodGrid, Uncertain};
use flatsam_factors::nalgebra::Matrix3;
use flatsam_factors::testing::Rng;
use flatsam_factors::{Point2, Pose2};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

// ---- likelihood grid and branch and bound ----

fn random_points(rng: &mut Rng, n: usize, half: f64) -> Vec<Point2> {
    (0..n)
        .map(|_| Point2::new(rng.symmetric(half), rng.symmetric(half)))
        .collect()
}

#[test]
fn max_filtered_levels_bound_their_blocks() {
    let mut rng = Rng::new(3);
    let pts = random_points(&mut rng, 40, 1.0);
    let g = LikelihoodGrid::new(&pts, 0.05, 0.05, 0.3, 4).unwrap();
    let (w, h) = g.size();
    for level in 1..4 {
        for _ in 0..300 {
            let x = rng.below(w + 8) as i64 - 8;
            let y = rng.below(h + 8) as i64 - 8;
            let mut m = 0f32;
            for i in 0..(1 << level) {
                for j in 0..(1 << level) {
                    m = m.max(g.value(0, x + i, y + j));
                }
            }
            assert_eq!(g.value(level, x, y), m, "level {level} at ({x}, {y})");
        }
    }
}

#[test]
fn branch_and_bound_finds_the_brute_force_optimum() {
    let mut rng = Rng::new(11);
    for trial in 0..6 {
        let reference = random_points(&mut rng, 60, 2.0);
        let truth = Pose2::new(rng.symmetric(0.3), rng.symmetric(0.3), rng.symmetric(0.2));
        // the scan: the reference seen from `truth`, partly, with noise
        let scan: Vec<Point2> = reference
            .iter()
            .take(45)
            .map(|p| truth.transform_to(p) + Point2::new(rng.symmetric(0.01), rng.symmetric(0.01)))
            .collect();
        let grid = LikelihoodGrid::new(&reference, 0.05, 0.05, 0.6, 5).unwrap();
        let window = Window {
            center: Pose2::identity(),
            linear: 0.45,
            angular: 0.25,
        };
        let best = branch_and_bound(&grid, &scan, &window, 0.0, None).unwrap();
        // brute force over the same discretisation
        let (r, dth) = best.steps;
        let wx = (0.45 / r).ceil() as i64;
        let nth = (0.25 / dth).ceil() as i64;
        let mut brute = (f64::MIN, Pose2::identity());
        for j in -nth..=nth {
            for y in -wx..=wx {
                for x in -wx..=wx {
                    let pose = Pose2::new(x as f64 * r, y as f64 * r, j as f64 * dth);
                    let s: f64 = scan
                        .iter()
                        .map(|p| grid.at(&pose.transform_from(p)) as f64)
                        .sum::<f64>()
                        / scan.len() as f64;
                    if s > brute.0 {
                        brute = (s, pose);
                    }
                }
            }
        }
        assert!(
            close(best.score, brute.0, 1e-6),
            "trial {trial}: {} vs {}",
            best.score,
            brute.0
        );
        assert!(
            (best.pose.t - truth.t).norm() < 0.08,
            "trial {trial}: {:?} vs {truth:?}",
            best.pose
        );
        // nothing when the least score is out of reach
        assert!(branch_and_bound(&grid, &scan, &window, best.score + 1e-3, None).is_none());
        // excluding the best's neighbourhood gives a lower, distant pose
        if let Some(s) = branch_and_bound(&grid, &scan, &window, 0.0, Some((best.pose, 0.2, 0.05)))
        {
            assert!(s.score <= best.score);
            let near = (s.pose.t - best.pose.t).norm() <= 0.2
                && (s.pose.theta() - best.pose.theta()).abs() <= 0.05;
            assert!(!near);
        }
    }
}

// ---- geometric gate ----

#[test]
fn gate_uses_distance_to_the_overlap_disc() {
    let p = GateParams::default();
    let at = |x: f64, sigma: f64| Uncertain {
        pose: Pose2::new(x, 0.0, 0.0),
        covariance: Matrix3::from_diagonal(&flatsam_factors::nalgebra::Vector3::new(
            sigma * sigma,
            sigma * sigma,
            0.01,
        )),
    };
    assert_eq!(gate(&at(1.5, 0.1), &p), Some(0.0)); // inside the disc
    assert!(gate(&at(3.0, 0.1), &p).is_none()); // 1 m beyond it, σ 0.1: d² = 100
    let d2 = gate(&at(3.0, 1.0), &p).unwrap(); // σ 1 m: d² = 1
    assert!(close(d2, 1.0, 1e-12));
    assert!(gate(&at(12.0, 10.0), &p).is_none()); // beyond the distance cap
}

// ---- consistency ----

#[test]
fn uncertain_composition_matches_monte_carlo() {
    let mut rng = Rng::new(19);
    let a = Uncertain {
        pose: Pose2::new(1.0, 0.5, 0.4),
        covariance: Matrix3::from_diagonal(&flatsam_factors::nalgebra::Vector3::new(
            0.01, 0.02, 0.005,
        )),
    };
    let b = Uncertain {
        pose: Pose2::new(-0.3, 2.0, -1.1),
        covariance: Matrix3::from_diagonal(&flatsam_factors::nalgebra::Vector3::new(
            0.03, 0.01, 0.002,
        )),
    };
    let c = a.compose(&b.inverse());
    let n = 40000;
    let mut acc = Matrix3::zeros();
    let sample = |u: &Uncertain, rng: &mut Rng| {
        let s = u.covariance.map(f64::sqrt);
        u.pose.retract(&flatsam_factors::nalgebra::Vector3::new(
            s[(0, 0)] * rng.normal(),
            s[(1, 1)] * rng.normal(),
            s[(2, 2)] * rng.normal(),
        ))
    };
    for _ in 0..n {
        let x = sample(&a, &mut rng).compose(&sample(&b, &mut rng).inverse());
        let e = c.pose.local(&x);
        acc += e * e.transpose();
    }
    acc /= n as f64;
    let rel = (acc - c.covariance).abs().max() / c.covariance.abs().max();
    assert!(rel < 0.05, "{acc} vs {}", c.covariance);
}

#[test]
fn relative_of_a_joint_estimate_recovers_the_link_and_matches_monte_carlo() {
    use flatsam_factors::nalgebra::{Matrix6, Vector3};
    // b = a · z with a and z independent: the joint covariance of (a, b) in their right
    // tangents, from which the relative pose's covariance must come back as z's exactly
    let a = Uncertain {
        pose: Pose2::new(1.0, 0.5, 0.4),
        covariance: Matrix3::from_diagonal(&Vector3::new(0.04, 0.01, 0.003)),
    };
    let z = Uncertain {
        pose: Pose2::new(2.0, -1.0, 0.9),
        covariance: Matrix3::from_diagonal(&Vector3::new(0.002, 0.005, 0.0004)),
    };
    let b = a.compose(&z);
    let m = z.pose.inverse().adjoint();
    let mut joint = Matrix6::zeros();
    joint.fixed_view_mut::<3, 3>(0, 0).copy_from(&a.covariance);
    joint
        .fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(a.covariance * m.transpose()));
    joint
        .fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(m * a.covariance));
    joint.fixed_view_mut::<3, 3>(3, 3).copy_from(&b.covariance);
    let r = Uncertain::relative(&a.pose, &b.pose, &joint);
    assert!(r.pose.local(&z.pose).norm() < 1e-12);
    let err = (r.covariance - z.covariance).abs().max();
    assert!(err < 1e-12, "{} vs {}", r.covariance, z.covariance);
    // the single path through a's own uncertainty twice would be far larger
    let path = a.inverse().compose(&b);
    assert!(path.covariance[(0, 0)] > 10.0 * z.covariance[(0, 0)]);

    // a general joint covariance (correlated blocks): against sampled pairs
    let mut rng = Rng::new(23);
    let mut l = Matrix6::zeros();
    for i in 0..6 {
        for j in 0..=i {
            l[(i, j)] = if i == j {
                0.1 + 0.05 * i as f64
            } else {
                0.03 * rng.normal()
            };
        }
    }
    let joint = l * l.transpose();
    let r = Uncertain::relative(&a.pose, &b.pose, &joint);
    let (n, mut acc) = (40000, Matrix3::zeros());
    for _ in 0..n {
        let w: flatsam_factors::nalgebra::Vector6<f64> =
            l * flatsam_factors::nalgebra::Vector6::from_fn(|_, _| rng.normal());
        let xa = a.pose.retract(&w.fixed_rows::<3>(0).into_owned());
        let xb = b.pose.retract(&w.fixed_rows::<3>(3).into_owned());
        let e = r.pose.local(&xa.between(&xb));
        acc += e * e.transpose();
    }
    acc /= n as f64;
    let rel = (acc - r.covariance).abs().max() / r.covariance.abs().max();
    assert!(rel < 0.05, "{acc} vs {}", r.covariance);
    // the innovation of the link's own measurement is zero; √2 σ_x off along x (the two
    // covariances added), at least 1 (exactly 1 were x uncorrelated)
    assert!(r.innovation2(&r) < 1e-18);
    let off = Uncertain {
        pose: r
            .pose
            .retract(&Vector3::new((r.covariance[(0, 0)] * 2.0).sqrt(), 0.0, 0.0)),
        covariance: r.covariance,
    };
    let d2 = r.innovation2(&off);
    assert!((1.0 - 1e-9..10.0).contains(&d2), "{d2}");
}

#[test]
fn pairwise_consistency_keeps_the_inliers_of_a_square() {
    // a square path of sequential steps; closures are relative poses between corners. Three are
    // right, one is off by 2 m: the clique is the three.
    let sigma = Matrix3::from_diagonal(&flatsam_factors::nalgebra::Vector3::new(0.01, 0.01, 0.001));
    let step = |k: usize| {
        Pose2::new(
            1.0,
            0.0,
            if k % 5 == 4 {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            },
        )
    };
    let truth: Vec<Pose2> = {
        let mut v = vec![Pose2::identity()];
        for k in 0..20 {
            let p = v[k].compose(&step(k));
            v.push(p);
        }
        v
    };
    let chain = |p: usize, q: usize| -> Uncertain {
        let (lo, hi) = (p.min(q), p.max(q));
        let u = Uncertain {
            pose: truth[lo].between(&truth[hi]),
            covariance: sigma * (hi - lo) as f64,
        };
        if p <= q {
            u
        } else {
            u.inverse()
        }
    };
    let closures = [
        (0usize, 20usize, false),
        (2, 17, false),
        (5, 15, true),
        (3, 19, false),
    ];
    let z: Vec<(usize, usize, Uncertain)> = closures
        .iter()
        .map(|&(i, j, wrong)| {
            let mut pose = truth[i].between(&truth[j]);
            if wrong {
                pose = pose.compose(&Pose2::new(2.0, 0.0, 0.0));
            }
            (
                i,
                j,
                Uncertain {
                    pose,
                    covariance: sigma,
                },
            )
        })
        .collect();
    let mut set = ConsistencySet::new();
    let mut cliques = Vec::new();
    for (b, (ib, jb, zb)) in z.iter().enumerate() {
        let consistent: Vec<usize> = (0..b)
            .filter(|&a| {
                let (ia, ja, za) = &z[a];
                let d2 = flatsam_factors::loop_closure::consistency::cycle_distance2(
                    za,
                    &chain(*ja, *jb),
                    zb,
                    &chain(*ib, *ia),
                );
                d2 <= 11.34
            })
            .collect();
        cliques.push(set.add(&consistent));
    }
    // the wrong closure stands alone; the last right one joins the other two
    assert_eq!(cliques, vec![vec![0], vec![0, 1], vec![2], vec![0, 1, 3]]);
    assert!(set.connected(0, 3) && !set.connected(2, 3));
}

// ---- alignment ----

#[test]
fn alignment_recovers_a_motion_despite_outliers() {
    let mut rng = Rng::new(23);
    let motion = Pose2::new(0.7, -1.2, 0.9);
    let b = random_points(&mut rng, 25, 5.0);
    let mut a: Vec<Point2> = b.iter().map(|p| motion.transform_from(p)).collect();
    for p in a.iter_mut().take(6) {
        *p += Point2::new(3.0, -2.0); // wrong matches
    }
    let al = align(&a, &b, 0.1, 4).unwrap();
    assert_eq!(al.inliers, (6..25).collect::<Vec<_>>());
    assert!(al.pose.local(&motion).norm() < 1e-9, "{:?}", al.pose);
    assert!(fit(&a[6..], &b[6..]).unwrap().local(&motion).norm() < 1e-9);
}
