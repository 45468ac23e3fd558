//! A variable type defined outside the crates — a scalar range bias — estimated jointly with poses
//! and points through a custom factor.

use flatsam::prelude::*;
use flatsam_factors::nalgebra::{DMatrix, DVector};
use flatsam_factors::testing::{check_factor_jacobians, check_variable_laws};

/// An additive range bias (metres).
#[derive(Clone, Debug, PartialEq)]
struct Bias(f64);

impl Variable for Bias {
    const DIM: usize = 1;
    const NAME: &'static str = "Bias";
    fn retract(&self, d: &[f64]) -> Self {
        Bias(self.0 + d[0])
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        DVector::from_element(1, o.0 - self.0)
    }
}

/// A biased range from a known pose to a known beacon position: `r = ‖p − t‖ + b − z`.
struct BiasedRange {
    beacon: Point2,
    z: f64,
}

impl Residual2 for BiasedRange {
    type A = Pose2;
    type B = Bias;
    const DIM: usize = 1;
    fn residual(
        &self,
        x: &Pose2,
        b: &Bias,
        jx: Option<&mut DMatrix<f64>>,
        jb: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        let d = self.beacon - x.t;
        let r = d.norm();
        if let Some(j) = jx {
            let q = x.r.unrotate(&d);
            j.copy_from_slice(&[-q.x / r, -q.y / r, 0.0]);
        }
        if let Some(j) = jb {
            j[(0, 0)] = 1.0;
        }
        DVector::from_element(1, r + b.0 - self.z)
    }
}

#[test]
fn custom_variable_is_estimated() {
    check_variable_laws(&Bias(0.3), &[0.1], 1e-12).unwrap();
    let beacons = [
        Point2::new(5.0, 0.0),
        Point2::new(0.0, 5.0),
        Point2::new(-4.0, -3.0),
        Point2::new(3.0, 3.0),
    ];
    let truth = Pose2::new(0.5, -0.5, 0.2);
    let bias = 0.25;
    let mut graph = FactorGraph::new();
    for b in beacons {
        let z = (b - truth.t).norm() + bias;
        graph.add(
            Factor2::new(
                Key::pose(0),
                Key::symbol('b', 0),
                NoiseModel::isotropic(1, 0.01).unwrap(),
                BiasedRange { beacon: b, z },
            )
            .unwrap(),
        );
    }
    // heading is unobservable from ranges: pin it with a loose prior
    graph.add(
        PriorFactor::new(
            Key::pose(0),
            Pose2::new(0.0, 0.0, 0.2),
            NoiseModel::from_sigmas(&[100.0, 100.0, 0.01]).unwrap(),
        )
        .unwrap(),
    );
    let mut init = Values::new();
    init.insert(Key::pose(0), Pose2::new(0.0, 0.0, 0.0))
        .unwrap();
    init.insert(Key::symbol('b', 0), Bias(0.0)).unwrap();
    check_factor_jacobians(graph.get(0).unwrap(), &init, 1e-6).unwrap();
    let mut opt = GaussNewton::new(&graph, init, GaussNewtonParams::default()).unwrap();
    opt.optimize().unwrap();
    let b = opt.values().get::<Bias>(Key::symbol('b', 0)).unwrap();
    let x = opt.values().get::<Pose2>(Key::pose(0)).unwrap();
    assert!((b.0 - bias).abs() < 1e-5, "bias {}", b.0);
    assert!((x.t - truth.t).norm() < 1e-4, "position {:?}", x.t);
    // the marginal covariance of the bias is available without inverting everything
    let mut m = Marginals::new(&graph, opt.values(), &Default::default()).unwrap();
    let c = m.marginal_covariance(Key::symbol('b', 0)).unwrap();
    assert!(c[(0, 0)] > 0.0 && c[(0, 0)] < 1e-3);
}

/// A variable whose dimension is known only at run time, defined outside the crates: the ranges of
/// one scan as a single block (`DIM = DYNAMIC`, one coordinate per beam).
#[derive(Clone, Debug, PartialEq)]
struct ScanRanges(DVector<f64>);

impl Variable for ScanRanges {
    const DIM: usize = flatsam_factors::DYNAMIC;
    const NAME: &'static str = "ScanRanges";
    fn dim(&self) -> usize {
        self.0.len()
    }
    fn retract(&self, d: &[f64]) -> Self {
        ScanRanges(&self.0 + DVector::from_column_slice(d))
    }
    fn local(&self, o: &Self) -> DVector<f64> {
        &o.0 - &self.0
    }
}

/// Each beam of a scan taken at `pose` hits the wall `x = wall`: its range is
/// `(wall − x) / cos(θ + φ_i)`. The residual has one row per beam, so its dimension too is known only
/// at run time: a [`Factor`] written directly.
struct RangesOnWall {
    keys: [Key; 2],
    bearings: Vec<f64>,
    wall: f64,
    sigma: f64,
}

impl RangesOnWall {
    fn rows(&self, x: &Pose2, r: &ScanRanges) -> Vec<(f64, [f64; 3])> {
        self.bearings
            .iter()
            .zip(r.0.iter())
            .map(|(&phi, &ri)| {
                let c = (x.r.angle() + phi).cos();
                let s = (x.r.angle() + phi).sin();
                let pred = (self.wall - x.t.x) / c;
                // right-perturbed pose: x.t += R [dx dy] (so t.x moves by c dx − s dy), θ += dθ
                let (ct, st) = (x.r.angle().cos(), x.r.angle().sin());
                let dpred_dtx = -1.0 / c;
                let dpred_dth = (self.wall - x.t.x) * s / (c * c);
                (
                    (ri - pred) / self.sigma,
                    [
                        -dpred_dtx * ct / self.sigma,
                        dpred_dtx * st / self.sigma,
                        -dpred_dth / self.sigma,
                    ],
                )
            })
            .collect()
    }
}

impl Factor for RangesOnWall {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        self.bearings.len()
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        let x = values.get::<Pose2>(self.keys[0])?;
        let r = values.get::<ScanRanges>(self.keys[1])?;
        let n = self.bearings.len();
        out.reset(&self.keys, n, &[3, r.dim()]);
        for (i, (e, jx)) in self.rows(x, r).into_iter().enumerate() {
            out.residual[i] = e;
            for (c, v) in jx.iter().enumerate() {
                out.jacobians[0][(i, c)] = *v;
            }
            out.jacobians[1][(i, i)] = 1.0 / self.sigma;
        }
        out.error = 0.5 * out.residual.norm_squared();
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        let x = values.get::<Pose2>(self.keys[0])?;
        let r = values.get::<ScanRanges>(self.keys[1])?;
        Ok(0.5 * self.rows(x, r).iter().map(|(e, _)| e * e).sum::<f64>())
    }
}

use flatsam_factors::FactorError;

#[test]
fn runtime_dimension_variables_are_estimated() {
    let x = ScanRanges(DVector::from_vec(vec![1.0, 2.0, 3.0, 4.0, 5.0]));
    check_variable_laws(&x, &[0.1, -0.2, 0.3, 0.0, 0.5], 1e-12).unwrap();
    // δ of the wrong length is refused, not read past its end
    assert!(check_variable_laws(&x, &[0.1, 0.2], 1e-12).is_err());

    // two scans of 4 and 7 beams, from two poses facing the wall x = 5
    let wall = 5.0;
    let (sigma_prior, sigma_wall) = (0.03, 0.02);
    let poses = [Pose2::new(0.0, 0.0, 0.1), Pose2::new(1.0, 0.5, -0.2)];
    let bearings: [Vec<f64>; 2] = [
        (0..4).map(|i| -0.3 + 0.2 * i as f64).collect(),
        (0..7).map(|i| -0.6 + 0.2 * i as f64).collect(),
    ];
    let mut graph = FactorGraph::new();
    let mut init = Values::new();
    let mut measured = Vec::new();
    for (s, (pose, b)) in poses.iter().zip(&bearings).enumerate() {
        let xk = Key::pose(s as u64);
        let rk = Key::symbol('r', s as u64);
        // the readings: true ranges plus a fixed, known perturbation
        let z: Vec<f64> = b
            .iter()
            .enumerate()
            .map(|(i, phi)| {
                (wall - pose.t.x) / (pose.r.angle() + phi).cos() + 0.04 * (i as f64 - 2.0)
            })
            .collect();
        let z = ScanRanges(DVector::from_vec(z));
        graph.add(PriorFactor::new(xk, *pose, NoiseModel::isotropic(3, 1e-6).unwrap()).unwrap());
        graph.add(
            PriorFactor::new(
                rk,
                z.clone(),
                NoiseModel::isotropic(b.len(), sigma_prior).unwrap(),
            )
            .unwrap(),
        );
        graph.add(RangesOnWall {
            keys: [xk, rk],
            bearings: b.clone(),
            wall,
            sigma: sigma_wall,
        });
        init.insert(
            xk,
            pose.retract(&flatsam_factors::nalgebra::Vector3::new(0.01, 0.0, 0.0)),
        )
        .unwrap();
        init.insert(rk, z.clone()).unwrap();
        measured.push(z);
    }
    check_factor_jacobians(graph.get(2).unwrap(), &init, 1e-6).unwrap();
    let mut opt = LevenbergMarquardt::new(&graph, init, Default::default()).unwrap();
    opt.optimize().unwrap();
    // with the poses pinned, each range is the information-weighted mean of its reading and the
    // wall's prediction
    let (wp, ww) = (sigma_prior.powi(-2), sigma_wall.powi(-2));
    for (s, (pose, b)) in poses.iter().zip(&bearings).enumerate() {
        let r = opt
            .values()
            .get::<ScanRanges>(Key::symbol('r', s as u64))
            .unwrap();
        assert_eq!(r.dim(), b.len());
        for (i, phi) in b.iter().enumerate() {
            let pred = (wall - pose.t.x) / (pose.r.angle() + phi).cos();
            let want = (wp * measured[s].0[i] + ww * pred) / (wp + ww);
            assert!(
                (r.0[i] - want).abs() < 1e-7,
                "scan {s} beam {i}: {} vs {want}",
                r.0[i]
            );
        }
    }
    // the block's marginal covariance has the block's run-time shape and the analytic variance
    let mut m = Marginals::new(&graph, opt.values(), &Default::default()).unwrap();
    let c = m.marginal_covariance(Key::symbol('r', 1)).unwrap();
    assert_eq!((c.nrows(), c.ncols()), (7, 7));
    let var = 1.0 / (wp + ww);
    for i in 0..7 {
        assert!(
            (c[(i, i)] - var).abs() < 1e-3 * var,
            "{} vs {var}",
            c[(i, i)]
        );
    }
}
