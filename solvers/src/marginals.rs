//! Marginal covariances from the information matrix at a solution.
//!
//! At the optimum the Gauss-Newton information `H = JᵀJ` approximates the inverse covariance of the
//! estimate. The marginal covariance of a set of variables `S` is the `S × S` block of `H⁻¹`; it is
//! obtained from the sparse factorisation by solving `H X = E_S` for the columns of `S` only
//! (`E_S` the matching identity columns), never forming `H⁻¹`.

use crate::{LinearSystem, Ordering, SolverError};
use flatsam_factors::{FactorGraph, Key, Values};
use nalgebra::DMatrix;
use std::collections::BTreeSet;

/// Marginal covariances of the variables of a graph at one linearisation point, from one sparse
/// factorisation of `H` (see the module docs).
pub struct Marginals {
    system: LinearSystem,
}

impl Marginals {
    /// Linearise `graph` at `values` and factorise, with `fixed` variables held constant (a fixed
    /// variable has no covariance; hold the gauge this way or by a prior).
    pub fn new(
        graph: &FactorGraph,
        values: &Values,
        fixed: &BTreeSet<Key>,
    ) -> Result<Self, SolverError> {
        let mut system = LinearSystem::new(graph, values, fixed, &Ordering::Auto, 1)?;
        system.linearize(graph, values)?;
        system.factorize(0.0)?;
        Ok(Marginals { system })
    }
    /// The covariance of one variable (`dim × dim`).
    pub fn marginal_covariance(&mut self, key: Key) -> Result<DMatrix<f64>, SolverError> {
        self.joint_marginal_covariance(&[key])
    }
    /// The joint covariance of several variables, blocks in the order given.
    pub fn joint_marginal_covariance(&mut self, keys: &[Key]) -> Result<DMatrix<f64>, SolverError> {
        let layout = self.system.layout();
        let mut cols = Vec::new();
        for &k in keys {
            let b = layout.block(k).ok_or(SolverError::NotEstimated(k))?;
            let o = layout.offsets()[b];
            cols.extend(o..o + layout.dims()[b]);
        }
        let n = layout.dim();
        let mut out = DMatrix::zeros(cols.len(), cols.len());
        let mut rhs = vec![0.0; n];
        for (j, &c) in cols.iter().enumerate() {
            rhs.iter_mut().for_each(|v| *v = 0.0);
            rhs[c] = 1.0;
            self.system.solve_in_place(&mut rhs);
            for (i, &r) in cols.iter().enumerate() {
                out[(i, j)] = rhs[r];
            }
        }
        // exact symmetry
        Ok((&out + out.transpose()) * 0.5)
    }
    /// The information matrix of the joint marginal, `Σ_S⁻¹`.
    pub fn joint_marginal_information(
        &mut self,
        keys: &[Key],
    ) -> Result<DMatrix<f64>, SolverError> {
        let c = self.joint_marginal_covariance(keys)?;
        c.try_inverse()
            .ok_or_else(|| SolverError::Factorization("marginal covariance is singular".into()))
    }
}
