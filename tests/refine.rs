//! Refined readings on simulated rooms with known walls: the refined ranges are closer to the
//! truth than the measured ones, and the poses too.

#[path = "support/refine_sim.rs"]
mod refine_sim;

use flatsam::refine::{refine, RefineParams};
use flatsam_factors::{LaserScan, Pose2};
use refine_sim::{range_rms, simulate, Sim};

#[test]
fn refinement_recovers_true_ranges_and_poses() {
    let sim = simulate(7, 12);
    let scans: Vec<&LaserScan> = sim.scans.iter().collect();
    // the simulated sensor has no surface error
    let mut params = RefineParams::default();
    params.readings.noise.sigma_surface = 0.0;
    let out = refine(&scans, &Pose2::identity(), &sim.start, &sim.edges, &params).unwrap();
    let raw: Vec<Vec<f64>> = sim.scans.iter().map(|s| s.ranges().to_vec()).collect();
    // over the readings refined
    let refined = |k: usize, i: usize| out.ranges[k][i] != raw[k][i];
    let (before, n) = range_rms(&sim, &raw, refined);
    let (after, _) = range_rms(&sim, &out.ranges, refined);
    eprintln!("{n} readings compared");
    let pose_err = |poses: &[Pose2]| {
        (poses
            .iter()
            .zip(&sim.truth)
            .map(|(a, b)| (a.t - b.t).norm_squared())
            .sum::<f64>()
            / poses.len() as f64)
            .sqrt()
    };
    eprintln!(
        "ranges rms {before:.5} -> {after:.5}; poses rms {:.5} -> {:.5}; {:?}",
        pose_err(&sim.start),
        pose_err(&out.poses),
        out.report
    );
    assert!(after < 0.8 * before, "{after} vs {before}");
    assert!(pose_err(&out.poses) < 0.5 * pose_err(&sim.start));
}

/// The first round's problem of three simulated keyframes.
fn small_problem() -> (Sim, flatsam::refine::RefinementProblem) {
    let sim = simulate(11, 3);
    let scans: Vec<&LaserScan> = sim.scans.iter().collect();
    let p = flatsam::refine::refinement_problem(
        &scans,
        &Pose2::identity(),
        &sim.start,
        &sim.edges,
        &RefineParams::default(),
    )
    .unwrap();
    (sim, p)
}

#[test]
fn eliminating_the_readings_first_is_the_schur_complement_of_the_full_system() {
    use flatsam_factors::nalgebra::{DMatrix, DVector};
    use flatsam_factors::LinearizedFactor;
    let (_, p) = small_problem();
    // the dense normal equations, by hand, over every variable but the fixed pose
    let keys: Vec<_> = p.values.keys().filter(|k| *k != p.fixed).collect();
    let mut offset = std::collections::BTreeMap::new();
    let mut dim = 0;
    for k in &keys {
        offset.insert(*k, dim);
        dim += p.values.dim(*k).unwrap();
    }
    let (mut h, mut g) = (DMatrix::zeros(dim, dim), DVector::zeros(dim));
    let mut lin = LinearizedFactor::default();
    for f in p.graph.iter() {
        f.linearize(&p.values, &mut lin).unwrap();
        let blocks: Vec<_> = lin
            .keys
            .iter()
            .zip(&lin.jacobians)
            .filter_map(|(k, j)| offset.get(k).map(|o| (*o, j)))
            .collect();
        for (oa, ja) in &blocks {
            let gv = ja.transpose() * &lin.residual;
            for (r, v) in gv.iter().enumerate() {
                g[oa + r] += v;
            }
            for (ob, jb) in &blocks {
                let hb = ja.transpose() * *jb;
                for c in 0..hb.ncols() {
                    for r in 0..hb.nrows() {
                        h[(oa + r, ob + c)] += hb[(r, c)];
                    }
                }
            }
        }
    }
    let full = -h.clone().cholesky().unwrap().solve(&g);
    // the ranges' block is diagonal: no factor ties two readings
    let ranges: Vec<usize> = p.ranges.iter().map(|k| offset[k]).collect();
    let is_range: std::collections::BTreeSet<usize> = ranges.iter().copied().collect();
    let rest: Vec<usize> = (0..dim).filter(|i| !is_range.contains(i)).collect();
    for &a in &ranges {
        for &b in &ranges {
            if a != b {
                assert_eq!(h[(a, b)], 0.0, "readings {a} and {b} are coupled");
            }
        }
    }
    // S = H_pp − H_pr D⁻¹ H_rp, solved on the rest, each range back-substituted alone
    let d: Vec<f64> = ranges.iter().map(|&r| h[(r, r)]).collect();
    let np = rest.len();
    let mut s = DMatrix::from_fn(np, np, |i, j| h[(rest[i], rest[j])]);
    let mut rhs = DVector::from_fn(np, |i, _| g[rest[i]]);
    for (q, &r) in ranges.iter().enumerate() {
        for i in 0..np {
            rhs[i] -= h[(rest[i], r)] * g[r] / d[q];
            for j in 0..np {
                s[(i, j)] -= h[(rest[i], r)] * h[(r, rest[j])] / d[q];
            }
        }
    }
    let dp = -s.cholesky().unwrap().solve(&rhs);
    for (i, &pi) in rest.iter().enumerate() {
        assert!((dp[i] - full[pi]).abs() < 1e-9 * (1.0 + full[pi].abs()));
    }
    for (q, &r) in ranges.iter().enumerate() {
        let hr: f64 = rest
            .iter()
            .enumerate()
            .map(|(i, &pi)| h[(r, pi)] * dp[i])
            .sum();
        let dr = -(g[r] + hr) / d[q];
        assert!((dr - full[r]).abs() < 1e-9 * (1.0 + full[r].abs()));
    }
    // and flatsam's step with the readings eliminated first is that step, as with AMD
    for ordering in [
        flatsam_solvers::Ordering::EliminateFirst(p.ranges.clone()),
        flatsam_solvers::Ordering::Amd,
    ] {
        let mut gp = flatsam_solvers::GaussNewtonParams::default();
        gp.common.max_iterations = 1;
        gp.common.fixed.insert(p.fixed);
        gp.common.ordering = ordering.clone();
        let mut opt = flatsam_solvers::GaussNewton::new(&p.graph, p.values.clone(), gp).unwrap();
        use flatsam_solvers::Optimizer;
        opt.optimize().unwrap();
        for k in &keys {
            let mut want = p.values.get_dyn(*k).unwrap().clone_box();
            let o = offset[k];
            let n = p.values.dim(*k).unwrap();
            want.retract_in_place(full.rows(o, n).as_slice());
            let got = opt.values().get_dyn(*k).unwrap();
            let diff = want.local_dyn(got).unwrap();
            assert!(diff.amax() < 1e-9, "{ordering:?}: {k} off by {diff}");
        }
    }
}

/// The mean NEES of the refined poses (keyframes 1.., against the truth, under their marginal
/// covariances) over `runs` simulated logs of `n` keyframes.
#[allow(clippy::needless_range_loop)]
fn mean_nees(runs: u64, n: usize, params: &RefineParams) -> f64 {
    let (mut sum, mut count) = (0.0, 0);
    for seed in 0..runs {
        let sim = simulate(100 + seed, n);
        let scans: Vec<&LaserScan> = sim.scans.iter().collect();
        let out = refine(&scans, &Pose2::identity(), &sim.start, &sim.edges, params).unwrap();
        let cov = out.covariances.unwrap();
        for k in 1..n {
            let e = sim.truth[k].local(&out.poses[k]);
            let info = cov[k].try_inverse().unwrap();
            sum += (e.transpose() * info * e)[(0, 0)];
            count += 1;
        }
    }
    sum / count as f64
}

#[test]
fn refined_poses_are_as_uncertain_as_their_covariance_says() {
    // the simulated sensor has range and bearing noise and no surface error: so has the model
    let mut params = RefineParams {
        covariances: true,
        ..RefineParams::default()
    };
    params.readings.noise.sigma_surface = 0.0;
    let nees = mean_nees(16, 10, &params);
    eprintln!("NEES {nees:.3}");
    // 144 poses: the mean of χ²₃ draws has a standard deviation of 0.2
    assert!((2.4..=3.6).contains(&nees), "NEES {nees:.2}");
}

#[test]
fn revisits_tie_a_second_pass_to_the_first() {
    // two passes through a hall; nothing but a loose link (1 m, 30°) joins them
    let sim = refine_sim::two_passes(5);
    let n = sim.truth.len() / 2;
    let scans: Vec<&LaserScan> = sim.scans.iter().collect();
    let params = RefineParams::default();
    let surfaces: Vec<_> = scans
        .iter()
        .map(|s| params.readings.surfaces(s, &Pose2::identity()).unwrap())
        .collect();
    let p = flatsam::refine::pairs(&surfaces, &sim.start, &params);
    for &(a, b) in &p.revisits {
        assert!(a < b && b - a >= params.multi_scan, "({a}, {b})");
        assert!(
            p.ordered.binary_search(&(a, b)).is_ok() && p.ordered.binary_search(&(b, a)).is_ok()
        );
    }
    // every keyframe of the second pass leans on its first visit (the scan that overlaps it most)
    for b in n..2 * n {
        assert!(
            p.revisits
                .iter()
                .any(|&(a, c)| c == b && a.abs_diff(b - n) <= 1),
            "keyframe {b}: {:?}",
            p.revisits
        );
    }
    let between_passes = |poses: &[Pose2]| {
        let s: f64 = (0..n)
            .map(|j| {
                let t = sim.truth[j].between(&sim.truth[n + j]);
                let e = poses[j].between(&poses[n + j]);
                (t.t - e.t).norm_squared()
            })
            .sum();
        (s / n as f64).sqrt()
    };
    let run = |revisits: usize| {
        let params = RefineParams {
            revisits,
            ..RefineParams::default()
        };
        refine(&scans, &Pose2::identity(), &sim.start, &sim.edges, &params).unwrap()
    };
    let (with, without) = (run(4), run(0));
    let start = between_passes(&sim.start);
    let (a, b) = (between_passes(&with.poses), between_passes(&without.poses));
    eprintln!("second pass against the first: start {start:.4}, without revisits {b:.4}, with {a:.4} m rms");
    assert_eq!(with.report.revisit_pairs, p.revisits.len());
    assert_eq!(without.report.revisit_pairs, 0);
    assert!(
        b > 0.5 * start,
        "without revisits nothing joins the passes: {start} -> {b}"
    );
    assert!(a < 0.1 * start, "{start} -> {a}");
}
