//! Moving variables by a rigid motion of the plane, the correction the global graph feeds back.
//!
//! Left-multiplying every pose by `T` (and moving points and lines with them) leaves every
//! relative measurement unchanged. The window's prior is written in the tangent offsets
//! `local(x̄, x)`: for poses (right perturbation) these do not change when `x̄` and `x` both move by
//! `T`; for points they rotate by `R(T)`; for lines (a turn about an anchor that moves with the
//! line, and a shift along its normal) they do not change but for the shift's sign when the
//! canonical form flips. The tangent map of each variable is returned so the prior's Jacobian can
//! follow.

use flatsam_factors::nalgebra::{DMatrix, Vector2};
use flatsam_factors::{DynVariable, Line2, Point2, Pose2};

/// `T · x` for poses, points and lines, with the map `J` between tangent offsets
/// (`δ_new = J δ_old`); `None` for other variable types, which do not move.
pub(crate) fn transform(
    t: &Pose2,
    x: &dyn DynVariable,
) -> Option<(Box<dyn DynVariable>, DMatrix<f64>)> {
    let any = x.as_any();
    if let Some(p) = any.downcast_ref::<Pose2>() {
        return Some((Box::new(t.compose(p).normalized()), DMatrix::identity(3, 3)));
    }
    if let Some(p) = any.downcast_ref::<Point2>() {
        let q: Point2 = t.transform_from(p);
        let r = t.r.matrix();
        let j = DMatrix::from_fn(2, 2, |i, k| r[(i, k)]);
        return Some((Box::new(q), j));
    }
    if let Some(l) = any.downcast_ref::<Line2>() {
        // the anchor moves with the line, so the tangent (turn about the anchor, shift along the
        // normal) is carried unchanged, but for the shift's sign when the canonical form flips
        let moved = l.transform_from(t);
        let a = l.alpha() + t.theta();
        let flipped = Vector2::new(a.cos(), a.sin()).dot(&moved.normal()) < 0.0;
        let j = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, if flipped { -1.0 } else { 1.0 }]);
        return Some((Box::new(moved), j));
    }
    None
}

/// The correction `T` with `T · from = to`, its rotation normalised: the window is moved by it
/// again at every global solve, so rounding must not accumulate in it.
pub(crate) fn correction(from: &Pose2, to: &Pose2) -> Pose2 {
    to.normalized()
        .compose(&from.normalized().inverse())
        .normalized()
}

#[cfg(test)]
mod tests {
    use super::*;
    use flatsam_factors::Variable;

    /// `local(T x̄, T (x̄ ⊕ δ)) = J δ` for each kind of variable.
    #[test]
    fn tangent_maps_carry_offsets() {
        let t = Pose2::new(40.0, -25.0, 2.4);
        let d2 = [0.01, -0.02];
        let check = |x: &dyn DynVariable, moved_plus: &dyn DynVariable, d: &[f64]| {
            let (bar, j) = transform(&t, x).unwrap();
            let (plus, _) = transform(&t, moved_plus).unwrap();
            let got = bar.local_dyn(plus.as_ref()).unwrap();
            let want = &j * flatsam_factors::nalgebra::DVector::from_column_slice(d);
            assert!((got - want).amax() < 1e-9);
        };
        let p = Point2::new(3.0, 4.0);
        check(&p, &Variable::retract(&p, &d2), &d2);
        for l in [
            Line2::new(0.3, 2.0).anchored_at(&Point2::new(5.0, 1.0)),
            // one the motion carries through the origin's side (its canonical form flips)
            Line2::new(0.184, 30.0).anchored_at(&Point2::new(-10.0, 20.0)),
        ] {
            check(&l, &Variable::retract(&l, &d2), &d2);
        }
        let flips = Line2::new(0.184, 30.0).transform_from(&t);
        assert!((flips.alpha() - (0.184 + 2.4 - std::f64::consts::PI)).abs() < 1e-9);
        let x = Pose2::new(1.0, 2.0, 0.3);
        let d3 = [0.01, 0.02, -0.01];
        check(&x, &Variable::retract(&x, &d3), &d3);
    }
}
