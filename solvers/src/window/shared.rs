//! Factor wrappers the window uses: one factor shared by the window and the global graph, and a
//! factor whose variables partly left the window, evaluated with those held at a given value.

use flatsam_factors::{Factor, FactorError, Key, LinearizedFactor, Values};
use std::sync::{Arc, Mutex};

/// A factor held by several graphs at once (the window's and the global one).
#[derive(Clone)]
pub(crate) struct SharedFactor(pub Arc<dyn Factor>);

impl Factor for SharedFactor {
    fn keys(&self) -> &[Key] {
        self.0.keys()
    }
    fn dim(&self) -> usize {
        self.0.dim()
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        self.0.linearize(values, out)
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        self.0.error(values)
    }
}

/// A factor some of whose variables have left the window ("late" factor, typically a loop closure
/// to a marginalised pose), seen by the window as a factor on its active variables only, with the
/// others held at their global-graph estimate (the *anchors*).
///
/// The window then treats the anchors as known: its estimate agrees with the global map, at the
/// price of ignoring the anchors' own uncertainty (the window's covariances are optimistic while
/// such a factor is active). The factor itself also goes, unchanged, to the global graph.
pub(crate) struct AnchoredFactor {
    inner: Arc<dyn Factor>,
    /// The active keys, in the inner factor's order.
    keys: Vec<Key>,
    /// For each inner key, whether it is active.
    active: Vec<bool>,
    /// The anchors and the active keys' latest values (scratch for [`Self::with_merged`]).
    merged: Mutex<Values>,
}

impl AnchoredFactor {
    /// `anchors` must hold every key of `inner` that is not in `active_keys`.
    pub fn new(
        inner: Arc<dyn Factor>,
        is_active: impl Fn(Key) -> bool,
        anchors: Values,
    ) -> Result<Self, FactorError> {
        let mut keys = Vec::new();
        let mut active = Vec::new();
        for &k in inner.keys() {
            let a = is_active(k);
            if a {
                keys.push(k);
            } else if !anchors.contains(k) {
                return Err(FactorError::MissingVariable(k));
            }
            active.push(a);
        }
        Ok(AnchoredFactor {
            inner,
            keys,
            active,
            merged: Mutex::new(anchors),
        })
    }
    /// Run `f` on the anchors merged with the active keys' current values. The merged set is kept
    /// between calls and refreshed in place, so a linearisation allocates nothing.
    fn with_merged<R>(
        &self,
        values: &Values,
        f: impl FnOnce(&Values) -> Result<R, FactorError>,
    ) -> Result<R, FactorError> {
        let mut merged = self
            .merged
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        merged.assign_copies(values, self.keys.iter().copied())?;
        f(&merged)
    }
}

impl Factor for AnchoredFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn linearize(&self, values: &Values, out: &mut LinearizedFactor) -> Result<(), FactorError> {
        self.with_merged(values, |v| self.inner.linearize(v, out))?;
        // keep the active keys' blocks, in order
        let mut kept = 0;
        for (i, &a) in self.active.iter().enumerate() {
            if a {
                out.jacobians.swap(kept, i);
                kept += 1;
            }
        }
        out.jacobians.truncate(kept);
        out.keys.clear();
        out.keys.extend_from_slice(&self.keys);
        Ok(())
    }
    fn error(&self, values: &Values) -> Result<f64, FactorError> {
        self.with_merged(values, |v| self.inner.error(v))
    }
}
