//! Compressed sparse rows: the neighbour lists and every per-pair array aligned with them.

use rayon::prelude::*;

use crate::error::{CoreError, Result};

/// An owned CSR pattern: row i is `indices[offsets[i]..offsets[i + 1]]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Csr {
    pub offsets: Vec<usize>,
    pub indices: Vec<u32>,
}

/// A borrowed CSR pattern (for example the arrays of a numpy caller).
#[derive(Clone, Copy, Debug)]
pub struct CsrRef<'a> {
    pub offsets: &'a [usize],
    pub indices: &'a [u32],
}

impl Csr {
    /// Offsets (length N + 1, starting at 0) from row lengths.
    pub fn offsets_from_counts(counts: &[usize]) -> Vec<usize> {
        let mut offsets = Vec::with_capacity(counts.len() + 1);
        offsets.push(0);
        let mut total = 0;
        for &c in counts {
            total += c;
            offsets.push(total);
        }
        offsets
    }

    /// The matrix of rows built in consecutive chunks: each part holds its rows' lengths,
    /// columns and values, in row order.
    pub fn from_parts(parts: Vec<(Vec<usize>, Vec<u32>, Vec<f64>)>) -> (Self, Vec<f64>) {
        let counts: Vec<usize> = parts.iter().flat_map(|p| p.0.iter().copied()).collect();
        let offsets = Self::offsets_from_counts(&counts);
        let nnz = offsets[counts.len()];
        let mut indices = Vec::with_capacity(nnz);
        let mut values = Vec::with_capacity(nnz);
        for (_, c, v) in parts {
            indices.extend_from_slice(&c);
            values.extend_from_slice(&v);
        }
        (Self { offsets, indices }, values)
    }

    /// A CSR from explicit rows.
    pub fn from_rows(rows: &[Vec<u32>]) -> Self {
        let counts: Vec<usize> = rows.iter().map(Vec::len).collect();
        Self {
            offsets: Self::offsets_from_counts(&counts),
            indices: rows.concat(),
        }
    }

    /// Number of rows.
    pub fn n_rows(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Row i.
    pub fn row(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i]..self.offsets[i + 1]]
    }

    /// Length of row i.
    pub fn row_len(&self, i: usize) -> usize {
        self.offsets[i + 1] - self.offsets[i]
    }

    /// The borrowed view.
    pub fn view(&self) -> CsrRef<'_> {
        CsrRef {
            offsets: &self.offsets,
            indices: &self.indices,
        }
    }

    /// Calls `f(i, row_i)` for every row of `data` (`width` values per entry, aligned with
    /// `offsets`), in parallel over chunks of rows of about equal work.
    pub fn par_rows_mut<T: Send, F>(offsets: &[usize], data: &mut [T], width: usize, f: F)
    where
        F: Fn(usize, &mut [T]) + Sync,
    {
        let n = offsets.len() - 1;
        let nnz = offsets[n];
        let chunks = (rayon::current_num_threads() * 16).min(n.max(1));
        let mut bounds: Vec<usize> = (0..=chunks)
            .map(|c| offsets.partition_point(|&o| o < nnz * c / chunks).min(n))
            .collect();
        bounds[0] = 0;
        bounds[chunks] = n;
        bounds.dedup();
        let mut pieces = Vec::with_capacity(bounds.len());
        let mut rest = data;
        for w in bounds.windows(2) {
            let (head, tail) = rest.split_at_mut((offsets[w[1]] - offsets[w[0]]) * width);
            pieces.push((w[0], w[1], head));
            rest = tail;
        }
        pieces.into_par_iter().for_each(|(r0, r1, piece)| {
            let base = offsets[r0];
            for r in r0..r1 {
                f(
                    r,
                    &mut piece[(offsets[r] - base) * width..(offsets[r + 1] - base) * width],
                );
            }
        });
    }
}

impl<'a> CsrRef<'a> {
    /// Validates a borrowed pattern over `n` nodes: N + 1 non-decreasing offsets from 0
    /// to nnz, and every index below n.
    pub fn new(offsets: &'a [usize], indices: &'a [u32], n: usize) -> Result<Self> {
        let bad = |message: String| CoreError::InvalidArgument {
            argument: "neighbours",
            message,
        };
        if offsets.len() != n + 1 {
            return Err(bad(format!(
                "offsets has length {}, expected N + 1 = {}",
                offsets.len(),
                n + 1
            )));
        }
        if offsets[0] != 0 || offsets[n] != indices.len() {
            return Err(bad(format!(
                "offsets must run from 0 to nnz = {}, got {}..{}",
                indices.len(),
                offsets[0],
                offsets[n]
            )));
        }
        if let Some(i) = offsets.windows(2).position(|w| w[1] < w[0]) {
            return Err(bad(format!("offsets decrease at row {i}")));
        }
        if let Some(k) = indices.par_iter().position_first(|&j| j as usize >= n) {
            let row = offsets.partition_point(|&o| o <= k) - 1;
            return Err(bad(format!(
                "row {row} names node {}, but there are only {n} nodes",
                indices[k]
            )));
        }
        Ok(Self { offsets, indices })
    }

    /// Number of rows.
    pub fn n_rows(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Row i.
    #[inline]
    pub fn row(&self, i: usize) -> &'a [u32] {
        &self.indices[self.offsets[i]..self.offsets[i + 1]]
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.indices.len()
    }
}

/// CSR offsets (length n + 1, from 0) of rows of lengths `count(0..n)`, in parallel.
pub(crate) fn par_offsets(n: usize, count: impl Fn(usize) -> usize + Sync) -> Vec<usize> {
    const CHUNK: usize = 1 << 14;
    let sums: Vec<usize> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| (c * CHUNK..((c + 1) * CHUNK).min(n)).map(&count).sum())
        .collect();
    let mut offsets = vec![0usize; n + 1];
    let mut total = 0;
    let bases: Vec<usize> = sums
        .iter()
        .map(|&s| {
            total += s;
            total - s
        })
        .collect();
    offsets[1..]
        .par_chunks_mut(CHUNK)
        .zip(bases)
        .enumerate()
        .for_each(|(c, (dst, mut acc))| {
            for (i, d) in (c * CHUNK..).zip(dst) {
                acc += count(i);
                *d = acc;
            }
        });
    offsets
}
