//! Pairwise consistency of loop closures and the largest mutually consistent set (PCM, Mangelson
//! et al. 2018).
//!
//! Two closures `a: i_a → j_a` and `b: i_b → j_b` agree when the cycle they close with the
//! trajectory between their ends composes to the identity:
//!
//! ```text
//! C_ab = z_a · T(j_a → j_b) · z_b⁻¹ · T(i_b → i_a),      e = Log(C_ab),    d² = eᵀ Σ_C⁻¹ e ≤ γ
//! ```
//!
//! where `T(p → q)` is the relative pose along the trajectory (sequential edges only, so that no
//! closure judges itself) and `Σ_C` the covariance of the cycle, the four factors' covariances
//! moved into the right tangent of `C_ab` (product rule: for `P = A_1 ⋯ A_n` with independent
//! right perturbations, `Σ_P = Σ_k M_k Σ_k M_kᵀ`, `M_k = Ad((A_{k+1} ⋯ A_n)⁻¹)`; an inverse
//! factor `z⁻¹` contributes `Ad(z) Σ_z Ad(z)ᵀ`). The accepted closures are a maximum clique of the
//! graph whose edges are the consistent pairs: adding a closure never removes an edge, so a new
//! closure is judged by the largest clique it belongs to, searched among its consistent
//! neighbours.

use crate::Pose2;
use nalgebra::{Matrix3, Matrix3x6, Matrix6};

/// A relative pose with its covariance in the right tangent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Uncertain {
    /// The relative pose.
    pub pose: Pose2,
    /// Its covariance in the right tangent of `pose`.
    pub covariance: Matrix3<f64>,
}

impl Uncertain {
    /// `self · other`, covariances propagated (independent factors).
    pub fn compose(&self, other: &Uncertain) -> Uncertain {
        let m = other.pose.inverse().adjoint();
        Uncertain {
            pose: self.pose.compose(&other.pose),
            covariance: m * self.covariance * m.transpose() + other.covariance,
        }
    }
    /// `self⁻¹`, covariance propagated.
    pub fn inverse(&self) -> Uncertain {
        let a = self.pose.adjoint();
        Uncertain {
            pose: self.pose.inverse(),
            covariance: a * self.covariance * a.transpose(),
        }
    }
    /// The relative pose `a⁻¹ b` of two poses estimated jointly, `joint` their 6 × 6 covariance
    /// (`a`'s right tangent first): with right perturbations `a Exp(δa)` and `b Exp(δb)`,
    /// `a⁻¹ b` moves by `−Ad((a⁻¹ b)⁻¹) δa + δb`, so
    ///
    /// ```text
    /// Σ_ab = J Σ Jᵀ,      J = [ −Ad((a⁻¹ b)⁻¹)   I ]
    /// ```
    ///
    /// Unlike [`Uncertain::compose`] along one path, this keeps every correlation the joint
    /// estimate has (the loops of a graph that pin `b` to `a` more tightly than any one path).
    pub fn relative(a: &Pose2, b: &Pose2, joint: &Matrix6<f64>) -> Uncertain {
        let pose = a.between(b);
        let ad = pose.inverse().adjoint();
        let mut j = Matrix3x6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-ad));
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&Matrix3::identity());
        let c = j * joint * j.transpose();
        Uncertain {
            pose,
            covariance: (c + c.transpose()) * 0.5,
        }
    }
    /// The squared Mahalanobis distance of `measured` from `self` as a prediction of the same
    /// relative pose, under both covariances (independent): `Log(self⁻¹ measured)` against
    /// `Σ_self + Σ_measured`.
    pub fn innovation2(&self, measured: &Uncertain) -> f64 {
        Uncertain {
            pose: self.pose.between(&measured.pose),
            covariance: self.covariance + measured.covariance,
        }
        .mahalanobis2()
    }
    /// `Log(pose)ᵀ Σ⁻¹ Log(pose)`: how far from the identity (∞ for a singular covariance).
    pub fn mahalanobis2(&self) -> f64 {
        let e = self.pose.log();
        match self.covariance.try_inverse() {
            Some(w) => e.dot(&(w * e)),
            None => f64::INFINITY,
        }
    }
}

/// The squared Mahalanobis distance of the cycle closed by closures `za` (`i_a → j_a`) and `zb`
/// (`i_b → j_b`) with the trajectory's `j_a → j_b` and `i_b → i_a`.
pub fn cycle_distance2(za: &Uncertain, jajb: &Uncertain, zb: &Uncertain, ibia: &Uncertain) -> f64 {
    za.compose(jajb)
        .compose(&zb.inverse())
        .compose(ibia)
        .mahalanobis2()
}

/// Branches of one clique search. The neighbours are tried most connected first, so the first
/// dive finds a large clique; the budget bounds the search that proves it the largest (when it
/// runs out, the best clique found stands).
const SEARCH_BUDGET: usize = 5_000;

/// The consistency graph of the closures: which pairs agree. Each new closure is judged by the
/// largest clique it belongs to (a set of mutually consistent closures): adding a vertex never
/// removes an edge, so its cliques lie in its own neighbourhood.
#[derive(Clone, Debug, Default)]
pub struct ConsistencySet {
    /// `adjacent[a]`: the closures consistent with `a` (sorted).
    adjacent: Vec<Vec<usize>>,
}

impl ConsistencySet {
    /// No closure yet.
    pub fn new() -> Self {
        Self::default()
    }
    /// Closures added so far.
    pub fn len(&self) -> usize {
        self.adjacent.len()
    }
    /// Whether no closure was added.
    pub fn is_empty(&self) -> bool {
        self.adjacent.is_empty()
    }
    /// Whether closures `a` and `b` agree.
    pub fn connected(&self, a: usize, b: usize) -> bool {
        a != b && self.adjacent[a.max(b)].binary_search(&a.min(b)).is_ok()
    }

    /// Add a closure consistent with the earlier closures `consistent` (its index is the number
    /// of closures before it), and return a largest clique containing it (sorted).
    pub fn add(&mut self, consistent: &[usize]) -> Vec<usize> {
        let id = self.adjacent.len();
        let mut nb: Vec<usize> = consistent.iter().copied().filter(|&c| c < id).collect();
        nb.sort_unstable();
        nb.dedup();
        for &c in &nb {
            let row = &mut self.adjacent[c];
            if let Err(p) = row.binary_search(&id) {
                row.insert(p, id);
            }
        }
        self.adjacent.push(nb.clone());
        // `id` plus a maximum clique of its neighbourhood, the best connected tried first
        let degree: Vec<usize> = nb
            .iter()
            .map(|&v| nb.iter().filter(|&&u| self.connected(u, v)).count())
            .collect();
        let mut order: Vec<(usize, usize)> = nb.iter().copied().zip(degree).collect();
        order.sort_by_key(|&(v, d)| (std::cmp::Reverse(d), v));
        let order: Vec<usize> = order.into_iter().map(|x| x.0).collect();
        let (mut best, mut current) = (Vec::new(), Vec::new());
        let mut budget = SEARCH_BUDGET;
        self.expand(&order, &mut current, &mut best, &mut budget);
        best.push(id);
        best.sort_unstable();
        best
    }

    /// Branch and bound for a maximum clique among `candidates` (Carraghan–Pardalos), at most
    /// `budget` branches (then the best clique found so far).
    fn expand(
        &self,
        candidates: &[usize],
        current: &mut Vec<usize>,
        best: &mut Vec<usize>,
        budget: &mut usize,
    ) {
        if candidates.is_empty() || *budget == 0 {
            if current.len() > best.len() {
                *best = current.clone();
            }
            return;
        }
        for (k, &v) in candidates.iter().enumerate() {
            if current.len() + candidates.len() - k <= best.len() {
                return;
            }
            let next: Vec<usize> = candidates[k + 1..]
                .iter()
                .copied()
                .filter(|&u| self.connected(u, v))
                .collect();
            *budget = budget.saturating_sub(1);
            current.push(v);
            self.expand(&next, current, best, budget);
            current.pop();
        }
    }
}
