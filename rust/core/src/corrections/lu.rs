//! Sparse LU by faer (supernodal, COLAMD column order, partial pivoting by rows): the
//! non-symmetric nodal Laplacian K_II of the local corrections (docs/theory.md §10), for
//! its comparison with SuperLU and the Krylov solves (benchmarks/bench_local.py).

use faer::linalg::solvers::SolveCore;
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut};

use crate::error::{check_finite, CoreError, Result};

fn invalid(argument: &'static str, message: String) -> CoreError {
    CoreError::InvalidArgument { argument, message }
}

/// The LU factors of a square sparse matrix given by its CSC arrays.
pub struct SparseLu {
    lu: Lu<usize, f64>,
    n: usize,
}

impl SparseLu {
    /// Factors the n × n matrix with column `c` holding rows `indices[offsets[c]..]`.
    pub fn factor(offsets: &[usize], indices: &[u32], values: &[f64]) -> Result<Self> {
        let n = offsets.len().saturating_sub(1);
        if offsets.first() != Some(&0) || offsets[n] != indices.len() {
            return Err(invalid(
                "offsets",
                format!("must run from 0 to nnz = {}", indices.len()),
            ));
        }
        if values.len() != indices.len() {
            return Err(invalid(
                "values",
                format!("expected {} values, got {}", indices.len(), values.len()),
            ));
        }
        check_finite("values", values, 1)?;
        let rows: Vec<usize> = indices.iter().map(|&r| r as usize).collect();
        if let Some(k) = rows.iter().position(|&r| r >= n) {
            return Err(invalid(
                "indices",
                format!("entry {k} names row {}, beyond {n}", rows[k]),
            ));
        }
        let symbolic = SymbolicSparseColMatRef::new_unsorted_checked(n, n, offsets, None, &rows);
        let matrix = SparseColMatRef::new(symbolic, values);
        let pattern = SymbolicLu::try_new(symbolic)
            .map_err(|e| invalid("matrix", format!("no symbolic LU: {e:?}")))?;
        let lu = Lu::try_new_with_symbolic(pattern, matrix)
            .map_err(|e| invalid("matrix", format!("the LU factorisation failed: {e:?}")))?;
        Ok(Self { lu, n })
    }

    /// Order of the matrix.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Solves A X = B in place, `rhs` the k columns of B one after the other.
    pub fn solve(&self, rhs: &mut [f64]) -> Result<()> {
        if self.n == 0 || !rhs.len().is_multiple_of(self.n) {
            return Err(invalid(
                "rhs",
                format!(
                    "{} values do not make whole columns of {}",
                    rhs.len(),
                    self.n
                ),
            ));
        }
        check_finite("rhs", rhs, 1)?;
        let k = rhs.len() / self.n;
        let columns = MatMut::from_column_major_slice_mut(rhs, self.n, k);
        self.lu.solve_in_place_with_conj(Conj::No, columns);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_non_symmetric_system() {
        // [[4, 1, 0], [2, 5, 1], [0, 3, 6]] in CSC
        let offsets = [0, 2, 5, 7];
        let indices = [0, 1, 0, 1, 2, 1, 2];
        let values = [4.0, 2.0, 1.0, 5.0, 3.0, 1.0, 6.0];
        let lu = SparseLu::factor(&offsets, &indices, &values).unwrap();
        let x = [1.0, -2.0, 0.5];
        let mut b = vec![
            4.0 * x[0] + x[1],
            2.0 * x[0] + 5.0 * x[1] + x[2],
            3.0 * x[1] + 6.0 * x[2],
        ];
        lu.solve(&mut b).unwrap();
        for (got, want) in b.iter().zip(x) {
            assert!((got - want).abs() < 1e-14, "{got} vs {want}");
        }
    }
}
