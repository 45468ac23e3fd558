//! Moving variables by a rigid motion of the plane, the correction the global graph feeds back.
//!
//! Left-multiplying every pose by `T` (and moving points and lines with them) leaves every
//! relative measurement unchanged. The window's prior is written in the tangent offsets
//! `local(x̄, x)`: for poses (right perturbation) these do not change when `x̄` and `x` both move by
//! `T`; for points they rotate by `R(T)`, for lines the distance picks up a term in the angle. The
//! tangent map of each variable is returned so the prior's Jacobian can follow.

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
