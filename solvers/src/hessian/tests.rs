//! The diagonal blocks' definiteness test.

use super::*;
use flatsam_factors::nalgebra::SVector;
use flatsam_factors::testing::Rng;
use flatsam_factors::{Key, NoiseModel, Point2, Pose2, PriorFactor, Values, VectorVar};

#[test]
fn the_cholesky_test_of_a_diagonal_block_agrees_with_its_eigenvalues() {
    // blocks of 3 (a pose), 2 (a point), 1 and 4 (vectors)
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    v.set(Key::pose(0), Pose2::identity());
    v.set(Key::landmark(0), Point2::zeros());
    v.set(Key::symbol('a', 0), VectorVar(SVector::<f64, 1>::zeros()));
    v.set(Key::symbol('b', 0), VectorVar(SVector::<f64, 4>::zeros()));
    let p = |d| NoiseModel::unit(d);
    g.add(PriorFactor::new(Key::pose(0), Pose2::identity(), p(3)).unwrap());
    g.add(PriorFactor::new(Key::landmark(0), Point2::zeros(), p(2)).unwrap());
    g.add(
        PriorFactor::new(
            Key::symbol('a', 0),
            VectorVar(SVector::<f64, 1>::zeros()),
            p(1),
        )
        .unwrap(),
    );
    g.add(
        PriorFactor::new(
            Key::symbol('b', 0),
            VectorVar(SVector::<f64, 4>::zeros()),
            p(4),
        )
        .unwrap(),
    );
    let layout = Layout::new(&g, &v, &Default::default()).unwrap();
    let pattern = HessianPattern::new(&g, &layout);
    let mut rng = Rng::new(11);
    let (mut above, mut below) = (0, 0);
    for _ in 0..400 {
        // a random symmetric matrix's lower triangle: some blocks definite, some not
        let h: Vec<f64> = (0..pattern.nnz()).map(|_| rng.symmetric(1.0)).collect();
        let mut h = h;
        for &at in &pattern.diagonal_positions() {
            h[at] += 1.5 * rng.uniform();
        }
        for b in 0..layout.len() {
            let tau = rng.symmetric(0.5);
            let want = pattern.diagonal_block_min_eigenvalue(&h, b) > tau;
            assert_eq!(pattern.diagonal_block_exceeds(&h, b, tau), want);
            if want {
                above += 1;
            } else {
                below += 1;
            }
        }
    }
    assert!(above > 100 && below > 100, "{above} above, {below} below");
}
