//! Which variables are estimated, and where each sits in the stacked tangent vector.

use crate::SolverError;
use flatsam_factors::{FactorGraph, Key, Values};
use std::collections::{BTreeMap, BTreeSet};

/// The estimated variables in key order, each with its offset in the stacked tangent vector `δ`.
/// Variables in `fixed` are held constant: they keep their value and get no column.
#[derive(Clone, Debug)]
pub struct Layout {
    keys: Vec<Key>,
    offsets: Vec<usize>,
    dims: Vec<usize>,
    index: BTreeMap<Key, usize>,
    dim: usize,
}

impl Layout {
    /// Every variable in `values` that some factor of `graph` touches, except `fixed`.
    pub fn new(
        graph: &FactorGraph,
        values: &Values,
        fixed: &BTreeSet<Key>,
    ) -> Result<Self, SolverError> {
        let used = graph.keys();
        for k in &used {
            if !values.contains(*k) {
                return Err(SolverError::MissingVariable(*k));
            }
        }
        let keys: Vec<Key> = used.into_iter().filter(|k| !fixed.contains(k)).collect();
        Ok(Self::from_keys(keys, values))
    }
    /// The same variables laid out in the order `order` (block indices of `self`): the tangent
    /// vector then follows the elimination order, so the factorisation needs no permutation.
    pub fn permuted(&self, order: &[usize]) -> Self {
        let keys: Vec<Key> = order.iter().map(|&b| self.keys[b]).collect();
        let dims: Vec<usize> = order.iter().map(|&b| self.dims[b]).collect();
        Self::from_parts(keys, dims)
    }
    fn from_keys(keys: Vec<Key>, values: &Values) -> Self {
        let dims = keys.iter().map(|&k| values.dim(k).unwrap_or(0)).collect();
        Self::from_parts(keys, dims)
    }
    fn from_parts(keys: Vec<Key>, dims: Vec<usize>) -> Self {
        let mut offsets = Vec::with_capacity(keys.len());
        let mut index = BTreeMap::new();
        let mut dim = 0;
        for (i, &k) in keys.iter().enumerate() {
            offsets.push(dim);
            index.insert(k, i);
            dim += dims[i];
        }
        Layout {
            keys,
            offsets,
            dims,
            index,
            dim,
        }
    }
    /// Number of estimated variables.
    pub fn len(&self) -> usize {
        self.keys.len()
    }
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }
    /// Total tangent dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }
    pub fn keys(&self) -> &[Key] {
        &self.keys
    }
    pub fn offsets(&self) -> &[usize] {
        &self.offsets
    }
    pub fn dims(&self) -> &[usize] {
        &self.dims
    }
    /// Block index of a key, if estimated.
    #[inline]
    pub fn block(&self, k: Key) -> Option<usize> {
        self.index.get(&k).copied()
    }
    /// `(key, offset)` pairs, for [`Values::retract_slices`].
    pub fn key_offsets(&self) -> impl Iterator<Item = (Key, usize)> + '_ {
        self.keys.iter().copied().zip(self.offsets.iter().copied())
    }
}
