//! Pfister's weighted scan matching (see the [module docs](super) for the equations).

use super::{
    nearest_within, perp, pose_covariance, MatchParams, MatchResult, PreparedScan, ScanMatchError,
    ScanMatcher, SharedSurfaceError,
};
use crate::{Pose2, Rot2};
use nalgebra::{Matrix2, Matrix3, RowVector3, Vector2};

/// Parameters of [`Wlsm`].
#[derive(Clone, Debug, PartialEq)]
pub struct WlsmParams {
    /// Iterations, correspondence gate and convergence.
    pub matching: MatchParams,
    /// Weight each pair by its covariance `P_k` (Pfister's method); `false` gives the classical
    /// unweighted closed-form matcher (`P_k = I`), the baseline it is compared with.
    pub weighted: bool,
    /// Along-surface spacings `s±` are capped here (metres): at grazing incidence they grow
    /// without bound.
    pub max_spacing: f64,
    /// Pairs whose squared Mahalanobis error `εᵀ P⁻¹ ε` exceeds this threshold, scaled up while the
    /// scans are still misaligned (by the median error over its value for a χ²₂ variable), are
    /// rejected: a pair across an occlusion edge or a moving object is no sample of one surface.
    pub outlier_chi2: f64,
    /// While the correspondence gate is still shrinking, the pose is off by up to the gate, so the
    /// nearest sample is not yet the correspondent: the along-surface variance is raised by
    /// `(annealing · (gate − final_gate))²`, which vanishes once the gate reaches its final size.
    /// Zero turns this off (the matcher then creeps along walls, like point-to-point ICP).
    pub annealing: f64,
    /// Neighbouring pairs on one surface share their sampling offset, so their correspondence
    /// errors are correlated rather than independent. With this set, the covariance of the result
    /// treats them as fully correlated within each run of neighbouring reference points: each pair's
    /// `CP_k` is multiplied by the number of pairs in its run, so a run contributes the
    /// along-surface information of one pair. Off, the pairs count as independent (Pfister's
    /// formula as written), which makes the covariance overconfident.
    pub correlated_correspondence: bool,
}

impl Default for WlsmParams {
    fn default() -> Self {
        WlsmParams {
            matching: MatchParams::default(),
            weighted: true,
            max_spacing: 1.0,
            outlier_chi2: 9.21,
            annealing: 0.5,
            correlated_correspondence: true,
        }
    }
}

/// Weighted (or unweighted) point-to-point scan matching with closed-form position and
/// series-expansion orientation updates.
#[derive(Clone, Debug, Default)]
pub struct Wlsm {
    params: WlsmParams,
}

struct Pair {
    reference: Vector2<f64>,
    /// `q = R u^cur`.
    q: Vector2<f64>,
    /// `P_k⁻¹`.
    w: Matrix2<f64>,
    /// `εᵀ P_k⁻¹ ε` at the pose the pair was formed.
    m: f64,
    /// The reference point's run of neighbours.
    segment: u32,
    /// `NP^i + R NP^j Rᵀ` and `CP` (weighted mode only).
    noise: Matrix2<f64>,
    correspondence: Matrix2<f64>,
    /// The reference point.
    index: usize,
}

impl Wlsm {
    /// `Err(InvalidParameter)` on invalid matching parameters or a non-positive `max_spacing` or
    /// `outlier_chi2`.
    pub fn try_new(params: WlsmParams) -> Result<Self, ScanMatchError> {
        params.matching.validate()?;
        if params.max_spacing.is_nan()
            || params.max_spacing <= 0.0
            || params.outlier_chi2.is_nan()
            || params.outlier_chi2 <= 0.0
        {
            return Err(ScanMatchError::InvalidParameter(
                "max_spacing and outlier_chi2 must be positive".into(),
            ));
        }
        Ok(Wlsm { params })
    }
    /// The validated parameters.
    pub fn params(&self) -> &WlsmParams {
        &self.params
    }

    /// `CP_k`: the correspondence-error covariance at reference point `m`.
    fn correspondence_covariance(
        &self,
        reference: &PreparedScan,
        m: usize,
        misalignment: f64,
    ) -> Matrix2<f64> {
        let l = reference.range(m);
        let beta = reference.angular_step();
        let cap = self.params.max_spacing;
        match reference.surface(m) {
            Some(s) => {
                let spacing = |a: f64| {
                    let den = a.sin();
                    if den <= 0.0 {
                        cap
                    } else {
                        (l * beta.sin() / den).min(cap)
                    }
                };
                let dp = spacing(s.incidence - beta);
                let dm = spacing(s.incidence + beta);
                let e2 =
                    (dp.powi(3) + dm.powi(3)) / (3.0 * (dp + dm)) + misalignment * misalignment;
                s.tangent * s.tangent.transpose() * e2
            }
            // No line through the point: the correspondent is somewhere within half a beam
            // spacing, in no known direction.
            None => {
                let h = (l * beta.sin()).min(cap);
                Matrix2::identity() * (h * h / 3.0 + misalignment * misalignment)
            }
        }
    }

    fn pairs(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        rot: &Rot2,
        p: &Vector2<f64>,
        gate: f64,
        out: &mut Vec<Pair>,
    ) {
        out.clear();
        let r = rot.matrix();
        let final_gate = self.params.matching.final_gate;
        let misalignment = self.params.annealing * (gate - final_gate).max(0.0);
        for (k, m, q) in nearest_within(reference, current, &r, p, gate) {
            let (noise, correspondence) = if self.params.weighted {
                (
                    reference.noise_covariance(m) + r * current.noise_covariance(k) * r.transpose(),
                    self.correspondence_covariance(reference, m, misalignment),
                )
            } else {
                (Matrix2::identity(), Matrix2::zeros())
            };
            let Some(w) = (noise + correspondence).try_inverse() else {
                continue;
            };
            let e = reference.point(m) - q - p;
            out.push(Pair {
                reference: *reference.point(m),
                q,
                w,
                m: e.dot(&(w * e)),
                segment: reference.segment(m),
                noise,
                correspondence,
                index: m,
            });
        }
        // Outliers are told apart once the scans are aligned to within the final gate.
        if out.len() >= 3 && self.params.outlier_chi2.is_finite() && gate <= final_gate {
            let mut ms: Vec<f64> = out.iter().map(|pr| pr.m).collect();
            let mid = ms.len() / 2;
            let (_, median, _) = ms.select_nth_unstable_by(mid, f64::total_cmp);
            // The median of a χ²₂ variable is 2 ln 2.
            let limit =
                self.params.outlier_chi2 * (*median / (2.0 * std::f64::consts::LN_2)).max(1.0);
            out.retain(|pr| pr.m <= limit);
        }
    }
}

/// One step of the alternation: the closed-form position for the current rotation, then a
/// series-expansion orientation step about it: `(p, Δφ)`.
fn step(pairs: &[Pair]) -> Result<(Vector2<f64>, f64), ScanMatchError> {
    let mut sw = Matrix2::zeros();
    let mut swb = Vector2::zeros();
    for pr in pairs {
        sw += pr.w;
        swb += pr.w * (pr.reference - pr.q);
    }
    let Some(p) = sw.try_inverse().map(|m| m * swb) else {
        return Err(ScanMatchError::Degenerate([0.0; 3]));
    };
    // The position follows the rotation (it is re-solved in closed form), so the curvature is
    // that of the reduced cost: `Σ qᵀJᵀWJq − bᵀ (ΣW)⁻¹ b`, `b = Σ W J q`.
    let (mut num, mut den) = (0.0, 0.0);
    let mut b = Vector2::zeros();
    for pr in pairs {
        let jq = perp(&pr.q);
        let e = pr.reference - p - pr.q;
        let wjq = pr.w * jq;
        num += e.dot(&wjq);
        den += jq.dot(&wjq);
        b += wjq;
    }
    if let Some(inv) = sw.try_inverse() {
        den -= b.dot(&(inv * b));
    }
    let dphi = if den > 0.0 {
        (num / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Ok((p, dphi))
}

/// The pose's information and the cost at `p` from the final pairs, with the surface errors
/// the pairs of one run share (weighted matching only).
fn information(
    pairs: &[Pair],
    reference: &PreparedScan,
    current: &PreparedScan,
    p: &Vector2<f64>,
    weighted: bool,
) -> (Matrix3<f64>, f64, (f64, usize)) {
    let mut info = Matrix3::zeros();
    let mut cost = 0.0;
    let mut shared = SharedSurfaceError::default();
    for pr in pairs {
        if weighted {
            if let (Some(s), Some(run)) =
                (reference.surface(pr.index), reference.surface_run(pr.index))
            {
                // the surface's error (in both scans) moves the pair along its normal
                let wn = pr.w * s.normal;
                let cwa = RowVector3::new(wn.x, wn.y, wn.dot(&perp(&pr.q)));
                let e = s.normal.dot(&(pr.reference - p - pr.q));
                shared.add(run, cwa, e, s.normal.dot(&(pr.noise * s.normal)));
            }
        }
        let e = pr.reference - p - pr.q;
        cost += e.dot(&(pr.w * e));
        let jq = perp(&pr.q);
        // A = [I  Jq] (the derivative of R u + p); AᵀWA block by block.
        let wjq = pr.w * jq;
        let mut a = Matrix3::zeros();
        a.fixed_view_mut::<2, 2>(0, 0).copy_from(&pr.w);
        a.fixed_view_mut::<2, 1>(0, 2).copy_from(&wjq);
        a.fixed_view_mut::<1, 2>(2, 0).copy_from(&wjq.transpose());
        a[(2, 2)] = jq.dot(&wjq);
        info += a;
    }
    // the surface's error, in both scans
    let surface = reference.surface_variance() + current.surface_variance();
    let info = shared.information(&info, surface);
    (info, cost, shared.residual_chi2(surface))
}

impl Wlsm {
    /// Errors shared between pairs count once: a reference point paired with several current
    /// points lends each the same noise, and (with `correlated_correspondence`) the pairs of one
    /// run share their correspondence error.
    fn share_errors(&self, reference: &PreparedScan, pairs: &mut [Pair]) {
        let mut uses = vec![0u32; reference.len()];
        // runs are numbered in beam order, so the last point's is the largest
        let mut runs = vec![0.0; reference.segment(reference.len() - 1) as usize + 1];
        for pr in pairs.iter() {
            uses[pr.index] += 1;
            runs[pr.segment as usize] += 1.0;
        }
        for pr in pairs.iter_mut() {
            let n = if self.params.correlated_correspondence {
                runs[pr.segment as usize]
            } else {
                1.0
            };
            let shared = reference.noise_covariance(pr.index) * (uses[pr.index] - 1) as f64;
            if let Some(w) = (pr.noise + shared + pr.correspondence * n).try_inverse() {
                pr.w = w;
            }
        }
    }
}

impl ScanMatcher for Wlsm {
    fn refine_scans(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        initial: &Pose2,
    ) -> Result<MatchResult, ScanMatchError> {
        let near = WlsmParams {
            matching: self.params.matching.near(),
            ..self.params.clone()
        };
        Wlsm { params: near }.match_scans(reference, current, initial)
    }

    fn match_scans(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        initial: &Pose2,
    ) -> Result<MatchResult, ScanMatchError> {
        let mp = &self.params.matching;
        let (mut p, mut phi) = mp.start(reference, current, initial);
        let mut pairs = Vec::with_capacity(current.len());
        let mut converged = false;
        let mut iterations = 0;
        for it in 0..mp.max_iterations {
            iterations = it + 1;
            let gate = mp.gate(it);
            let rot = Rot2::from_angle(phi);
            self.pairs(reference, current, &rot, &p, gate, &mut pairs);
            mp.enough_pairs(pairs.len())?;
            let (p_new, dphi) = step(&pairs)?;
            let dp = (p_new - p).norm();
            p = p_new;
            phi += dphi;
            if mp.converged(gate, dp, dphi) {
                converged = true;
                break;
            }
        }
        // Information at the solution, from the final pairs.
        let rot = Rot2::from_angle(phi);
        self.pairs(reference, current, &rot, &p, mp.final_gate, &mut pairs);
        mp.enough_pairs(pairs.len())?;
        if self.params.weighted {
            self.share_errors(reference, &mut pairs);
        }
        let (mut info, cost, (residual_chi2, residual_dof)) =
            information(&pairs, reference, current, &p, self.params.weighted);
        if !self.params.weighted {
            // Unit weights: the residual variance per coordinate sets the scale.
            let dof = (2 * pairs.len()).saturating_sub(3).max(1) as f64;
            info /= (cost / dof).max(f64::MIN_POSITIVE);
        }
        let covariance = pose_covariance(&info, phi)?;
        Ok(MatchResult {
            delta: Pose2::new(p.x, p.y, phi),
            covariance,
            cost,
            residual_chi2,
            residual_dof,
            correspondences: pairs.len(),
            overlap: pairs.len() as f64 / current.len() as f64,
            iterations,
            converged,
        })
    }
}
