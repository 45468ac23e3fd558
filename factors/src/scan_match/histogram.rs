//! Orientation histograms: the rotation between two scans from the directions of their surfaces
//! alone, before any correspondence is known.
//!
//! Each point with a fitted [`Surface`](super::Surface) votes for its tangent direction modulo π
//! (a line has no sense), split linearly between the two nearest bins and smoothed. Rotating the
//! current scan by `φ` shifts its histogram by `φ`, so the circular cross-correlation
//! `c(s) = Σ_b H_ref(b) · H_cur(b − s)` peaks at the rotation between the scans, whatever their
//! translation. Rectilinear rooms give a peak every 90°, so the search is confined to the initial
//! guess's neighbourhood (less than 45° either way).

use super::PreparedScan;
use std::f64::consts::PI;

/// Bins over `[0, π)`.
pub(crate) const BINS: usize = 360;
const STEP: f64 = PI / BINS as f64;

/// The orientation histogram of a scan's surfaces, each direction first turned by `offset`.
pub(crate) fn histogram(scan: &PreparedScan, offset: f64) -> Vec<f64> {
    let mut h = vec![0.0; BINS];
    for k in 0..scan.len() {
        if let Some(s) = scan.surface(k) {
            let a = (s.tangent.y.atan2(s.tangent.x) + offset).rem_euclid(PI) / STEP;
            let i = a.floor() as usize % BINS;
            let f = a - a.floor();
            h[i] += 1.0 - f;
            h[(i + 1) % BINS] += f;
        }
    }
    // Smooth with a 1-2-1 kernel twice (about ±1° of spread).
    for _ in 0..2 {
        let prev = h.clone();
        for b in 0..BINS {
            h[b] = 0.25 * prev[(b + BINS - 1) % BINS] + 0.5 * prev[b] + 0.25 * prev[(b + 1) % BINS];
        }
    }
    h
}

/// The rotation correction in `[−max, max]` that best aligns the current scan's histogram (already
/// turned by the initial guess) with the reference's, or `None` when the histograms say nothing
/// clearly better than no correction (the peak must beat the zero shift by `margin`, relatively).
pub(crate) fn rotation_correction(
    reference: &[f64],
    current: &[f64],
    max: f64,
    margin: f64,
) -> Option<f64> {
    let span = ((max / STEP).ceil() as isize).min(BINS as isize / 2 - 1);
    let corr = |s: isize| -> f64 {
        (0..BINS)
            .map(|b| {
                let j = (b as isize - s).rem_euclid(BINS as isize) as usize;
                reference[b] * current[j]
            })
            .sum()
    };
    let c0 = corr(0);
    let (mut best, mut best_c) = (0isize, c0);
    for s in -span..=span {
        let c = corr(s);
        if c > best_c {
            best = s;
            best_c = c;
        }
    }
    if best == 0 || best_c <= c0 * (1.0 + margin) {
        return None;
    }
    // Parabolic refinement of the peak.
    let (cm, cp) = (corr(best - 1), corr(best + 1));
    let den = cm - 2.0 * best_c + cp;
    let frac = if den < 0.0 {
        (0.5 * (cm - cp) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some((best as f64 + frac) * STEP)
}
