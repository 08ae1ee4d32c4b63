//! A balanced kd-tree over a permuted copy of the points, for fixed-radius queries.
//!
//! The tree is implicit and complete: depth L is the smallest with ⌈N / 2^L⌉ ≤ the leaf
//! size; every internal node splits its index range at the middle (count median) along
//! the widest extent of its points (judged on a strided sample), so node k has children
//! 2k + 1 and 2k + 2 and the leaves cover consecutive ranges of the permuted order.
//! Bounding boxes are tight. The build is deterministic (no randomness;
//! `select_nth_unstable_by` is deterministic, and the parallel recursion only splits work
//! that is independent), so the permutation — and every result computed in tree order —
//! is reproducible bit for bit, on any number of threads.
//!
//! Besides the points in tree order, every leaf is stored as a padded block, structure of
//! arrays (`leaf_coords`, `leaf_ids`), for the vectorised distance tests of the search.

use rayon::prelude::*;

/// Largest number of points per leaf, by dimension (at most [`MAX_LEAF_CAP`]). Leaves
/// hold between about half this and this many points. Measured at 10^6 uniform points
/// (leaves of 15-16 or 30-31 points there), 32 was as fast as 16 in 2D and faster in 3D,
/// and saves a level of the build.
pub const fn leaf_size(dim: usize) -> usize {
    match dim {
        2 => 32,
        _ => 32,
    }
}

/// The near lists of the search are made for nodes this many levels above the leaves;
/// each point then tests the boxes of the leaves under the near nodes of its node
/// (measured: one level up pays a little in 2D, not in 3D).
pub const fn near_level_gap(dim: usize) -> u32 {
    match dim {
        2 => 1,
        _ => 0,
    }
}

/// Lanes per SIMD block: a leaf block is padded to a multiple of this.
pub const LANES: usize = 8;

/// The largest padded leaf the search is compiled for.
pub const MAX_LEAF_CAP: usize = 32;

const _: () = assert!(leaf_size(2) <= MAX_LEAF_CAP && leaf_size(3) <= MAX_LEAF_CAP);

/// An axis-aligned box.
#[derive(Clone, Copy, Debug)]
pub struct Bounds<const D: usize> {
    pub lo: [f64; D],
    pub hi: [f64; D],
}

impl<const D: usize> Bounds<D> {
    fn empty() -> Self {
        Self {
            lo: [f64::INFINITY; D],
            hi: [f64::NEG_INFINITY; D],
        }
    }

    fn include(&mut self, p: &[f64; D]) {
        for k in 0..D {
            self.lo[k] = self.lo[k].min(p[k]);
            self.hi[k] = self.hi[k].max(p[k]);
        }
    }

    fn union(a: &Self, b: &Self) -> Self {
        let mut u = *a;
        for k in 0..D {
            u.lo[k] = u.lo[k].min(b.lo[k]);
            u.hi[k] = u.hi[k].max(b.hi[k]);
        }
        u
    }

    /// Squared distance between two boxes, computed so that it never exceeds the
    /// squared distance `Σ_k (p_k − q_k)²` of any two points p ∈ self, q ∈ other as the
    /// same floating-point expression evaluates it (rounding is monotone: for p_k ≤
    /// self.hi_k < other.lo_k ≤ q_k the rounded other.lo_k − self.hi_k is at most the
    /// rounded q_k − p_k, squares and sums of larger non-negative terms are not smaller).
    ///
    /// The gap on an axis is max(other.lo − self.hi, self.lo − other.hi, 0), branch-free:
    /// when the boxes are apart on the axis exactly one difference is positive (the sign
    /// of a rounded difference is exact), otherwise both are ≤ 0 and the gap is 0.
    #[inline]
    pub fn gap_sq(&self, other: &Self) -> f64 {
        let mut s = 0.0;
        for k in 0..D {
            let g = max0(other.lo[k] - self.hi[k], self.lo[k] - other.hi[k]);
            s += g * g;
        }
        s
    }

    /// Squared distance from a point to the box, with the same guarantee as `gap_sq`
    /// (the gap on an axis is max(lo − p, p − hi, 0), the search's vectorised box test
    /// evaluates the same expression).
    #[inline]
    pub fn point_gap_sq(&self, p: &[f64; D]) -> f64 {
        let mut s = 0.0;
        for k in 0..D {
            let g = max0(self.lo[k] - p[k], p[k] - self.hi[k]);
            s += g * g;
        }
        s
    }

    fn widest_axis(&self) -> usize {
        let mut best = 0;
        for k in 1..D {
            if self.hi[k] - self.lo[k] > self.hi[best] - self.lo[best] {
                best = k;
            }
        }
        best
    }
}

/// The kd-tree: points in tree order, the permutation back to the input order, and the
/// bounds and index ranges of every node.
pub struct KdTree<const D: usize> {
    /// Points in tree order (left empty by the internal builds that only search).
    pub points: Vec<[f64; D]>,
    /// `perm[s]` is the input index of the point at tree position s.
    pub perm: Vec<u32>,
    /// Tree depth L (2^L leaves).
    pub depth: u32,
    /// Bounds of the nodes, implicit layout (root 0, children 2k+1, 2k+2).
    pub bounds: Vec<Bounds<D>>,
    /// Range [start, end) of tree positions covered by each node.
    pub ranges: Vec<(usize, usize)>,
    /// Slots per leaf in `leaf_coords`: the largest leaf rounded up to [`LANES`].
    pub leaf_cap: usize,
    /// The coordinates of every leaf, structure of arrays and padded: leaf l (counted
    /// from the first leaf), axis k, point j is at `(l * D + k) * leaf_cap + j`; slots past
    /// the leaf's points hold +∞, so that no distance to them is below any radius.
    pub leaf_coords: Vec<f64>,
    /// The input indices of the points of every leaf, same slots as `leaf_coords` (leaf
    /// l, point j at `l * leaf_cap + j`; padding u32::MAX).
    pub leaf_ids: Vec<u32>,
}

impl<const D: usize> KdTree<D> {
    /// Builds the tree over `points` (input order). N must fit in u32.
    pub fn build(points: &[[f64; D]]) -> Self {
        Self::build_with(points, true)
    }

    /// [`KdTree::build`], leaving `points` empty unless `keep_points` (the search itself
    /// reads the leaf blocks only).
    pub(crate) fn build_with(points: &[[f64; D]], keep_points: bool) -> Self {
        let n = points.len();
        let leaf = leaf_size(D);
        let mut depth = 0u32;
        while n.div_ceil(1 << depth) > leaf {
            depth += 1;
        }
        let mut items: Vec<([f64; D], u32)> = points
            .par_iter()
            .enumerate()
            .map(|(i, p)| (*p, i as u32))
            .collect();
        split(&mut items, depth);
        let perm: Vec<u32> = items.par_iter().map(|x| x.1).collect();
        let n_nodes = (1usize << (depth + 1)) - 1;
        let mut ranges = vec![(0usize, 0usize); n_nodes];
        ranges[0] = (0, n);
        for k in 0..(n_nodes - (1usize << depth)) {
            let (s, e) = ranges[k];
            let mid = s + (e - s) / 2;
            ranges[2 * k + 1] = (s, mid);
            ranges[2 * k + 2] = (mid, e);
        }
        let first_leaf = (1usize << depth) - 1;
        let n_leaves = 1usize << depth;
        let leaf_cap = n.div_ceil(n_leaves).div_ceil(LANES).max(1) * LANES;
        let mut bounds = vec![Bounds::empty(); n_nodes];
        let mut leaf_coords = vec![0.0; n_leaves * D * leaf_cap];
        let mut leaf_ids = vec![0u32; n_leaves * leaf_cap];
        bounds[first_leaf..]
            .par_iter_mut()
            .zip(leaf_coords.par_chunks_mut(D * leaf_cap))
            .zip(leaf_ids.par_chunks_mut(leaf_cap))
            .zip(ranges[first_leaf..].par_iter())
            .for_each(|(((b, block), ids), &(s, e))| {
                let leaf = &items[s..e];
                for (k, lane) in block.chunks_mut(leaf_cap).enumerate() {
                    for (dst, (p, _)) in lane.iter_mut().zip(leaf) {
                        *dst = p[k];
                    }
                    lane[e - s..].fill(f64::INFINITY);
                }
                for (dst, (p, i)) in ids.iter_mut().zip(leaf) {
                    *dst = *i;
                    b.include(p);
                }
                ids[e - s..].fill(u32::MAX);
            });
        for k in (0..first_leaf).rev() {
            bounds[k] = Bounds::union(&bounds[2 * k + 1], &bounds[2 * k + 2]);
        }
        let points = if keep_points {
            items.par_iter().map(|x| x.0).collect()
        } else {
            Vec::new()
        };
        Self {
            points,
            perm,
            depth,
            bounds,
            ranges,
            leaf_cap,
            leaf_coords,
            leaf_ids,
        }
    }

    /// The padded coordinate block of leaf `l` (counted from the first leaf).
    #[inline]
    pub fn leaf_block(&self, l: usize) -> &[f64] {
        let size = D * self.leaf_cap;
        &self.leaf_coords[l * size..(l + 1) * size]
    }

    /// For every node of depth `level` under node `q` (in order), the nodes of that depth
    /// (counted from the first one, increasing) whose box lies closer than √radius_sq to
    /// its box: a dual-tree traversal, which shares the pruning of the upper levels among
    /// the nodes under q. `out` is resized to the number of those nodes under q.
    pub fn near_nodes_under(&self, q: usize, level: u32, radius_sq: f64, out: &mut Vec<Vec<u32>>) {
        let count = 1usize << (level - node_depth(q));
        out.resize_with(count, Vec::new);
        for v in out.iter_mut() {
            v.clear();
        }
        let first = (1usize << level) - 1;
        // the leftmost node of depth `level` under q, counted from `first`
        let base = (q + 1) * count - 1 - first;
        self.dual(q, 0, radius_sq, first, base, out);
    }

    fn dual(
        &self,
        q: usize,
        r: usize,
        radius_sq: f64,
        first: usize,
        base: usize,
        out: &mut [Vec<u32>],
    ) {
        if self.bounds[q].gap_sq(&self.bounds[r]) >= radius_sq {
            return;
        }
        let (dq, dr) = (node_depth(q), node_depth(r));
        if dr < dq {
            // r is the larger node: open it (left first, so lists come out increasing)
            self.dual(q, 2 * r + 1, radius_sq, first, base, out);
            self.dual(q, 2 * r + 2, radius_sq, first, base, out);
        } else if q >= first {
            // both are at the level (same depth)
            out[q - first - base].push((r - first) as u32);
        } else {
            for qc in [2 * q + 1, 2 * q + 2] {
                self.dual(qc, 2 * r + 1, radius_sq, first, base, out);
                self.dual(qc, 2 * r + 2, radius_sq, first, base, out);
            }
        }
    }

    /// Index of the first leaf in the implicit layout.
    pub fn first_leaf(&self) -> usize {
        (1usize << self.depth) - 1
    }

    /// Number of leaves.
    pub fn n_leaves(&self) -> usize {
        1usize << self.depth
    }

    /// Pushes onto `out` the leaves whose box lies closer than √radius_sq to `query`.
    pub fn leaves_near(&self, query: &Bounds<D>, radius_sq: f64, out: &mut Vec<usize>) {
        let first_leaf = self.first_leaf();
        let mut stack = [0usize; 64];
        let mut top = 1usize;
        stack[0] = 0;
        while top > 0 {
            top -= 1;
            let k = stack[top];
            if self.bounds[k].gap_sq(query) >= radius_sq {
                continue;
            }
            if k >= first_leaf {
                out.push(k);
            } else {
                stack[top] = 2 * k + 2;
                stack[top + 1] = 2 * k + 1;
                top += 2;
            }
        }
    }
}

/// max(a, b, 0) for non-NaN a, b, as `maxsd` computes it (the sign of a zero result is
/// irrelevant: it is squared).
#[inline(always)]
fn max0(a: f64, b: f64) -> f64 {
    let m = if a > b { a } else { b };
    if m > 0.0 {
        m
    } else {
        0.0
    }
}

/// Depth of node k in the implicit layout (root 0).
#[inline]
fn node_depth(k: usize) -> u32 {
    (k + 1).ilog2()
}

/// Recursively partitions `items` at the middle along the widest axis, `levels` times.
/// The widest axis is judged on a strided sample of at most about 256 points (any
/// deterministic choice of axis is correct; this one is nearly as good as the full
/// extent and saves a pass over the points per level).
fn split<const D: usize>(items: &mut [([f64; D], u32)], levels: u32) {
    if levels == 0 || items.len() < 2 {
        return;
    }
    let step = (items.len() / 256).max(1);
    let bounds = items
        .iter()
        .step_by(step)
        .fold(Bounds::empty(), |mut b, (p, _)| {
            b.include(p);
            b
        });
    let axis = bounds.widest_axis();
    let mid = items.len() / 2;
    // `is_less` is `<` on the coordinate (finite): a strict weak order; ties land on
    // either side, deterministically
    items.select_nth_unstable_by(mid, |a, b| {
        if a.0[axis] < b.0[axis] {
            std::cmp::Ordering::Less
        } else {
            std::cmp::Ordering::Greater
        }
    });
    let (left, right) = items.split_at_mut(mid);
    if left.len() > 4096 {
        rayon::join(|| split(left, levels - 1), || split(right, levels - 1));
    } else {
        split(left, levels - 1);
        split(right, levels - 1);
    }
}
