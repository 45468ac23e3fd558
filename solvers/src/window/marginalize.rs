//! Marginalisation by the Schur complement, into a [`LinearPrior`] on the Markov blanket.
//!
//! Let `M` be the variables leaving the window and `B` their Markov blanket: every other variable
//! that shares a factor with them, or sits in the current prior. Every factor touching `M`, and the
//! current prior, is linearised at one point `p` and stacked into the dense information of
//! `[δ_M ; δ_B]`:
//!
//! ```text
//! H = [ H_MM  H_MB ]      g = [ g_M ]      cost ≈ ½ δᵀ H δ + gᵀ δ + const.
//!     [ H_BM  H_BB ]          [ g_B ]
//! ```
//!
//! Minimising over `δ_M` leaves `H̃ = H_BB − H_BM H_MM⁻¹ H_MB` and `g̃ = g_B − H_BM H_MM⁻¹ g_M`, which
//! become the new prior (replacing the old one) with `H̃ = AᵀA`, `g̃ = Aᵀb`.
//!
//! **First-estimate Jacobians.** The point `p` keeps, for every variable already in the old prior,
//! that prior's linearisation point (its first estimate); only variables new to the prior take
//! their current estimate. The old prior is therefore never relinearised, every factor folded into
//! the prior is evaluated at the same point, and the prior's null space (the directions the data
//! never observed, such as the gauge of a pose graph without an absolute factor) is kept exact.
//!
//! Fixed variables take no column: they are conditioned on (their offset is zero).

use super::WindowError;
use flatsam_factors::nalgebra::{DMatrix, DVector};
use flatsam_factors::{Factor, Key, LinearPrior, LinearizedFactor, Values};
use std::collections::BTreeSet;

/// Size and fill of the marginal prior (the [`LinearPrior`] on the window's oldest variables).
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct PriorStats {
    /// Variables the prior couples.
    pub variables: usize,
    /// Their total tangent dimension.
    pub dimension: usize,
    /// Non-zero entries of its information matrix `AᵀA` (both triangles).
    pub nonzeros: usize,
    /// `nonzeros / dimension²`.
    pub fill: f64,
    /// The prior couples at least [`super::WindowParams::dense_prior_variables`] variables with at
    /// least half of its information non-zero. The window does not sparsify it: each update then
    /// costs `O(dimension³)` in the prior alone.
    pub dense: bool,
}

/// Information of the variables laid out as `[M ; B]`.
struct Columns {
    keys: Vec<Key>,
    offsets: Vec<usize>,
    dims: Vec<usize>,
    /// Each key's position in `keys`.
    index: std::collections::BTreeMap<Key, usize>,
}

impl Columns {
    fn find(&self, k: Key) -> Option<usize> {
        self.index.get(&k).copied()
    }
}

/// Fold `factors` (all touching `leaving`) and `old` into a new prior on the blanket. Returns
/// `None` as the prior when the blanket is empty.
pub(crate) fn marginalize(
    leaving: &BTreeSet<Key>,
    factors: &[&dyn Factor],
    old: Option<&LinearPrior>,
    values: &Values,
    fixed: &BTreeSet<Key>,
    dense_variables: usize,
) -> Result<(Option<LinearPrior>, PriorStats), WindowError> {
    // the linearisation point: the old prior's for its keys, the current estimate otherwise
    let mut all: BTreeSet<Key> = BTreeSet::new();
    for f in factors {
        all.extend(f.keys().iter().copied());
    }
    let mut point = Values::new();
    if let Some(p) = old {
        for (i, &k) in p.keys().iter().enumerate() {
            all.insert(k);
            point.set_boxed(k, p.linearization_point(i).clone_box());
        }
    }
    for &k in &all {
        if !point.contains(k) {
            let v = values.get_dyn(k).ok_or(WindowError::UnknownVariable(k))?;
            point.set_boxed(k, v.clone_box());
        }
    }
    // columns: leaving first, then the blanket, each in key order; fixed keys take none
    let mut cols = Columns {
        keys: Vec::new(),
        offsets: Vec::new(),
        dims: Vec::new(),
        index: Default::default(),
    };
    let mut n = 0;
    let mut nm = 0;
    let mut blanket = Vec::new();
    for pass in [true, false] {
        for &k in &all {
            if fixed.contains(&k) || leaving.contains(&k) != pass {
                continue;
            }
            let d = point.dim(k).ok_or(WindowError::UnknownVariable(k))?;
            cols.index.insert(k, cols.keys.len());
            cols.keys.push(k);
            cols.offsets.push(n);
            cols.dims.push(d);
            n += d;
            if pass {
                nm = n;
            } else {
                blanket.push(k);
            }
        }
    }
    let mut h = DMatrix::<f64>::zeros(n, n);
    let mut g = DVector::<f64>::zeros(n);
    let mut lin = LinearizedFactor::default();
    let old_dyn = old.map(|p| p as &dyn Factor);
    for f in factors.iter().copied().chain(old_dyn) {
        f.linearize(&point, &mut lin)?;
        accumulate(&cols, &lin, &mut h, &mut g);
    }
    if h.iter().chain(g.iter()).any(|x| !x.is_finite()) {
        return Err(WindowError::NonFinite);
    }
    if blanket.is_empty() {
        return Ok((None, PriorStats::default()));
    }
    let nb = n - nm;
    let nl = cols.dims.len() - blanket.len();
    let (ht, gt) = if nm == 0 {
        (h, g)
    } else {
        schur(&h, &g, nm, &cols.offsets[..nl], &cols.dims[..nl])
    };
    let stats = stats(
        &ht,
        &cols.dims[cols.dims.len() - blanket.len()..],
        dense_variables,
    );
    debug_assert_eq!(stats.dimension, nb);
    let prior = prior_from_information(blanket, &point, ht, gt)?;
    Ok((Some(prior), stats))
}

fn accumulate(cols: &Columns, lin: &LinearizedFactor, h: &mut DMatrix<f64>, g: &mut DVector<f64>) {
    let idx: Vec<Option<usize>> = lin.keys.iter().map(|&k| cols.find(k)).collect();
    for (a, ca) in idx.iter().enumerate() {
        let Some(ca) = *ca else { continue };
        let (oa, da) = (cols.offsets[ca], cols.dims[ca]);
        let ja = &lin.jacobians[a];
        let mut ga = g.rows_mut(oa, da);
        ga += ja.transpose() * &lin.residual;
        for (b, cb) in idx.iter().enumerate().skip(a) {
            let Some(cb) = *cb else { continue };
            let (ob, db) = (cols.offsets[cb], cols.dims[cb]);
            let block = ja.transpose() * &lin.jacobians[b];
            let mut hab = h.view_mut((oa, ob), (da, db));
            hab += &block;
            if a != b {
                // the mirrored block (also when one variable appears twice in a factor)
                let mut hba = h.view_mut((ob, oa), (db, da));
                hba += block.transpose();
            }
        }
    }
}

/// `H̃ = H_BB − H_BM H_MM⁻¹ H_MB`, `g̃ = g_B − H_BM H_MM⁻¹ g_M`. A singular `H_MM` (a direction of
/// the leaving variables nothing constrains) is inverted on its range only: that direction carries
/// no information about the blanket. A large `H_MM` whose variables fall into groups sharing no
/// factor (a scan's readings, each tied to poses only) is block-diagonal: each group is solved on
/// its own.
fn schur(
    h: &DMatrix<f64>,
    g: &DVector<f64>,
    nm: usize,
    offsets: &[usize],
    dims: &[usize],
) -> (DMatrix<f64>, DVector<f64>) {
    let n = h.nrows();
    let nb = n - nm;
    let mut rhs = DMatrix::zeros(nm, nb + 1);
    rhs.view_mut((0, 0), (nm, nb))
        .copy_from(&h.view((0, nm), (nm, nb)));
    rhs.column_mut(nb).copy_from(&g.rows(0, nm));
    let groups = if nm >= BLOCK_DIAGONAL_MIN {
        uncoupled_groups(h, offsets, dims)
    } else {
        vec![(0..nm).collect()]
    };
    let x = if groups.len() == 1 {
        solve_psd(h.view((0, 0), (nm, nm)).into_owned(), &rhs)
    } else {
        let mut x = DMatrix::zeros(nm, nb + 1);
        for rows in &groups {
            let hmm = DMatrix::from_fn(rows.len(), rows.len(), |i, j| h[(rows[i], rows[j])]);
            let r = DMatrix::from_fn(rows.len(), nb + 1, |i, j| rhs[(rows[i], j)]);
            let xi = solve_psd(hmm, &r);
            for (i, &row) in rows.iter().enumerate() {
                x.row_mut(row).copy_from(&xi.row(i));
            }
        }
        x
    };
    let hbm = h.view((nm, 0), (nb, nm));
    let ht = h.view((nm, nm), (nb, nb)) - hbm * x.view((0, 0), (nm, nb));
    let gt = g.rows(nm, nb) - hbm * x.column(nb);
    ((&ht + ht.transpose()) * 0.5, gt)
}

/// Below this many leaving dimensions one dense solve is cheap: no search for groups.
const BLOCK_DIAGONAL_MIN: usize = 64;

/// The leaving variables (at `offsets` in `h`, of dimensions `dims`) grouped by the non-zero
/// blocks that join them, each group as its scalar rows in increasing order; groups ordered by
/// their first row.
fn uncoupled_groups(h: &DMatrix<f64>, offsets: &[usize], dims: &[usize]) -> Vec<Vec<usize>> {
    // union-find over the variables
    let mut parent: Vec<usize> = (0..dims.len()).collect();
    fn root(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for a in 0..dims.len() {
        for b in a + 1..dims.len() {
            let block = h.view((offsets[a], offsets[b]), (dims[a], dims[b]));
            if block.iter().any(|x| *x != 0.0) {
                let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
    }
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut index_of = vec![usize::MAX; dims.len()];
    for v in 0..dims.len() {
        let r = root(&mut parent, v);
        if index_of[r] == usize::MAX {
            index_of[r] = groups.len();
            groups.push(Vec::new());
        }
        groups[index_of[r]].extend(offsets[v]..offsets[v] + dims[v]);
    }
    groups
}

/// `H⁻¹ R` for a positive semi-definite `H`: by Cholesky when it is well conditioned, else on the
/// range of its eigen-decomposition.
fn solve_psd(hmm: DMatrix<f64>, rhs: &DMatrix<f64>) -> DMatrix<f64> {
    let nm = hmm.nrows();
    let max_diag = hmm.diagonal().iter().cloned().fold(0.0f64, f64::max);
    match hmm.clone().cholesky() {
        Some(c)
            if c.l_dirty()
                .diagonal()
                .iter()
                .all(|&d| d * d > 1e-12 * max_diag) =>
        {
            c.solve(rhs)
        }
        _ => {
            let eig = hmm.symmetric_eigen();
            let lmax = eig.eigenvalues.iter().cloned().fold(0.0f64, f64::max);
            let mut inv = DMatrix::zeros(nm, nm);
            for i in 0..nm {
                let l = eig.eigenvalues[i];
                if l > 1e-12 * lmax.max(f64::MIN_POSITIVE) {
                    let v = eig.eigenvectors.column(i);
                    inv += v * v.transpose() / l;
                }
            }
            inv * rhs
        }
    }
}

fn stats(h: &DMatrix<f64>, dims: &[usize], dense_variables: usize) -> PriorStats {
    let n = h.nrows();
    let nonzeros = h.iter().filter(|x| **x != 0.0).count();
    let fill = if n == 0 {
        0.0
    } else {
        nonzeros as f64 / (n * n) as f64
    };
    PriorStats {
        variables: dims.len(),
        dimension: n,
        nonzeros,
        fill,
        dense: dims.len() >= dense_variables && fill >= 0.5,
    }
}

/// `A = Lᵀ`, `b = L⁻¹ g̃` from the Cholesky factor `H̃ = L Lᵀ`; the eigen-decomposition of
/// [`LinearPrior::from_information`] (which drops directions without information) when `H̃` is
/// singular.
fn prior_from_information(
    keys: Vec<Key>,
    point: &Values,
    h: DMatrix<f64>,
    g: DVector<f64>,
) -> Result<LinearPrior, WindowError> {
    let max_diag = h.diagonal().iter().cloned().fold(0.0f64, f64::max);
    if let Some(c) = h.clone().cholesky() {
        let l = c.l();
        if l.diagonal().iter().all(|&d| d * d > 1e-10 * max_diag) {
            let b = l.solve_lower_triangular(&g).ok_or(WindowError::NonFinite)?;
            return Ok(LinearPrior::from_jacobian(keys, point, l.transpose(), b)?);
        }
    }
    Ok(LinearPrior::from_information(keys, point, h, g)?)
}
