//! Fixed-radius neighbour search: all pairs (i, j) with |x_i − x_j| < radius.
//!
//! Convention: the test is strict, `d² < radius²`, with d² evaluated as
//! `Σ_k (x_i,k − x_j,k)²` summed over the axes in order, and radius² as `radius * radius`.
//! Every node is its own neighbour (d² = 0), duplicates are neighbours of each other, and
//! a pair exactly on the radius is not a pair. The relation is symmetric bit for bit.
//! The result is a CSR list: row i holds the neighbours of node i in increasing order
//! ([`neighbours`]), optionally in kd-tree order ([`neighbours_ordered`]), or in tree
//! order for the internal pipelines ([`TreeNeighbours`]).
//!
//! The search is leaf-batched: for each leaf of the kd-tree the leaves within reach of
//! its box are found once; then for each of its points the boxes of those leaves are
//! tested four at a time, and each leaf that passes is tested whole: the squared
//! distances from the point to all the slots of its padded structure-of-arrays block
//! (`KdTree::leaf_coords`) give a bit mask of hits, which is appended branch-free. On
//! x86-64 CPUs with AVX2 these kernels run as AVX2 code (selected at run time); elsewhere
//! as portable code. Both evaluate exactly the same IEEE expressions (separate multiply
//! and add, no fused multiply-add), so the result does not depend on the CPU.

use rayon::prelude::*;

use crate::csr::Csr;
use crate::error::{CoreError, Result};
use crate::tree::{KdTree, MAX_LEAF_CAP};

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

/// The squared distance as every search in this crate evaluates it.
#[inline(always)]
pub fn dist_sq<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    let mut s = 0.0;
    for k in 0..D {
        let t = a[k] - b[k];
        s += t * t;
    }
    s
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

/// A kd-tree and the neighbour lists of its points, both in tree order: row s of `csr`
/// lists the tree positions of the neighbours of the point at tree position s, in
/// increasing order.
pub struct TreeNeighbours<const D: usize> {
    pub tree: KdTree<D>,
    pub csr: Csr,
}

impl<const D: usize> TreeNeighbours<D> {
    /// Builds the tree and searches every point's neighbours within `radius`.
    pub fn new(points: &[[f64; D]], radius: f64) -> Result<Self> {
        let radius_sq = check_radius(radius)?;
        check_len(points.len())?;
        let tree = KdTree::build(points);
        let parts = search(&tree, radius_sq, Output::TreeOrder);
        let csr = concat_parts(tree.points.len(), &parts);
        Ok(Self { tree, csr })
    }

    /// Permutes a per-node array (`width` values per node) from input order to tree order.
    pub fn to_tree_order<T: Copy + Send + Sync>(&self, values: &[T], width: usize) -> Vec<T> {
        let perm = &self.tree.perm;
        let mut out = Vec::with_capacity(values.len());
        out.par_extend(perm.par_iter().flat_map_iter(|&o| {
            values[o as usize * width..(o as usize + 1) * width]
                .iter()
                .copied()
        }));
        out
    }

    /// Permutes a per-node array (`width` values per node) from tree order to input order.
    pub fn to_input_order<T: Copy + Send + Sync + Default>(
        &self,
        values: &[T],
        width: usize,
    ) -> Vec<T> {
        let mut out = vec![T::default(); values.len()];
        let inverse = self.inverse_perm();
        out.par_chunks_mut(width)
            .zip(inverse.par_iter())
            .for_each(|(dst, &s)| {
                dst.copy_from_slice(&values[s as usize * width..(s as usize + 1) * width])
            });
        out
    }

    /// `inverse[o]` is the tree position of the point of input index o.
    pub fn inverse_perm(&self) -> Vec<u32> {
        inverse_of(&self.tree.perm)
    }

    /// The neighbour lists in input order with increasing indices in every row.
    pub fn into_input_order(self) -> Csr {
        let perm = &self.tree.perm;
        let inverse = self.inverse_perm();
        let counts: Vec<usize> = inverse
            .par_iter()
            .map(|&s| self.csr.row_len(s as usize))
            .collect();
        let offsets = Csr::offsets_from_counts(&counts);
        let mut indices = vec![0u32; self.csr.indices.len()];
        let csr = &self.csr;
        let use_avx2 = avx2_available();
        par_row_chunks(&offsets, &mut indices, |r0, r1, piece| {
            #[cfg(target_arch = "x86_64")]
            if use_avx2 {
                // SAFETY: the CPU supports the features (checked at run time above).
                return unsafe { x86::map_sort_rows(csr, perm, &inverse, &offsets, r0, r1, piece) };
            }
            let _ = use_avx2;
            map_sort_rows(csr, perm, &inverse, &offsets, r0, r1, piece)
        });
        Csr { offsets, indices }
    }
}

/// Rows r0..r1 of the input-order CSR (`piece` holds exactly them): row o is the tree row
/// `inverse[o]` of `csr` mapped through `perm` and sorted.
#[inline(always)]
fn map_sort_rows(
    csr: &Csr,
    perm: &[u32],
    inverse: &[u32],
    offsets: &[usize],
    r0: usize,
    r1: usize,
    piece: &mut [u32],
) {
    let base = offsets[r0];
    let mut scratch = vec![0u32; SMALL_ROW];
    let mut keys = RankKeys::new();
    for o in r0..r1 {
        let row = &mut piece[offsets[o] - base..offsets[o + 1] - base];
        let src = csr.row(inverse[o] as usize);
        if row.len() <= SMALL_ROW {
            let mapped = &mut scratch[..row.len()];
            for (dst, &t) in mapped.iter_mut().zip(src) {
                *dst = perm[t as usize];
            }
            keys.sort_into(mapped, row);
        } else {
            for (dst, &t) in row.iter_mut().zip(src) {
                *dst = perm[t as usize];
            }
            row.sort_unstable();
        }
    }
}

/// `inverse[perm[s]] = s`.
fn inverse_of(perm: &[u32]) -> Vec<u32> {
    let mut inverse = vec![0u32; perm.len()];
    for (s, &o) in perm.iter().enumerate() {
        inverse[o as usize] = s as u32;
    }
    inverse
}

/// Calls `f(r0, r1, rows)` for chunks of consecutive rows r0..r1 of about equal work, in
/// parallel; `rows` is the part of `data` that holds them.
fn par_row_chunks<F>(offsets: &[usize], data: &mut [u32], f: F)
where
    F: Fn(usize, usize, &mut [u32]) + Sync,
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
        let (head, tail) = rest.split_at_mut(offsets[w[1]] - offsets[w[0]]);
        pieces.push((w[0], w[1], head));
        rest = tail;
    }
    pieces
        .into_par_iter()
        .for_each(|(r0, r1, piece)| f(r0, r1, piece));
}

/// Rows up to this length are sorted by counting ranks (branch-free, vectorised), longer
/// ones by `sort_unstable`.
const SMALL_ROW: usize = 128;

/// Scratch space of the rank sort.
struct RankKeys {
    signed: Vec<i32>,
}

impl RankKeys {
    fn new() -> Self {
        Self {
            signed: vec![i32::MAX; SMALL_ROW + 8],
        }
    }

    /// Writes the distinct values `keys` (at most [`SMALL_ROW`]) into `out` in increasing
    /// order: the rank of a value is the number of values below it.
    #[inline(always)]
    fn sort_into(&mut self, keys: &[u32], out: &mut [u32]) {
        let n = keys.len();
        assert!(n <= SMALL_ROW && out.len() == n);
        let padded = n.div_ceil(8) * 8;
        let signed = &mut self.signed[..padded];
        // signed keys with the order of the unsigned ones (SSE2/AVX2 compare signed lanes);
        // the padding (i32::MAX) is above every key and never counted
        for (s, &k) in signed.iter_mut().zip(keys) {
            *s = (k ^ 0x8000_0000) as i32;
        }
        signed[n..].fill(i32::MAX);
        let signed = &self.signed[..padded];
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

/// What the search writes in a row.
#[derive(Clone, Copy)]
enum Output {
    /// Tree positions, increasing.
    TreeOrder,
    /// Input indices: sorted increasingly, or in increasing tree position.
    Input { sort: bool },
}

/// The rows of a consecutive group of leaves: row lengths and the concatenated rows.
struct Part {
    counts: Vec<u32>,
    found: Vec<u32>,
}

/// `BYTE_BITS[b]` lists the set bits of the byte b, lowest first (padded with 0).
static BYTE_BITS: [[u32; 8]; 256] = {
    let mut t = [[0u32; 8]; 256];
    let mut b = 0;
    while b < 256 {
        let mut k = 0;
        let mut j = 0;
        while j < 8 {
            if b & (1 << j) != 0 {
                t[b][k] = j as u32;
                k += 1;
            }
            j += 1;
        }
        b += 1;
    }
    t
};

fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("popcnt")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Leaf-batched search over all leaves, in parallel over groups of leaves that are whole
/// subtrees.
fn search<const D: usize>(tree: &KdTree<D>, radius_sq: f64, output: Output) -> Vec<Part> {
    // about 16 groups per thread, a power of two so that every group is a subtree
    let wanted = (rayon::current_num_threads() * 16).next_power_of_two();
    let group_depth = wanted.ilog2().min(tree.depth);
    let first = (1usize << group_depth) - 1;
    let use_avx2 = avx2_available();
    (first..2 * first + 1)
        .into_par_iter()
        .map(|q| match tree.leaf_cap {
            8 => search_subtree::<D, 8>(tree, q, radius_sq, output, use_avx2),
            16 => search_subtree::<D, 16>(tree, q, radius_sq, output, use_avx2),
            24 => search_subtree::<D, 24>(tree, q, radius_sq, output, use_avx2),
            32 => search_subtree::<D, 32>(tree, q, radius_sq, output, use_avx2),
            cap => unreachable!("leaf capacity {cap}"),
        })
        .collect()
}

fn search_subtree<const D: usize, const CAP: usize>(
    tree: &KdTree<D>,
    q: usize,
    radius_sq: f64,
    output: Output,
    use_avx2: bool,
) -> Part {
    #[cfg(target_arch = "x86_64")]
    if use_avx2 {
        // SAFETY: the CPU supports the features (checked at run time by the caller).
        return unsafe { x86::search_subtree::<D, CAP>(tree, q, radius_sq, output) };
    }
    let _ = use_avx2;
    search_group::<D, CAP, _, _, _>(
        tree,
        q,
        radius_sq,
        output,
        portable::box_mask::<D>,
        portable::leaf_mask::<D, CAP>,
        portable::emit,
    )
}

/// The rows of the leaves under node q. `box_mask(p, lo, hi, c, r²)` has bit j set when
/// box 4c + j of the structure-of-arrays boxes `lo`, `hi` is within reach of p;
/// `leaf_mask(p, block, r²)` bit j when slot j of the leaf block is;
/// `emit(byte, lanes, dst)` writes to `dst` the lanes of the set bits of `byte`, in order.
#[inline(always)]
fn search_group<const D: usize, const CAP: usize, BM, LM, EM>(
    tree: &KdTree<D>,
    q: usize,
    radius_sq: f64,
    output: Output,
    box_mask: BM,
    leaf_mask: LM,
    emit: EM,
) -> Part
where
    BM: Fn(&[f64; D], &[f64], &[f64], usize, f64) -> u32,
    LM: Fn(&[f64; D], &[f64], f64) -> u64,
    EM: Fn(usize, &[u32; 8], &mut [u32; 8]),
{
    let first_leaf = tree.first_leaf();
    let (s0, s1) = tree.ranges[q];
    let mut near_lists = Vec::new();
    tree.near_leaves_under(q, radius_sq, &mut near_lists);
    let leaf0 = tree.ranges[first_leaf..].partition_point(|r| r.0 < s0);
    let mut counts = Vec::with_capacity(s1 - s0);
    let mut found: Vec<u32> = Vec::new();
    let mut lo: Vec<f64> = Vec::new();
    let mut hi: Vec<f64> = Vec::new();
    let mut close: Vec<u32> = Vec::new();
    let mut row: Vec<u32> = Vec::new();
    let mut sorted: Vec<u32> = vec![0; SMALL_ROW];
    let mut keys = RankKeys::new();
    let mut offsets = [0u32; MAX_LEAF_CAP];
    for (leaf, near) in (leaf0..).zip(&near_lists) {
        let nb = near.len();
        let padded = nb.div_ceil(4) * 4;
        // the boxes of the near leaves, structure of arrays, padded with empty boxes
        lo.clear();
        hi.clear();
        lo.resize(D * padded, f64::INFINITY);
        hi.resize(D * padded, f64::INFINITY);
        for (i, &c) in near.iter().enumerate() {
            let b = &tree.bounds[first_leaf + c as usize];
            for k in 0..D {
                lo[k * padded + i] = b.lo[k];
                hi[k * padded + i] = b.hi[k];
            }
        }
        if close.len() < padded + 4 {
            close.resize(padded + 4, 0);
        }
        if row.len() < nb * CAP + 8 {
            row.resize(nb * CAP + 8, 0);
        }
        let (s, e) = tree.ranges[first_leaf + leaf];
        for p in &tree.points[s..e] {
            // the near leaves whose box is within reach of p, appended branch-free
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
            // their points within reach of p, appended branch-free 8 slots at a time
            let mut len = 0usize;
            for &i in &close[..nc] {
                let other = near[i as usize] as usize;
                let m = leaf_mask(p, tree.leaf_block(other), radius_sq);
                let ids: &[u32] = match output {
                    Output::TreeOrder => {
                        let base = tree.ranges[first_leaf + other].0 as u32;
                        for (j, v) in offsets[..CAP].iter_mut().enumerate() {
                            *v = base + j as u32;
                        }
                        &offsets[..CAP]
                    }
                    Output::Input { .. } => &tree.leaf_ids[other * CAP..(other + 1) * CAP],
                };
                for g in 0..CAP / 8 {
                    let byte = ((m >> (8 * g)) & 0xff) as usize;
                    let lanes: &[u32; 8] = ids[8 * g..8 * g + 8].try_into().unwrap();
                    let dst: &mut [u32; 8] = (&mut row[len..len + 8]).try_into().unwrap();
                    emit(byte, lanes, dst);
                    len += byte.count_ones() as usize;
                }
            }
            let hits = &mut row[..len];
            match output {
                Output::Input { sort: true } if len <= SMALL_ROW => {
                    let out = &mut sorted[..len];
                    keys.sort_into(hits, out);
                    found.extend_from_slice(out);
                }
                Output::Input { sort: true } => {
                    hits.sort_unstable();
                    found.extend_from_slice(hits);
                }
                _ => found.extend_from_slice(hits),
            }
            counts.push(len as u32);
        }
        if leaf == leaf0 && s1 - s0 > e - s {
            // room for the group, estimated from its first leaf
            let estimate = found.len() * (s1 - s0) / (e - s).max(1);
            found.reserve(estimate + estimate / 8);
        }
    }
    Part { counts, found }
}

/// Portable kernels (plain scalar code), the same expressions as the AVX2 ones.
mod portable {
    use super::BYTE_BITS;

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
}

/// AVX2 kernels, selected at run time. No fused multiply-add: every squared distance is
/// the same IEEE expression as in the portable code, `((t_0² + t_1²) + t_2²)` with each
/// square and sum rounded (and `0 + t_0² = t_0²` exactly).
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Output, Part, BYTE_BITS};
    use crate::csr::Csr;
    use crate::tree::KdTree;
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

    /// See `portable::box_mask`. The gap on an axis is max(lo − p, p − hi, 0): the same
    /// value as the branches of `Bounds::point_gap_sq` (one of the differences is ≤ 0).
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
        let v = _mm256_permutevar8x32_epi32(load8(lanes), load8(&BYTE_BITS[byte]));
        // SAFETY: `dst` is 32 writable bytes; the store has no alignment requirement.
        unsafe { _mm256_storeu_si256(dst.as_mut_ptr().cast(), v) }
    }

    #[target_feature(enable = "avx2,popcnt")]
    pub fn search_subtree<const D: usize, const CAP: usize>(
        tree: &KdTree<D>,
        q: usize,
        radius_sq: f64,
        output: Output,
    ) -> Part {
        super::search_group::<D, CAP, _, _, _>(
            tree,
            q,
            radius_sq,
            output,
            |p, lo, hi, c, r2| box_mask::<D>(p, lo, hi, c, r2),
            |p, block, r2| leaf_mask::<D, CAP>(p, block, r2),
            |byte, lanes, dst| emit(byte, lanes, dst),
        )
    }

    #[target_feature(enable = "avx2,popcnt")]
    pub fn map_sort_rows(
        csr: &Csr,
        perm: &[u32],
        inverse: &[u32],
        offsets: &[usize],
        r0: usize,
        r1: usize,
        piece: &mut [u32],
    ) {
        super::map_sort_rows(csr, perm, inverse, offsets, r0, r1, piece)
    }
}

/// The tree-order CSR from the parts.
fn concat_parts(n: usize, parts: &[Part]) -> Csr {
    let mut offsets = Vec::with_capacity(n + 1);
    offsets.push(0usize);
    let mut total = 0usize;
    for part in parts {
        for &c in &part.counts {
            total += c as usize;
            offsets.push(total);
        }
    }
    let mut indices = vec![0u32; total];
    let mut rest: &mut [u32] = &mut indices;
    let mut targets = Vec::with_capacity(parts.len());
    for part in parts {
        let (head, tail) = rest.split_at_mut(part.found.len());
        targets.push(head);
        rest = tail;
    }
    targets
        .into_par_iter()
        .zip(parts.par_iter())
        .for_each(|(dst, part)| dst.copy_from_slice(&part.found));
    Csr { offsets, indices }
}

/// The input-order CSR from parts whose rows already hold input indices: row o is the
/// row of tree position `inverse[o]`.
fn gather_parts(perm: &[u32], parts: &[Part]) -> Csr {
    let n = perm.len();
    let inverse = inverse_of(perm);
    // every tree row as a slice of its part
    let mut rows: Vec<&[u32]> = vec![&[][..]; n];
    let mut rest: &mut [&[u32]] = &mut rows;
    let mut pieces = Vec::with_capacity(parts.len());
    for part in parts {
        let (head, tail) = rest.split_at_mut(part.counts.len());
        pieces.push(head);
        rest = tail;
    }
    pieces
        .into_par_iter()
        .zip(parts.par_iter())
        .for_each(|(dst, part)| {
            let mut at = 0usize;
            for (d, &c) in dst.iter_mut().zip(&part.counts) {
                *d = &part.found[at..at + c as usize];
                at += c as usize;
            }
        });
    let counts: Vec<usize> = inverse
        .par_iter()
        .map(|&s| rows[s as usize].len())
        .collect();
    let offsets = Csr::offsets_from_counts(&counts);
    let mut indices = vec![0u32; offsets[n]];
    par_row_chunks(&offsets, &mut indices, |r0, r1, piece| {
        let base = offsets[r0];
        for o in r0..r1 {
            piece[offsets[o] - base..offsets[o + 1] - base]
                .copy_from_slice(rows[inverse[o] as usize]);
        }
    });
    Csr { offsets, indices }
}

/// All neighbour lists of `points` (row-major, `dim` = 2 or 3 values per point) within
/// `radius`, in input order, each row sorted increasingly.
pub fn neighbours(points: &[f64], dim: usize, radius: f64) -> Result<Csr> {
    neighbours_ordered(points, dim, radius, true)
}

/// [`neighbours`] with the order within each row chosen: increasing indices when
/// `sort_rows`, otherwise the kd-tree order of the neighbours (the order of the points in
/// `KdTree::points`), which saves the sort. Either way the rows are a deterministic
/// function of the points: the same bit for bit on every run and any number of threads.
pub fn neighbours_ordered(points: &[f64], dim: usize, radius: f64, sort_rows: bool) -> Result<Csr> {
    crate::error::check_finite("points", points, dim)?;
    match dim {
        2 => search_input_order(crate::as_points::<2>(points)?, radius, sort_rows),
        3 => search_input_order(crate::as_points::<3>(points)?, radius, sort_rows),
        _ => Err(crate::bad_dim(dim)),
    }
}

fn search_input_order<const D: usize>(points: &[[f64; D]], radius: f64, sort: bool) -> Result<Csr> {
    let radius_sq = check_radius(radius)?;
    check_len(points.len())?;
    let t0 = std::time::Instant::now();
    let tree = KdTree::build(points);
    let t1 = std::time::Instant::now();
    let parts = search(&tree, radius_sq, Output::Input { sort });
    let t2 = std::time::Instant::now();
    let r = gather_parts(&tree.perm, &parts);
    let t3 = std::time::Instant::now();
    if std::env::var("NB_T").is_ok() {
        eprintln!(
            "  [sort={sort}] build {:.3} search {:.3} gather {:.3}",
            (t1 - t0).as_secs_f64(),
            (t2 - t1).as_secs_f64(),
            (t3 - t2).as_secs_f64()
        );
    }
    Ok(r)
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
}
