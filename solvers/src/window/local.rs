//! What the window keeps to itself (local variables and factors), what it gives the global graph
//! alone, and the variables the caller retires.
//!
//! A local variable is a landmark the global graph never sees: its factors are local too, and it
//! leaves the window at the first of
//! - the update after [`Window::retire`] names it;
//! - the update at which a state it shares a factor with leaves.
//!
//! Either way it is marginalised with the factors touching it, so what it told about the states
//! stays in the window's prior (the Schur complement), and its value is dropped: nothing outside
//! the window reads it. Marginalising a block of variables that share no factor with one another
//! (a scan's readings, each tied to poses only) costs a few flops per variable: the Schur
//! complement inverts each such variable's own block ([`super::marginalize`]).

use super::{Entry, Window, WindowError};
use flatsam_factors::{Factor, Key, Variable};
use std::sync::Arc;

impl Window {
    /// Add a variable the window keeps to itself (see the module notes): only local factors may
    /// touch it, and it is never in the global graph nor in [`Window::estimate`].
    pub fn add_local_variable<V: Variable>(
        &mut self,
        key: Key,
        value: V,
    ) -> Result<(), WindowError> {
        self.add_landmark(key, value)?;
        self.local.insert(key);
        Ok(())
    }

    /// Add a factor the window alone holds. Every variable it touches must be active;
    /// `Err(NotActive)` names the first that is not.
    pub fn add_local_factor(&mut self, factor: impl Factor + 'static) -> Result<(), WindowError> {
        self.add_local_shared(Arc::new(factor))
    }
    /// [`Window::add_local_factor`] for a boxed factor.
    pub fn add_local_boxed_factor(&mut self, factor: Box<dyn Factor>) -> Result<(), WindowError> {
        self.add_local_shared(Arc::from(factor))
    }
    fn add_local_shared(&mut self, factor: Arc<dyn Factor>) -> Result<(), WindowError> {
        if let Some(&k) = factor.keys().iter().find(|k| !self.values.contains(**k)) {
            return Err(if self.left.contains(&k) {
                WindowError::NotActive(k)
            } else {
                WindowError::UnknownVariable(k)
            });
        }
        self.insert_entry(Entry { factor, late: None });
        self.stats.local_factors += 1;
        Ok(())
    }

    /// Add a factor to the global graph alone: the window does not see it (its information on the
    /// active variables reaches the window through the next applied global solve). It counts as
    /// late, and so schedules a global solve, when it touches a variable that has left.
    pub fn add_global_factor(&mut self, factor: impl Factor + 'static) -> Result<(), WindowError> {
        let (late, _) = self.global_keys(factor.keys())?;
        self.global.factors.push(Arc::new(factor));
        if late {
            self.global.pending += 1;
            self.global.late += 1;
        }
        self.stats.global_only_factors += 1;
        Ok(())
    }

    /// Marginalise these local variables at the next update (those already gone are skipped).
    /// `Err(InvalidParameter)` on a variable that is not local.
    pub fn retire(&mut self, keys: impl IntoIterator<Item = Key>) -> Result<(), WindowError> {
        for k in keys {
            if !self.local.contains(&k) {
                return Err(WindowError::InvalidParameter(format!(
                    "only a local variable can be retired, and {k} is not"
                )));
            }
            if self.values.contains(k) {
                self.retired.insert(k);
            }
        }
        Ok(())
    }

    /// Whether `key` was added as a local variable (active or not).
    pub fn is_local(&self, key: Key) -> bool {
        self.local.contains(&key)
    }
}
