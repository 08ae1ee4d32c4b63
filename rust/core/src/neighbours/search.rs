//! Fixed-radius neighbour search: all pairs (i, j) with |x_i − x_j| < radius.
//!
//! Convention: the test is strict, `d² < radius²`, with d² evaluated as
//! `Σ_k (x_i,k − x_j,k)²` summed over the axes in order, and radius² as `radius * radius`.
//! Every node is its own neighbour (d² = 0), duplicates are neighbours of each other, and
//! a pair exactly on the radius is not a pair. The relation is symmetric bit for bit.
//! The result is a CSR list: row i holds the neighbours of node i in increasing order
//! ([`neighbours`]) or, without the sort, in kd-tree order ([`neighbours_ordered`]); the
//! internal pipelines work in tree order ([`TreeNeighbours`]).
//!
//! The search is leaf-batched and runs in two passes over the subtrees of the kd-tree, in
//! parallel. Pass 1: for each leaf (or node just above the leaves, see
//! `tree::near_level_gap`) the leaves within reach of its box are found once (a dual-tree
//! traversal per subtree); then for each of its points the boxes of those leaves are
//! tested four at a time, and each leaf that passes is tested whole: the
//! squared distances from the point to all the slots of its padded structure-of-arrays
//! block (`KdTree::leaf_coords`) give a bit mask of hits. Pass 1 keeps only the non-empty
//! (leaf, mask) pairs and the row lengths, which fix the offsets of the result; pass 2
//! expands the masks into the indices of the hits (eight slots at a time), sorts the rows
//! if asked and writes them straight into the result. On x86-64 CPUs with AVX2 the
//! kernels run as AVX2 code (selected at run time), elsewhere as portable code; both
//! evaluate exactly the same IEEE expressions (separate multiply and add, no fused
//! multiply-add), so the result does not depend on the CPU, and it does not depend on
//! the number of threads either.

use std::marker::PhantomData;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering::Relaxed};

use rayon::prelude::*;

use crate::csr::{par_offsets, Csr};
use crate::error::{CoreError, Result};
use crate::neighbours::grid::CellGrid;
use crate::neighbours::permutation::{gather_by, inverse_of, scatter_by};
use crate::neighbours::tree::{near_level_gap, KdTree, MAX_LEAF_CAP};
use crate::simd::masks::BYTE_BITS;
use crate::simd::{Level, Simd};

/// Validates a search radius.
pub fn check_radius(radius: f64) -> Result<f64> {
    if radius.is_finite() && radius > 0.0 {
        Ok(radius * radius)
    } else {
        Err(CoreError::InvalidArgument {
            argument: "radius",
            message: format!("the search radius must be positive and finite, got {radius}"),
        })
    }
}

fn check_len(n: usize) -> Result<()> {
    if n > u32::MAX as usize {
        return Err(CoreError::InvalidArgument {
            argument: "points",
            message: format!("at most {} points are supported, got {n}", u32::MAX),
        });
    }
    Ok(())
}

/// The points and their neighbour lists in a spatial order ("tree order"): row s of
/// `csr` lists the tree positions of the neighbours of the point at tree position s, in
/// increasing order. The order is that of a cell grid for quasi-uniform clouds
/// ([`CellGrid`], the faster search there) and of the kd-tree otherwise; either is a
/// function of the positions alone.
pub struct TreeNeighbours<const D: usize> {
    /// The points in tree order.
    pub points: Vec<[f64; D]>,
    /// `perm[s]` is the input index of the point at tree position s.
    pub perm: Vec<u32>,
    pub csr: Csr,
}

impl<const D: usize> TreeNeighbours<D> {
    /// Sorts the points spatially and searches every point's neighbours within `radius`.
    pub fn new(points: &[[f64; D]], radius: f64) -> Result<Self> {
        let radius_sq = check_radius(radius)?;
        check_len(points.len())?;
        if let Some(grid) = CellGrid::build(points, radius) {
            let csr = grid.neighbours(radius_sq);
            return Ok(Self {
                points: grid.points,
                perm: grid.perm,
                csr,
            });
        }
        Ok(Self::by_tree(
            KdTree::build(points),
            radius_sq,
            search_build(),
        ))
    }

    /// [`TreeNeighbours::new`] by the kd-tree whatever the cloud (for comparisons).
    pub fn by_kd_tree(points: &[[f64; D]], radius: f64) -> Result<Self> {
        let radius_sq = check_radius(radius)?;
        check_len(points.len())?;
        Ok(Self::by_tree(
            KdTree::build(points),
            radius_sq,
            search_build(),
        ))
    }

    /// The kd-tree search (any cloud).
    fn by_tree(tree: KdTree<D>, radius_sq: f64, simd: Simd) -> Self {
        let csr = search_tree_order(&tree, radius_sq, simd);
        Self {
            points: tree.points,
            perm: tree.perm,
            csr,
        }
    }

    /// Permutes a per-node array (`width` values per node) from input order to tree order.
    pub fn to_tree_order<T: Copy + Send + Sync>(&self, values: &[T], width: usize) -> Vec<T> {
        gather_by(&self.perm, values, width)
    }

    /// Permutes a per-node array (`width` values per node) from tree order to input order.
    pub fn to_input_order<T: Copy + Send + Sync + Default>(
        &self,
        values: &[T],
        width: usize,
    ) -> Vec<T> {
        scatter_by(&self.perm, values, width)
    }

    /// `inverse[o]` is the tree position of the point of input index o.
    pub fn inverse_perm(&self) -> Vec<u32> {
        inverse_of(&self.perm)
    }

    /// The neighbour lists in input order with increasing indices in every row (rows of
    /// `csr` must not repeat an index, as [`TreeNeighbours::new`] makes them).
    ///
    /// Panics if `tree.perm` is not a permutation of 0..N or `csr` does not have N rows.
    pub fn into_input_order(self) -> Csr {
        self.input_order_with(search_build())
    }

    fn input_order_with(self, simd: Simd) -> Csr {
        let perm = &self.perm;
        let n = perm.len();
        assert_eq!(self.csr.n_rows(), n, "one row per point");
        // row lengths in input order (+ 1, so that a repeated index is seen): with N
        // indices below N and none repeated, perm is a permutation, which makes the
        // parallel writes of the rows below disjoint
        let counts: Vec<AtomicU64> = (0..n).into_par_iter().map(|_| AtomicU64::new(0)).collect();
        perm.par_iter().enumerate().for_each(|(s, &o)| {
            let before = counts[o as usize].swap(self.csr.row_len(s) as u64 + 1, Relaxed);
            assert_eq!(before, 0, "tree.perm repeats the index {o}");
        });
        let offsets = par_offsets(n, |o| counts[o].load(Relaxed) as usize - 1);
        let mut indices = vec![0u32; self.csr.indices.len()];
        let dest = ScatterRows::new(&mut indices, &offsets, perm);
        let csr = &self.csr;
        let chunk = n.div_ceil(rayon::current_num_threads() * 16).max(1);
        (0..n.div_ceil(chunk)).into_par_iter().for_each(|c| {
            let rows = c * chunk..((c + 1) * chunk).min(n);
            #[cfg(target_arch = "x86_64")]
            if simd.level() == Level::Avx2 {
                // SAFETY: a Simd names a build the CPU runs.
                return unsafe { x86::map_sort_rows(csr, perm, rows, &dest) };
            }
            let _ = simd;
            map_sort_rows(csr, perm, rows, &dest, portable::rank_sort)
        });
        Csr { offsets, indices }
    }
}

/// Tree rows `rows` of `csr`, mapped through `perm`, sorted and written to their rows of
/// the input-order result.
#[inline(always)]
fn map_sort_rows(
    csr: &Csr,
    perm: &[u32],
    rows: std::ops::Range<usize>,
    dest: &ScatterRows<'_>,
    sort: impl Fn(&[u32], &mut [u32], &mut RankScratch),
) {
    let mut mapped = Vec::new();
    let mut scratch = RankScratch::new();
    for s in rows {
        let src = csr.row(s);
        mapped.clear();
        mapped.extend(src.iter().map(|&t| perm[t as usize]));
        // SAFETY: perm is a permutation and the offsets come from the row lengths of
        // `csr` (both checked by the caller), and every tree row s is visited once (the
        // ranges of the tasks are disjoint).
        let out = unsafe { dest.row(s, src.len()) };
        sort(&mapped, out, &mut scratch);
    }
}

/// The rows of an input-order result under construction, handed out by tree position to
/// the parallel tasks that fill them: the tasks visit disjoint sets of tree rows, and a
/// permutation maps those to disjoint rows of the result.
struct ScatterRows<'a> {
    data: *mut u32,
    len: usize,
    /// Where the row of tree position s starts in the result: `offsets[perm[s]]`.
    starts: Vec<usize>,
    _rows: PhantomData<&'a mut [u32]>,
}

// SAFETY: the pointer is only used through `row`, whose callers guarantee that the rows
// they take are disjoint (see there); the rows are then disjoint parts of one `&mut [u32]`.
unsafe impl Sync for ScatterRows<'_> {}

impl<'a> ScatterRows<'a> {
    /// `offsets` are the CSR offsets of the result (input order), `perm` the permutation
    /// from tree positions to input indices.
    fn new(data: &'a mut [u32], offsets: &[usize], perm: &[u32]) -> Self {
        assert_eq!(data.len(), offsets[offsets.len() - 1]);
        Self {
            data: data.as_mut_ptr(),
            len: data.len(),
            starts: perm.par_iter().map(|&o| offsets[o as usize]).collect(),
            _rows: PhantomData,
        }
    }

    /// The row of tree position s, of length `len`.
    ///
    /// # Safety
    /// `perm` is a permutation, `len` is the length of row perm[s] in `offsets`, and each
    /// s is taken at most once over the lifetime of `self`: then the rows taken are
    /// disjoint.
    #[allow(clippy::mut_from_ref)]
    #[inline]
    unsafe fn row(&self, s: usize, len: usize) -> &mut [u32] {
        let a = self.starts[s];
        assert!(a + len <= self.len);
        // SAFETY: in bounds (just checked), and the caller guarantees that no other
        // reference to these elements exists.
        unsafe { std::slice::from_raw_parts_mut(self.data.add(a), len) }
    }
}

/// Rows up to this length are sorted by counting ranks (branch-free, vectorised), longer
/// ones by `sort_unstable`.
const SMALL_ROW: usize = 128;

/// Scratch space of the rank sort: the keys as signed lanes, padded.
struct RankScratch {
    signed: [i32; SMALL_ROW + 8],
}

impl RankScratch {
    fn new() -> Self {
        Self {
            signed: [i32::MAX; SMALL_ROW + 8],
        }
    }

    /// The keys as i32 with the order of the u32 (SSE2/AVX2 compare signed lanes), padded
    /// to a multiple of 8 with i32::MAX (above every key; never counted).
    #[inline(always)]
    fn load(&mut self, keys: &[u32]) -> &[i32] {
        let n = keys.len();
        let padded = n.div_ceil(8) * 8;
        for (s, &k) in self.signed.iter_mut().zip(keys) {
            *s = (k ^ 0x8000_0000) as i32;
        }
        self.signed[n..padded].fill(i32::MAX);
        &self.signed[..padded]
    }
}

/// The widest build of the search this CPU runs: the search has a portable and an AVX2
/// build (its hand-written kernels), which an AVX-512 CPU runs too.
fn search_build() -> Simd {
    Simd::detect().at_most(Level::Avx2)
}

/// What pass 2 writes in a row.
#[derive(Clone, Copy)]
enum Output {
    /// Tree positions, increasing.
    TreeOrder,
    /// Input indices: sorted increasingly, or in increasing tree position.
    Input { sort: bool },
}

/// Pass 1 over one subtree: for each of its points (in tree order) the number of hits
/// and the number of its non-empty (leaf, mask) pairs; the pairs, `leaf << 32 | mask`,
/// row after row.
struct Pairs {
    /// Tree position of the first point of the subtree.
    start: usize,
    hits: Vec<u32>,
    npairs: Vec<u32>,
    pairs: Vec<u64>,
}

/// Depth of node k in the implicit layout (root 0).
fn node_level(k: usize) -> u32 {
    (k + 1).ilog2()
}

/// The subtrees searched as tasks: about 16 per thread, at one level of the tree.
fn subtrees<const D: usize>(tree: &KdTree<D>) -> std::ops::Range<usize> {
    let wanted = (rayon::current_num_threads() * 16).next_power_of_two();
    let level = wanted.ilog2().min(tree.depth);
    let first = (1usize << level) - 1;
    first..2 * first + 1
}

/// Pass 1 over every subtree.
fn find_all_pairs<const D: usize>(tree: &KdTree<D>, radius_sq: f64, simd: Simd) -> Vec<Pairs> {
    subtrees(tree)
        .into_par_iter()
        .map(|q| match tree.leaf_cap {
            8 => find_pairs_in::<D, 8>(tree, q, radius_sq, simd),
            16 => find_pairs_in::<D, 16>(tree, q, radius_sq, simd),
            24 => find_pairs_in::<D, 24>(tree, q, radius_sq, simd),
            32 => find_pairs_in::<D, 32>(tree, q, radius_sq, simd),
            cap => unreachable!("leaf capacity {cap}"),
        })
        .collect()
}

fn find_pairs_in<const D: usize, const CAP: usize>(
    tree: &KdTree<D>,
    q: usize,
    radius_sq: f64,
    simd: Simd,
) -> Pairs {
    #[cfg(target_arch = "x86_64")]
    if simd.level() == Level::Avx2 {
        // SAFETY: a Simd names a build the CPU runs (AVX2 includes POPCNT).
        return unsafe { x86::find_pairs::<D, CAP>(tree, q, radius_sq) };
    }
    let _ = simd;
    find_pairs::<D, CAP, _, _>(
        tree,
        q,
        radius_sq,
        portable::box_mask::<D>,
        portable::leaf_mask::<D, CAP>,
    )
}

/// Pass 1 over the subtree under node q. `box_mask(p, lo, hi, c, r²)` has bit j set when
/// box 4c + j of the structure-of-arrays boxes `lo`, `hi` is within reach of p;
/// `leaf_mask(p, block, r²)` bit j when slot j of the leaf block is.
#[inline(always)]
fn find_pairs<const D: usize, const CAP: usize, BM, LM>(
    tree: &KdTree<D>,
    q: usize,
    radius_sq: f64,
    box_mask: BM,
    leaf_mask: LM,
) -> Pairs
where
    BM: Fn(&[f64; D], &[f64], &[f64], usize, f64) -> u32,
    LM: Fn(&[f64; D], &[f64], f64) -> u64,
{
    let first_leaf = tree.first_leaf();
    let (s0, s1) = tree.ranges[q];
    // near lists of the nodes `gap` levels above the leaves
    let gap = near_level_gap(D).min(tree.depth - node_level(q));
    let level = tree.depth - gap;
    let mut near_lists = Vec::new();
    tree.near_nodes_under(q, level, radius_sq, &mut near_lists);
    let node0 = (q + 1) * near_lists.len() - 1 - ((1usize << level) - 1);
    let mut hits = Vec::with_capacity(s1 - s0);
    let mut npairs = Vec::with_capacity(s1 - s0);
    let mut pairs: Vec<u64> = Vec::new();
    let mut cand: Vec<u32> = Vec::new();
    let mut lo: Vec<f64> = Vec::new();
    let mut hi: Vec<f64> = Vec::new();
    let mut close: Vec<u32> = Vec::new();
    let mut found: Vec<u64> = Vec::new();
    for (node, near) in (node0..).zip(&near_lists) {
        // the leaves under the near nodes
        cand.clear();
        for &c in near {
            cand.extend(c << gap..(c + 1) << gap);
        }
        let nb = cand.len();
        let padded = nb.div_ceil(4) * 4;
        // their boxes, structure of arrays, padded with empty boxes
        lo.clear();
        hi.clear();
        lo.resize(D * padded, f64::INFINITY);
        hi.resize(D * padded, f64::INFINITY);
        for (i, &c) in cand.iter().enumerate() {
            let b = &tree.bounds[first_leaf + c as usize];
            for k in 0..D {
                lo[k * padded + i] = b.lo[k];
                hi[k * padded + i] = b.hi[k];
            }
        }
        if close.len() < padded + 4 {
            close.resize(padded + 4, 0);
            found.resize(padded + 4, 0);
        }
        for leaf in node << gap..(node + 1) << gap {
            let (s, e) = tree.ranges[first_leaf + leaf];
            let own = tree.leaf_block(leaf);
            for j in 0..e - s {
                let p: &[f64; D] = &std::array::from_fn(|k| own[k * CAP + j]);
                // the candidate leaves whose box is within reach of p, appended
                // branch-free
                let mut nc = 0usize;
                for c in 0..padded / 4 {
                    let bits = box_mask(p, &lo, &hi, c, radius_sq) as usize;
                    let dst: &mut [u32; 4] = (&mut close[nc..nc + 4]).try_into().unwrap();
                    let lanes = &BYTE_BITS[bits];
                    for l in 0..4 {
                        dst[l] = (4 * c) as u32 + lanes[l];
                    }
                    nc += bits.count_ones() as usize;
                }
                // the slots of those leaves within reach of p, a mask per leaf
                let mut nf = 0usize;
                let mut count = 0u32;
                for &i in &close[..nc] {
                    let other = cand[i as usize];
                    let m = leaf_mask(p, tree.leaf_block(other as usize), radius_sq);
                    found[nf] = (other as u64) << 32 | m;
                    nf += (m != 0) as usize;
                    count += m.count_ones();
                }
                pairs.extend_from_slice(&found[..nf]);
                hits.push(count);
                npairs.push(nf as u32);
            }
        }
        if node == node0 && s1 - s0 > hits.len() {
            // room for the subtree, estimated from its first node
            let estimate = pairs.len() * (s1 - s0) / hits.len().max(1);
            pairs.reserve(estimate + estimate / 8);
        }
    }
    Pairs {
        start: s0,
        hits,
        npairs,
        pairs,
    }
}

/// Pass 2 over the subtree of `pairs`: row s (tree position), of length len, expanded
/// and written to `dest(s, len)`, in increasing s. `emit(byte, lanes, dst)` writes to `dst` the lanes of the set bits of
/// `byte`, in order; `sort(keys, out, scratch)` writes the distinct `keys` to `out`,
/// increasing.
#[inline(always)]
fn write_rows<'d, const D: usize, const CAP: usize, EM, SO, DE>(
    tree: &KdTree<D>,
    pairs: &Pairs,
    output: Output,
    mut dest: DE,
    emit: EM,
    sort: SO,
) where
    EM: Fn(usize, &[u32; 8], &mut [u32; 8]),
    SO: Fn(&[u32], &mut [u32], &mut RankScratch),
    DE: FnMut(usize, usize) -> &'d mut [u32],
{
    let first_leaf = tree.first_leaf();
    let mut row: Vec<u32> = Vec::new();
    let mut scratch = RankScratch::new();
    let mut positions = [0u32; MAX_LEAF_CAP];
    // rows are finished in a local batch and then copied out together: the copies to
    // scattered rows of the result then overlap their cache misses
    let mut batch: Vec<u32> = Vec::new();
    let mut batch_rows: Vec<(usize, usize)> = Vec::new();
    let mut flush = |batch: &mut Vec<u32>, batch_rows: &mut Vec<(usize, usize)>| {
        let mut at = 0;
        for &(s, len) in batch_rows.iter() {
            copy(dest(s, len), &batch[at..at + len]);
            at += len;
        }
        batch.clear();
        batch_rows.clear();
    };
    let mut at = 0usize;
    for (s, (&count, &np)) in (pairs.start..).zip(pairs.hits.iter().zip(&pairs.npairs)) {
        let list = &pairs.pairs[at..at + np as usize];
        at += np as usize;
        if row.len() < count as usize + 8 {
            row.resize(count as usize + 8, 0);
        }
        let mut len = 0usize;
        for &pm in list {
            let (leaf, m) = ((pm >> 32) as usize, pm as u32);
            let ids: &[u32] = match output {
                Output::TreeOrder => {
                    let base = tree.ranges[first_leaf + leaf].0 as u32;
                    for (j, v) in positions[..CAP].iter_mut().enumerate() {
                        *v = base + j as u32;
                    }
                    &positions[..CAP]
                }
                Output::Input { .. } => &tree.leaf_ids[leaf * CAP..(leaf + 1) * CAP],
            };
            for g in 0..CAP / 8 {
                let byte = ((m >> (8 * g)) & 0xff) as usize;
                let lanes: &[u32; 8] = ids[8 * g..8 * g + 8].try_into().unwrap();
                let dst: &mut [u32; 8] = (&mut row[len..len + 8]).try_into().unwrap();
                emit(byte, lanes, dst);
                len += byte.count_ones() as usize;
            }
        }
        debug_assert_eq!(len, count as usize);
        let start = batch.len();
        batch.resize(start + len, 0);
        match output {
            Output::Input { sort: true } => sort(&row[..len], &mut batch[start..], &mut scratch),
            _ => batch[start..].copy_from_slice(&row[..len]),
        }
        batch_rows.push((s, len));
        if batch.len() >= 4096 {
            flush(&mut batch, &mut batch_rows);
        }
    }
    flush(&mut batch, &mut batch_rows);
}

/// `dst = src` for short rows without a call to `memcpy`: eight lanes at a time, the
/// last eight overlapping.
#[inline(always)]
fn copy(dst: &mut [u32], src: &[u32]) {
    let n = src.len();
    assert_eq!(dst.len(), n);
    if n < 8 {
        for (d, &v) in dst.iter_mut().zip(src) {
            *d = v;
        }
        return;
    }
    let mut i = 0;
    while i + 8 <= n {
        let d: &mut [u32; 8] = (&mut dst[i..i + 8]).try_into().unwrap();
        *d = src[i..i + 8].try_into().unwrap();
        i += 8;
    }
    if i < n {
        let d: &mut [u32; 8] = (&mut dst[n - 8..]).try_into().unwrap();
        *d = src[n - 8..].try_into().unwrap();
    }
}

/// Pass 2 over one subtree, rows written by `dest`.
fn write_rows_in<'d, const D: usize>(
    tree: &KdTree<D>,
    pairs: &Pairs,
    output: Output,
    dest: impl FnMut(usize, usize) -> &'d mut [u32],
    simd: Simd,
) {
    macro_rules! with_cap {
        ($cap:literal) => {{
            #[cfg(target_arch = "x86_64")]
            if simd.level() == Level::Avx2 {
                // SAFETY: a Simd names a build the CPU runs (AVX2 includes POPCNT).
                return unsafe { x86::write_rows::<D, $cap>(tree, pairs, output, dest) };
            }
            write_rows::<D, $cap, _, _, _>(
                tree,
                pairs,
                output,
                dest,
                portable::emit,
                portable::rank_sort,
            )
        }};
    }
    let _ = simd;
    match tree.leaf_cap {
        8 => with_cap!(8),
        16 => with_cap!(16),
        24 => with_cap!(24),
        32 => with_cap!(32),
        cap => unreachable!("leaf capacity {cap}"),
    }
}

/// Both passes, rows in tree order.
fn search_tree_order<const D: usize>(tree: &KdTree<D>, radius_sq: f64, simd: Simd) -> Csr {
    let parts = find_all_pairs(tree, radius_sq, simd);
    let n = tree.perm.len();
    let mut hits = Vec::with_capacity(n);
    for part in &parts {
        hits.extend_from_slice(&part.hits);
    }
    let offsets = par_offsets(n, |s| hits[s] as usize);
    drop(hits);
    let mut indices = vec![0u32; offsets[n]];
    // every subtree covers consecutive rows: split the result accordingly
    let mut rest: &mut [u32] = &mut indices;
    let mut pieces = Vec::with_capacity(parts.len());
    for part in &parts {
        let end = part.start + part.hits.len();
        let (head, tail) = rest.split_at_mut(offsets[end] - offsets[part.start]);
        pieces.push(head);
        rest = tail;
    }
    pieces
        .into_par_iter()
        .zip(&parts)
        .for_each(|(piece, part)| {
            // the rows come in order: each takes the next `len` values
            let mut rest: &mut [u32] = piece;
            let dest = move |_s: usize, len: usize| {
                let (head, tail) = std::mem::take(&mut rest).split_at_mut(len);
                rest = tail;
                head
            };
            write_rows_in(tree, part, Output::TreeOrder, dest, simd)
        });
    Csr { offsets, indices }
}

/// The row lengths of the parts in input order, `counts[perm[s]] = hits[s]`, scattered
/// in parallel (every input index is stored once; relaxed atomic stores are plain stores).
fn scatter_counts(perm: &[u32], parts: &[Pairs]) -> Vec<AtomicU32> {
    let counts: Vec<AtomicU32> = (0..perm.len())
        .into_par_iter()
        .map(|_| AtomicU32::new(0))
        .collect();
    parts.par_iter().for_each(|part| {
        for (&o, &c) in perm[part.start..].iter().zip(&part.hits) {
            counts[o as usize].store(c, Relaxed);
        }
    });
    counts
}

/// Both passes, rows in input order.
fn search_input_order<const D: usize>(
    tree: &KdTree<D>,
    radius_sq: f64,
    sort: bool,
    simd: Simd,
) -> Csr {
    let parts = find_all_pairs(tree, radius_sq, simd);
    let perm = &tree.perm;
    let counts = scatter_counts(perm, &parts);
    let offsets = par_offsets(perm.len(), |o| counts[o].load(Relaxed) as usize);
    drop(counts);
    let mut indices = vec![0u32; offsets[perm.len()]];
    let rows = ScatterRows::new(&mut indices, &offsets, perm);
    parts.par_iter().for_each(|part| {
        // SAFETY: perm is a permutation (the tree was built here), the lengths are the
        // hits that gave the offsets, and the subtrees cover disjoint tree rows, each
        // visited once.
        let dest = |s: usize, len: usize| unsafe { rows.row(s, len) };
        write_rows_in(tree, part, Output::Input { sort }, dest, simd)
    });
    drop(rows);
    Csr { offsets, indices }
}

/// Portable kernels (plain scalar code), the same expressions as the AVX2 ones.
mod portable {
    use super::{RankScratch, SMALL_ROW};
    use crate::simd::masks::BYTE_BITS;

    /// Bit j set when box 4c + j (structure of arrays `lo`, `hi`, padded to a multiple of
    /// 4) is within reach of p, by the expression of `Bounds::point_gap_sq`.
    #[inline(always)]
    pub fn box_mask<const D: usize>(
        p: &[f64; D],
        lo: &[f64],
        hi: &[f64],
        c: usize,
        r2: f64,
    ) -> u32 {
        let padded = lo.len() / D;
        let mut m = 0u32;
        for j in 0..4 {
            let i = 4 * c + j;
            let mut s = 0.0;
            for k in 0..D {
                let (l, h) = (lo[k * padded + i], hi[k * padded + i]);
                let g = if p[k] < l {
                    l - p[k]
                } else if p[k] > h {
                    p[k] - h
                } else {
                    0.0
                };
                s += g * g;
            }
            m |= ((s < r2) as u32) << j;
        }
        m
    }

    /// Bit j set when slot j of the padded leaf block (D lanes of CAP slots) is within
    /// reach of p, by the expression of `dist_sq`.
    #[inline(always)]
    pub fn leaf_mask<const D: usize, const CAP: usize>(
        p: &[f64; D],
        block: &[f64],
        r2: f64,
    ) -> u64 {
        let block = &block[..D * CAP];
        let mut m = 0u64;
        for j in 0..CAP {
            let mut s = 0.0;
            for k in 0..D {
                let t = p[k] - block[k * CAP + j];
                s += t * t;
            }
            m |= ((s < r2) as u64) << j;
        }
        m
    }

    /// `dst[..popcount]` = the lanes of the set bits of `byte`.
    #[inline(always)]
    pub fn emit(byte: usize, lanes: &[u32; 8], dst: &mut [u32; 8]) {
        let order = &BYTE_BITS[byte];
        for l in 0..8 {
            dst[l] = lanes[order[l] as usize & 7];
        }
    }

    /// Writes the distinct `keys` to `out` in increasing order: short rows by counting
    /// ranks (the rank of a key is the number of keys below it), long ones by
    /// `sort_unstable`.
    #[inline(always)]
    pub fn rank_sort(keys: &[u32], out: &mut [u32], scratch: &mut RankScratch) {
        let n = keys.len();
        assert_eq!(out.len(), n);
        if n > SMALL_ROW {
            out.copy_from_slice(keys);
            out.sort_unstable();
            return;
        }
        let signed = scratch.load(keys);
        for (c, s8) in signed.chunks_exact(8).enumerate() {
            let mut rank = [0i32; 8];
            for &kb in &signed[..n] {
                for l in 0..8 {
                    rank[l] += (s8[l] > kb) as i32;
                }
            }
            for l in 0..(n - 8 * c).min(8) {
                out[rank[l] as usize] = keys[8 * c + l];
            }
        }
    }
}

/// AVX2 kernels, selected at run time. No fused multiply-add: every squared distance is
/// the same IEEE expression as in the portable code, `((t_0² + t_1²) + t_2²)` with each
/// square and sum rounded (and `0 + t_0² = t_0²` exactly).
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Output, Pairs, RankScratch, ScatterRows, SMALL_ROW};
    use crate::csr::Csr;
    use crate::neighbours::tree::KdTree;
    use crate::simd::masks::BYTE_BITS;
    use std::arch::x86_64::*;

    #[inline]
    #[target_feature(enable = "avx2")]
    fn load4(a: &[f64]) -> __m256d {
        let a: &[f64; 4] = a[..4].try_into().unwrap();
        _mm256_set_pd(a[3], a[2], a[1], a[0])
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn load8(a: &[u32; 8]) -> __m256i {
        let a = a.map(|x| x as i32);
        _mm256_set_epi32(a[7], a[6], a[5], a[4], a[3], a[2], a[1], a[0])
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn store8(dst: &mut [u32; 8], v: __m256i) {
        // SAFETY: `dst` is 32 writable bytes; the unaligned store has no alignment
        // requirement.
        unsafe { _mm256_storeu_si256(dst.as_mut_ptr().cast(), v) }
    }

    /// See `portable::box_mask`. The gap on an axis is max(lo − p, p − hi, 0): the same
    /// value as `Bounds::point_gap_sq` computes.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn box_mask<const D: usize>(p: &[f64; D], lo: &[f64], hi: &[f64], c: usize, r2: f64) -> u32 {
        let padded = lo.len() / D;
        let zero = _mm256_setzero_pd();
        let mut s = zero;
        for k in 0..D {
            let pk = _mm256_set1_pd(p[k]);
            let below = _mm256_sub_pd(load4(&lo[k * padded + 4 * c..]), pk);
            let above = _mm256_sub_pd(pk, load4(&hi[k * padded + 4 * c..]));
            let g = _mm256_max_pd(_mm256_max_pd(below, above), zero);
            let g2 = _mm256_mul_pd(g, g);
            s = if k == 0 { g2 } else { _mm256_add_pd(s, g2) };
        }
        _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(s, _mm256_set1_pd(r2))) as u32
    }

    /// See `portable::leaf_mask`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn leaf_mask<const D: usize, const CAP: usize>(p: &[f64; D], block: &[f64], r2: f64) -> u64 {
        let block = &block[..D * CAP];
        let r2 = _mm256_set1_pd(r2);
        let pv: [__m256d; D] = std::array::from_fn(|k| _mm256_set1_pd(p[k]));
        let mut m = 0u64;
        for c in 0..CAP / 4 {
            let mut s = _mm256_setzero_pd();
            for k in 0..D {
                let t = _mm256_sub_pd(pv[k], load4(&block[k * CAP + 4 * c..]));
                let t2 = _mm256_mul_pd(t, t);
                s = if k == 0 { t2 } else { _mm256_add_pd(s, t2) };
            }
            let lt = _mm256_cmp_pd::<_CMP_LT_OQ>(s, r2);
            m |= (_mm256_movemask_pd(lt) as u64) << (4 * c);
        }
        m
    }

    /// See `portable::emit`: one permutation of the eight lanes.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn emit(byte: usize, lanes: &[u32; 8], dst: &mut [u32; 8]) {
        store8(
            dst,
            _mm256_permutevar8x32_epi32(load8(lanes), load8(&BYTE_BITS[byte])),
        );
    }

    /// See `portable::rank_sort`: ranks of eight keys at a time, two accumulators.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn rank_sort(keys: &[u32], out: &mut [u32], scratch: &mut RankScratch) {
        let n = keys.len();
        assert_eq!(out.len(), n);
        if n > SMALL_ROW {
            out.copy_from_slice(keys);
            out.sort_unstable();
            return;
        }
        let signed = scratch.load(keys);
        for (c, s8) in signed.chunks_exact(8).enumerate() {
            let s8: &[i32; 8] = s8.try_into().unwrap();
            let v = _mm256_set_epi32(s8[7], s8[6], s8[5], s8[4], s8[3], s8[2], s8[1], s8[0]);
            let (mut r0, mut r1) = (_mm256_setzero_si256(), _mm256_setzero_si256());
            let mut pairs = signed[..n].chunks_exact(2);
            for kb in &mut pairs {
                r0 = _mm256_sub_epi32(r0, _mm256_cmpgt_epi32(v, _mm256_set1_epi32(kb[0])));
                r1 = _mm256_sub_epi32(r1, _mm256_cmpgt_epi32(v, _mm256_set1_epi32(kb[1])));
            }
            if let [kb] = pairs.remainder() {
                r0 = _mm256_sub_epi32(r0, _mm256_cmpgt_epi32(v, _mm256_set1_epi32(*kb)));
            }
            let mut rank = [0u32; 8];
            store8(&mut rank, _mm256_add_epi32(r0, r1));
            for l in 0..(n - 8 * c).min(8) {
                out[rank[l] as usize] = keys[8 * c + l];
            }
        }
    }

    #[target_feature(enable = "avx2,popcnt")]
    pub fn find_pairs<const D: usize, const CAP: usize>(
        tree: &KdTree<D>,
        q: usize,
        radius_sq: f64,
    ) -> Pairs {
        super::find_pairs::<D, CAP, _, _>(
            tree,
            q,
            radius_sq,
            |p, lo, hi, c, r2| box_mask::<D>(p, lo, hi, c, r2),
            |p, block, r2| leaf_mask::<D, CAP>(p, block, r2),
        )
    }

    #[target_feature(enable = "avx2,popcnt")]
    pub fn write_rows<'d, const D: usize, const CAP: usize>(
        tree: &KdTree<D>,
        pairs: &Pairs,
        output: Output,
        dest: impl FnMut(usize, usize) -> &'d mut [u32],
    ) {
        super::write_rows::<D, CAP, _, _, _>(
            tree,
            pairs,
            output,
            dest,
            |byte, lanes, dst| emit(byte, lanes, dst),
            |keys, out, scratch| rank_sort(keys, out, scratch),
        )
    }

    #[target_feature(enable = "avx2,popcnt")]
    pub fn map_sort_rows(
        csr: &Csr,
        perm: &[u32],
        rows: std::ops::Range<usize>,
        dest: &ScatterRows<'_>,
    ) {
        super::map_sort_rows(csr, perm, rows, dest, |keys, out, scratch| {
            rank_sort(keys, out, scratch)
        })
    }
}

/// All neighbour lists of `points` (row-major, `dim` = 2 or 3 values per point) within
/// `radius`, in input order, each row sorted increasingly.
pub fn neighbours(points: &[f64], dim: usize, radius: f64) -> Result<Csr> {
    neighbours_ordered(points, dim, radius, true)
}

/// [`neighbours`] with the order within each row chosen: increasing indices when
/// `sort_rows`, otherwise the kd-tree order of the neighbours (increasing tree position,
/// the order of `KdTree::perm`), which saves the sort. Either way the rows are a
/// deterministic function of the points: the same bit for bit on every run, on any CPU
/// and on any number of threads.
pub fn neighbours_ordered(points: &[f64], dim: usize, radius: f64, sort_rows: bool) -> Result<Csr> {
    neighbours_with(points, dim, radius, sort_rows, search_build())
}

fn neighbours_with(
    points: &[f64],
    dim: usize,
    radius: f64,
    sort_rows: bool,
    simd: Simd,
) -> Result<Csr> {
    // in parallel; the sequential check only to name the first bad value
    if !points
        .par_chunks(1 << 16)
        .all(|c| c.iter().all(|v| v.is_finite()))
    {
        crate::error::check_finite("points", points, dim)?;
    }
    let radius_sq = check_radius(radius)?;
    check_len(points.len() / dim.max(1))?;
    match dim {
        2 => {
            let tree = KdTree::build_with(crate::points::as_points::<2>(points)?, false);
            Ok(search_input_order(&tree, radius_sq, sort_rows, simd))
        }
        3 => {
            let tree = KdTree::build_with(crate::points::as_points::<3>(points)?, false);
            Ok(search_input_order(&tree, radius_sq, sort_rows, simd))
        }
        _ => Err(crate::points::bad_dim(dim)),
    }
}

/// The O(N²) oracle: the same pairs by a double loop (for tests and benchmarks).
pub fn brute_force_neighbours(points: &[f64], dim: usize, radius: f64) -> Result<Csr> {
    let radius_sq = check_radius(radius)?;
    let n = points.len() / dim;
    let rows: Vec<Vec<u32>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let xi = &points[i * dim..(i + 1) * dim];
            (0..n)
                .filter(|&j| {
                    let xj = &points[j * dim..(j + 1) * dim];
                    let mut s = 0.0;
                    for k in 0..dim {
                        let t = xi[k] - xj[k];
                        s += t * t;
                    }
                    s < radius_sq
                })
                .map(|j| j as u32)
                .collect()
        })
        .collect();
    Ok(Csr::from_rows(&rows))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Lcg;

    fn assert_same(points: &[f64], dim: usize, radius: f64) {
        let fast = neighbours(points, dim, radius).unwrap();
        let slow = brute_force_neighbours(points, dim, radius).unwrap();
        assert_eq!(
            fast.offsets, slow.offsets,
            "row lengths differ (dim {dim}, radius {radius})"
        );
        assert_eq!(
            fast.indices, slow.indices,
            "neighbours differ (dim {dim}, radius {radius})"
        );
    }

    #[test]
    fn random_clouds_match_brute_force() {
        let mut rng = Lcg::new(7);
        for dim in [2, 3] {
            for &n in &[1usize, 2, 13, 100, 2000] {
                let points: Vec<f64> = (0..n * dim).map(|_| rng.uniform()).collect();
                for radius in [0.01, 0.07, 0.3, 2.0] {
                    assert_same(&points, dim, radius);
                }
            }
        }
    }

    #[test]
    fn clustered_and_duplicate_clouds_match_brute_force() {
        let mut rng = Lcg::new(11);
        for dim in [2, 3] {
            let mut points = Vec::new();
            // tight clusters of very different sizes, with exact duplicates
            for c in 0..20 {
                let centre: Vec<f64> = (0..dim).map(|_| rng.uniform()).collect();
                let spread = 10f64.powi(-(c % 6));
                for _ in 0..(5 + 40 * (c % 3)) {
                    for &x in &centre {
                        points.push(x + spread * (rng.uniform() - 0.5));
                    }
                }
                for _ in 0..3 {
                    points.extend_from_slice(&centre);
                }
            }
            let copy: Vec<f64> = points[..30 * dim].to_vec();
            points.extend_from_slice(&copy);
            for radius in [1e-7, 1e-3, 0.05, 0.2] {
                assert_same(&points, dim, radius);
            }
        }
    }

    #[test]
    fn pairs_on_the_radius_are_excluded_on_a_lattice() {
        // On an integer lattice with radius 1 the axis neighbours lie exactly on the radius.
        for dim in [2, 3] {
            let m = 9usize;
            let count = m.pow(dim as u32);
            let mut points = Vec::new();
            for idx in 0..count {
                let mut r = idx;
                for _ in 0..dim {
                    points.push((r % m) as f64 * 0.25);
                    r /= m;
                }
            }
            assert_same(&points, dim, 0.25);
            assert_same(&points, dim, 0.25 * 2f64.sqrt());
            assert_same(&points, dim, 0.5);
            let csr = neighbours(&points, dim, 0.25).unwrap();
            assert!(
                (0..count).all(|i| csr.row(i) == [i as u32]),
                "radius = spacing: only self pairs"
            );
        }
    }

    #[test]
    fn relation_is_symmetric_and_contains_self() {
        let mut rng = Lcg::new(3);
        let points: Vec<f64> = (0..3000 * 2).map(|_| rng.uniform()).collect();
        let csr = neighbours(&points, 2, 0.04).unwrap();
        for i in 0..3000 {
            assert!(csr.row(i).contains(&(i as u32)));
            for &j in csr.row(i) {
                assert!(csr.row(j as usize).binary_search(&(i as u32)).is_ok());
            }
        }
    }

    #[test]
    fn bad_radius_and_points_are_errors() {
        let points = vec![0.0, 0.0, 1.0, 1.0];
        assert!(neighbours(&points, 2, 0.0).is_err());
        assert!(neighbours(&points, 2, -1.0).is_err());
        assert!(neighbours(&points, 2, f64::NAN).is_err());
        assert!(matches!(
            neighbours(&[0.0, f64::NAN], 2, 1.0),
            Err(CoreError::NonFinite {
                node: 0,
                axis: 1,
                ..
            })
        ));
        assert!(neighbours(&points, 4, 1.0).is_err());
    }

    /// Every variant of the search (kernels, row order, tree order then input order,
    /// thread counts) gives the brute-force rows, bit for bit.
    fn assert_variants_agree(points: &[f64], dim: usize, radius: f64) {
        let slow = brute_force_neighbours(points, dim, radius).unwrap();
        let mut kernels = vec![Simd::PORTABLE];
        if search_build() != Simd::PORTABLE {
            kernels.push(search_build());
        }
        let mut unsorted_rows = None;
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for &simd in &kernels {
                pool.install(|| {
                    let sorted = neighbours_with(points, dim, radius, true, simd).unwrap();
                    assert_eq!(sorted, slow, "{simd:?}, {threads} threads");
                    let unsorted = neighbours_with(points, dim, radius, false, simd).unwrap();
                    assert_eq!(unsorted.offsets, slow.offsets);
                    for i in 0..slow.n_rows() {
                        let mut row = unsorted.row(i).to_vec();
                        row.sort_unstable();
                        assert_eq!(row, slow.row(i), "{simd:?}: unsorted row {i}");
                    }
                    // the unsorted order is the same on every run, kernel and thread count
                    match &unsorted_rows {
                        None => unsorted_rows = Some(unsorted),
                        Some(first) => assert_eq!(first, &unsorted),
                    }
                    let via_tree = by_tree(points, dim, radius, simd);
                    assert_eq!(via_tree, slow, "{simd:?}: tree order to input order");
                });
            }
        }
    }

    fn by_tree(points: &[f64], dim: usize, radius: f64, simd: Simd) -> Csr {
        fn go<const D: usize>(points: &[f64], radius: f64, simd: Simd) -> Csr {
            let pts = crate::points::as_points::<D>(points).unwrap();
            let tree = KdTree::build(pts);
            let csr = search_tree_order(&tree, radius * radius, simd);
            // tree-order rows: increasing tree positions, symmetric
            for s in 0..csr.n_rows() {
                let row = csr.row(s);
                assert!(row.windows(2).all(|w| w[0] < w[1]));
                for &t in row {
                    assert!(csr.row(t as usize).binary_search(&(s as u32)).is_ok());
                }
            }
            TreeNeighbours {
                points: tree.points,
                perm: tree.perm,
                csr,
            }
            .input_order_with(simd)
        }
        match dim {
            2 => go::<2>(points, radius, simd),
            _ => go::<3>(points, radius, simd),
        }
    }

    #[test]
    fn every_variant_matches_brute_force() {
        let mut rng = Lcg::new(5);
        for dim in [2, 3] {
            // leaf capacities 8, 16, 24, 32 and several tree depths
            for &n in &[0usize, 1, 7, 13, 300, 1000, 5000] {
                let points: Vec<f64> = (0..n * dim).map(|_| rng.uniform()).collect();
                for radius in [0.003, 0.05, 0.3, 3.0] {
                    if n <= 1000 || radius < 0.1 {
                        assert_variants_agree(&points, dim, radius);
                    }
                }
            }
            // a tight cluster with exact duplicates: rows longer than the rank sort takes
            let mut points: Vec<f64> = (0..300 * dim).map(|_| 0.5 + 1e-9 * rng.uniform()).collect();
            let copy = points[..100 * dim].to_vec();
            points.extend_from_slice(&copy);
            points.extend((0..300 * dim).map(|_| rng.uniform()));
            assert_variants_agree(&points, dim, 1e-3);
            let m = 12usize;
            let lattice: Vec<f64> = (0..m.pow(dim as u32))
                .flat_map(|i| (0..dim).map(move |k| ((i / m.pow(k as u32)) % m) as f64 * 0.125))
                .collect();
            assert_variants_agree(&lattice, dim, 0.125);
            assert_variants_agree(&lattice, dim, 0.25);
        }
    }
}
