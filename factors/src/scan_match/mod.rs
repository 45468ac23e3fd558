//! Scan matching: the displacement between two laser scans, with its covariance.
//!
//! A matcher estimates the rigid motion `g = (p, φ)` that carries the *current* scan's points into
//! the *reference* scan's frame, `u^ref ≈ R(φ) u^cur + p`. As a [`Pose2`] this is the pose of the
//! current sensor frame in the reference sensor frame, `delta = x_ref⁻¹ · x_cur`, and its covariance
//! is returned in the right-perturbation tangent of `delta` (`delta_true = delta · Exp(ε)`), the
//! convention of [`BetweenFactor`](crate::BetweenFactor), so a [`ScanMatchFactor`] takes it as is.
//!
//! ## Noise of one reading
//!
//! A reading at range `d` and bearing `θ`, with range noise `σ_d` and bearing noise `σ_θ`, has the
//! point covariance (its first-order propagation through `u = d (cos θ, sin θ)`)
//!
//! ```text
//! NP = σ_d² b bᵀ + d² σ_θ² b⊥ b⊥ᵀ,     b = (cos θ, sin θ),  b⊥ = (−sin θ, cos θ).
//! ```
//!
//! ## Weighted scan matching (Pfister et al.), [`Wlsm`]
//!
//! Each current point `u_k^j` is paired with the nearest reference point `u_k^i`. The pair's error
//! `ε_k = u_k^i − R u_k^j − p` has the covariance
//!
//! ```text
//! P_k = NP_k^i + R NP_k^j Rᵀ + CP_k,
//! ```
//!
//! whose last term is the *correspondence error*: the two scans sample a surface at different
//! places, so the reference sample nearest to the true correspondent lies up to half a beam spacing
//! away along the surface. With incidence angle `α` (from a local line fit, [`Surface`]) and
//! angular step `β`, the neighbouring samples of a beam at range `l` lie
//! `δ± = l sin β / sin(α ∓ β)` away along the tangent `t` (law of sines). With the error taken
//! uniform on `[−δ₋, δ₊]`, as Pfister writes it,
//!
//! ```text
//! CP_k = E[μ²] t tᵀ,    E[μ²] = (δ₊³ + δ₋³) / (3 (δ₊ + δ₋)).
//! ```
//!
//! (Half those spacings bound the error of an exact nearest sample; the full ones also cover the
//! sampling bias that nearest-sample pairs leave, and measure as consistent on simulated scans.)
//!
//! The maximum-likelihood displacement minimises `Σ ε_kᵀ P_k⁻¹ ε_k`. For a fixed rotation the
//! position has the closed form `p̂ = (Σ P_k⁻¹)⁻¹ Σ P_k⁻¹ (u_k^i − R u_k^j)`; the rotation then moves by
//! the series-expansion (one Newton) step
//!
//! ```text
//! δφ = Σ e_kᵀ P_k⁻¹ J q_k / Σ q_kᵀ Jᵀ P_k⁻¹ J q_k,   q_k = R u_k^j,  e_k = u_k^i − p̂ − q_k,
//! J = [[0, −1], [1, 0]],
//! ```
//!
//! and pairs and covariances are formed again, until the step vanishes. The displacement's
//! covariance is the inverse Fisher information `(Σ A_kᵀ P_k⁻¹ A_k)⁻¹`, `A_k = [I  J q_k]`. The
//! *unweighted* variant (`P_k = I`, the classical closed-form point-to-point matcher) scales the
//! same expression by the residual variance.
//!
//! ## Point-to-line ICP, [`PointToLineIcp`]
//!
//! Each current point is paired with the nearest reference point (a kd-tree) and measured along that
//! point's surface normal `n`: `e_k = nᵀ (R u_k^j + p − u_k^i)`, with variance
//! `v_k = nᵀ (NP_k^i + R NP_k^j Rᵀ) n`. Gauss-Newton steps solve `(Σ a aᵀ / v) δ = −Σ a e / v`,
//! `a_k = (n, nᵀ J q_k)`; pairs farther than a shrinking gate, or whose error exceeds a multiple of
//! the robust (median-absolute-deviation) scale, are rejected. The covariance is the closed form
//! `(Σ a_k a_kᵀ / v_k)⁻¹` at the solution.
//!
//! ## What the residuals say of the noise model
//!
//! Both covariances are as honest as the noise model, and the readings of one surface share an
//! error that does not average out (σ_s of [`RangeBearingNoise`], counted once per run of readings
//! on one surface). The residuals show whether the model holds. The mean error along the normal
//! of run `s`'s `n_s` pairs, `ē_s`, has under the model the variance
//! `π_s = Σ_k v_k / n_s² + σ_s,ref² + σ_s,cur²`, so over the `S` runs of a match, of which the
//! pose took three degrees of freedom,
//!
//! ```text
//! s² = Σ_s ē_s² / π_s / (S − 3)
//! ```
//!
//! is about 1 ([`MatchResult::residual_chi2`] and [`residual_dof`](MatchResult::residual_dof)).
//! Larger, the match's errors are larger than its covariance says: the scanner is noisier than
//! the model (a short-range scanner whose error grows with range), or the scene is (glass,
//! clutter, people), or the match is off. [`MatchResult::residual_variance_factor`] is
//! `max(1, s²)`, the a posteriori variance factor of least squares floored at the model, which is
//! the sensor's least noise (a run's mean carries the other scan's error at another place too,
//! which the pose partly absorbs, so `s²` runs below 1 on a sensor as good as its model).
//!
//! The matchers report the factor and leave their covariance as the model makes it: a caller
//! that tests a match against other evidence (odometry, a chain of matches, the graph) should test
//! under the model, since a wrong match's residuals scatter too and it must not pass a test by
//! being made uncertain; a match that passed is then weighted by its covariance times the factor.

mod factor;
mod histogram;
mod icp;
mod prepared;
mod wlsm;

pub use factor::ScanMatchFactor;
pub use icp::{IcpParams, PointToLineIcp};
pub use prepared::{PreparedScan, Surface, SurfaceParams};
pub use wlsm::{Wlsm, WlsmParams};

use crate::Pose2;
use nalgebra::{Matrix2, Matrix3, Vector2};

/// Noise of a laser range finder (standard deviations): per reading, in range and bearing; and
/// per surface, an error shared by all the readings of one surface in one scan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeBearingNoise {
    /// Range noise σ_d (metres).
    pub sigma_range: f64,
    /// Bearing noise σ_θ (radians).
    pub sigma_bearing: f64,
    /// Surface error σ_s (metres): in one scan, the readings of one surface are all off along its
    /// normal by one and the same error (the sensor's systematic range error, which depends on
    /// range, material and incidence; the surface's roughness at scales above the beam spacing).
    /// It does not average out over a surface's readings: the matchers' covariances count each run
    /// of readings on one surface as one observation of its position (see the module notes).
    pub sigma_surface: f64,
}

impl Default for RangeBearingNoise {
    /// A SICK LMS-class scanner: 1 cm in range, 0.1° in bearing, and [`SURFACE_ERROR`] per surface.
    fn default() -> Self {
        RangeBearingNoise {
            sigma_range: 0.01,
            sigma_bearing: 0.1f64.to_radians(),
            sigma_surface: SURFACE_ERROR,
        }
    }
}

/// The default surface error σ_s of [`RangeBearingNoise`] (metres).
pub const SURFACE_ERROR: f64 = 0.015;

impl RangeBearingNoise {
    /// Per-reading noise only (no surface error); `Err(InvalidParameter)` unless
    /// `sigma_range > 0` and `sigma_bearing ≥ 0`, both finite.
    pub fn try_new(sigma_range: f64, sigma_bearing: f64) -> Result<Self, ScanMatchError> {
        let valid = sigma_range > 0.0
            && sigma_range.is_finite()
            && sigma_bearing >= 0.0
            && sigma_bearing.is_finite();
        if !valid {
            return Err(ScanMatchError::InvalidParameter(format!(
                "range noise must be positive and bearing noise non-negative, got {sigma_range}, {sigma_bearing}"
            )));
        }
        Ok(RangeBearingNoise {
            sigma_range,
            sigma_bearing,
            sigma_surface: 0.0,
        })
    }

    /// The same noise with a surface error `sigma_surface ≥ 0` (metres).
    pub fn with_surface_error(self, sigma_surface: f64) -> Result<Self, ScanMatchError> {
        if !(sigma_surface >= 0.0 && sigma_surface.is_finite()) {
            return Err(ScanMatchError::InvalidParameter(format!(
                "surface error must be non-negative, got {sigma_surface}"
            )));
        }
        Ok(RangeBearingNoise {
            sigma_surface,
            ..self
        })
    }

    /// `NP`: the covariance of the point of a reading at range `d`, bearing `theta`.
    pub fn point_covariance(&self, d: f64, theta: f64) -> Matrix2<f64> {
        let (s, c) = theta.sin_cos();
        let b = Vector2::new(c, s);
        let bp = Vector2::new(-s, c);
        let (vr, vb) = (
            self.sigma_range * self.sigma_range,
            d * d * self.sigma_bearing * self.sigma_bearing,
        );
        b * b.transpose() * vr + bp * bp.transpose() * vb
    }
}

/// What the matchers share: iterations, the correspondence gate, convergence.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchParams {
    /// Maximum number of iterations, > 0.
    pub max_iterations: usize,
    /// Correspondence gate at the first iteration (metres): pairs farther apart are not used.
    pub initial_gate: f64,
    /// The gate shrinks by this factor each iteration ...
    pub gate_shrink: f64,
    /// ... down to this (metres).
    pub final_gate: f64,
    /// Fewer pairs than this and the match fails.
    pub min_correspondences: usize,
    /// Converged when a step moves less than this (metres) ...
    pub translation_tolerance: f64,
    /// ... and turns less than this (radians), with the gate at its final size.
    pub rotation_tolerance: f64,
    /// Before iterating, correct the initial rotation by up to this much (radians; 0: off) from
    /// the orientation histograms of both scans (each point's surface direction, binned modulo π,
    /// cross-correlated); keep it below 45°, where the peaks of a rectilinear room repeat.
    pub rotation_search: f64,
    /// The histogram's best rotation must beat the initial one's correlation by this fraction.
    pub rotation_search_margin: f64,
}

impl Default for MatchParams {
    fn default() -> Self {
        MatchParams {
            max_iterations: 60,
            initial_gate: 1.5,
            gate_shrink: 0.85,
            final_gate: 0.25,
            min_correspondences: 12,
            translation_tolerance: 1e-5,
            rotation_tolerance: 1e-6,
            rotation_search: 0.7,
            rotation_search_margin: 0.05,
        }
    }
}

impl MatchParams {
    /// The same for a start already near the answer (the best pose of a correlative search, off
    /// by about a cell and an angular step): the gate at its final size from the first iteration
    /// and no rotation search. A wide first gate exists to pull a poor guess in; from a near
    /// start it pairs points with the wrong surfaces and can pull a right pose away. On the log
    /// rebuilt from MIT-CSAIL's corrected log (a scan a metre), eight consecutive steps whose
    /// search poses fit the reference scan at 0.28–0.65 (mean field value) were refined 0.4–1.8 m
    /// or 10–60° away, to fits of 0.04–0.18; from the final gate all eight stayed within 0.05 m
    /// and 1° of the search's pose.
    pub fn near(&self) -> MatchParams {
        MatchParams {
            initial_gate: self.final_gate,
            rotation_search: 0.0,
            ..self.clone()
        }
    }

    pub(crate) fn validate(&self) -> Result<(), ScanMatchError> {
        let ok = self.max_iterations > 0
            && self.initial_gate > 0.0
            && self.final_gate > 0.0
            && self.final_gate <= self.initial_gate
            && self.gate_shrink > 0.0
            && self.gate_shrink <= 1.0
            && self.translation_tolerance > 0.0
            && self.rotation_tolerance > 0.0
            && (0.0..std::f64::consts::FRAC_PI_4).contains(&self.rotation_search)
            && self.rotation_search_margin >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(ScanMatchError::InvalidParameter(format!(
                "match parameters out of range: {self:?}"
            )))
        }
    }
    /// The initial guess, its rotation corrected by the orientation histograms when enabled.
    pub(crate) fn start(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        initial: &Pose2,
    ) -> (Vector2<f64>, f64) {
        let phi = initial.theta();
        if self.rotation_search > 0.0 {
            let h = histogram::histogram(current, phi);
            if let Some(d) = histogram::rotation_correction(
                reference.histogram(),
                &h,
                self.rotation_search,
                self.rotation_search_margin,
            ) {
                return (initial.t, phi + d);
            }
        }
        (initial.t, phi)
    }
    pub(crate) fn gate(&self, iteration: usize) -> f64 {
        (self.initial_gate * self.gate_shrink.powi(iteration as i32)).max(self.final_gate)
    }
    /// `Ok` when `found` pairs are enough to estimate a pose.
    pub(crate) fn enough_pairs(&self, found: usize) -> Result<(), ScanMatchError> {
        if found < self.min_correspondences {
            return Err(ScanMatchError::TooFewCorrespondences {
                found,
                required: self.min_correspondences,
            });
        }
        Ok(())
    }
    /// The iterations may stop: the gate has shrunk to its final size and the last step
    /// (translation `dp`, rotation `dphi`) is below the tolerances.
    pub(crate) fn converged(&self, gate: f64, dp: f64, dphi: f64) -> bool {
        gate <= self.final_gate
            && dp < self.translation_tolerance
            && dphi.abs() < self.rotation_tolerance
    }
}

/// The outcome of a match.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchResult {
    /// Pose of the current sensor frame in the reference sensor frame.
    pub delta: Pose2,
    /// Covariance of `delta` in its right-perturbation tangent `(v_x, v_y, ω)`.
    pub covariance: Matrix3<f64>,
    /// The matcher's cost at the solution (its weighted squared errors over the final pairs).
    pub cost: f64,
    /// The surface runs' mean residuals against the noise model, `Σ_s ē_s² / π_s` (see the
    /// module notes): about a χ² of [`residual_dof`](Self::residual_dof) degrees of freedom when
    /// the model holds; 0 from a matcher without a noise model.
    pub residual_chi2: f64,
    /// The degrees of freedom of `residual_chi2`: the runs less the pose's three (0: none).
    pub residual_dof: usize,
    /// Pairs used at the solution.
    pub correspondences: usize,
    /// Pairs used over the current scan's points.
    pub overlap: f64,
    /// Iterations run.
    pub iterations: usize,
    /// The step vanished before `max_iterations`.
    pub converged: bool,
}

impl MatchResult {
    /// `max(1, residual_chi2 / residual_dof)` (1 without degrees of freedom): the factor by which
    /// this match's residuals say its covariance is too small.
    pub fn residual_variance_factor(&self) -> f64 {
        if self.residual_dof == 0 {
            return 1.0;
        }
        (self.residual_chi2 / self.residual_dof as f64).max(1.0)
    }
}

/// A scan matcher (object safe).
pub trait ScanMatcher: Send + Sync {
    /// Estimate the pose of `current`'s frame in `reference`'s frame, starting from `initial`.
    fn match_scans(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        initial: &Pose2,
    ) -> Result<MatchResult, ScanMatchError>;

    /// The same from a start already near the answer: the best pose of a correlative search
    /// (branch and bound over a likelihood field), off by about a cell and an angular step. A
    /// matcher that widens its search for poor guesses (a wide first correspondence gate, a
    /// rotation search) should narrow it here ([`MatchParams::near`]); the default is
    /// [`match_scans`](Self::match_scans).
    fn refine_scans(
        &self,
        reference: &PreparedScan,
        current: &PreparedScan,
        initial: &Pose2,
    ) -> Result<MatchResult, ScanMatchError> {
        self.match_scans(reference, current, initial)
    }
}

/// What can go wrong in scan matching.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScanMatchError {
    /// Too few valid beams in a scan to match it.
    #[error("scan has {valid} valid readings, at least {required} are needed")]
    TooFewPoints {
        /// Valid beams in the scan.
        valid: usize,
        /// Valid beams needed.
        required: usize,
    },
    /// Too few pairs within the gate to estimate a pose ([`MatchParams::min_correspondences`]).
    #[error("only {found} correspondences between the scans, at least {required} are needed")]
    TooFewCorrespondences {
        /// Pairs found.
        found: usize,
        /// Pairs needed.
        required: usize,
    },
    /// The pairs leave a direction unconstrained (a corridor, a single wall).
    #[error("scan geometry leaves the displacement unconstrained (information eigenvalues {0:?})")]
    Degenerate([f64; 3]),
    /// A parameter outside its domain; the payload says which.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
}

/// For each current point `k`: `q = R u_k` and its nearest reference point `m`, when `q + p` lies
/// within `gate` of it. Both matchers form their pairs from this.
pub(crate) fn nearest_within<'a>(
    reference: &'a PreparedScan,
    current: &'a PreparedScan,
    r: &'a Matrix2<f64>,
    p: &'a Vector2<f64>,
    gate: f64,
) -> impl Iterator<Item = (usize, usize, Vector2<f64>)> + 'a {
    let g2 = gate * gate;
    (0..current.len()).filter_map(move |k| {
        let q = r * current.point(k);
        let (m, d2) = reference.nearest(&(q + p));
        (d2 <= g2).then_some((k, m, q))
    })
}

/// `J = [[0, −1], [1, 0]]`, the derivative of a rotation at the identity: `J q = (−q_y, q_x)`.
#[inline]
pub(crate) fn perp(q: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-q.y, q.x)
}

/// The covariance of `(p, φ)` from its information, mapped into the right tangent of the pose
/// (`dp = R v`): `Σ_ξ = M H⁻¹ Mᵀ`, `M = diag(Rᵀ, 1)`.
pub(crate) fn pose_covariance(
    information: &Matrix3<f64>,
    phi: f64,
) -> Result<Matrix3<f64>, ScanMatchError> {
    let eig = information.symmetric_eigen();
    let mut ev = [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]];
    ev.sort_by(f64::total_cmp);
    let scale = ev[2].abs().max(f64::MIN_POSITIVE);
    if ev[0].is_nan() || ev[0] <= 1e-10 * scale || !ev.iter().all(|e| e.is_finite()) {
        return Err(ScanMatchError::Degenerate(ev));
    }
    let cov = information
        .try_inverse()
        .ok_or(ScanMatchError::Degenerate(ev))?;
    let (s, c) = phi.sin_cos();
    let m = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
    let out = m * cov * m.transpose();
    Ok((out + out.transpose()) * 0.5)
}

/// What the surface errors add to a matcher's covariance, and what the residuals say of them.
///
/// The matchers weigh each pair by its own noise, `W_k = P_k⁻¹`, so their estimate has, to first
/// order, the covariance `H⁻¹` with `H = Σ_k A_kᵀ W_k A_k` when the pairs' errors are independent.
/// A surface error `β_s ~ N(0, σ²)` shared by the pairs of one run `s` (entering pair `k` with the
/// coefficient `c_k`) adds to the residuals' covariance the block `σ² c cᵀ` over the run, and the
/// estimate's covariance becomes (the sandwich `H⁻¹ Aᵀ W C W A H⁻¹`)
///
/// ```text
/// Σ = H⁻¹ + σ² H⁻¹ G H⁻¹,      G = Σ_s g_sᵀ g_s,   g_s = Σ_{k ∈ s} c_kᵀ W_k A_k.
/// ```
///
/// So a run of many readings moves the estimate as one reading of variance σ² would, weighted by
/// all its pairs: it does not average out.
///
/// The same runs give the residual test of the module notes, "What the residuals say of the noise
/// model" ([`residual_chi2`](Self::residual_chi2)).
#[derive(Clone, Debug, Default)]
pub(crate) struct SharedSurfaceError {
    runs: std::collections::BTreeMap<u32, SurfaceRun>,
}

/// One run's share: `g_s`, and its pairs' count, summed normal error and summed reading variance.
#[derive(Clone, Debug)]
struct SurfaceRun {
    g: nalgebra::RowVector3<f64>,
    pairs: f64,
    error: f64,
    variance: f64,
}

impl SharedSurfaceError {
    /// Add a pair of run `run`: its `c_kᵀ W_k A_k` (1 × 3), its error along the surface's normal
    /// and that error's variance from the readings' noise.
    pub(crate) fn add(
        &mut self,
        run: u32,
        cwa: nalgebra::RowVector3<f64>,
        normal_error: f64,
        normal_variance: f64,
    ) {
        let r = self.runs.entry(run).or_insert(SurfaceRun {
            g: nalgebra::RowVector3::zeros(),
            pairs: 0.0,
            error: 0.0,
            variance: 0.0,
        });
        r.g += cwa;
        r.pairs += 1.0;
        r.error += normal_error;
        r.variance += normal_variance;
    }
    /// The information whose inverse is the covariance above, for `H` and the surface errors'
    /// variance `variance` (`H` itself when the variance is 0 or `H` is singular).
    pub(crate) fn information(&self, h: &Matrix3<f64>, variance: f64) -> Matrix3<f64> {
        if variance <= 0.0 || self.runs.is_empty() {
            return *h;
        }
        let Some(hi) = h.try_inverse() else {
            return *h;
        };
        let mut g = Matrix3::zeros();
        for r in self.runs.values() {
            g += r.g.transpose() * r.g;
        }
        let cov = hi + hi * g * hi * variance;
        let cov = (cov + cov.transpose()) * 0.5;
        cov.try_inverse().unwrap_or(*h)
    }
    /// `(Σ_s ē_s² / π_s, S − 3)` (see above) for the surface errors' variance `variance`; `(0, 0)`
    /// with three runs or fewer.
    pub(crate) fn residual_chi2(&self, variance: f64) -> (f64, usize) {
        let dof = self.runs.len().saturating_sub(3);
        if dof == 0 {
            return (0.0, 0);
        }
        let chi2 = self
            .runs
            .values()
            .map(|r| {
                let mean = r.error / r.pairs;
                let predicted = r.variance / (r.pairs * r.pairs) + variance;
                if predicted > 0.0 {
                    mean * mean / predicted
                } else {
                    0.0
                }
            })
            .sum();
        (chi2, dof)
    }
}
