//! Sparse symmetric positive definite systems by supernodal Cholesky (faer): the
//! correction system M Mᵀ y = r (theory §6) and any other SPD matrix the Python side hands
//! over.
//!
//! A = P⁻¹ L Lᵀ P⁻ᵀ with P an approximate-minimum-degree ordering (faer's), a nested
//! dissection by METIS ([`metis_order`]) or a given one; L lower triangular; the
//! factorisation reads the upper triangle of A only. Supernodal Cholesky keeps the dense
//! fronts of the nested fill in BLAS-3 blocks; a nested dissection gives the larger
//! systems far less fill than the minimum degree (the figures are in
//! benchmarks/README.md).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltError as DenseLltError;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use crate::error::{check_finite, CoreError, Result};

/// The elimination order of a factorisation.
#[derive(Clone, Copy, Debug)]
pub enum Ordering<'a> {
    /// faer's approximate minimum degree.
    Amd,
    /// A nested dissection of A's graph by METIS ([`metis_order`]).
    Metis,
    /// Row `order[k]` of A eliminated k-th (a permutation of 0..n).
    Given(&'a [usize]),
}

/// The inverse of the permutation `order` of 0..n, or an error naming what is wrong.
fn inverse_permutation(order: &[usize], n: usize) -> Result<Vec<usize>> {
    if order.len() != n {
        return Err(invalid(
            "ordering",
            format!(
                "expected a permutation of {n} rows, got {} entries",
                order.len()
            ),
        ));
    }
    let mut inverse = vec![usize::MAX; n];
    for (k, &row) in order.iter().enumerate() {
        if row >= n || inverse[row] != usize::MAX {
            return Err(invalid(
                "ordering",
                format!("entry {k} ({row}) is out of range or repeated: not a permutation"),
            ));
        }
        inverse[row] = k;
    }
    Ok(inverse)
}

/// The elimination order of a nested dissection of A's graph by METIS (`METIS_NodeND`,
/// default options): `order[k]` is the row eliminated k-th. The graph is the pattern of A
/// made symmetric, without the diagonal; `offsets`/`indices` as in [`Cholesky::factor`].
pub fn metis_order(offsets: &[usize], indices: &[u32]) -> Result<Vec<usize>> {
    let n = offsets.len().saturating_sub(1);
    if n == 0 {
        return Ok(Vec::new());
    }
    let too_large = || {
        invalid(
            "matrix",
            "too many entries for METIS's 32-bit indices".into(),
        )
    };
    // both directions of every off-diagonal entry, by counting, then sorted and deduplicated
    // row by row (a full symmetric pattern gives every edge twice)
    let mut degree = vec![0usize; n + 1];
    for column in 0..n {
        for &row in &indices[offsets[column]..offsets[column + 1]] {
            if row as usize != column {
                degree[column + 1] += 1;
                degree[row as usize + 1] += 1;
            }
        }
    }
    for v in 0..n {
        degree[v + 1] += degree[v];
    }
    let mut fill = degree.clone();
    let mut edges: Vec<metis_sys::idx_t> = vec![0; degree[n]];
    for column in 0..n {
        for &row in &indices[offsets[column]..offsets[column + 1]] {
            let row = row as usize;
            if row != column {
                edges[fill[column]] = row as metis_sys::idx_t;
                fill[column] += 1;
                edges[fill[row]] = column as metis_sys::idx_t;
                fill[row] += 1;
            }
        }
    }
    drop(fill);
    let mut xadj: Vec<metis_sys::idx_t> = Vec::with_capacity(n + 1);
    xadj.push(0);
    let mut kept = 0usize;
    for v in 0..n {
        let (lo, hi) = (degree[v], degree[v + 1]);
        edges[lo..hi].sort_unstable();
        let mut last = -1;
        for k in lo..hi {
            let e = edges[k];
            if e != last {
                edges[kept] = e;
                kept += 1;
                last = e;
            }
        }
        xadj.push(metis_sys::idx_t::try_from(kept).map_err(|_| too_large())?);
    }
    edges.truncate(kept);
    let mut adjncy = edges;
    let mut nvtxs = metis_sys::idx_t::try_from(n).map_err(|_| too_large())?;
    let mut options = [0 as metis_sys::idx_t; metis_sys::METIS_NOPTIONS as usize];
    let mut perm = vec![0 as metis_sys::idx_t; n];
    let mut iperm = vec![0 as metis_sys::idx_t; n];
    // SAFETY: every pointer is to a live buffer of the length METIS reads or writes (n + 1
    // offsets, xadj[n] neighbours, METIS_NOPTIONS options, n entries of perm and iperm);
    // vwgt may be null (unit weights)
    let status = unsafe {
        metis_sys::METIS_SetDefaultOptions(options.as_mut_ptr());
        metis_sys::METIS_NodeND(
            &mut nvtxs,
            xadj.as_mut_ptr(),
            adjncy.as_mut_ptr(),
            std::ptr::null_mut(),
            options.as_mut_ptr(),
            perm.as_mut_ptr(),
            iperm.as_mut_ptr(),
        )
    };
    if status != metis_sys::rstatus_et_METIS_OK {
        return Err(invalid(
            "matrix",
            format!("METIS could not order the matrix's graph (status {status})"),
        ));
    }
    Ok(perm.into_iter().map(|k| k as usize).collect())
}

/// The Cholesky factor of a sparse SPD matrix, ready to solve.
pub struct Cholesky {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
}

fn invalid(argument: &'static str, message: String) -> CoreError {
    CoreError::InvalidArgument { argument, message }
}

/// Checks a square CSC (or, A being symmetric, CSR) pattern: `offsets` (n + 1,
/// nondecreasing from 0 to nnz), `indices` (nnz, below n, strictly increasing within a
/// column), `values` (nnz, finite).
fn check_pattern(offsets: &[usize], indices: &[u32], values: &[f64]) -> Result<usize> {
    let Some(n) = offsets.len().checked_sub(1) else {
        return Err(invalid("offsets", "must hold n + 1 ≥ 1 entries".into()));
    };
    if offsets[0] != 0 || offsets[n] != indices.len() {
        return Err(invalid(
            "offsets",
            format!(
                "must run from 0 to nnz = {} (got {} .. {})",
                indices.len(),
                offsets[0],
                offsets[n]
            ),
        ));
    }
    if values.len() != indices.len() {
        return Err(invalid(
            "values",
            format!(
                "expected {} values (one per index), got {}",
                indices.len(),
                values.len()
            ),
        ));
    }
    for column in 0..n {
        let (lo, hi) = (offsets[column], offsets[column + 1]);
        if lo > hi || hi > indices.len() {
            return Err(invalid("offsets", format!("decrease at column {column}")));
        }
        let rows = &indices[lo..hi];
        if let Some(&row) = rows.iter().find(|&&r| r as usize >= n) {
            return Err(invalid(
                "indices",
                format!("row {row} of column {column} is not below n = {n}"),
            ));
        }
        if rows.windows(2).any(|w| w[0] >= w[1]) {
            return Err(invalid(
                "indices",
                format!("the rows of column {column} must be strictly increasing (sorted, no duplicates)"),
            ));
        }
    }
    check_finite("values", values, 1)?;
    Ok(n)
}

impl Cholesky {
    /// Factors the symmetric matrix A (n × n) given by its columns: the rows of column j
    /// are `indices[offsets[j]..offsets[j + 1]]`, their entries `values[..]` (a CSR of a
    /// symmetric matrix is its CSC). Entries below the diagonal are ignored. A matrix
    /// that is not numerically positive definite is an error naming the row of the first
    /// pivot ≤ 0 (in the order of A).
    pub fn factor(offsets: &[usize], indices: &[u32], values: &[f64]) -> Result<Self> {
        Self::factor_ordered(offsets, indices, values, Ordering::Amd)
    }

    /// [`Cholesky::factor`] with the elimination order `ordering` in place of AMD's.
    pub fn factor_ordered(
        offsets: &[usize],
        indices: &[u32],
        values: &[f64],
        ordering: Ordering<'_>,
    ) -> Result<Self> {
        let n = check_pattern(offsets, indices, values)?;
        let nested;
        let order = match ordering {
            Ordering::Amd => None,
            Ordering::Metis => {
                nested = metis_order(offsets, indices)?;
                Some(&nested[..])
            }
            Ordering::Given(order) => Some(order),
        };
        let inverse = match order {
            Some(order) => Some(inverse_permutation(order, n)?),
            None => None,
        };
        let ordering = match (order, &inverse) {
            (Some(order), Some(inverse)) => {
                SymmetricOrdering::Custom(PermRef::new_checked(order, inverse, n))
            }
            _ => SymmetricOrdering::Amd,
        };
        let rows: Vec<usize> = indices.iter().map(|&r| r as usize).collect();
        let pattern = SymbolicSparseColMatRef::new_unsorted_checked(n, n, offsets, None, &rows);
        let out_of_memory = |what: &str| {
            invalid(
                "matrix",
                format!("the Cholesky factor does not fit in memory ({what})"),
            )
        };
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Upper,
            ordering,
            CholeskySymbolicParams::default(),
        )
        .map_err(|_| out_of_memory("symbolic analysis"))?;
        let mut factor = Vec::new();
        factor
            .try_reserve_exact(symbolic.len_val())
            .map_err(|_| out_of_memory(&format!("{} entries", symbolic.len_val())))?;
        factor.resize(symbolic.len_val(), 0.0);
        let par = Par::rayon(0);
        let mut scratch = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|_| out_of_memory("workspace"))?;
        let result = symbolic.factorize_numeric_llt(
            &mut factor,
            SparseColMatRef::new(pattern, values),
            Side::Upper,
            Default::default(),
            par,
            MemStack::new(&mut scratch),
            Default::default(),
        );
        if let Err(DenseLltError::NonPositivePivot { index }) = result {
            // faer counts the failed pivot from 1 in its simplicial factorisation and
            // from 0 in its supernodal one (0.24.4)
            let index = match symbolic.raw() {
                SymbolicCholeskyRaw::Simplicial(_) => index.saturating_sub(1),
                SymbolicCholeskyRaw::Supernodal(_) => index,
            };
            // the factorisation runs on P A Pᵀ (inv[old] = new): pivot `index` is row
            // fwd[index] of A
            let row = symbolic.perm().map_or(index, |p| p.arrays().0[index]);
            return Err(CoreError::DegenerateNodes {
                operator: "Cholesky factorisation",
                nodes: vec![row],
                first: row,
                detail: "the matrix is not numerically positive definite (pivot ≤ 0 at this row)"
                    .into(),
            });
        }
        Ok(Self {
            symbolic,
            values: factor,
        })
    }

    /// Order of A.
    pub fn n(&self) -> usize {
        self.symbolic.nrows()
    }

    /// Entries stored for L (its nonzeros, supernodal blocks included).
    pub fn factor_entries(&self) -> usize {
        self.values.len()
    }

    /// Solves A X = B in place: `rhs` holds the k columns of B one after the other
    /// (column-major n × k).
    pub fn solve(&self, rhs: &mut [f64]) -> Result<()> {
        let n = self.n();
        if n == 0 {
            return if rhs.is_empty() {
                Ok(())
            } else {
                Err(invalid(
                    "rhs",
                    format!("expected 0 values, got {}", rhs.len()),
                ))
            };
        }
        if !rhs.len().is_multiple_of(n) {
            return Err(invalid(
                "rhs",
                format!("{} values do not make whole columns of {n}", rhs.len()),
            ));
        }
        check_finite("rhs", rhs, 1)?;
        let k = rhs.len() / n;
        let par = Par::rayon(0);
        let mut scratch =
            MemBuffer::try_new(self.symbolic.solve_in_place_scratch::<f64>(k, par))
                .map_err(|_| invalid("rhs", "no memory for the solve's workspace".into()))?;
        LltRef::new(&self.symbolic, &self.values).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, n, k),
            par,
            MemStack::new(&mut scratch),
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Lcg;

    /// A random sparse SPD matrix (diagonally dominant), as full CSR.
    fn random_spd(n: usize, rng: &mut Lcg) -> (Vec<usize>, Vec<u32>, Vec<f64>, Vec<Vec<f64>>) {
        let mut dense = vec![vec![0.0; n]; n];
        for i in 0..n {
            for _ in 0..3 {
                let j = (rng.uniform() * n as f64) as usize % n;
                if j != i {
                    let a = rng.uniform() - 0.5;
                    dense[i][j] += a;
                    dense[j][i] += a;
                }
            }
        }
        for i in 0..n {
            dense[i][i] = 1.0 + dense[i].iter().map(|a| a.abs()).sum::<f64>();
        }
        let (mut offsets, mut indices, mut values) = (vec![0], Vec::new(), Vec::new());
        for row in &dense {
            for (j, &a) in row.iter().enumerate() {
                if a != 0.0 {
                    indices.push(j as u32);
                    values.push(a);
                }
            }
            offsets.push(indices.len());
        }
        (offsets, indices, values, dense)
    }

    #[test]
    fn solves_against_the_dense_product() {
        let mut rng = Lcg::new(11);
        let n = 300;
        let (offsets, indices, values, dense) = random_spd(n, &mut rng);
        let chol = Cholesky::factor(&offsets, &indices, &values).unwrap();
        let want: Vec<f64> = (0..2 * n).map(|_| rng.uniform() - 0.5).collect();
        // B = A X for the two columns of X
        let mut rhs: Vec<f64> = (0..2)
            .flat_map(|c| {
                let x = &want[c * n..(c + 1) * n];
                dense
                    .iter()
                    .map(move |row| row.iter().zip(x).map(|(a, b)| a * b).sum::<f64>())
            })
            .collect();
        chol.solve(&mut rhs).unwrap();
        let err = rhs
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "max error {err}");
    }

    /// A given elimination order (reversed, and the identity) solves the same system as
    /// AMD's to rounding; an ordering that is not a permutation is refused.
    #[test]
    fn a_given_ordering_solves_the_same_system() {
        let mut rng = Lcg::new(5);
        let n = 200;
        let (offsets, indices, values, _) = random_spd(n, &mut rng);
        let rhs: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
        let solve = |ordering: Ordering<'_>| {
            let chol = Cholesky::factor_ordered(&offsets, &indices, &values, ordering).unwrap();
            let mut x = rhs.clone();
            chol.solve(&mut x).unwrap();
            x
        };
        let amd = solve(Ordering::Amd);
        let reversed: Vec<usize> = (0..n).rev().collect();
        let identity: Vec<usize> = (0..n).collect();
        for x in [
            solve(Ordering::Given(&reversed)),
            solve(Ordering::Given(&identity)),
        ] {
            let err = x
                .iter()
                .zip(&amd)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-12, "max difference {err}");
        }
        let mut repeated = identity.clone();
        repeated[3] = 2;
        for bad in [&repeated[..], &identity[..n - 1]] {
            let result =
                Cholesky::factor_ordered(&offsets, &indices, &values, Ordering::Given(bad));
            assert!(matches!(
                result,
                Err(CoreError::InvalidArgument {
                    argument: "ordering",
                    ..
                })
            ));
        }
    }

    /// METIS's order is a permutation and solves the same system; on a 2D grid Laplacian
    /// it fills less than AMD.
    #[test]
    fn metis_orders_solve_the_same_system_with_less_fill_on_a_grid() {
        let side = 60;
        let n = side * side;
        let mut offsets = vec![0usize];
        let mut indices = Vec::new();
        let mut values = Vec::new();
        for r in 0..side {
            for c in 0..side {
                let mut row: Vec<(u32, f64)> = vec![((r * side + c) as u32, 4.5)];
                for (dr, dc) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if (0..side as i64).contains(&rr) && (0..side as i64).contains(&cc) {
                        row.push(((rr as usize * side + cc as usize) as u32, -1.0));
                    }
                }
                row.sort_by_key(|e| e.0);
                indices.extend(row.iter().map(|e| e.0));
                values.extend(row.iter().map(|e| e.1));
                offsets.push(indices.len());
            }
        }
        let order = metis_order(&offsets, &indices).unwrap();
        let mut seen = vec![false; n];
        order.iter().for_each(|&k| seen[k] = true);
        assert!(seen.iter().all(|&s| s));
        let amd = Cholesky::factor(&offsets, &indices, &values).unwrap();
        let nd = Cholesky::factor_ordered(&offsets, &indices, &values, Ordering::Metis).unwrap();
        assert!(nd.factor_entries() < amd.factor_entries());
        let rhs: Vec<f64> = (0..n).map(|i| (i % 7) as f64 - 3.0).collect();
        let (mut x, mut y) = (rhs.clone(), rhs.clone());
        amd.solve(&mut x).unwrap();
        nd.solve(&mut y).unwrap();
        let err = x
            .iter()
            .zip(&y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-10, "max difference {err}");
    }

    /// The row named when A is not positive definite: the negative diagonal entry of a
    /// diagonal matrix (faer's simplicial path), a row of the negative definite block of
    /// a block-diagonal matrix of dense blocks (its supernodal path).
    #[test]
    fn names_the_row_that_is_not_positive_definite() {
        let n = 50;
        let offsets: Vec<usize> = (0..=n).collect();
        let indices: Vec<u32> = (0..n as u32).collect();
        let values: Vec<f64> = (0..n).map(|i| if i == 37 { -1.0 } else { 2.0 }).collect();
        let symbolic = |offsets: &[usize], indices: &[u32]| {
            let rows: Vec<usize> = indices.iter().map(|&r| r as usize).collect();
            let pattern = SymbolicSparseColMatRef::new_checked(
                offsets.len() - 1,
                offsets.len() - 1,
                offsets,
                None,
                &rows,
            );
            let s = factorize_symbolic_cholesky(
                pattern,
                Side::Upper,
                SymmetricOrdering::Amd,
                CholeskySymbolicParams::default(),
            )
            .unwrap();
            matches!(s.raw(), SymbolicCholeskyRaw::Supernodal(_))
        };
        assert!(!symbolic(&offsets, &indices));
        match Cholesky::factor(&offsets, &indices, &values) {
            Err(CoreError::DegenerateNodes { nodes, .. }) => assert_eq!(nodes, vec![37]),
            other => panic!("expected DegenerateNodes, got {:?}", other.map(|_| ())),
        }
        // 8 dense blocks of 150 rows, the sixth negative definite
        let (blocks, size) = (8, 150);
        let (mut offsets, mut indices, mut values) = (vec![0], Vec::new(), Vec::new());
        for b in 0..blocks {
            let sign = if b == 5 { -1.0 } else { 1.0 };
            for i in 0..size {
                for j in 0..size {
                    indices.push((b * size + j) as u32);
                    values.push(sign * if i == j { size as f64 } else { 0.5 });
                }
                offsets.push(indices.len());
            }
        }
        assert!(symbolic(&offsets, &indices));
        match Cholesky::factor(&offsets, &indices, &values) {
            Err(CoreError::DegenerateNodes { nodes, .. }) => {
                assert_eq!(nodes.len(), 1);
                assert!((5 * size..6 * size).contains(&nodes[0]), "row {}", nodes[0]);
            }
            other => panic!("expected DegenerateNodes, got {:?}", other.map(|_| ())),
        }
    }

    #[test]
    fn rejects_malformed_patterns() {
        let bad = [
            (vec![0, 1, 2], vec![0u32, 2], vec![1.0, 1.0]), // row 2 ≥ n
            (vec![0, 2, 2], vec![1u32, 0], vec![1.0, 1.0]), // unsorted
            (vec![0, 1, 3], vec![0u32, 1], vec![1.0, 1.0]), // nnz mismatch
            (vec![0, 1, 2], vec![0u32, 1], vec![1.0, f64::NAN]),
        ];
        for (offsets, indices, values) in bad {
            assert!(Cholesky::factor(&offsets, &indices, &values).is_err());
        }
    }
}
