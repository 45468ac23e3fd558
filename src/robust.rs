//! Edges that may be wrong: which ones, the method that decides, and its verdicts.
//!
//! A graph from a SLAM front end holds sequential edges (odometry, consecutive matches), which
//! are right or at worst noisy, and loop closures, some of which may be plain wrong. One wrong
//! closure folds a map. [`Robustness`] names the edges to doubt ([`RobustOn`]: the loops, i.e.
//! pose edges between non-consecutive ids, or every edge) and the method ([`RobustMethod`]):
//!
//! - **M-estimators** (Huber, Cauchy, Tukey, Geman-McClure, DCS): a kernel on each doubted edge,
//!   iteratively reweighted; they need a start near the answer.
//! - **Max-mixtures** ([`MaxMixture`]): each doubted edge against a null hypothesis.
//! - **Graduated non-convexity** (`gnc`: truncated least squares, `gnc-gm`: Geman-McClure;
//!   [`flatsam_solvers::gnc`]), from the least-squares solution with no start needed.
//!
//! The inlier threshold `c̄²` of an edge of dimension `d` is a family-wise χ² quantile: with `N`
//! doubted edges of that dimension, `c̄² = χ²_d(1 − (1 − p) / N)`, `p = 0.99`, so that the
//! chance of *any* right edge lying beyond it at the true solution is at most 1 % (Bonferroni).
//! A per-edge 0.99 quantile (11.34 for a pose edge) expects to cut 1 % of the right closures,
//! 20 of Manhattan's 1,954, and once cut they no longer hold the map where they are right; with
//! `N = 1954` the threshold is 27.1. Wrong closures of a real front end, or random ones, lie
//! orders of magnitude beyond either — where the covariances are honest. Where they are
//! pessimistic (the classic simulated graphs: χ² ≈ 0.03 per closure at the optimum, 100 times
//! below its expectation) the map bends to a wrong closure for a χ² of a few units and passes
//! any honest threshold; give those graphs their own (`--robust-width 1` for GNC, as g2o's and
//! Sünderhauf's classic `Φ = 1`, `Ξ = 1` do for DCS and switchable constraints).
//! - **Switchable constraints** ([`Switchable`](flatsam_factors::Switchable)): a switch variable per doubted edge, estimated
//!   with the poses. Its prior's variance `Ξ` sets the price of turning a closure off, `½/Ξ`;
//!   Sünderhauf's `Ξ = 1` suits the pessimistic covariances of the classic simulated graphs
//!   (χ² ≈ 0.03 per closure at the optimum) but turns right closures of honest covariances
//!   (χ² ≈ 3) down to `ψ ≈ 0.25`. The default is `Ξ = 1/c̄²`, the switchable counterpart of DCS
//!   with `Φ = c̄²` (Agarwal et al. 2013 show the two agree for `Φ = 1/Ξ`).
//! - **DCS without a width** chooses its `Φ` from the graph ([`crate::solve::DcsScale`]): g2o's
//!   `Φ = 1` first, which is what resists wrong closures where the covariances are pessimistic
//!   (the classic graphs, `benches/outliers`); then `Φ = c̄²` scaled by the χ² per degree of
//!   freedom of the edges it kept, floored at 1 — `c̄²` for honest covariances — solved again
//!   from the start if that is wider, since `Φ = 1` gives right closures of honest covariances
//!   with `χ² > 1.8` less than half their weight and can settle in another minimum. A width
//!   given is a fixed `Φ`.
//!
//! After the solve each doubted edge gets a [`Verdict`]: its χ² at the estimate, its weight (the
//! kernel's, the GNC weight, or `ψ(s)²` of its switch), and whether the method judged it an
//! outlier — GNC with TLS: weight below ½ (weights end at 0 or 1); switchable: `ψ(s)` below
//! `1 / (1 + Ξ c̄²)` (a switch settles where `∂/∂s` of its closure and prior cancel,
//! `s = 1 / (1 + Ξ e²)` with `e²` the closure's χ², so a right closure with `e² ≈ 3` sits near
//! 0.25: the cut is at `e² = c̄²`); max-mixture: the null hypothesis
//! chosen; GNC with Geman-McClure and the M-estimators: χ² above the threshold `c̄²` (their
//! weights never reach 0: the estimate decides).

use crate::io::{Edge, PoseOrder};
use crate::problem::{edge_factor, Problem};
use flatsam_factors::{
    Cauchy, Chart, Dcs, GemanMcClure, GncKernel, GncLoss, Huber, Key, MaxMixture, RobustKernel,
    Switch, Tukey, Values,
};
use flatsam_solvers::chi2_quantile;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering as AtomicOrdering};
use std::sync::Arc;

/// The inlier probability behind GNC's threshold and the M-estimators' verdicts.
pub const INLIER_PROBABILITY: f64 = 0.99;

/// How doubted edges are handled (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum RobustMethod {
    /// Huber kernel, width `k` (default 1).
    Huber,
    /// Cauchy kernel, width `k` (default 1).
    Cauchy,
    /// Tukey's biweight, width `c` (default 1).
    Tukey,
    /// Geman-McClure kernel, width `c` (default 1).
    GemanMcclure,
    /// Dynamic covariance scaling, width `Φ` (default: chosen from the graph, 1 or `c̄²`; see
    /// the module docs).
    Dcs,
    /// Max-mixture with a null hypothesis (width: the null hypothesis' weight, default 0.01).
    MaxMixture,
    /// Graduated non-convexity, truncated least squares (width: below 1, the family-wise inlier
    /// probability of the threshold, default 0.99; from 1 up, the threshold `c̄²` itself).
    Gnc,
    /// Graduated non-convexity, Geman-McClure (width as for `gnc`).
    GncGm,
    /// Switchable constraints (width: the switch prior's σ; default `1/c̄`, see the module
    /// docs).
    Switchable,
}

impl RobustMethod {
    /// The name on the command line.
    pub fn as_str(&self) -> &'static str {
        match self {
            RobustMethod::Huber => "huber",
            RobustMethod::Cauchy => "cauchy",
            RobustMethod::Tukey => "tukey",
            RobustMethod::GemanMcclure => "geman-mcclure",
            RobustMethod::Dcs => "dcs",
            RobustMethod::MaxMixture => "max-mixture",
            RobustMethod::Gnc => "gnc",
            RobustMethod::GncGm => "gnc-gm",
            RobustMethod::Switchable => "switchable",
        }
    }
    /// The width used when none is given.
    pub fn default_width(&self) -> f64 {
        match self {
            RobustMethod::MaxMixture => MaxMixture::DEFAULT_NULL_WEIGHT,
            RobustMethod::Gnc | RobustMethod::GncGm => INLIER_PROBABILITY,
            _ => 1.0,
        }
    }
    /// Whether `width` is valid for the method.
    pub fn valid_width(&self, width: f64) -> bool {
        match self {
            RobustMethod::MaxMixture => width > 0.0 && width < 1.0,
            _ => width > 0.0 && width.is_finite(),
        }
    }
}

/// Which edges are doubted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum RobustOn {
    /// Pose edges between poses that are not consecutive in id order ([`PoseOrder`]);
    /// sequential edges and landmark observations are trusted.
    #[default]
    Loops,
    /// Every edge.
    All,
}

/// Where the per-dimension state of an edge of dimension `dim` is kept: 0 for 2, 1 for 3.
pub(crate) fn slot(dim: usize) -> usize {
    usize::from(dim == 3)
}

/// The doubted edges and the method (see the module docs).
#[derive(Clone, Debug)]
pub struct Robustness {
    /// The method.
    pub method: RobustMethod,
    /// The edges it applies to.
    pub on: RobustOn,
    /// Its width (see [`RobustMethod`]); `None`: [`RobustMethod::default_width`].
    pub width: Option<f64>,
    kernels: [Option<Arc<dyn RobustKernel>>; 2],
    gnc: [Option<Arc<GncKernel>>; 2],
    adaptive: [Option<Arc<AdaptiveDcs>>; 2],
    thresholds: [f64; 2],
}

impl Robustness {
    /// `method` on the edges `on`, with `width` (or the default); `None` if the width is not
    /// valid for the method. The kernels are made for one doubted edge of each dimension until
    /// [`Robustness::prepare`] gives the counts.
    pub fn new(method: RobustMethod, on: RobustOn, width: Option<f64>) -> Option<Self> {
        let w = width.unwrap_or(method.default_width());
        if !method.valid_width(w) {
            return None;
        }
        let mut r = Robustness {
            method,
            on,
            width,
            kernels: [None, None],
            gnc: [None, None],
            adaptive: [None, None],
            thresholds: [0.0; 2],
        };
        r.prepare([1, 1])?;
        Some(r)
    }
    /// Make the kernels for `counts[0]` doubted edges of dimension 2 and `counts[1]` of
    /// dimension 3 (the family-wise thresholds depend on them); `None` if a kernel cannot be
    /// made.
    pub fn prepare(&mut self, counts: [usize; 2]) -> Option<()> {
        let w = self.width();
        let method = self.method;
        for (slot, dim) in [2usize, 3].into_iter().enumerate() {
            let n = counts[slot].max(1) as f64;
            let gnc = matches!(method, RobustMethod::Gnc | RobustMethod::GncGm);
            self.thresholds[slot] = if gnc && w >= 1.0 {
                w
            } else {
                let p = if gnc { w } else { INLIER_PROBABILITY };
                chi2_quantile(dim, 1.0 - (1.0 - p) / n)
            };
            let kernel: Option<Arc<dyn RobustKernel>> = match method {
                RobustMethod::Huber => Some(Arc::new(Huber(w))),
                RobustMethod::Cauchy => Some(Arc::new(Cauchy(w))),
                RobustMethod::Tukey => Some(Arc::new(Tukey(w))),
                RobustMethod::GemanMcclure => Some(Arc::new(GemanMcClure(w))),
                RobustMethod::Dcs => match self.width {
                    Some(phi) => Some(Arc::new(Dcs(phi))),
                    None => {
                        let k = Arc::new(AdaptiveDcs::new(dim, self.thresholds[slot]));
                        self.adaptive[slot] = Some(k.clone());
                        Some(k)
                    }
                },
                RobustMethod::MaxMixture => Some(Arc::new(MaxMixture::new(
                    dim,
                    w,
                    MaxMixture::DEFAULT_NULL_SCALE,
                )?)),
                RobustMethod::Gnc | RobustMethod::GncGm => {
                    let loss = if method == RobustMethod::Gnc {
                        GncLoss::Tls
                    } else {
                        GncLoss::GemanMcClure
                    };
                    let k = Arc::new(GncKernel::new(loss, self.thresholds[slot])?);
                    self.gnc[slot] = Some(k.clone());
                    Some(k)
                }
                RobustMethod::Switchable => None,
            };
            self.kernels[slot] = kernel;
        }
        Some(())
    }
    /// The switch prior's σ for a doubted edge of dimension `dim`: the width given, else
    /// `1/c̄` (see the module docs).
    pub fn switch_sigma(&self, dim: usize) -> f64 {
        self.width
            .unwrap_or_else(|| 1.0 / self.threshold(dim).sqrt())
    }
    /// The inlier threshold `c̄²` of a doubted edge of dimension `dim` (see the module docs).
    pub fn threshold(&self, dim: usize) -> f64 {
        self.thresholds[slot(dim)]
    }
    /// The width in use (DCS and switchable: that of pose edges when none was given).
    pub fn width(&self) -> f64 {
        match (self.width, self.method) {
            (Some(w), _) => w,
            (None, RobustMethod::Dcs) => self.adaptive[1]
                .as_ref()
                .map_or(self.threshold(3), |k| k.phi()),
            (None, RobustMethod::Switchable) => self.switch_sigma(3),
            (None, m) => m.default_width(),
        }
    }
    /// Whether edge `e` of a graph whose poses stand in `order` is doubted.
    pub fn doubts(&self, e: &Edge, order: &PoseOrder) -> bool {
        match self.on {
            RobustOn::All => true,
            RobustOn::Loops => order.is_loop(e),
        }
    }
    /// The kernel of a doubted edge of dimension `dim` (2 or 3), `None` for switchable.
    pub fn kernel(&self, dim: usize) -> Option<&Arc<dyn RobustKernel>> {
        self.kernels[slot(dim)].as_ref()
    }
    /// The adaptive DCS kernels of the doubted edges (`dcs` without a width), of both
    /// dimensions.
    pub fn adaptive_kernels(&self) -> impl Iterator<Item = &Arc<AdaptiveDcs>> {
        self.adaptive.iter().flatten()
    }
    /// The GNC kernel of a doubted edge of dimension `dim`, for the GNC methods.
    pub fn gnc_kernel(&self, dim: usize) -> Option<&Arc<GncKernel>> {
        self.gnc[slot(dim)].as_ref()
    }
    /// The weight and the outlier verdict of an edge of dimension `dim` with χ² `chi2` at the
    /// estimate, or switch `psi` (switchable).
    fn judge(&self, dim: usize, chi2: f64, psi: Option<f64>) -> (f64, bool) {
        let e = chi2.max(0.0).sqrt();
        match self.method {
            RobustMethod::Switchable => {
                let p = psi.unwrap_or(1.0);
                let xi = self.switch_sigma(dim).powi(2);
                (p * p, p < 1.0 / (1.0 + xi * self.threshold(dim)))
            }
            RobustMethod::Gnc => {
                let w = self.kernel(dim).map_or(1.0, |k| k.weight(e));
                (w, w < 0.5)
            }
            RobustMethod::MaxMixture => {
                let w = self.kernel(dim).map_or(1.0, |k| k.weight(e));
                (w, w < 1.0)
            }
            _ => {
                let w = self.kernel(dim).map_or(1.0, |k| k.weight(e));
                (w, chi2 > self.threshold(dim))
            }
        }
    }
}

/// DCS whose `Φ` its driver sets between solves: `dcs` without a width, which
/// [`crate::solve::solve_problem`] runs at `Φ = 1` and then at the `Φ` the covariances' scale
/// calls for, from several starts (see [`crate::solve::DcsScale`]). For one of them it is a
/// max-mixture kernel instead. Shared by the noise models of the doubted edges of one
/// dimension; a solve sees one loss. It starts as DCS at `Φ = c̄²`, which the window keeps.
#[derive(Debug)]
pub struct AdaptiveDcs {
    threshold: f64,
    phi: AtomicU64,
    mixture: MaxMixture,
    mixture_on: AtomicBool,
}

impl AdaptiveDcs {
    /// The narrowest `Φ`, g2o's and Agarwal et al.'s classic 1.
    pub const MIN_PHI: f64 = 1.0;
    /// DCS at `Φ = threshold` (`c̄²`) for edges of dimension `dim`, until
    /// [`AdaptiveDcs::set_phi`] or [`AdaptiveDcs::set_mixture`].
    pub fn new(dim: usize, threshold: f64) -> Self {
        AdaptiveDcs {
            threshold,
            phi: AtomicU64::new(threshold.to_bits()),
            mixture: MaxMixture::for_dim(dim),
            mixture_on: AtomicBool::new(false),
        }
    }
    /// The `Φ` for covariances whose χ² per degree of freedom is `scale`:
    /// `max(1, c̄² · min(1, scale))`, and `c̄²` for an unknown (`NaN`) scale
    /// ([`crate::solve::DcsScale`]).
    pub fn phi_at_scale(&self, scale: f64) -> f64 {
        if scale.is_nan() {
            return self.threshold;
        }
        (self.threshold * scale.min(1.0)).max(Self::MIN_PHI)
    }
    /// The honest `Φ`, `c̄²`.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }
    /// `Φ` now.
    pub fn phi(&self) -> f64 {
        f64::from_bits(self.phi.load(AtomicOrdering::Relaxed))
    }
    /// Set `Φ` (positive; `∞` is no kernel) and be DCS.
    pub fn set_phi(&self, phi: f64) {
        self.phi.store(phi.to_bits(), AtomicOrdering::Relaxed);
        self.mixture_on.store(false, AtomicOrdering::Relaxed);
    }
    /// Be the default max-mixture kernel ([`MaxMixture::for_dim`]) until the next
    /// [`AdaptiveDcs::set_phi`].
    pub fn set_mixture(&self) {
        self.mixture_on.store(true, AtomicOrdering::Relaxed);
    }
    /// `f` of the kernel in use.
    fn with<R>(&self, f: impl FnOnce(&dyn RobustKernel) -> R) -> R {
        if self.mixture_on.load(AtomicOrdering::Relaxed) {
            f(&self.mixture)
        } else {
            f(&Dcs(self.phi()))
        }
    }
}

impl RobustKernel for AdaptiveDcs {
    fn name(&self) -> &str {
        if self.mixture_on.load(AtomicOrdering::Relaxed) {
            self.mixture.name()
        } else {
            "dcs"
        }
    }
    fn loss(&self, e: f64) -> f64 {
        self.with(|k| k.loss(e))
    }
    fn weight(&self, e: f64) -> f64 {
        self.with(|k| k.weight(e))
    }
}

/// A doubted edge of a problem: where its factor is, and its switch.
#[derive(Clone, Debug, PartialEq)]
pub struct Doubted {
    /// Index of the edge in the document.
    pub edge: usize,
    /// Index of its factor in the graph.
    pub factor: usize,
    /// Its switch variable (switchable constraints).
    pub switch: Option<Key>,
}

/// The verdict on one doubted edge after a solve.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Verdict {
    /// The edge's index in the document's edges.
    #[serde(skip)]
    pub edge: usize,
    /// The edge's line in its file.
    pub line: usize,
    /// The ids it joins.
    pub from: u64,
    /// See `from`.
    pub to: u64,
    /// Its χ² (squared whitened residual, without kernel or switch) at the estimate.
    pub chi2: f64,
    /// The weight the method gives it at the estimate (switchable: `ψ(s)²`).
    pub weight: f64,
    /// The switch's value (switchable).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub switch: Option<f64>,
    /// Whether the method judged it an outlier.
    pub outlier: bool,
}

/// Verdicts on the doubted edges of `problem` (built from `edges` in `chart`) at `values`, by
/// the robustness it was built with (none without).
pub fn verdicts(problem: &Problem, edges: &[Edge], values: &Values, chart: Chart) -> Vec<Verdict> {
    let Some(robust) = &problem.robust else {
        return Vec::new();
    };
    problem
        .doubted
        .iter()
        .filter_map(|d| {
            let e = edges.get(d.edge)?;
            // the edge's plain χ², without kernel or switch
            let c2 = 2.0 * edge_factor(e, chart, None).ok()?.error(values).ok()?;
            let s = d
                .switch
                .and_then(|k| values.get::<Switch>(k).ok())
                .map(|s| s.0[0]);
            let (weight, outlier) = robust.judge(e.dim(), c2, s.map(|s| s.clamp(0.0, 1.0)));
            Some(Verdict {
                edge: d.edge,
                line: e.line,
                from: e.from,
                to: e.to,
                chi2: c2,
                weight,
                switch: s,
                outlier,
            })
        })
        .collect()
}
