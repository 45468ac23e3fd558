//! Values: the current estimate of every variable, by key.

use crate::{DynVariable, FactorError, Key, Variable};

/// A typed map from [`Key`] to variable, iterated in key order (deterministic).
///
/// Storage is a key-sorted array searched by bisection: lookups, the operation every factor
/// evaluation performs, touch a compact key array rather than a tree. Inserting keys in increasing
/// order appends in O(1); an insertion elsewhere shifts the tail, so bulk-load unordered variables
/// with [`Values::extend`], which sorts once.
#[derive(Clone, Debug, Default)]
pub struct Values {
    keys: Vec<Key>,
    vars: Vec<Box<dyn DynVariable>>,
}

impl Values {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }
    /// Number of variables.
    pub fn len(&self) -> usize {
        self.keys.len()
    }
    /// Whether there are no variables.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }
    #[inline]
    fn find(&self, key: Key) -> Result<usize, usize> {
        // a run of consecutive keys (x0, x1, … as graph files number poses) is found at once:
        // the key's distance from the first key is its position
        if let Some(first) = self.keys.first() {
            let guess = key.0.wrapping_sub(first.0);
            if guess < self.keys.len() as u64 && self.keys[guess as usize] == key {
                return Ok(guess as usize);
            }
        }
        match self.keys.last() {
            Some(last) if *last < key => Err(self.keys.len()),
            None => Err(0),
            _ => self.keys.binary_search(&key),
        }
    }
    /// Insert a new variable; an error if the key is taken.
    pub fn insert<V: Variable>(&mut self, key: Key, v: V) -> Result<(), FactorError> {
        self.insert_boxed(key, Box::new(v))
    }
    /// [`Values::insert`] for a boxed variable of any type.
    pub fn insert_boxed(&mut self, key: Key, v: Box<dyn DynVariable>) -> Result<(), FactorError> {
        match self.find(key) {
            Ok(_) => Err(FactorError::DuplicateVariable(key)),
            Err(i) => {
                self.keys.insert(i, key);
                self.vars.insert(i, v);
                Ok(())
            }
        }
    }
    /// Insert or replace.
    pub fn set<V: Variable>(&mut self, key: Key, v: V) {
        self.set_boxed(key, Box::new(v));
    }
    /// [`Values::set`] for a boxed variable of any type.
    pub fn set_boxed(&mut self, key: Key, v: Box<dyn DynVariable>) {
        match self.find(key) {
            Ok(i) => self.vars[i] = v,
            Err(i) => {
                self.keys.insert(i, key);
                self.vars.insert(i, v);
            }
        }
    }
    /// Insert or replace many variables at once, in any order (the last of repeated keys wins).
    pub fn extend(&mut self, items: impl IntoIterator<Item = (Key, Box<dyn DynVariable>)>) {
        let mut all: Vec<(Key, Box<dyn DynVariable>)> =
            self.keys.drain(..).zip(self.vars.drain(..)).collect();
        all.extend(items);
        // stable: among equal keys the later one comes last
        all.sort_by_key(|(k, _)| *k);
        for (k, v) in all {
            if self.keys.last() == Some(&k) {
                *self.vars.last_mut().expect("parallel arrays") = v;
            } else {
                self.keys.push(k);
                self.vars.push(v);
            }
        }
    }
    /// Remove the variable at `key` and return it, if present.
    pub fn remove(&mut self, key: Key) -> Option<Box<dyn DynVariable>> {
        let i = self.find(key).ok()?;
        self.keys.remove(i);
        Some(self.vars.remove(i))
    }
    /// Whether a variable is stored at `key`.
    pub fn contains(&self, key: Key) -> bool {
        self.find(key).is_ok()
    }
    /// The variable at `key` as a `V`.
    #[inline]
    pub fn get<V: Variable>(&self, key: Key) -> Result<&V, FactorError> {
        let v = self.get_dyn(key).ok_or(FactorError::MissingVariable(key))?;
        v.as_any()
            .downcast_ref::<V>()
            .ok_or(FactorError::WrongType {
                key,
                expected: V::NAME,
                found: v.type_name(),
            })
    }
    /// The variable at `key` as a mutable `V`.
    pub fn get_mut<V: Variable>(&mut self, key: Key) -> Result<&mut V, FactorError> {
        let i = self
            .find(key)
            .map_err(|_| FactorError::MissingVariable(key))?;
        let v = &mut self.vars[i];
        let found = v.type_name();
        v.as_any_mut()
            .downcast_mut::<V>()
            .ok_or(FactorError::WrongType {
                key,
                expected: V::NAME,
                found,
            })
    }
    /// The variable at `key`, of whatever type; `None` if absent.
    #[inline]
    pub fn get_dyn(&self, key: Key) -> Option<&dyn DynVariable> {
        self.find(key).ok().map(|i| self.vars[i].as_ref())
    }
    /// Tangent dimension of the variable at `key`.
    pub fn dim(&self, key: Key) -> Option<usize> {
        self.get_dyn(key).map(|v| v.dim())
    }
    /// The keys, in increasing order.
    pub fn keys(&self) -> impl Iterator<Item = Key> + '_ {
        self.keys.iter().copied()
    }
    /// `(key, variable)` pairs, in key order.
    pub fn iter(&self) -> impl Iterator<Item = (Key, &dyn DynVariable)> {
        self.keys
            .iter()
            .copied()
            .zip(self.vars.iter().map(|v| v.as_ref()))
    }
    /// All variables of type `V`, in key order.
    pub fn iter_typed<V: Variable>(&self) -> impl Iterator<Item = (Key, &V)> {
        self.iter()
            .filter_map(|(k, v)| v.as_any().downcast_ref::<V>().map(|x| (k, x)))
    }
    fn slot_mut(&mut self, key: Key) -> Result<&mut Box<dyn DynVariable>, FactorError> {
        let i = self
            .find(key)
            .map_err(|_| FactorError::MissingVariable(key))?;
        Ok(&mut self.vars[i])
    }
    /// `x ⊕ δ` for one variable in place.
    pub fn retract_key(&mut self, key: Key, delta: &[f64]) -> Result<(), FactorError> {
        let v = self.slot_mut(key)?;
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
            let b = base.get_dyn(key).ok_or(FactorError::MissingVariable(key))?;
            let slice = tangent_slice(delta, off, b.dim())?;
            let done = match self.find(key) {
                Ok(i) => self.vars[i].assign_retracted(b, slice),
                Err(_) => false,
            };
            if !done {
                let mut v = b.clone_box();
                v.retract_in_place(slice);
                self.set_boxed(key, v);
            }
        }
        Ok(())
    }
    /// `self[k] ← base[k]` for each key: in place when `self` already holds a value of the same
    /// type (no allocation), otherwise replaced or inserted.
    pub fn assign_copies(
        &mut self,
        base: &Values,
        keys: impl IntoIterator<Item = Key>,
    ) -> Result<(), FactorError> {
        for key in keys {
            let b = base.get_dyn(key).ok_or(FactorError::MissingVariable(key))?;
            let done = match self.find(key) {
                Ok(i) => self.vars[i].assign_from(b),
                Err(_) => false,
            };
            if !done {
                self.set_boxed(key, b.clone_box());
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
            let v = self.slot_mut(key)?;
            let slice = tangent_slice(delta, off, v.dim())?;
            v.retract_in_place(slice);
        }
        Ok(())
    }
}

/// `delta[off..off + dim]`, or an error naming the length needed.
fn tangent_slice(delta: &[f64], off: usize, dim: usize) -> Result<&[f64], FactorError> {
    delta
        .get(off..off + dim)
        .ok_or(FactorError::DimensionMismatch {
            expected: off + dim,
            got: delta.len(),
        })
}
