//! The readings plugin extended from outside the crates: a factor of one's own on its range
//! variables — each reading of a round pillar of known centre and radius lies on the pillar —
//! solved with the plugin's own measurements and priors.

use flatsam::prelude::*;
use flatsam_factors::nalgebra::{DMatrix, DVector};
use flatsam_factors::readings::{reading_prior, readings, BeamModel, BeamRange, Reading};
use flatsam_factors::testing::check_factor_jacobians;
use flatsam_factors::LaserScan;

/// `‖x · p(r) − c‖ − ρ`: the reading's end point in the world is on the circle `(c, ρ)`.
struct OnPillar {
    reading: Reading,
    centre: Point2,
    radius: f64,
}

impl Residual2 for OnPillar {
    type A = Pose2;
    type B = BeamRange;
    const DIM: usize = 1;
    fn residual(
        &self,
        x: &Pose2,
        r: &BeamRange,
        jx: Option<&mut DMatrix<f64>>,
        jr: Option<&mut DMatrix<f64>>,
    ) -> DVector<f64> {
        let p = self.reading.point_at(r.0);
        let w = x.transform_from(&p);
        let d = w - self.centre;
        let n = d / d.norm();
        if let Some(j) = jx {
            // w moves by R δt and by R J p δθ
            let rn = x.r.unrotate(&n);
            j.copy_from_slice(&[rn.x, rn.y, rn.x * -p.y + rn.y * p.x]);
        }
        if let Some(j) = jr {
            j[(0, 0)] = x.r.unrotate(&n).dot(&self.reading.direction);
        }
        DVector::from_element(1, d.norm() - self.radius)
    }
}

#[test]
fn a_factor_of_ones_own_refines_the_readings() {
    // a robot 3 m from a pillar of radius 0.4 m, its beams over the pillar's face
    let pose = Pose2::new(0.0, 0.0, 0.1);
    let (centre, radius) = (Point2::new(3.0, 0.5), 0.4);
    let angles: Vec<f64> = (0..9).map(|i| 0.06 + 0.02 * (i as f64 - 4.0)).collect();
    let truth: Vec<f64> = angles
        .iter()
        .map(|a| {
            // the ray from the sensor at bearing θ + a hits the circle at the nearer root
            let u = Point2::new((0.1 + a).cos(), (0.1 + a).sin());
            let b = u.dot(&centre);
            b - (b * b - centre.norm_squared() + radius * radius).sqrt()
        })
        .collect();
    // the readings: the truth off by a known pattern
    let measured: Vec<f64> = truth
        .iter()
        .enumerate()
        .map(|(i, t)| t + 0.02 * if i % 2 == 0 { 1.0 } else { -1.0 })
        .collect();
    let scan = LaserScan::try_new(angles, measured, 0.0, 30.0).unwrap();
    let model = BeamModel::default();
    let sigma_pillar = 0.005;
    let mut graph = FactorGraph::new();
    let mut values = Values::new();
    graph.add(
        PriorFactor::new(Key::pose(0), pose, NoiseModel::isotropic(3, 1e-6).unwrap()).unwrap(),
    );
    values.insert(Key::pose(0), pose).unwrap();
    let rs = readings(&scan, &Pose2::identity());
    for (i, reading) in rs.iter().enumerate() {
        let key = Key::symbol('r', i as u64);
        graph.add(reading_prior(key, reading, model.sigma_range).unwrap());
        let f = Factor2::new(
            Key::pose(0),
            key,
            NoiseModel::isotropic(1, sigma_pillar).unwrap(),
            OnPillar {
                reading: *reading,
                centre,
                radius,
            },
        )
        .unwrap();
        values.insert(key, BeamRange(reading.range)).unwrap();
        check_factor_jacobians(&f, &values, 1e-6).unwrap();
        graph.add(f);
    }
    let mut opt = LevenbergMarquardt::new(&graph, values, Default::default()).unwrap();
    opt.optimize().unwrap();
    // each refined range is (to first order) the information-weighted mean of its reading and
    // the pillar's range along the beam, the pillar's weight projected on the beam: along it the
    // distance to the circle changes by g = n·u per metre
    let (wz, wp) = (model.sigma_range.powi(-2), sigma_pillar.powi(-2));
    for (i, reading) in rs.iter().enumerate() {
        let hit = pose.transform_from(&reading.point_at(truth[i]));
        let g = ((hit - centre) / radius).dot(&pose.r.rotate(&reading.direction));
        let wp = wp * g * g;
        let r = opt
            .values()
            .get::<BeamRange>(Key::symbol('r', i as u64))
            .unwrap()
            .0;
        let want = (wz * reading.range + wp * truth[i]) / (wz + wp);
        assert!((r - want).abs() < 2e-4, "beam {i}: {r} vs {want}");
        assert!((r - truth[i]).abs() < (reading.range - truth[i]).abs());
    }
}
