//! Per-node arrays between the input order and a spatial order (a kd-tree's or a cell
//! grid's): gathers and scatters by a permutation, written in parallel, and the
//! disjoint-slot pointer those writes go through.

use rayon::prelude::*;

/// `values` (input order, `width` values per node) in the order of `perm` (out[s] =
/// values[perm[s]]).
pub fn gather_by<T: Copy + Send + Sync>(perm: &[u32], values: &[T], width: usize) -> Vec<T> {
    let mut out: Vec<T> = Vec::with_capacity(perm.len() * width);
    if width > 0 {
        out.spare_capacity_mut()
            .par_chunks_mut(width)
            .zip(perm.par_iter())
            .for_each(|(row, &o)| {
                let from = &values[o as usize * width..(o as usize + 1) * width];
                for (slot, &v) in row.iter_mut().zip(from) {
                    slot.write(v);
                }
            });
    }
    // SAFETY: the perm.len() rows of `width` values were all written above
    unsafe { out.set_len(perm.len() * width) };
    out
}

/// The inverse of [`gather_by`]: out[perm[s]] = values[s], that is the gather by the
/// inverse permutation (callers that keep `inverse_of(perm)` call [`gather_by`] with it).
pub fn scatter_by<T: Copy + Send + Sync>(perm: &[u32], values: &[T], width: usize) -> Vec<T> {
    gather_by(&inverse_of(perm), values, width)
}

/// The start of an output buffer that parallel workers write through, each to slots no
/// other worker writes (the caller's proof of that makes each write sound).
pub(crate) struct DisjointSlots<T>(pub(crate) *mut T);

// (by hand: a derive would ask T: Copy, and the pointer is Copy whatever T is)
impl<T> Clone for DisjointSlots<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for DisjointSlots<T> {}

// SAFETY: the workers write disjoint slots, so sharing the pointer creates no data race.
unsafe impl<T: Send> Send for DisjointSlots<T> {}
unsafe impl<T: Send> Sync for DisjointSlots<T> {}

impl<T> DisjointSlots<T> {
    /// Slot `k` of the buffer.
    ///
    /// # Safety
    /// `k` lies within the buffer's capacity, and no other worker touches slot `k`.
    #[inline(always)]
    pub(crate) unsafe fn at(self, k: usize) -> *mut T {
        self.0.add(k)
    }
}

/// [`scatter_by`] for a `perm` known to be a permutation of 0..n (a [`crate::neighbours::grid::CellGrid`]'s
/// or a tree's): out[perm[s]] = values[s], written in parallel without the inverse.
pub(crate) fn scatter_by_permutation<T: Copy + Send + Sync>(
    perm: &[u32],
    values: &[T],
    width: usize,
) -> Vec<T> {
    assert_eq!(
        perm.len() * width,
        values.len(),
        "one row of values per node"
    );
    let mut out: Vec<T> = Vec::with_capacity(values.len());
    let base = DisjointSlots(out.as_mut_ptr());
    perm.par_iter()
        .zip(values.par_chunks(width.max(1)))
        .for_each(move |(&o, row)| {
            debug_assert!((o as usize) < perm.len());
            // SAFETY: o < n, and every o is written once (perm is a permutation), so
            // the rows are disjoint and in bounds of the capacity n · width.
            unsafe {
                std::ptr::copy_nonoverlapping(row.as_ptr(), base.at(o as usize * width), width)
            }
        });
    // SAFETY: every one of the n rows was written above
    unsafe { out.set_len(values.len()) };
    out
}

/// out[perm[s]] = the values `f(first, perm[first..first + len], values)` computes for
/// the positions s of each run first..first + len (at most [`SCATTER_RUN`] long), for a
/// `perm` known to be a permutation of 0..n, computed and written in parallel: a last
/// per-node pass in grid order that writes its results in input order, without a
/// grid-order array and a scatter after it, its per-node work in loops over a run that
/// vectorise (`values`, filled with `zero` before the first run, receives the results
/// in run order; `f` gets the input positions, for the inputs kept in input order).
pub(crate) fn scatter_runs<T, F>(perm: &[u32], zero: T, f: F) -> Vec<T>
where
    T: Copy + Send + Sync,
    F: Fn(usize, &[u32], &mut [T]) + Sync,
{
    let n = perm.len();
    let mut out: Vec<T> = Vec::with_capacity(n);
    let base = DisjointSlots(out.as_mut_ptr());
    let f = &f;
    const PER_TASK: usize = 4096;
    perm.par_chunks(PER_TASK)
        .enumerate()
        .for_each(move |(c, part)| {
            let mut values = [zero; SCATTER_RUN];
            for (r, run) in part.chunks(SCATTER_RUN).enumerate() {
                let values = &mut values[..run.len()];
                f(c * PER_TASK + r * SCATTER_RUN, run, values);
                for (&o, &value) in run.iter().zip(values.iter()) {
                    assert!((o as usize) < n, "perm holds {o}, not below {n}");
                    // SAFETY: o < n, and every o is written once (perm is a
                    // permutation), so the slots are disjoint and within the capacity n.
                    unsafe { base.at(o as usize).write(value) }
                }
            }
        });
    // SAFETY: every one of the n slots was written above
    unsafe { out.set_len(n) };
    out
}

/// The longest run of [`scatter_runs`] (its values stay on the stack).
pub(crate) const SCATTER_RUN: usize = 256;

/// `inverse[perm[s]] = s`.
pub fn inverse_of(perm: &[u32]) -> Vec<u32> {
    let mut inverse = vec![0u32; perm.len()];
    for (s, &o) in perm.iter().enumerate() {
        inverse[o as usize] = s as u32;
    }
    inverse
}
