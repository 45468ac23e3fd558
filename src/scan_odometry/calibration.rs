//! The odometry model's covariance scaled from the log itself (see [`OdometryCalibration`]).

use flatsam_factors::nalgebra::{Matrix2, Matrix3, Vector3};
use flatsam_factors::odometry::OdometryIncrement;
use flatsam_factors::Pose2;

/// The odometry model's covariance fitted to the log itself, from `e = Log(z_odom⁻¹ z_match)` for
/// the consecutive keyframes whose scans matched.
///
/// - Scales `s_t`, `s_θ` of the model's covariance, `D Σ D` with `D = diag(√s_t, √s_t, √s_θ)`,
///   set so that the medians of `e_tᵀ (s_t Σ_odom,tt + Σ_match,tt)⁻¹ e_t` and
///   `e_θ² / (s_θ σ²_odom,θ + σ²_match,θ)` are those of χ²₂ (1.386) and χ²₁ (0.455).
/// - Then, on the half of the increments that turn most, standard deviations proportional to
///   the turn, `k_t |Δθ|` on each axis of the translation and `k_θ |Δθ|` on the heading, set so
///   that the same medians hold there too (0 when they already do). Wheel odometry errs most
///   where the robot turns: an offset between the wheels' centre of rotation and the robot's
///   origin moves it by a share of each turn, a wheel base slightly off turns it by a share of
///   each turn, and the wheels skid. On ACES, MIT-CSAIL and the rebuilt Freiburg campus log the
///   most-turning fifth of the odometry edges had χ² medians 4 to 10 times the straightest fifth's
///   under the scales alone.
///
/// Medians, so that the matches that failed do not set the scale. The scales lie in `[1/16, 10⁴]`,
/// the per-turn deviations in `[0, 1]` (m/rad, rad/rad). [`OdometryCalibration::apply`] gives the
/// whole covariance, which the graph's odometry factors take; the front end's test of a
/// consecutive keyframe match against the odometry takes the scales alone
/// ([`OdometryCalibration::scales_only`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct OdometryCalibration {
    /// Scale of the translational variances.
    pub translation: f64,
    /// Scale of the rotational variance.
    pub rotation: f64,
    /// Standard deviation added to each translation axis per radian turned (m/rad).
    pub translation_per_turn: f64,
    /// Standard deviation added to the heading per radian turned (rad/rad).
    pub rotation_per_turn: f64,
    /// Consecutive matches it was estimated from.
    pub pairs: usize,
}

impl Default for OdometryCalibration {
    /// No scaling.
    fn default() -> Self {
        OdometryCalibration {
            translation: 1.0,
            rotation: 1.0,
            translation_per_turn: 0.0,
            rotation_per_turn: 0.0,
            pairs: 0,
        }
    }
}

/// Medians of χ²₂ and χ²₁.
const MEDIAN_CHI2_2: f64 = 1.386;
const MEDIAN_CHI2_1: f64 = 0.455;

/// One calibration pair: the odometry's error against the match, the turn, and both covariances.
struct Pair<'a> {
    e: Vector3<f64>,
    turn: f64,
    odometry: &'a Matrix3<f64>,
    matched: &'a Matrix3<f64>,
}

impl Pair<'_> {
    /// The translation's χ² under scale `s` and per-turn deviation `k`.
    fn chi2_translation(&self, s: f64, k: f64) -> f64 {
        let c: Matrix2<f64> = self.odometry.fixed_view::<2, 2>(0, 0) * s
            + Matrix2::identity() * (k * self.turn).powi(2)
            + self.matched.fixed_view::<2, 2>(0, 0);
        let et = self.e.xy();
        c.try_inverse().map_or(f64::INFINITY, |w| et.dot(&(w * et)))
    }
    /// The heading's χ² under scale `s` and per-turn deviation `k`.
    fn chi2_rotation(&self, s: f64, k: f64) -> f64 {
        let v = self.odometry[(2, 2)] * s + (k * self.turn).powi(2) + self.matched[(2, 2)];
        self.e.z * self.e.z / v.max(f64::MIN_POSITIVE)
    }
}

impl OdometryCalibration {
    /// Too few matches to estimate from: no scaling.
    const MIN_PAIRS: usize = 20;

    /// Estimate the calibration from `(odometry increment, matched motion, its covariance)`
    /// triples.
    pub fn estimate(pairs: &[(OdometryIncrement, Pose2, Matrix3<f64>)]) -> Self {
        if pairs.len() < Self::MIN_PAIRS {
            return OdometryCalibration {
                pairs: pairs.len(),
                ..Self::default()
            };
        }
        let mut all: Vec<Pair> = pairs
            .iter()
            .map(|(inc, z, cov)| Pair {
                e: inc.delta.inverse().compose(z).log(),
                turn: inc.delta.theta().abs(),
                odometry: &inc.covariance,
                matched: cov,
            })
            .collect();
        // the turning half (ties kept in input order)
        all.sort_by(|a, b| a.turn.total_cmp(&b.turn));
        let turning = &all[all.len() / 2..];
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let median_of =
            |part: &[Pair], f: &dyn Fn(&Pair) -> f64| median(&mut part.iter().map(f).collect());
        let translation = solve_scale(MEDIAN_CHI2_2, |s| {
            median_of(&all, &|p| p.chi2_translation(s, 0.0))
        });
        let rotation = solve_scale(MEDIAN_CHI2_1, |s| {
            median_of(&all, &|p| p.chi2_rotation(s, 0.0))
        });
        let translation_per_turn = solve_deviation(MEDIAN_CHI2_2, |k| {
            median_of(turning, &|p| p.chi2_translation(translation, k))
        });
        let rotation_per_turn = solve_deviation(MEDIAN_CHI2_1, |k| {
            median_of(turning, &|p| p.chi2_rotation(rotation, k))
        });
        OdometryCalibration {
            translation,
            rotation,
            translation_per_turn,
            rotation_per_turn,
            pairs: pairs.len(),
        }
    }

    /// The calibrated covariance of `inc`: `D Σ D` with `D = diag(√s_t, √s_t, √s_θ)`, plus
    /// `diag(k_t², k_t², k_θ²) Δθ²`.
    pub fn apply(&self, inc: &OdometryIncrement) -> Matrix3<f64> {
        let d = Matrix3::from_diagonal(&Vector3::new(
            self.translation.sqrt(),
            self.translation.sqrt(),
            self.rotation.sqrt(),
        ));
        let turn = inc.delta.theta() * inc.delta.theta();
        let per_turn = Matrix3::from_diagonal(&Vector3::new(
            self.translation_per_turn.powi(2),
            self.translation_per_turn.powi(2),
            self.rotation_per_turn.powi(2),
        ));
        d * inc.covariance * d + per_turn * turn
    }

    /// The scales without the per-turn deviations: what the front end tests a consecutive
    /// keyframe match against (the dense trajectory's matches between keyframes take the whole
    /// covariance).
    /// With the deviations a wrong match in a turn passes the test more easily; on MIT-CSAIL
    /// that took the revisits from 0.045 to 0.16 m, where the factors' covariance alone takes
    /// them from 0.046 to 0.045 m.
    pub fn scales_only(&self) -> Self {
        OdometryCalibration {
            translation_per_turn: 0.0,
            rotation_per_turn: 0.0,
            ..*self
        }
    }
}

/// The scale `s ∈ [1/16, 10⁴]` at which the decreasing `f(s)` meets `target`.
fn solve_scale(target: f64, f: impl Fn(f64) -> f64) -> f64 {
    bisect_log(target, &f, 1.0 / 16.0, 1e4)
}

/// The deviation `k ∈ [0, 1]` at which the decreasing `f(k)` meets `target`: 0 when `f(0)` is
/// already at most `target`, else searched from `10⁻⁶`.
fn solve_deviation(target: f64, f: impl Fn(f64) -> f64) -> f64 {
    if f(0.0) <= target {
        return 0.0;
    }
    bisect_log(target, &f, 1e-6, 1.0)
}

/// Where the decreasing `f` meets `target` in `[lo, hi]` (an end when it does not), by
/// bisection on the logarithm.
fn bisect_log(target: f64, f: &dyn Fn(f64) -> f64, lo: f64, hi: f64) -> f64 {
    if f(lo) <= target {
        return lo;
    }
    if f(hi) >= target {
        return hi;
    }
    let (mut lo, mut hi) = (lo.ln(), hi.ln());
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if f(mid.exp()) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
}

#[cfg(test)]
mod tests {
    use super::*;
    use flatsam_factors::testing::Rng;

    /// Increments of 1 m turning by `θ` spread over `[0, 1]` rad with model covariance `model`,
    /// and matches whose error against them has the deviations `truth(θ)` (translation axis,
    /// heading), the matches themselves exact to 1 mm and 0.01°.
    fn pairs(
        n: usize,
        model: Matrix3<f64>,
        truth: impl Fn(f64) -> (f64, f64),
    ) -> Vec<(OdometryIncrement, Pose2, Matrix3<f64>)> {
        let mut rng = Rng::new(3);
        let matched = Matrix3::from_diagonal(&Vector3::new(1e-6, 1e-6, (1e-4f64).powi(2)));
        (0..n)
            .map(|i| {
                let theta = i as f64 / n as f64;
                let delta = Pose2::new(1.0, 0.0, theta);
                let (st, sr) = truth(theta);
                let e = Vector3::new(st * rng.normal(), st * rng.normal(), sr * rng.normal());
                let z = delta.compose(&Pose2::exp(&e));
                let inc = OdometryIncrement::new(delta, model).unwrap();
                (inc, z, matched)
            })
            .collect()
    }

    #[test]
    fn a_turn_proportional_error_is_found_beside_the_scale() {
        let model = Matrix3::from_diagonal(&Vector3::new(
            0.01f64.powi(2),
            0.01f64.powi(2),
            0.01f64.powi(2),
        ));
        // the straight error is half the model's; turns add 5 cm and 0.05 rad per radian
        let c = OdometryCalibration::estimate(&pairs(4000, model, |t| {
            (
                (0.005f64.powi(2) + (0.05 * t).powi(2)).sqrt(),
                (0.005f64.powi(2) + (0.05 * t).powi(2)).sqrt(),
            )
        }));
        // the scales hold the median error of all the increments, turns among them
        assert!(c.translation > 2.0 && c.translation < 8.0, "{c:?}");
        assert!(c.rotation > 2.0 && c.rotation < 8.0, "{c:?}");
        // and the turning half adds most of its 0.05 per radian (the scales took the rest)
        assert!(
            c.translation_per_turn > 0.025 && c.translation_per_turn < 0.06,
            "{c:?}"
        );
        assert!(
            c.rotation_per_turn > 0.025 && c.rotation_per_turn < 0.06,
            "{c:?}"
        );
        // and the calibrated χ² of the sharpest turns is about its median
        let inc = OdometryIncrement::new(Pose2::new(1.0, 0.0, 0.9), model).unwrap();
        let v = c.apply(&inc)[(2, 2)];
        let truth = 0.005f64.powi(2) + (0.05f64 * 0.9).powi(2);
        assert!((v / truth - 1.0).abs() < 0.35, "{v} {truth}");
    }

    #[test]
    fn an_error_independent_of_the_turn_adds_nothing_per_turn() {
        let model = Matrix3::from_diagonal(&Vector3::new(
            0.01f64.powi(2),
            0.01f64.powi(2),
            0.01f64.powi(2),
        ));
        let c = OdometryCalibration::estimate(&pairs(4000, model, |_| (0.02, 0.02)));
        assert!((c.translation / 4.0 - 1.0).abs() < 0.1, "{c:?}");
        assert!((c.rotation / 4.0 - 1.0).abs() < 0.1, "{c:?}");
        // at most a trace: the turning half's median sits at its target
        assert!(c.translation_per_turn < 0.004, "{c:?}");
        assert!(c.rotation_per_turn < 0.004, "{c:?}");
        // too few pairs: nothing changes
        let few = OdometryCalibration::estimate(&pairs(10, model, |_| (0.02, 0.02)));
        assert_eq!(
            few,
            OdometryCalibration {
                pairs: 10,
                ..Default::default()
            }
        );
    }
}
