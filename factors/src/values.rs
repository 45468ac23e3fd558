//! Values: the current estimate of every variable, by key.

use crate::{DynVariable, FactorError, Key, Variable};
use std::collections::BTreeMap;

/// A typed map from [`Key`] to variable, iterated in key order (deterministic).
#[derive(Clone, Debug, Default)]
pub struct Values {
    map: BTreeMap<Key, Box<dyn DynVariable>>,
}

impl Values {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn len(&self) -> usize {
        self.map.len()
    }
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
    /// Insert a new variable; an error if the key is taken.
    pub fn insert<V: Variable>(&mut self, key: Key, v: V) -> Result<(), FactorError> {
        self.insert_boxed(key, Box::new(v))
    }
    pub fn insert_boxed(&mut self, key: Key, v: Box<dyn DynVariable>) -> Result<(), FactorError> {
        use std::collections::btree_map::Entry;
        match self.map.entry(key) {
            Entry::Occupied(_) => Err(FactorError::DuplicateVariable(key)),
            Entry::Vacant(e) => {
                e.insert(v);
                Ok(())
            }
        }
    }
    /// Insert or replace.
    pub fn set<V: Variable>(&mut self, key: Key, v: V) {
        self.map.insert(key, Box::new(v));
    }
    pub fn remove(&mut self, key: Key) -> Option<Box<dyn DynVariable>> {
        self.map.remove(&key)
    }
    pub fn contains(&self, key: Key) -> bool {
        self.map.contains_key(&key)
    }
    /// The variable at `key` as a `V`.
    #[inline]
    pub fn get<V: Variable>(&self, key: Key) -> Result<&V, FactorError> {
        let v = self
            .map
            .get(&key)
            .ok_or(FactorError::MissingVariable(key))?;
        v.as_any()
            .downcast_ref::<V>()
            .ok_or(FactorError::WrongType {
                key,
                expected: V::NAME,
                found: v.type_name(),
            })
    }
    pub fn get_mut<V: Variable>(&mut self, key: Key) -> Result<&mut V, FactorError> {
        let v = self
            .map
            .get_mut(&key)
            .ok_or(FactorError::MissingVariable(key))?;
        let found = v.type_name();
        v.as_any_mut()
            .downcast_mut::<V>()
            .ok_or(FactorError::WrongType {
                key,
                expected: V::NAME,
                found,
            })
    }
    pub fn get_dyn(&self, key: Key) -> Option<&dyn DynVariable> {
        self.map.get(&key).map(|b| b.as_ref())
    }
    /// Tangent dimension of the variable at `key`.
    pub fn dim(&self, key: Key) -> Option<usize> {
        self.map.get(&key).map(|v| v.dim())
    }
    pub fn keys(&self) -> impl Iterator<Item = Key> + '_ {
        self.map.keys().copied()
    }
    pub fn iter(&self) -> impl Iterator<Item = (Key, &dyn DynVariable)> {
        self.map.iter().map(|(k, v)| (*k, v.as_ref()))
    }
    /// All variables of type `V`, in key order.
    pub fn iter_typed<V: Variable>(&self) -> impl Iterator<Item = (Key, &V)> {
        self.map
            .iter()
            .filter_map(|(k, v)| v.as_any().downcast_ref::<V>().map(|x| (*k, x)))
    }
    /// `x ⊕ δ` for one variable in place.
    pub fn retract_key(&mut self, key: Key, delta: &[f64]) -> Result<(), FactorError> {
        let v = self
            .map
            .get_mut(&key)
            .ok_or(FactorError::MissingVariable(key))?;
        if v.dim() != delta.len() {
            return Err(FactorError::DimensionMismatch {
                expected: v.dim(),
                got: delta.len(),
            });
        }
        v.retract_in_place(delta);
        Ok(())
    }
    /// `self[k] ← base[k] ⊕ δ_k` for each `(key, offset)` in `layout`, reusing this set's storage
    /// (no allocation when `self` already holds the same variables as `base`).
    pub fn assign_retracted(
        &mut self,
        base: &Values,
        layout: impl IntoIterator<Item = (Key, usize)>,
        delta: &[f64],
    ) -> Result<(), FactorError> {
        for (key, off) in layout {
            let b = base
                .map
                .get(&key)
                .ok_or(FactorError::MissingVariable(key))?;
            let d = b.dim();
            let slice = delta
                .get(off..off + d)
                .ok_or(FactorError::DimensionMismatch {
                    expected: off + d,
                    got: delta.len(),
                })?;
            let done = match self.map.get_mut(&key) {
                Some(v) => v.assign_retracted(b.as_ref(), slice),
                None => false,
            };
            if !done {
                let mut v = b.clone_box();
                v.retract_in_place(slice);
                self.map.insert(key, v);
            }
        }
        Ok(())
    }
    /// Retract many variables: `delta[offset..offset + dim]` for each `(key, offset)`.
    pub fn retract_slices(
        &mut self,
        layout: impl IntoIterator<Item = (Key, usize)>,
        delta: &[f64],
    ) -> Result<(), FactorError> {
        for (key, off) in layout {
            let v = self
                .map
                .get_mut(&key)
                .ok_or(FactorError::MissingVariable(key))?;
            let d = v.dim();
            let slice = delta
                .get(off..off + d)
                .ok_or(FactorError::DimensionMismatch {
                    expected: off + d,
                    got: delta.len(),
                })?;
            v.retract_in_place(slice);
        }
        Ok(())
    }
}
