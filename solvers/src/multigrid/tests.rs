//! The hierarchy and conjugate gradients on a grid and on reused operators.

use super::*;
use faer::sparse::Triplet;

/// A 2D grid of `side²` nodes of dimension 3, coupled to their four neighbours by
/// `[[2,0,0],[0,2,0],[0,0,1]]`-weighted differences, plus a small shift.
fn grid(side: usize) -> (SparseColMat<usize, f64>, Vec<usize>) {
    let n = side * side;
    let w = [2.0, 2.0, 1.0];
    let mut t = Vec::new();
    let mut diag = vec![[1e-3; 3]; n];
    for yy in 0..side {
        for xx in 0..side {
            let u = yy * side + xx;
            let mut link = |v: usize| {
                for c in 0..3 {
                    t.push(Triplet::new(3 * u + c, 3 * v + c, -w[c]));
                    t.push(Triplet::new(3 * v + c, 3 * u + c, -w[c]));
                    diag[u][c] += w[c];
                    diag[v][c] += w[c];
                }
            };
            if xx + 1 < side {
                link(u + 1);
            }
            if yy + 1 < side {
                link(u + side);
            }
        }
    }
    for (u, d) in diag.iter().enumerate() {
        for (c, &dc) in d.iter().enumerate() {
            for c2 in 0..3 {
                let v = if c == c2 { dc } else { 0.0 };
                t.push(Triplet::new(3 * u + c, 3 * u + c2, v));
            }
        }
    }
    let a = SparseColMat::try_new_from_triplets(3 * n, 3 * n, &t).unwrap();
    (a, (0..=n).map(|u| 3 * u).collect())
}

fn rhs(n: usize) -> Vec<f64> {
    (0..n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect()
}

fn identity_null_space(n: usize) -> Vec<f64> {
    let mut b = vec![0.0; n * 3];
    for i in 0..n {
        b[i * 3 + i % 3] = 1.0;
    }
    b
}

#[test]
fn conjugate_gradients_solve_a_grid_in_few_iterations() {
    let (a, offsets) = grid(60);
    let n = a.nrows();
    let b = rhs(n);
    let direct = {
        let llt = a.as_ref().sp_cholesky(faer::Side::Lower).unwrap();
        let mut x = b.clone();
        faer::linalg::solvers::Solve::solve_in_place(
            &llt,
            faer::MatMut::from_column_major_slice_mut(&mut x, n, 1),
        );
        x
    };
    for (single, smooth, at_most) in [(false, true, 20), (true, true, 20), (false, false, 60)] {
        let params = MultigridParams {
            coarse_nodes: 50,
            tolerance: 1e-10,
            smooth,
            single_precision: single,
            ..Default::default()
        };
        let mut mg = Multigrid::new(
            a.clone(),
            offsets.clone(),
            &identity_null_space(n),
            3,
            params,
            1,
        )
        .unwrap();
        assert!(mg.level_sizes().len() >= 4, "{:?}", mg.level_sizes());
        let mut x = vec![0.0; n];
        let out = mg.solve(&b, &mut x);
        assert!(out.converged && out.iterations <= at_most, "{out:?}");
        let err = x
            .iter()
            .zip(&direct)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max);
        let scale = direct.iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(err < 1e-7 * scale, "{err} against {scale}");
    }
}

#[test]
fn the_solution_does_not_depend_on_the_thread_count() {
    let (a, offsets) = grid(100); // large enough for every parallel product
    let n = a.nrows();
    let run = |threads: usize| {
        let mut mg = Multigrid::new(
            a.clone(),
            offsets.clone(),
            &identity_null_space(n),
            3,
            MultigridParams::default(),
            threads,
        )
        .unwrap();
        let mut x = vec![0.0; n];
        let out = mg.solve(&rhs(n), &mut x);
        (out, x)
    };
    let (o1, x1) = run(1);
    let (o2, x2) = run(2);
    assert_eq!(o1, o2);
    assert!(x1.iter().zip(&x2).all(|(p, q)| p.to_bits() == q.to_bits()));
}

#[test]
fn a_reused_hierarchy_still_solves_exactly() {
    let (a, offsets) = grid(40);
    let n = a.nrows();
    let mut mg = Multigrid::new(
        a.clone(),
        offsets,
        &identity_null_space(n),
        3,
        MultigridParams::default(),
        1,
    )
    .unwrap();
    // the same pattern, every value scaled and the diagonal raised: another damping
    let mut b2 = a.clone();
    let ptr = a.as_ref().col_ptr().to_vec();
    let rows = a.as_ref().row_idx().to_vec();
    for (j, w) in ptr.windows(2).enumerate() {
        for (e, &i) in (w[0]..w[1]).zip(&rows[w[0]..w[1]]) {
            let v = &mut b2.val_mut()[e];
            *v *= 1.5;
            if i == j {
                *v += 0.3;
            }
        }
    }
    assert!(mg.update_finest(b2.clone()).is_ok());
    let b = rhs(n);
    let mut x = vec![0.0; n];
    let out = mg.solve(&b, &mut x);
    assert!(out.converged, "{out:?}");
    let mut ax = vec![0.0; n];
    cycle::gather(&b2, &x, &mut ax, 1);
    let res = ax
        .iter()
        .zip(&b)
        .map(|(p, q)| (p - q).powi(2))
        .sum::<f64>()
        .sqrt();
    let norm = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(res <= 1.01e-6 * norm, "{res} against {norm}");
    // another size is refused and handed back
    let (small, _) = grid(10);
    assert!(mg.update_finest(small).is_err());
}

#[test]
fn refreshing_the_finest_operator_in_place_equals_replacing_it() {
    // scalar nodes: the grid's couplings are not full 3 × 3 blocks
    let (a, _) = grid(30);
    let n = a.nrows();
    let (offsets, null): (Vec<usize>, _) = ((0..=n).collect(), vec![1.0; n]);
    let blocks = |m: &SparseColMat<usize, f64>| blocks::BlockCols::from_csc(m, 1, 1).unwrap();
    let build = || {
        let params = MultigridParams::default();
        Multigrid::of(
            Full::Blocks(blocks(&a)),
            offsets.clone(),
            &null,
            1,
            params,
            1,
        )
        .unwrap()
    };
    // another damping: the same pattern, the values scaled and the diagonal raised
    let mut a2 = a.clone();
    let ptr = a.as_ref().col_ptr().to_vec();
    let rows = a.as_ref().row_idx().to_vec();
    for (j, w) in ptr.windows(2).enumerate() {
        for (e, &i) in (w[0]..w[1]).zip(&rows[w[0]..w[1]]) {
            a2.val_mut()[e] = a.val()[e] * 1.5 + if i == j { 0.3 } else { 0.0 };
        }
    }
    let (mut replaced, mut refreshed) = (build(), build());
    assert!(replaced.update_finest_of(Full::Blocks(blocks(&a2))).is_ok());
    let b2 = blocks(&a2);
    assert!(refreshed.refresh_finest(|m| m.copy_values(&b2)));
    // a matrix of another pattern is refused, and nothing changes
    let (small, _) = grid(10);
    assert!(!refreshed.refresh_finest(|m| m.copy_values(&blocks(&small))));
    let b = rhs(n);
    let (mut x1, mut x2) = (vec![0.0; n], vec![0.0; n]);
    let (o1, o2) = (replaced.solve(&b, &mut x1), refreshed.solve(&b, &mut x2));
    assert!(o1.converged && o1.iterations > 0, "{o1:?}");
    assert_eq!(o1, o2);
    assert!(x1.iter().zip(&x2).all(|(p, q)| p.to_bits() == q.to_bits()));
}
