//! Point-to-line ICP with outlier rejection and a closed-form covariance (see the
//! [module docs](super)).

use super::{
    nearest_within, perp, pose_covariance, MatchParams, MatchResult, PreparedScan, ScanMatchError,
    ScanMatcher, SharedSurfaceError,
};
use crate::{Pose2, Rot2};
use nalgebra::{Matrix3, Vector2, Vector3};

/// Parameters of [`PointToLineIcp`].
#[derive(Clone, Debug, PartialEq)]
pub struct IcpParams {
    /// Iterations, correspondence gate and convergence.
    pub matching: MatchParams,
    /// Pairs whose point-to-line error exceeds this many robust standard deviations
    /// (1.4826 × the median absolute error) are rejected ...
    pub outlier_sigmas: f64,
    /// ... but never those within this distance of their line (metres), so a perfect match does not
    /// reject its own inliers.
    pub outlier_floor: f64,
}

impl Default for IcpParams {
    fn default() -> Self {
        IcpParams {
            matching: MatchParams::default(),
            outlier_sigmas: 3.0,
            outlier_floor: 0.02,
        }
    }
}

/// Point-to-line ICP: Gauss-Newton on the distances of the current points to the reference scan's
/// local lines, correspondences from a kd-tree.
#[derive(Clone, Debug, Default)]
pub struct PointToLineIcp {
    params: IcpParams,
}

struct Pair {
    /// Residual `nᵀ (q + p − u^ref)`.
    e: f64,
    /// `∂e/∂(p, φ)`.
    a: Vector3<f64>,
    /// Variance of `e` from the sensor noise of both points ...
    v: f64,
    /// ... of which this much is the reference point's.
    v_ref: f64,
    /// The reference point.
    m: usize,
}

impl PointToLineIcp {
    /// `Err(InvalidParameter)` on invalid matching parameters, a non-positive `outlier_sigmas` or a
    /// negative `outlier_floor`.
    pub fn try_new(params: IcpParams) -> Result<Self, ScanMatchError> {
        params.matching.validate()?;
        if !(params.outlier_sigmas > 0.0 && params.outlier_floor >= 0.0) {
            return Err(ScanMatchError::InvalidParameter(
                "outlier_sigmas must be positive and outlier_floor non-negative".into(),
            ));
        }
        Ok(PointToLineIcp { params })
    }
    /// The validated parameters.
    pub fn params(&self) -> &IcpParams {
        &self.params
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
        for (k, m, q) in nearest_within(reference, current, &r, p, gate) {
            let Some(s) = reference.surface(m) else {
                continue;
            };
            let n = s.normal;
            let e = n.dot(&(q + p - reference.point(m)));
            // the reference point's noise, and the fitted normal's: a direction error δ moves the
            // line by δ times the pair's offset along it
            let along = s.tangent.dot(&(q + p - reference.point(m)));
            let v_ref =
                n.dot(&(reference.noise_covariance(m) * n)) + along * along * s.direction_variance;
            let v = v_ref + n.dot(&(r * current.noise_covariance(k) * r.transpose() * n));
            if v.is_nan() || v <= 0.0 {
                continue;
            }
            out.push(Pair {
                e,
                a: Vector3::new(n.x, n.y, n.dot(&perp(&q))),
                v,
                v_ref,
                m,
            });
        }
        // Reject pairs far off their line relative to the robust scale of all errors, once the
        // scans are aligned to within the final gate: before that, the pairs far off their lines
        // are the ones that carry the misalignment, and trimming them would freeze it.
        if out.len() >= 3 && gate <= self.params.matching.final_gate {
            let mut abs: Vec<f64> = out.iter().map(|pr| pr.e.abs()).collect();
            let mid = abs.len() / 2;
            let (_, median, _) = abs.select_nth_unstable_by(mid, f64::total_cmp);
            let limit =
                (self.params.outlier_sigmas * 1.4826 * *median).max(self.params.outlier_floor);
            out.retain(|pr| pr.e.abs() <= limit);
        }
    }

    fn normal_equations(pairs: &[Pair]) -> (Matrix3<f64>, Vector3<f64>, f64) {
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        let mut cost = 0.0;
        for pr in pairs {
            let w = 1.0 / pr.v;
            h += pr.a * pr.a.transpose() * w;
            g += pr.a * (pr.e * w);
            cost += pr.e * pr.e * w;
        }
        (h, g, cost)
    }
}

impl ScanMatcher for PointToLineIcp {
    fn refine_scans(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        initial: &Pose2,
    ) -> Result<MatchResult, ScanMatchError> {
        let near = IcpParams {
            matching: self.params.matching.near(),
            ..self.params.clone()
        };
        PointToLineIcp { params: near }.match_scans(reference, current, initial)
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
            self.pairs(
                reference,
                current,
                &Rot2::from_angle(phi),
                &p,
                gate,
                &mut pairs,
            );
            mp.enough_pairs(pairs.len())?;
            let (h, g, _) = Self::normal_equations(&pairs);
            let Some(step) = h.cholesky().map(|c| -c.solve(&g)) else {
                let e = h.symmetric_eigen().eigenvalues;
                return Err(ScanMatchError::Degenerate([e[0], e[1], e[2]]));
            };
            let dphi = step.z.clamp(-0.5, 0.5);
            p += Vector2::new(step.x, step.y);
            phi += dphi;
            if mp.converged(gate, step.xy().norm(), dphi) {
                converged = true;
                break;
            }
        }
        self.pairs(
            reference,
            current,
            &Rot2::from_angle(phi),
            &p,
            mp.final_gate,
            &mut pairs,
        );
        mp.enough_pairs(pairs.len())?;
        // A reference point paired with several current points lends them one and the same noise:
        // for the covariance, its share of each pair's variance counts once per pairing.
        let mut uses = vec![0u32; reference.len()];
        for pr in &pairs {
            uses[pr.m] += 1;
        }
        let cost = pairs.iter().map(|pr| pr.e * pr.e / pr.v).sum();
        for pr in &mut pairs {
            pr.v += pr.v_ref * (uses[pr.m] - 1) as f64;
        }
        let (info, _, _) = Self::normal_equations(&pairs);
        // the run's surface error moves all its pairs' residuals alike (c_k = 1)
        let mut shared = SharedSurfaceError::default();
        for pr in &pairs {
            if let Some(run) = reference.surface_run(pr.m) {
                shared.add(run, pr.a.transpose() / pr.v, pr.e, pr.v);
            }
        }
        // the surface's error in both scans
        let surface = reference.surface_variance() + current.surface_variance();
        let info = shared.information(&info, surface);
        let (residual_chi2, residual_dof) = shared.residual_chi2(surface);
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
