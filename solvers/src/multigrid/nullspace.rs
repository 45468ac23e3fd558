//! The near-null space of a planar graph's `H`: the tangent of a rigid motion of the whole graph.

use crate::Layout;
use flatsam_factors::{Point2, Pose2, Rot2, Values};

/// The near-null space of `H` on `layout` at `values` and its number of columns `k`: a global
/// motion `ξ = (v_x, v_y, ω)` (`k = 3`, or the largest variable's dimension if that is more),
/// one row per unknown, row-major (`layout.dim() × k`).
///
/// - a [`Pose2`] `X` moves by `Ad(X⁻¹) ξ`, since `Exp(ξ) X = X Exp(Ad(X⁻¹) ξ)`;
/// - a [`Point2`] `p` by `v + ω J p`, `J p = (−p_y, p_x)`;
/// - a [`Rot2`] by `ω`;
/// - any other variable is given the first columns of the identity (each unknown its own
///   constant), which is what aggregation without geometry would use.
pub fn near_null_space(layout: &Layout, values: &Values) -> (Vec<f64>, usize) {
    let k = layout.dims().iter().copied().fold(3, usize::max);
    let mut b = vec![0.0; layout.dim() * k];
    for ((&key, &off), &d) in layout
        .keys()
        .iter()
        .zip(layout.offsets())
        .zip(layout.dims())
    {
        let rows = &mut b[off * k..(off + d) * k];
        let any = values.get_dyn(key).map(|v| v.as_any());
        if let Some(x) = any.and_then(|a| a.downcast_ref::<Pose2>()) {
            let ad = x.inverse().adjoint();
            for r in 0..3 {
                for c in 0..3 {
                    rows[r * k + c] = ad[(r, c)];
                }
            }
        } else if let Some(p) = any.and_then(|a| a.downcast_ref::<Point2>()) {
            rows[..3].copy_from_slice(&[1.0, 0.0, -p.y]);
            rows[k..k + 3].copy_from_slice(&[0.0, 1.0, p.x]);
        } else if any.is_some_and(|a| a.is::<Rot2>()) {
            rows[2] = 1.0;
        } else {
            for r in 0..d.min(k) {
                rows[r * k + r] = 1.0;
            }
        }
    }
    (b, k)
}
