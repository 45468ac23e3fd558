//! Links of the front end in doubt: a scan match and an odometry that disagree beyond their
//! covariances ([`LoopParams::doubt_chi2`](crate::slam::LoopParams::doubt_chi2)).

use crate::scan_odometry::Link;
use flatsam_factors::nalgebra::{Matrix3, Vector3};
use flatsam_factors::Pose2;
use std::collections::BTreeMap;

/// The doubt about where a link puts its keyframe: where its scan match and its odometry
/// disagree beyond `bound` (squared Mahalanobis distance under both covariances), one of them
/// is wrong, and `δ = Log(z_odom⁻¹ z_match)` (the right tangent at the keyframe) is returned
/// ([`super::LoopParams::doubt_chi2`](crate::slam::LoopParams::doubt_chi2)).
pub(super) fn link_doubt(link: &Link, bound: f64) -> Option<Vector3<f64>> {
    if !bound.is_finite() {
        return None;
    }
    let (Ok((z, c, _)), Some(o)) = (&link.scan_match, link.odometry_edge()) else {
        return None;
    };
    let d = o.delta.between(z).log();
    let d2 = (c + o.covariance).try_inverse().map(|i| d.dot(&(i * d)))?;
    (d2 > bound).then_some(d)
}

/// The doubt of the links an edge from keyframe `i` to `k` spans, in `k`'s frame, with
/// `doubts[m]` the doubt `δ_m` of the link into keyframe `m` and `pose(m)` the chained poses.
/// A link whose step may be off by `Exp(δ_m)` on its right moves the relative pose from `i` to
/// `k` by `Exp(Ad(z_mk⁻¹) δ_m)` on its right (`z_mk = x_m⁻¹ x_k`), so each doubt is carried to `k`
/// by that adjoint and the edge's covariance gains `Σ_m Ad(z_mk⁻¹) δ_m δ_mᵀ Ad(z_mk⁻¹)ᵀ`; `None`
/// when no doubtful link lies between them.
pub(super) fn doubt_across(
    doubts: &BTreeMap<usize, Vector3<f64>>,
    pose: impl Fn(usize) -> Pose2,
    i: usize,
    k: usize,
) -> Option<Matrix3<f64>> {
    let mut sum: Option<Matrix3<f64>> = None;
    for (&m, d) in doubts.range(i + 1..=k) {
        let z = pose(m).between(&pose(k));
        let v = z.inverse().adjoint() * d;
        *sum.get_or_insert_with(Matrix3::zeros) += v * v.transpose();
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;
    use flatsam_factors::odometry::OdometryIncrement;
    use flatsam_factors::scan_match::MatchResult;

    #[test]
    fn a_doubt_is_carried_to_the_edge_as_the_chain_moves() {
        // a chain of five steps; the step into keyframe 2 doubted by δ
        let steps: Vec<Pose2> = (0..5)
            .map(|s| Pose2::new(1.0, 0.2 * s as f64, 0.3 - 0.15 * s as f64))
            .collect();
        let chain = |steps: &[Pose2]| {
            let mut x = vec![Pose2::identity()];
            for s in steps {
                x.push(x.last().unwrap().compose(s));
            }
            x
        };
        let x = chain(&steps);
        let delta = Vector3::new(0.02, -0.01, 0.03);
        let doubts = BTreeMap::from([(2, delta)]);
        // the edge from 1 to 5 spans it: its relative pose moves by what the covariance carries
        let mut moved = steps.clone();
        moved[1] = moved[1].retract(&(delta * 1e-4));
        let y = chain(&moved);
        let shift = x[1].between(&x[5]).local(&y[1].between(&y[5])) / 1e-4;
        let sigma = doubt_across(&doubts, |m| x[m], 1, 5).unwrap();
        let outer = shift * shift.transpose();
        assert!(
            (sigma - outer).norm() < 1e-5 * outer.norm(),
            "{sigma} against {outer}"
        );
        // edges that do not span the link carry nothing
        assert!(doubt_across(&doubts, |m| x[m], 2, 5).is_none());
        assert!(doubt_across(&doubts, |m| x[m], 0, 1).is_none());
        assert_eq!(
            doubt_across(&doubts, |m| x[m], 0, 2),
            Some(delta * delta.transpose())
        );
    }

    /// A link whose odometry reads `odometry` (σ 0.1 m, 0.1 m, 5°) and whose match `matched`
    /// (σ 1 cm, 1 cm, 0.5°).
    fn link(odometry: Pose2, matched: Pose2) -> Link {
        let c = |t: f64, r: f64| Matrix3::from_diagonal(&[t * t, t * t, r * r].into());
        let cov = c(0.01, 0.5f64.to_radians());
        let result = MatchResult {
            delta: matched,
            covariance: cov,
            cost: 0.0,
            residual_chi2: 0.0,
            residual_dof: 0,
            correspondences: 100,
            overlap: 1.0,
            iterations: 1,
            converged: true,
        };
        Link {
            odometry: OdometryIncrement {
                delta: odometry,
                covariance: c(0.1, 5f64.to_radians()),
            },
            scan_match: Ok((matched, cov, result)),
            slip: false,
            recovered: false,
        }
    }

    #[test]
    fn a_link_is_in_doubt_beyond_the_bound_with_the_disagreement() {
        let odometry = Pose2::new(1.0, 0.0, 0.0);
        // 20° apart: d² = (20 / 5.02)² ≈ 15.9
        let far = link(odometry, Pose2::new(1.0, 0.0, 20f64.to_radians()));
        let d = link_doubt(&far, 11.34).expect("in doubt");
        let expected = odometry
            .between(&Pose2::new(1.0, 0.0, 20f64.to_radians()))
            .log();
        assert!((d - expected).norm() < 1e-12);
        assert!(link_doubt(&far, 16.27).is_none());
        assert!(link_doubt(&far, f64::INFINITY).is_none());
        // 5° apart: d² ≈ 1
        let near = link(odometry, Pose2::new(1.0, 0.0, 5f64.to_radians()));
        assert!(link_doubt(&near, 11.34).is_none());
        // no doubt without an odometry edge (a recovered step) or without a match
        let mut recovered = link(odometry, Pose2::new(1.0, 0.0, 20f64.to_radians()));
        recovered.recovered = true;
        assert!(link_doubt(&recovered, 11.34).is_none());
    }
}
