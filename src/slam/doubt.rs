//! Links of the front end in doubt: a scan match and an odometry that disagree beyond their
//! covariances ([`LoopParams::doubt_chi2`](crate::slam::LoopParams::doubt_chi2)).

use crate::scan_odometry::Link;
use flatsam_factors::nalgebra::Vector3;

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

#[cfg(test)]
mod tests {
    use super::*;
    use flatsam_factors::nalgebra::Matrix3;
    use flatsam_factors::odometry::OdometryIncrement;
    use flatsam_factors::scan_match::MatchResult;
    use flatsam_factors::Pose2;

    /// A link whose odometry reads `odometry` (σ 0.1 m, 0.1 m, 5°) and whose match `matched`
    /// (σ 1 cm, 1 cm, 0.5°).
    fn link(odometry: Pose2, matched: Pose2) -> Link {
        let c = |t: f64, r: f64| Matrix3::from_diagonal(&[t * t, t * t, r * r].into());
        let cov = c(0.01, 0.5f64.to_radians());
        let result = MatchResult {
            delta: matched,
            covariance: cov,
            cost: 0.0,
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
