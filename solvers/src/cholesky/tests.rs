//! The block simplicial factorisation against faer's on the same matrices.

use super::blocked::{uniform_blocks, BlockCholesky, BlockPattern};
use super::schur::SchurCholesky;
use super::{FaerLlt, SparseCholesky};
use faer::sparse::SymbolicSparseColMat;
use faer::Par;

/// A reproducible generator (xorshift64*).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() * n as f64) as usize % n
    }
}

/// A dense symmetric matrix of `nb` blocks of `d × d`: `Σ A_eᵀ A_e` over a chain and random
/// links of random `d × 2d` terms (rank-deficient per term, positive definite together when
/// `anchor` adds to the first block), and its scalar lower triangle.
fn block_matrix(
    nb: usize,
    d: usize,
    links: usize,
    anchor: f64,
    rng: &mut Rng,
) -> (Vec<f64>, Vec<usize>, Vec<usize>, Vec<f64>) {
    let n = nb * d;
    let mut dense = vec![0.0; n * n];
    let mut pairs: Vec<(usize, usize)> = (1..nb).map(|i| (i - 1, i)).collect();
    for _ in 0..links {
        let (i, j) = (rng.below(nb), rng.below(nb));
        if i != j {
            pairs.push((i, j));
        }
    }
    for (i, j) in pairs {
        let a: Vec<f64> = (0..d * 2 * d).map(|_| rng.next() - 0.5).collect();
        let col = |k: usize| if k < d { i * d + k } else { j * d + k - d };
        for r in 0..d {
            for p in 0..2 * d {
                for q in 0..2 * d {
                    dense[col(p) * n + col(q)] += a[r * 2 * d + p] * a[r * 2 * d + q];
                }
            }
        }
    }
    for k in 0..d {
        dense[k * n + k] += anchor;
    }
    // the scalar lower triangle of every block the terms touched (zeros included)
    let touched = |r: usize, c: usize| {
        (0..d).any(|s| (0..d).any(|t| dense[(r / d * d + s) * n + c / d * d + t] != 0.0))
    };
    let (col_ptr, rows, vals) = lower_triangle(&dense, n, touched);
    (dense, col_ptr, rows, vals)
}

/// The scalar lower triangle of the dense `n × n` matrix on the entries `keep(r, c)` chooses.
fn lower_triangle(
    dense: &[f64],
    n: usize,
    keep: impl Fn(usize, usize) -> bool,
) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    let (mut col_ptr, mut rows, mut vals) = (vec![0], Vec::new(), Vec::new());
    for c in 0..n {
        for r in (c..n).filter(|&r| keep(r, c)) {
            rows.push(r);
            vals.push(dense[r * n + c]);
        }
        col_ptr.push(rows.len());
    }
    (col_ptr, rows, vals)
}

fn faer(
    col_ptr: &[usize],
    rows: &[usize],
    h: &[f64],
    eps: f64,
    delta: f64,
    b: &[f64],
) -> Option<Vec<f64>> {
    let n = col_ptr.len() - 1;
    let pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr.to_vec(), None, rows.to_vec());
    let mut f = FaerLlt::analyze(n, col_ptr, rows, Par::Seq).unwrap();
    if !f.factorize(&pattern, h, eps, delta, Par::Seq) {
        return None;
    }
    let mut x = b.to_vec();
    f.solve_in_place(&mut x, Par::Seq);
    Some(x)
}

fn blocked(
    col_ptr: &[usize],
    rows: &[usize],
    h: &[f64],
    eps: f64,
    delta: f64,
    b: &[f64],
) -> Option<Vec<f64>> {
    let d = uniform_blocks(col_ptr, rows);
    let mut c = BlockCholesky::new(BlockPattern::new(d, col_ptr, rows), col_ptr, rows);
    if !c.factorize(h, eps, delta) {
        return None;
    }
    let mut x = b.to_vec();
    c.solve_in_place(&mut x);
    Some(x)
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

#[test]
fn uniform_blocks_found_only_where_every_column_is_blocked() {
    let mut rng = Rng(7);
    for d in 1..=3 {
        let (_, col_ptr, rows, _) = block_matrix(9, d, 6, 1.0, &mut rng);
        assert_eq!(uniform_blocks(&col_ptr, &rows), d);
    }
    // drop one row of an off-diagonal block: no longer 3 × 3 blocks, and not 2 × 2 either
    let (_, mut col_ptr, mut rows, _) = block_matrix(6, 3, 3, 1.0, &mut rng);
    let k = col_ptr[1] - 1; // the last row of column 0 lies in an off-diagonal block
    assert!(rows[k] >= 3);
    rows.remove(k);
    for p in col_ptr.iter_mut().skip(1) {
        *p -= 1;
    }
    assert_eq!(uniform_blocks(&col_ptr, &rows), 1);
}

#[test]
fn blocked_factorisation_solves_as_faer_does() {
    let mut rng = Rng(11);
    for d in 1..=3 {
        for (nb, links) in [(1, 0), (2, 0), (12, 4), (60, 90)] {
            let (dense, col_ptr, rows, h) = block_matrix(nb, d, links, 1.0, &mut rng);
            let n = nb * d;
            let b: Vec<f64> = (0..n).map(|_| rng.next() - 0.5).collect();
            let x = blocked(&col_ptr, &rows, &h, 0.0, 0.0, &b).expect("positive definite");
            let reference = faer(&col_ptr, &rows, &h, 0.0, 0.0, &b).unwrap();
            let scale = reference.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            assert!(max_diff(&x, &reference) < 1e-9 * scale, "d {d} nb {nb}");
            // and H x = b
            for r in 0..n {
                let hx: f64 = (0..n).map(|c| dense[r * n + c] * x[c]).sum();
                assert!((hx - b[r]).abs() < 1e-8 * scale, "d {d} nb {nb} row {r}");
            }
        }
    }
}

#[test]
fn rank_deficiency_is_regularised_as_faer_regularises_it() {
    let mut rng = Rng(5);
    for d in 1..=3 {
        // no anchor: the terms leave d directions free, so H is singular
        let (_, col_ptr, rows, h) = block_matrix(20, d, 10, 0.0, &mut rng);
        let b: Vec<f64> = (0..20 * d).map(|_| rng.next() - 0.5).collect();
        let max_diag = (0..20 * d).map(|k| h[col_ptr[k]]).fold(0.0, f64::max);
        let (eps, delta) = (max_diag * super::PIVOT_EPSILON, max_diag * 1e12);
        // H − 0.1 I is indefinite: the strict factorisation fails, as faer's does
        let shifted: Vec<f64> = h
            .iter()
            .enumerate()
            .map(|(k, v)| {
                if col_ptr[..20 * d].contains(&k) {
                    v - 0.1
                } else {
                    *v
                }
            })
            .collect();
        assert!(blocked(&col_ptr, &rows, &shifted, 0.0, 0.0, &b).is_none());
        assert!(faer(&col_ptr, &rows, &shifted, 0.0, 0.0, &b).is_none());
        let x = blocked(&col_ptr, &rows, &h, eps, delta, &b).expect("regularised");
        let reference = faer(&col_ptr, &rows, &h, eps, delta, &b).unwrap();
        let scale = reference.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        assert!(max_diff(&x, &reference) < 1e-6 * scale, "d {d}");
    }
}

#[test]
fn sparse_cholesky_takes_the_blocked_path_and_refactorises() {
    let mut rng = Rng(3);
    // scalar columns stay with faer
    let (_, col_ptr1, rows1, _) = block_matrix(40, 1, 4, 2.0, &mut rng);
    let c1 = SparseCholesky::analyze(&col_ptr1, &rows1, Par::Seq).unwrap();
    assert!(matches!(c1.engine, super::Engine::Faer(_)));
    let (dense, col_ptr, rows, h) = block_matrix(40, 3, 4, 2.0, &mut rng);
    let mut c = SparseCholesky::analyze(&col_ptr, &rows, Par::Seq).unwrap();
    assert!(matches!(c.engine, super::Engine::Blocked(_)));
    // a second matrix on the same pattern, after the first
    let h2: Vec<f64> = h
        .iter()
        .enumerate()
        .map(|(k, v)| {
            if col_ptr[..120].contains(&k) {
                v + 1.0
            } else {
                *v
            }
        })
        .collect();
    let b: Vec<f64> = (0..120).map(|_| rng.next()).collect();
    c.factorize(&h, 1.0).unwrap();
    c.factorize(&h2, 1.0).unwrap();
    let mut x = b.clone();
    c.solve_in_place(&mut x);
    for r in 0..120 {
        let hx: f64 = (0..120).map(|k| dense[r * 120 + k] * x[k]).sum::<f64>() + x[r];
        assert!((hx - b[r]).abs() < 1e-9, "row {r}");
    }
    // the factor's size agrees with faer's simplicial analysis
    use faer::sparse::linalg::cholesky::{
        factorize_symbolic_cholesky, CholeskySymbolicParams, SymmetricOrdering,
    };
    let upper = super::transpose_pattern(120, &col_ptr, &rows);
    let simplicial = factorize_symbolic_cholesky(
        upper.as_ref(),
        faer::Side::Upper,
        SymmetricOrdering::Identity,
        CholeskySymbolicParams {
            supernodal_flop_ratio_threshold:
                faer::sparse::linalg::SupernodalThreshold::FORCE_SIMPLICIAL,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(c.factor_nnz(), simplicial.len_val());
}

/// A symmetric positive definite matrix of `groups` independent small variables (sizes cycling
/// through `sizes`) first, each tied to a few of `nb` blocks of `d × d` after them (a chain
/// with an anchor); its dense form, and its scalar lower triangle on the variables' blocks.
fn eliminated_first(
    sizes: &[usize],
    groups: usize,
    nb: usize,
    d: usize,
    rng: &mut Rng,
) -> (Vec<f64>, Vec<usize>, Vec<usize>, Vec<f64>) {
    let mut vars: Vec<(usize, usize)> = Vec::new(); // (first column, size)
    let mut col = 0;
    for g in 0..groups {
        let s = sizes[g % sizes.len()];
        vars.push((col, s));
        col += s;
    }
    for _ in 0..nb {
        vars.push((col, d));
        col += d;
    }
    let n = col;
    let mut dense = vec![0.0; n * n];
    let mut touched = vec![false; vars.len() * vars.len()];
    let mut picks = Rng(rng.0 ^ 0x9e37);
    let mut term = |dense: &mut Vec<f64>, on: &[usize]| {
        let cols: Vec<usize> = on
            .iter()
            .flat_map(|&v| vars[v].0..vars[v].0 + vars[v].1)
            .collect();
        for _ in 0..cols.len().min(3) {
            let a: Vec<f64> = cols.iter().map(|_| rng.next() - 0.5).collect();
            for (p, &cp) in cols.iter().enumerate() {
                for (q, &cq) in cols.iter().enumerate() {
                    dense[cp * n + cq] += a[p] * a[q];
                }
            }
        }
        for &u in on {
            for &v in on {
                touched[u * vars.len() + v] = true;
            }
        }
    };
    let first = groups;
    for b in 1..nb {
        term(&mut dense, &[first + b - 1, first + b]);
    }
    for g in 0..groups {
        let mut on = vec![g];
        for _ in 0..1 + picks.below(4) {
            let b = first + picks.below(nb);
            if !on.contains(&b) {
                on.push(b);
            }
        }
        term(&mut dense, &on);
        term(&mut dense, &[g]);
    }
    for k in 0..d {
        let c = vars[first].0 + k;
        dense[c * n + c] += 1.0;
    }
    let var_of: Vec<usize> = vars
        .iter()
        .enumerate()
        .flat_map(|(v, &(_, s))| std::iter::repeat_n(v, s))
        .collect();
    let nv = vars.len();
    let (col_ptr, rows, vals) =
        lower_triangle(&dense, n, |r, c| touched[var_of[r] * nv + var_of[c]]);
    (dense, col_ptr, rows, vals)
}

/// Solve through the Schur path (`None`: not taken; `Some(None)`: a pivot failed), taking it
/// from `min_eliminated` eliminated unknowns.
fn through_schur(
    col_ptr: &[usize],
    rows: &[usize],
    h: &[f64],
    eps: f64,
    delta: f64,
    b: &[f64],
    min_eliminated: usize,
) -> Option<Option<Vec<f64>>> {
    let mut c = SchurCholesky::analyze(col_ptr, rows, Par::Seq, min_eliminated).unwrap()?;
    if !c.factorize(col_ptr, h, eps, delta) {
        return Some(None);
    }
    let mut x = b.to_vec();
    c.solve_in_place(&mut x);
    Some(Some(x))
}

#[test]
fn independent_variables_first_are_eliminated_by_their_schur_complement() {
    let mut rng = Rng(17);
    // (all of one size with the rest would be uniform blocks: the blocked path)
    for (sizes, d) in [
        (&[1][..], 3),
        (&[2][..], 3),
        (&[1, 2, 3][..], 2),
        (&[3][..], 2),
    ] {
        for (groups, nb) in [(4, 1), (30, 4), (400, 25)] {
            let (dense, col_ptr, rows, h) = eliminated_first(sizes, groups, nb, d, &mut rng);
            let n = col_ptr.len() - 1;
            let b: Vec<f64> = (0..n).map(|_| rng.next() - 0.5).collect();
            let x = through_schur(&col_ptr, &rows, &h, 0.0, 0.0, &b, 1)
                .unwrap_or_else(|| panic!("sizes {sizes:?} d {d} groups {groups}: not taken"))
                .expect("positive definite");
            let reference = faer(&col_ptr, &rows, &h, 0.0, 0.0, &b).unwrap();
            let scale = reference.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            assert!(
                max_diff(&x, &reference) < 1e-9 * scale,
                "{sizes:?} {groups}"
            );
            for r in 0..n {
                let hx: f64 = (0..n).map(|c| dense[r * n + c] * x[c]).sum();
                assert!(
                    (hx - b[r]).abs() < 1e-8 * scale,
                    "{sizes:?} {groups} row {r}"
                );
            }
        }
    }
}

#[test]
fn the_schur_path_needs_most_unknowns_independent_and_a_blocked_rest() {
    let mut rng = Rng(23);
    // 10 scalars before 20 blocks of 3: a sixth of the unknowns, faer's
    let (_, col_ptr, rows, h) = eliminated_first(&[1], 10, 20, 3, &mut rng);
    let b = vec![1.0; col_ptr.len() - 1];
    assert!(through_schur(&col_ptr, &rows, &h, 0.0, 0.0, &b, 1).is_none());
    // two of the leading scalars tied together: the prefix stops between them
    let (_, col_ptr, rows, _) = eliminated_first(&[1], 200, 10, 3, &mut rng);
    let (groups, m) = super::schur::independent_prefix_for_tests(&col_ptr, &rows);
    assert_eq!((groups, m), (200, 200));
    let mut tied_ptr = col_ptr.clone();
    let mut tied_rows = rows.clone();
    // add row 150 to column 100 (sorted: right after its diagonal)
    tied_rows.insert(col_ptr[100] + 1, 150);
    for p in tied_ptr.iter_mut().skip(101) {
        *p += 1;
    }
    // row 150 lies past a prefix of 150 scalars; the rest then starts with scalars, so faer
    let (_, m) = super::schur::independent_prefix_for_tests(&tied_ptr, &tied_rows);
    assert_eq!(m, 150);
    let h = vec![1.0; tied_rows.len()];
    let b = vec![1.0; tied_ptr.len() - 1];
    assert!(through_schur(&tied_ptr, &tied_rows, &h, 0.0, 0.0, &b, 1).is_none());
}

#[test]
fn the_schur_path_regularises_and_fails_as_faer_does() {
    let mut rng = Rng(29);
    let (_, col_ptr, rows, h) = eliminated_first(&[1, 2], 300, 12, 3, &mut rng);
    let n = col_ptr.len() - 1;
    let b: Vec<f64> = (0..n).map(|_| rng.next() - 0.5).collect();
    let diag: Vec<usize> = col_ptr[..n].to_vec();
    let max_diag = diag.iter().map(|&k| h[k]).fold(0.0, f64::max);
    let (eps, delta) = (max_diag * super::PIVOT_EPSILON, max_diag * 1e12);
    // one eliminated scalar with nothing on it, one rest block unanchored: both regularised
    let mut singular = h.clone();
    singular[col_ptr[0]..col_ptr[1]].fill(0.0);
    let x = through_schur(&col_ptr, &rows, &singular, eps, delta, &b, 1)
        .expect("taken")
        .expect("regularised");
    let reference = faer(&col_ptr, &rows, &singular, eps, delta, &b).unwrap();
    let scale = reference.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    assert!(max_diff(&x, &reference) < 1e-6 * scale);
    // strictly: a negative pivot among the eliminated, or in the rest, fails
    for k in [col_ptr[0], col_ptr[n - 1]] {
        let mut shifted = h.clone();
        shifted[k] -= 1e3;
        assert_eq!(
            through_schur(&col_ptr, &rows, &shifted, 0.0, 0.0, &b, 1),
            Some(None)
        );
        assert!(faer(&col_ptr, &rows, &shifted, 0.0, 0.0, &b).is_none());
    }
}

#[test]
fn sparse_cholesky_takes_the_schur_path_from_a_thousand_eliminated_unknowns() {
    let mut rng = Rng(31);
    for (groups, schur) in [(600, false), (1100, true)] {
        let (dense, col_ptr, rows, h) = eliminated_first(&[1], groups, 40, 3, &mut rng);
        let n = col_ptr.len() - 1;
        let mut c = SparseCholesky::analyze(&col_ptr, &rows, Par::Seq).unwrap();
        assert_eq!(
            matches!(c.engine, super::Engine::Schur(_)),
            schur,
            "{groups}"
        );
        let b: Vec<f64> = (0..n).map(|_| rng.next() - 0.5).collect();
        c.factorize(&h, 1.0).unwrap();
        let mut x = b.clone();
        c.solve_in_place(&mut x);
        let scale = x.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for r in 0..n {
            let hx: f64 = (0..n).map(|k| dense[r * n + k] * x[k]).sum();
            assert!((hx - b[r]).abs() < 1e-8 * scale, "{groups} row {r}");
        }
    }
}
