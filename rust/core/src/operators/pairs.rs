//! Matrix-free sums over the pairs of a cell grid, every pair evaluated once: the fast
//! path of ∇*1 from positions (SPH, R0, R1, Adami) on the clouds a [`CellGrid`] suits.
//!
//! The first pass walks the grid a row of cells at a time. Each pair (i, j) closer than
//! the radius, i before j in grid order, is found once (the candidates filtered with
//! their r² kept, eight at a time with AVX-512, see [`crate::simd::lanes::within`]); the
//! kernel terms of the row's pairs are then evaluated element by element (vectorised,
//! the same bits at any width), and each pair adds W_ij to both Shepard sums (W_ij =
//! W_ji). The candidates of a point are the points after it in its own cell and in the
//! next two cells of its row, and the 5-cell runs of the rows after its own within
//! reach: 3 contiguous runs in 2D, 13 in 3D, half the full stencil. The pairs found are
//! kept with their kernel slope F_ij (∇W_ij = F_ij r_ij) in a [`HalfPairs`] list: half
//! of the directed neighbour list, written once, with no counting pass. The sums after
//! the volumes (the gradient sums, R1's moments and its second sum) read that list: no
//! candidates beyond the radius and no kernel evaluations, each pair adding to both
//! ends (∇W_ji = −∇W_ij).
//!
//! Determinism: the layers of cells along the last axis are grouped in blocks of
//! `B ≥ REACH` layers (B depends on the grid alone). The even blocks run in parallel,
//! then the odd ones; a block adds only to the points of its layers and of the REACH
//! layers after it, so the blocks of one phase write disjoint ranges, and every node
//! receives its additions in an order fixed by the grid: the sums are the same bit for
//! bit on any number of threads.

use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

use crate::error::Result;
use crate::neighbours::grid::{CellGrid, REACH};
use crate::neighbours::permutation::{scatter_runs, SCATTER_RUN};
use crate::operators::families::{Family, FastPath};
use crate::operators::kernel::PairKernel;
use crate::operators::renormalisation::r1_inverses;
use crate::simd::lanes::{separations, total, within, LANES, WITHIN_SLACK};
use crate::simd::{builds, Simd};

/// The part of a per-node array a block may add to (grid positions `base..`).
pub struct Window<'a, T> {
    base: usize,
    data: &'a mut [T],
}

impl<T> Window<'_, T> {
    /// The entry of grid position s (in the window: checked in debug builds; the
    /// blocks' windows cover every pair end by construction, see [`CellGrid::phase_windows`]).
    #[inline(always)]
    pub fn at(&mut self, s: usize) -> &mut T {
        debug_assert!(s >= self.base && s - self.base < self.data.len());
        // SAFETY: a block adds only to its own layers and the REACH layers after them,
        // which its window spans (the pair ends lie at most REACH layers apart).
        unsafe { self.data.get_unchecked_mut(s.wrapping_sub(self.base)) }
    }
}

/// The pairs (i, j), i < j, whose first point lies in one block of layers.
struct Block {
    /// Grid position of the block's first point.
    first: usize,
    /// The pairs of point `first + k`: `offsets[k]..offsets[k + 1]`.
    offsets: Vec<u32>,
    /// Their second points j (grid positions).
    later: Vec<u32>,
    /// Their kernel slopes F_ij (units: 1/length^(d+2)), from the first pass (which
    /// shares the square root with W_ij).
    slopes: Vec<f64>,
}

/// The pairs of a grid's points closer than the kernel support, each once, by blocks of
/// layers.
pub struct HalfPairs {
    blocks: Vec<Block>,
    /// The number of points of the grid the pairs were found on.
    points: usize,
}

impl HalfPairs {
    /// Number of pairs (each counted once).
    pub fn len(&self) -> usize {
        self.blocks.iter().map(|b| b.later.len()).sum()
    }

    /// The number of other points closer than the support, per point (grid order).
    pub fn neighbour_counts(&self, n: usize) -> Vec<usize> {
        let mut counts = vec![0usize; n];
        for block in &self.blocks {
            for (k, bounds) in block.offsets.windows(2).enumerate() {
                counts[block.first + k] += (bounds[1] - bounds[0]) as usize;
            }
            for &j in &block.later {
                counts[j as usize] += 1;
            }
        }
        counts
    }

    /// True when no two points are closer than the support.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Adds every pair into `acc` (one entry per point, grid order) as `sum` says, with
    /// the slopes F_ij kept by the first pass.
    pub fn for_each<const D: usize, S: PairSum<D>>(
        &self,
        grid: &CellGrid<D>,
        acc: &mut [S::Acc],
        sum: &S,
    ) {
        self.for_each_with(Simd::detect(), grid, acc, sum)
    }

    /// [`Self::for_each`] by the build `simd` (which the CPU must run).
    fn for_each_with<const D: usize, S: PairSum<D>>(
        &self,
        simd: Simd,
        grid: &CellGrid<D>,
        acc: &mut [S::Acc],
        sum: &S,
    ) {
        let points = &grid.points;
        self.by_blocks(grid, acc, |block, window| {
            visit_in(simd, block, points, sum, window)
        })
    }

    /// `visit_block(block, window)` for every block, with the part of `acc` (one entry
    /// per point, grid order) it adds to: the even blocks in parallel, then the odd ones
    /// (the order that keeps the sums' bits on any number of threads, see the module's
    /// note).
    fn by_blocks<const D: usize, T: Send>(
        &self,
        grid: &CellGrid<D>,
        acc: &mut [T],
        visit_block: impl Fn(&Block, &mut Window<'_, T>) + Sync,
    ) {
        assert_eq!(acc.len(), grid.points.len(), "one entry per point");
        for phase in 0..2 {
            grid.phase_windows(phase, acc)
                .into_par_iter()
                .for_each(|(k, mut window)| visit_block(&self.blocks[k], &mut window));
        }
    }
}

/// [`CellGrid::find_block`] as a free function, for [`builds!`].
#[inline(always)]
fn find_block_of<const D: usize, K: PairKernel>(
    grid: &CellGrid<D>,
    simd: Simd,
    layers: std::ops::Range<usize>,
    kernel: &K,
    window: &mut Window<'_, f64>,
) -> (Block, f64) {
    grid.find_block(simd, layers, kernel, window)
}

builds! {
    /// [`CellGrid::find_block`] in the build `build` names (the build the candidate
    /// filter [`within`] runs is `build` too).
    [avx512, avx2] fn find_block_in[const D: usize, K: PairKernel][D, K](
        grid: &CellGrid<D>,
        build: Simd,
        layers: std::ops::Range<usize>,
        kernel: &K,
        window: &mut Window<'_, f64>,
    ) -> (Block, f64) = find_block_of;
}

builds! {
    /// [`visit`] in the build `simd` names.
    [avx512, avx2] fn visit_in[const D: usize, S: PairSum<D>][D, S](
        block: &Block,
        points: &[[f64; D]],
        sum: &S,
        window: &mut Window<'_, S::Acc>,
    ) -> () = visit;
}

/// The pairs of one block, LANES at a time: the separations recomputed from the
/// positions, the slopes read from the list.
#[inline(always)]
fn visit<const D: usize, S: PairSum<D>>(
    block: &Block,
    points: &[[f64; D]],
    sum: &S,
    window: &mut Window<'_, S::Acc>,
) {
    for (k, bounds) in block.offsets.windows(2).enumerate() {
        let i = block.first + k;
        let (lo, hi) = (bounds[0] as usize, bounds[1] as usize);
        let p = &points[i];
        let mut own = S::ZERO;
        let later = &block.later[lo..hi];
        let slopes = &block.slopes[lo..hi];
        // the full chunks with a constant lane count (no per-lane tests), then the rest
        for (js, f) in later.chunks_exact(LANES).zip(slopes.chunks_exact(LANES)) {
            let js: [usize; LANES] = std::array::from_fn(|l| js[l] as usize);
            let f: [f64; LANES] = std::array::from_fn(|l| f[l]);
            let (r, _) = separations(p, points, &js, LANES);
            sum.chunk(
                i,
                PairLanes {
                    js: &js,
                    live: LANES,
                    r: &r,
                    f: &f,
                },
                &mut own,
                window,
            );
        }
        let rest = later.len() % LANES;
        if rest > 0 {
            let (later, slopes) = (&later[later.len() - rest..], &slopes[slopes.len() - rest..]);
            let js: [usize; LANES] =
                std::array::from_fn(|l| later.get(l).map_or(i, |&j| j as usize));
            let f: [f64; LANES] = std::array::from_fn(|l| slopes.get(l).copied().unwrap_or(0.0));
            let (r, _) = separations(p, points, &js, rest);
            sum.chunk(
                i,
                PairLanes {
                    js: &js,
                    live: rest,
                    r: &r,
                    f: &f,
                },
                &mut own,
                window,
            );
        }
        sum.finish(i, &own, window);
    }
}

impl<const D: usize> CellGrid<D> {
    fn cells_per_layer(&self) -> usize {
        self.dims[..D - 1].iter().product()
    }

    /// Grid position of the first point of layer `layer` (N past the last layer).
    fn layer_start(&self, layer: usize) -> usize {
        let cell = (layer * self.cells_per_layer()).min(self.starts.len() - 1);
        self.starts[cell] as usize
    }

    /// Layers per block: at least REACH, about 64 blocks in all.
    fn block_layers(&self) -> usize {
        REACH.max(self.dims[D - 1].div_ceil(64))
    }

    fn block_count(&self) -> usize {
        self.dims[D - 1].div_ceil(self.block_layers())
    }

    /// The blocks of one phase (the even ones, or the odd ones), each with the part of
    /// `acc` it adds to: its own layers and the REACH layers after them.
    fn phase_windows<'a, T>(&self, phase: usize, acc: &'a mut [T]) -> Vec<(usize, Window<'a, T>)> {
        let layers = self.dims[D - 1];
        let b = self.block_layers();
        let mut windows = Vec::new();
        let mut rest = acc;
        let mut consumed = 0;
        for k in (phase..self.block_count()).step_by(2) {
            let lo = self.layer_start(k * b);
            let hi = self.layer_start(((k + 1) * b + REACH).min(layers));
            let (_, tail) = std::mem::take(&mut rest).split_at_mut(lo - consumed);
            let (data, tail) = tail.split_at_mut(hi - lo);
            rest = tail;
            consumed = hi;
            windows.push((k, Window { base: lo, data }));
        }
        windows
    }

    /// The first pass: every pair closer than the support of `kernel` (the grid's search
    /// radius), kept once; the Shepard sums Σ_{j≠i} W_ij of every point (grid order,
    /// units 1/length^d); and the smallest r² of a pair (+∞ when none).
    pub fn half_pairs<K: PairKernel>(&self, kernel: &K) -> (HalfPairs, Vec<f64>, f64) {
        self.half_pairs_with(Simd::detect(), kernel)
    }

    /// [`Self::half_pairs`] by the build `simd` (which the CPU must run).
    fn half_pairs_with<K: PairKernel>(&self, simd: Simd, kernel: &K) -> (HalfPairs, Vec<f64>, f64) {
        let mut shepard = filled(self.points.len(), 0.0);
        let mut blocks: Vec<Option<Block>> = (0..self.block_count()).map(|_| None).collect();
        let b = self.block_layers();
        let layers = self.dims[D - 1];
        let mut closest = f64::INFINITY;
        for phase in 0..2 {
            let found: Vec<(usize, Block, f64)> = self
                .phase_windows(phase, &mut shepard)
                .into_par_iter()
                .map(|(k, mut window)| {
                    let own = k * b..((k + 1) * b).min(layers);
                    let (block, c) = find_block_in(simd, self, simd, own, kernel, &mut window);
                    (k, block, c)
                })
                .collect();
            for (k, block, c) in found {
                closest = closest.min(c);
                blocks[k] = Some(block);
            }
        }
        let blocks = blocks
            .into_iter()
            .map(|b| b.expect("every block visited"))
            .collect();
        let points = self.points.len();
        (HalfPairs { blocks, points }, shepard, closest)
    }

    /// The pairs whose first point lies in `layers`, a row of cells at a time (the
    /// candidates filtered by [`within`] in the build `simd`), and their Shepard terms.
    #[inline(always)]
    fn find_block<K: PairKernel>(
        &self,
        simd: Simd,
        layers: std::ops::Range<usize>,
        kernel: &K,
        window: &mut Window<'_, f64>,
    ) -> (Block, f64) {
        let nx = self.dims[0];
        let rows_per_layer = self.cells_per_layer() / nx;
        let pts = &self.points;
        let first = self.layer_start(layers.start);
        let end = self.layer_start(layers.end);
        let mut offsets = Vec::with_capacity(end - first + 1);
        offsets.push(0u32);
        // about 11 pairs per point in 2D at h = 1.3 dx, 37 in 3D: grown when needed
        let guess = (end - first) * if D == 2 { 12 } else { 40 };
        let mut later: Vec<u32> = Vec::with_capacity(guess);
        let mut slopes: Vec<f64> = Vec::with_capacity(guess);
        let mut later_rows: Vec<usize> = Vec::with_capacity(LATER_ROWS);
        // the r² of a row's pairs, then their W_ij (scratch, reused row after row)
        let mut r2s: Vec<f64> = Vec::new();
        let mut ws: Vec<f64> = Vec::new();
        let mut closest = f64::INFINITY;
        let support_sq = kernel.support_sq();
        let rows = layers.start * rows_per_layer..layers.end * rows_per_layer;
        // (plain loops, not a closure: the body must be compiled with the caller's
        // target features)
        for row in rows {
            let row_first = later.len();
            r2s.clear();
            // 1. every point's candidates closer than the support, appended to `later`
            // in place with their r² (branch-free: about half of them are beyond it);
            // the first cells of the rows after this one within reach (2 in 2D, 12 in 3D)
            later_rows.clear();
            self.rows_within_reach(self.coords(row, 0), |other| {
                if other > row {
                    later_rows.push(other * nx);
                }
            });
            assert!(
                later_rows.len() <= LATER_ROWS,
                "at most {LATER_ROWS} rows (D ≤ 3)"
            );
            let base = row * nx;
            let (row_lo, row_hi) = (self.starts[base] as usize, self.starts[base + nx] as usize);
            // point by point, each with the runs of its cell (the grid's cell of the point,
            // not a loop over the cells: their occupancy varies, and so would its branches)
            for s in row_lo..row_hi {
                let (from, to) = self.cells_near(self.cells[s] as usize - base);
                // the rest of the own row: this cell after the point, the next REACH cells
                let row_end = self.starts[base + to] as usize;
                // (the candidates counted as the runs are written: a separate sum over
                // `runs` is vectorised by LLVM into gathers from the stack just written,
                // which stall on the store forwarding: a third of the pass's samples on
                // AVX-512)
                let mut runs = [(0usize, 0usize); LATER_ROWS];
                let mut others = 0;
                for (run, &o) in runs.iter_mut().zip(&later_rows) {
                    let (a, b) = (self.starts[o + from] as usize, self.starts[o + to] as usize);
                    others += b - a;
                    *run = (a, b);
                }
                let runs = &runs[..later_rows.len()];
                let p = &pts[s];
                let most = others + (row_end - s) + WITHIN_SLACK;
                let (len, len_r2) = (later.len(), r2s.len());
                later.reserve(most);
                r2s.reserve(most);
                let spare = later.spare_capacity_mut();
                let spare_r2 = r2s.spare_capacity_mut();
                let mut k = within(simd, p, pts, (s + 1, row_end), support_sq, spare, spare_r2);
                for &run in runs {
                    k += within(
                        simd,
                        p,
                        pts,
                        run,
                        support_sq,
                        &mut spare[k..],
                        &mut spare_r2[k..],
                    );
                }
                // SAFETY: the first k spare slots of both were written just above
                unsafe {
                    later.set_len(len + k);
                    r2s.set_len(len_r2 + k);
                }
                offsets.push(later.len() as u32);
            }
            // 2. the kernel terms of the row's pairs, element by element (the same bits
            // at any SIMD width)
            let m = r2s.len();
            ws.clear();
            ws.reserve(m + OWN_SPAN);
            slopes.reserve(m);
            for ((&r2, w), f) in r2s
                .iter()
                .zip(&mut ws.spare_capacity_mut()[..m])
                .zip(&mut slopes.spare_capacity_mut()[..m])
            {
                w.write(kernel.value_r2(r2));
                f.write(kernel.grad_factor_r2(r2));
            }
            // SAFETY: the first m spare slots of both were written just above
            unsafe {
                ws.set_len(m);
                slopes.set_len(slopes.len() + m);
            }
            // (zeros after the row's W: the last points read OWN_SPAN slots, see own_sum)
            ws.extend_from_slice(&[0.0; OWN_SPAN]);
            closest = r2s.iter().fold(closest, |a, &b| a.min(b));
            // 3. the Shepard sums: W_ij added to both ends of every pair, the second ends
            // in one loop over the row's pairs (in pair order, so every sum receives its
            // terms in the order of a loop over the points), then each point's own sum
            for (&j, &w) in later[row_first..].iter().zip(&ws[..m]) {
                *window.at(j as usize) += w;
            }
            for s in row_lo..row_hi {
                let (lo, hi) = (offsets[s - first] as usize, offsets[s - first + 1] as usize);
                *window.at(s) += own_sum(&ws[lo - row_first..], hi - lo);
            }
        }
        (
            Block {
                first,
                offsets,
                later,
                slopes,
            },
            closest,
        )
    }
}

/// Most rows of cells after a point's own within reach: 2 in 2D, 12 in 3D.
const LATER_ROWS: usize = 12;

/// Slots [`own_sum`] reads at once (the W of at most this many pairs take no branch).
const OWN_SPAN: usize = 4 * LANES;

/// Σ_{k<n} w[k] as [`lane_sum`] adds it. For n ≤ [`OWN_SPAN`] (nearly every point) it
/// reads `w[..OWN_SPAN]` and selects, without a branch on n: adding +0.0 leaves every
/// partial sum (never −0.0) unchanged, so the bits are those of the loop. The terms are
/// W_ij ≥ 0.
#[inline(always)]
fn own_sum(w: &[f64], n: usize) -> f64 {
    if n > OWN_SPAN {
        return lane_sum(&w[..n]);
    }
    let w: &[f64; OWN_SPAN] = w[..OWN_SPAN].try_into().expect("OWN_SPAN slots");
    let whole = n - n % LANES;
    let mut own = [0.0; LANES];
    for c in 0..OWN_SPAN / LANES {
        for l in 0..LANES {
            let k = c * LANES + l;
            own[l] += if k < whole { w[k] } else { 0.0 };
        }
    }
    let mut sum = total(&own);
    for k in 0..LANES - 1 {
        let t = (whole + k).min(OWN_SPAN - 1);
        sum += if whole + k < n { w[t] } else { 0.0 };
    }
    sum
}

/// Σ w in the order [`own_sum`] keeps: LANES partial sums over the whole chunks,
/// combined by [`total`], then the rest one by one.
#[inline(always)]
fn lane_sum(w: &[f64]) -> f64 {
    let (chunks, rest) = w.as_chunks::<LANES>();
    let mut own = [0.0; LANES];
    for c in chunks {
        for l in 0..LANES {
            own[l] += c[l];
        }
    }
    rest.iter().fold(total(&own), |a, &w| a + w)
}

/// A chunk of the pairs (i, js[l]) of one node i, l < live: r[k][l] = (x_i − x_j)_k and
/// f[l] = F_ij. Lanes ≥ live stand for no pair (j = i, r = 0, F = 0) and must add
/// nothing.
#[derive(Clone, Copy)]
pub struct PairLanes<'a, const D: usize> {
    pub js: &'a [usize; LANES],
    pub live: usize,
    pub r: &'a [[f64; LANES]; D],
    pub f: &'a [f64; LANES],
}

/// A sum over the pairs of a [`HalfPairs`] list: what a chunk of pairs adds to its two ends.
pub trait PairSum<const D: usize>: Sync {
    /// The per-node entry the sum fills.
    type Acc: Send;
    /// The partial sums of the node being visited, lane by lane.
    type Own;
    /// Empty partial sums.
    const ZERO: Self::Own;
    /// The pairs (i, js[l]) of `lanes` ([`PairLanes`]). Adds node i's part to `own`,
    /// node j's to `acc`.
    fn chunk(
        &self,
        i: usize,
        lanes: PairLanes<'_, D>,
        own: &mut Self::Own,
        acc: &mut Window<'_, Self::Acc>,
    );
    /// Adds node i's partial sums to its entry.
    fn finish(&self, i: usize, own: &Self::Own, acc: &mut Window<'_, Self::Acc>);
}

/// The weights of a chunk: V_j F_ij for node i's sums, V_i F_ij for node j's.
#[inline(always)]
fn volume_weights(
    volumes: &[f64],
    i: usize,
    js: &[usize; LANES],
    f: &[f64; LANES],
) -> ([f64; LANES], [f64; LANES]) {
    (
        std::array::from_fn(|l| volumes[js[l]] * f[l]),
        std::array::from_fn(|l| volumes[i] * f[l]),
    )
}

/// Adds the lanes' partial sums of a vector to its entry.
#[inline(always)]
fn add_lanes<const D: usize>(entry: &mut [f64; D], own: &[[f64; LANES]; D]) {
    for k in 0..D {
        entry[k] += total(&own[k]);
    }
}

impl HalfPairs {
    /// The gradient sums of SPH, R0 and Adami into `acc` (one entry per point, grid
    /// order; units 1/length with volumes in length^d):
    ///
    /// ```text
    /// acc_i += Σ_j c_ij F_ij r_ij,   c_ij = V_j (or V_i² + V_j² with ADAMI),
    /// ```
    ///
    /// r_ij = x_i − x_j, each pair adding to both ends (F_ji r_ji = −F_ij r_ij). Node i's
    /// part of its k-th pair goes to partial sum k mod LANES, combined by [`total`] at the
    /// end of its row, as in every pair pass. Visited pair by pair with the coordinates
    /// of a pair in one register (not lane by lane as [`Self::for_each`]: no transposes).
    pub fn gradient_sums<const D: usize, const ADAMI: bool>(
        &self,
        grid: &CellGrid<D>,
        volumes: &[f64],
        acc: &mut [[f64; D]],
    ) {
        self.gradient_sums_with::<D, ADAMI>(Simd::detect(), grid, volumes, acc)
    }

    /// [`Self::gradient_sums`] by the build `simd` (which the CPU must run).
    fn gradient_sums_with<const D: usize, const ADAMI: bool>(
        &self,
        simd: Simd,
        grid: &CellGrid<D>,
        volumes: &[f64],
        acc: &mut [[f64; D]],
    ) {
        let n = grid.points.len();
        assert_eq!(self.points, n, "the pairs of this grid");
        assert_eq!(volumes.len(), n, "one volume per point");
        let (points, v) = (&grid.points[..], volumes);
        self.by_blocks(grid, acc, |block, w| {
            // SAFETY: `simd` is a build the CPU runs (the AVX builds); every second point
            // of a pair is a point of the grid it was found on (asserted above: the
            // first pass writes positions of its points)
            unsafe { gradient_block_in::<D, ADAMI>(simd, block, points, v, w) }
        })
    }
}

builds! {
    /// [`gradient_block`] in the build `simd` names.
    [avx512, avx2] unsafe fn gradient_block_in[const D: usize, const ADAMI: bool][D, ADAMI](
        block: &Block,
        points: &[[f64; D]],
        volumes: &[f64],
        window: &mut Window<'_, [f64; D]>,
    ) -> () = gradient_block::<D, ADAMI>;
}

/// The gradient sums of one block's pairs (see [`HalfPairs::gradient_sums`]).
///
/// # Safety
/// Every second point j of the block's pairs is below `points.len()` = `volumes.len()`:
/// they are read unchecked (their bounds checks, a compare and branch per pair, were
/// among the hottest instructions of the generic pass).
#[inline(always)]
unsafe fn gradient_block<const D: usize, const ADAMI: bool>(
    block: &Block,
    points: &[[f64; D]],
    volumes: &[f64],
    window: &mut Window<'_, [f64; D]>,
) {
    debug_assert!(block.later.iter().all(|&j| (j as usize) < points.len()));
    for (k, bounds) in block.offsets.windows(2).enumerate() {
        let i = block.first + k;
        let (p, vi) = (points[i], volumes[i]);
        let (lo, hi) = (bounds[0] as usize, bounds[1] as usize);
        let mut own = [[0.0; D]; LANES];
        // the pair (i, j) with slope f, node i's part to partial sum `lane`
        let mut pair = |lane: usize, j: u32, f: f64, own: &mut [[f64; D]; LANES]| {
            let j = j as usize;
            // SAFETY: j < points.len() = volumes.len() (the caller's contract)
            let (xj, vj) = unsafe { (points.get_unchecked(j), *volumes.get_unchecked(j)) };
            let (wi, wj) = if ADAMI {
                let c = (vi * vi + vj * vj) * f;
                (c, c)
            } else {
                (vj * f, vi * f)
            };
            let theirs = window.at(j);
            for a in 0..D {
                let r = p[a] - xj[a];
                own[lane][a] += r * wi;
                theirs[a] -= r * wj;
            }
        };
        let (later, later_rest) = block.later[lo..hi].as_chunks::<LANES>();
        let (slopes, slopes_rest) = block.slopes[lo..hi].as_chunks::<LANES>();
        for (js, fs) in later.iter().zip(slopes) {
            for lane in 0..LANES {
                pair(lane, js[lane], fs[lane], &mut own);
            }
        }
        for (lane, (&j, &f)) in later_rest.iter().zip(slopes_rest).enumerate() {
            pair(lane, j, f, &mut own);
        }
        let entry = window.at(i);
        for a in 0..D {
            entry[a] += total(&std::array::from_fn(|lane| own[lane][a]));
        }
    }
}

/// R1's moments B_i⁻¹ = −Σ_j V_j F_ij r_ij r_ijᵀ (upper triangle) and its first sum
/// Σ_j V_j F_ij r_ij, in one pass.
struct MomentSum<'v> {
    volumes: &'v [f64],
}

/// What [`MomentSum`] fills per node.
#[derive(Clone, Copy)]
struct Moments<const D: usize> {
    /// B_i⁻¹, entries (a, b) with a ≤ b (dimensionless).
    moment: [[f64; D]; D],
    /// Σ_j V_j F_ij r_ij (units: 1/length).
    gradient: [f64; D],
}

impl<const D: usize> PairSum<D> for MomentSum<'_> {
    type Acc = Moments<D>;
    type Own = ([[[f64; LANES]; D]; D], [[f64; LANES]; D]);
    const ZERO: Self::Own = ([[[0.0; LANES]; D]; D], [[0.0; LANES]; D]);
    #[inline(always)]
    fn chunk(
        &self,
        i: usize,
        lanes: PairLanes<'_, D>,
        own: &mut Self::Own,
        acc: &mut Window<'_, Moments<D>>,
    ) {
        let PairLanes { js, live, r, f } = lanes;
        let v = self.volumes;
        let (wi, wj) = volume_weights(v, i, js, f);
        for a in 0..D {
            for b in a..D {
                for l in 0..LANES {
                    own.0[a][b][l] -= r[a][l] * r[b][l] * wi[l];
                }
            }
            for l in 0..LANES {
                own.1[a][l] += r[a][l] * wi[l];
            }
        }
        for l in 0..live {
            let m = acc.at(js[l]);
            for a in 0..D {
                for b in a..D {
                    m.moment[a][b] -= r[a][l] * r[b][l] * wj[l];
                }
                m.gradient[a] -= r[a][l] * wj[l];
            }
        }
    }
    #[inline(always)]
    fn finish(&self, i: usize, own: &Self::Own, acc: &mut Window<'_, Moments<D>>) {
        let m = acc.at(i);
        for a in 0..D {
            for b in a..D {
                m.moment[a][b] += total(&own.0[a][b]);
            }
            m.gradient[a] += total(&own.1[a]);
        }
    }
}

/// R1's second sum Σ_j V_j F_ij B_j r_ij.
struct TheirSum<'v, const D: usize> {
    volumes: &'v [f64],
    b: &'v [SMatrix<f64, D, D>],
}

impl<const D: usize> PairSum<D> for TheirSum<'_, D> {
    type Acc = [f64; D];
    type Own = [[f64; LANES]; D];
    const ZERO: Self::Own = [[0.0; LANES]; D];
    #[inline(always)]
    fn chunk(
        &self,
        i: usize,
        lanes: PairLanes<'_, D>,
        own: &mut Self::Own,
        acc: &mut Window<'_, [f64; D]>,
    ) {
        let PairLanes { js, live, r, f } = lanes;
        let v = self.volumes;
        let bi = &self.b[i];
        let (wi, wj) = volume_weights(v, i, js, f);
        for l in 0..LANES {
            let bj = &self.b[js[l]];
            for k in 0..D {
                let mut br = 0.0;
                for m in 0..D {
                    br += bj[(k, m)] * r[m][l];
                }
                own[k][l] += br * wi[l];
            }
        }
        for l in 0..live {
            let a = acc.at(js[l]);
            for k in 0..D {
                let mut br = 0.0;
                for m in 0..D {
                    br += bi[(k, m)] * r[m][l];
                }
                a[k] -= br * wj[l];
            }
        }
    }
    #[inline(always)]
    fn finish(&self, i: usize, own: &Self::Own, acc: &mut Window<'_, [f64; D]>) {
        add_lanes(acc.at(i), own);
    }
}

/// `n` copies of `value`, written in parallel (a per-node array of 10⁶ entries zeroed
/// by one thread costs milliseconds).
fn filled<T: Copy + Send + Sync>(n: usize, value: T) -> Vec<T> {
    (0..n).into_par_iter().map(|_| value).collect()
}

/// ∇*1 in input order (out[grid.perm[s]]: the last pass writes it there), the volumes
/// in grid order, and the smallest distance between two nodes.
pub struct GridState<const D: usize> {
    pub defect: Vec<[f64; D]>,
    pub volumes: Vec<f64>,
    pub min_pair_distance: f64,
}

/// The families [`grid_state`] evaluates: those whose ∇*1 is a few pair sums after the
/// volumes. MLS (a (d + 1)-moment with W, and G_j in the sum) goes through the
/// neighbour lists.
pub fn supports(family: Family) -> bool {
    family.fast_path().is_some()
}

/// The pair sums of ∇*1 on a grid (grid order), before its last per-node pass
/// ([`Self::defect_at`]): what [`grid_state`] scatters to input order, and what the
/// fused advection stages ([`crate::motion::moving::MovingCloud::rate`]) turn into a rate where
/// they write it.
pub struct GridSums<const D: usize> {
    terms: Terms<D>,
    /// The volumes V_i (grid order; units length^d).
    pub volumes: Vec<f64>,
    /// The smallest distance between two nodes (+∞ when no pair is within the support).
    pub min_pair_distance: f64,
}

/// The per-node sums of one family.
enum Terms<const D: usize> {
    /// SPH and R0 (Γ_i/V_i + scale·Σ, scale 1 or 2) and Adami ((Γ_i + Σ)/V_i).
    Gradient {
        sum: Vec<[f64; D]>,
        scale: f64,
        adami: bool,
    },
    /// R1: Γ_i/V_i + B_i Σ_j V_j F_ij r_ij + Σ_j V_j F_ij B_j r_ij.
    R1 {
        sums: Vec<Moments<D>>,
        b: Vec<SMatrix<f64, D, D>>,
        theirs: Vec<[f64; D]>,
    },
}

impl<const D: usize> GridSums<D> {
    /// ∇*_s 1 at grid position s, with Γ_s = `gamma` (units 1/length; see
    /// [`crate::operators::defect`] for the formulas).
    #[inline(always)]
    pub fn defect_at(&self, s: usize, gamma: &[f64; D]) -> [f64; D] {
        let v = &self.volumes;
        match &self.terms {
            Terms::Gradient { sum, scale, adami } => std::array::from_fn(|k| {
                if *adami {
                    (gamma[k] + sum[s][k]) / v[s]
                } else {
                    gamma[k] / v[s] + scale * sum[s][k]
                }
            }),
            Terms::R1 { sums, b, theirs } => {
                let own = b[s] * SVector::<f64, D>::from(sums[s].gradient);
                std::array::from_fn(|k| gamma[k] / v[s] + (own[k] + theirs[s][k]))
            }
        }
    }

    /// ∇*1 in input order: row `perm[s]` from grid position s, with Γ = `surface` (input
    /// order, read where ∇*1 is written, not gathered into grid order first).
    pub fn defect_by_perm(&self, perm: &[u32], surface: &[[f64; D]]) -> Vec<[f64; D]> {
        scatter_runs(perm, [0.0; D], |first, run, defect: &mut [[f64; D]]| {
            self.defect_of_run(first, run, surface, defect)
        })
    }

    /// out[l] = ∇*1 at grid position `first` + l, whose input position is run[l], with Γ
    /// read from `surface` (input order) at run[l]: [`Self::defect_run`] for one run of
    /// [`scatter_runs`] (at most [`SCATTER_RUN`] long).
    pub fn defect_of_run(
        &self,
        first: usize,
        run: &[u32],
        surface: &[[f64; D]],
        out: &mut [[f64; D]],
    ) {
        let mut gamma = [[0.0; D]; SCATTER_RUN];
        let gamma = &mut gamma[..run.len()];
        for (gamma, &o) in gamma.iter_mut().zip(run) {
            *gamma = surface[o as usize];
        }
        self.defect_run(first, gamma, out);
    }

    /// out[l] = ∇*1 at grid position `first` + l with Γ = gamma[l] ([`Self::defect_at`]
    /// for a run of positions, the same bits): SPH, R0 and Adami in a loop that
    /// vectorises (their divisions by V_i were the slowest part of a last pass).
    pub fn defect_run(&self, first: usize, gamma: &[[f64; D]], out: &mut [[f64; D]]) {
        let len = out.len();
        assert_eq!(gamma.len(), len, "one Γ per position");
        let Terms::Gradient { sum, scale, adami } = &self.terms else {
            for (l, (o, g)) in out.iter_mut().zip(gamma).enumerate() {
                *o = self.defect_at(first + l, g);
            }
            return;
        };
        let (v, sum) = (&self.volumes[first..first + len], &sum[first..first + len]);
        let simd = Simd::detect();
        if *adami {
            gradient_terms_in::<D, true>(simd, gamma, v, sum, 1.0, out)
        } else {
            gradient_terms_in::<D, false>(simd, gamma, v, sum, *scale, out)
        }
    }
}

builds! {
    /// [`gradient_terms`] in the build `simd` names: eight divisions at a time with
    /// AVX-512 (the AVX2 CPUs run the portable build, which measured as fast).
    [avx512] fn gradient_terms_in[const D: usize, const ADAMI: bool][D, ADAMI](
        gamma: &[[f64; D]],
        volumes: &[f64],
        sum: &[[f64; D]],
        scale: f64,
        out: &mut [[f64; D]],
    ) -> () = gradient_terms::<D, ADAMI>;
}

/// out[l] = Γ_l/V_l + scale·Σ_l (SPH, R0), or (Γ_l + Σ_l)/V_l with ADAMI, per component.
#[inline(always)]
fn gradient_terms<const D: usize, const ADAMI: bool>(
    gamma: &[[f64; D]],
    volumes: &[f64],
    sum: &[[f64; D]],
    scale: f64,
    out: &mut [[f64; D]],
) {
    let n = out.len();
    let (gamma, volumes, sum) = (&gamma[..n], &volumes[..n], &sum[..n]);
    for l in 0..n {
        for k in 0..D {
            out[l][k] = if ADAMI {
                (gamma[l][k] + sum[l][k]) / volumes[l]
            } else {
                gamma[l][k] / volumes[l] + scale * sum[l][k]
            };
        }
    }
}

/// The pair sums of ∇*1 of `family` on the points of `grid` ([`GridSums`]), with
/// Shepard volumes when `volumes` is `None` (else given, in grid order). The support
/// radius of `kernel` must be the grid's search radius. R1 nodes whose B_i does not
/// exist (fewer than d neighbours, or cond₁ above `max_condition`) are an error naming
/// them by grid position.
pub fn grid_sums<const D: usize, K: PairKernel>(
    grid: &CellGrid<D>,
    kernel: &K,
    family: Family,
    volumes: Option<Vec<f64>>,
    max_condition: f64,
) -> Result<GridSums<D>> {
    let Some(form) = family.fast_path() else {
        panic!("{family:?} is not a pair-pass family")
    };
    let n = grid.points.len();
    let (pairs, shepard, closest) = grid.half_pairs(kernel);
    let volumes = volumes.unwrap_or_else(|| {
        // V_i = 1 / (W(0) + Σ_{j≠i} W_ij), in place of the sums
        let own = kernel.value_r2(0.0);
        let mut v = shepard;
        v.par_iter_mut().for_each(|s| *s = 1.0 / (own + *s));
        v
    });
    let v = &volumes;
    let terms = match form {
        FastPath::R1 => {
            let zero = Moments {
                moment: [[0.0; D]; D],
                gradient: [0.0; D],
            };
            let mut sums = filled(n, zero);
            pairs.for_each(grid, &mut sums, &MomentSum { volumes: v });
            let moment = |i: usize| {
                let m = &sums[i].moment;
                SMatrix::from_fn(|a, c| m[a.min(c)][a.max(c)])
            };
            // the neighbour counts only tell the failures apart (too few neighbours, or
            // ill-conditioned): counted when there is one (a node with fewer than d
            // neighbours has a singular B_i⁻¹ and fails either way)
            let b = match r1_inverses::<D>(n, max_condition, |i| (moment(i), D)) {
                Ok(b) => b,
                Err(_) => {
                    let counts = pairs.neighbour_counts(n);
                    r1_inverses::<D>(n, max_condition, |i| (moment(i), counts[i]))?
                }
            };
            let mut theirs = filled(n, [0.0; D]);
            pairs.for_each(grid, &mut theirs, &TheirSum { volumes: v, b: &b });
            Terms::R1 { sums, b, theirs }
        }
        FastPath::Gradient { scale, adami } => {
            let mut sum = filled(n, [0.0; D]);
            if adami {
                pairs.gradient_sums::<D, true>(grid, v, &mut sum);
            } else {
                pairs.gradient_sums::<D, false>(grid, v, &mut sum);
            }
            Terms::Gradient { sum, scale, adami }
        }
    };
    Ok(GridSums {
        terms,
        volumes,
        min_pair_distance: closest.sqrt(),
    })
}

/// ∇*1 of `family` on the points of `grid` ([`grid_sums`], then its last pass), with
/// `surface` Γ in input order (row `grid.perm[s]` for grid position s: read where ∇*1
/// is written, not gathered into grid order first).
pub fn grid_state<const D: usize, K: PairKernel>(
    grid: &CellGrid<D>,
    kernel: &K,
    surface: &[[f64; D]],
    family: Family,
    volumes: Option<Vec<f64>>,
    max_condition: f64,
) -> Result<GridState<D>> {
    let sums = grid_sums(grid, kernel, family, volumes, max_condition)?;
    let defect = sums.defect_by_perm(&grid.perm, surface);
    Ok(GridState {
        defect,
        volumes: sums.volumes,
        min_pair_distance: sums.min_pair_distance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::kernel::{Kernel, KernelKind};
    use crate::operators::renormalisation::{node_matrices, DEFAULT_MAX_CONDITION};
    use crate::testing::Lcg;

    fn jittered<const D: usize>(m: usize, rng: &mut Lcg) -> Vec<[f64; D]> {
        (0..m.pow(D as u32))
            .map(|k| {
                let mut p = [0.0; D];
                let mut rest = k;
                for c in p.iter_mut() {
                    *c = ((rest % m) as f64 + 0.5 + 0.8 * (rng.uniform() - 0.5)) / m as f64;
                    rest /= m;
                }
                p
            })
            .collect()
    }

    /// The pair passes against the list passes (volumes, node matrices, defect) on the
    /// same grid order.
    fn assert_matches_lists<const D: usize, const P: usize>(m: usize, kind: KernelKind) {
        let mut rng = Lcg::new(3);
        let points = jittered::<D>(m, &mut rng);
        let kernel = Kernel::new(kind, 1.3 / m as f64, D).unwrap();
        let grid = CellGrid::build(&points, kernel.support()).unwrap();
        let surface: Vec<[f64; D]> = (0..points.len())
            .map(|_| std::array::from_fn(|_| rng.uniform() - 0.5))
            .collect();
        let surface_grid: Vec<[f64; D]> = grid.perm.iter().map(|&o| surface[o as usize]).collect();
        let csr = grid.neighbours(kernel.support() * kernel.support());
        let nb = csr.view();
        let pts = &grid.points;
        for family in Family::ALL.into_iter().filter(|&f| supports(f)) {
            for given in [false, true] {
                let lists_v = if given {
                    vec![1.0 / points.len() as f64; points.len()]
                } else {
                    crate::operators::volumes::shepard_volumes(pts, nb, &kernel).unwrap()
                };
                let mats = node_matrices::<D, P>(
                    &crate::operators::Stencil {
                        points: pts,
                        nbrs: nb,
                        kernel: &kernel,
                        volumes: &lists_v,
                    },
                    family,
                    DEFAULT_MAX_CONDITION,
                )
                .unwrap();
                let want = crate::operators::defect::defect::<D, P>(
                    &crate::operators::Stencil {
                        points: pts,
                        nbrs: nb,
                        kernel: &kernel,
                        volumes: &lists_v,
                    },
                    &surface_grid,
                    family,
                    &mats,
                );
                let state = crate::with_fixed_kernel!(&kernel, |k| grid_state(
                    &grid,
                    &k,
                    &surface,
                    family,
                    given.then(|| lists_v.clone()),
                    DEFAULT_MAX_CONDITION
                ))
                .unwrap();
                let scale = want.iter().flatten().fold(0.0_f64, |a, v| a.max(v.abs()));
                // (the state's ∇*1 is in input order)
                let worst = want
                    .iter()
                    .zip(&grid.perm)
                    .flat_map(|(a, &o)| a.iter().zip(&state.defect[o as usize]))
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst <= 1e-12 * scale,
                    "{D}D {kind:?} {family:?} given={given}: {worst:e}"
                );
                for (a, b) in lists_v.iter().zip(&state.volumes) {
                    assert!((a - b).abs() <= 1e-14 * a, "volumes {a} vs {b}");
                }
                let closest = crate::operators::volumes::min_pair_distance(pts, nb);
                assert_eq!(closest, state.min_pair_distance);
            }
        }
    }

    /// ∇^{R1*}1 by the pair passes with Shepard volumes and Γ = 0.
    fn r1_state(grid: &CellGrid<2>, kernel: &Kernel) -> Result<GridState<2>> {
        let surface = vec![[0.0; 2]; grid.points.len()];
        crate::with_fixed_kernel!(kernel, |k| grid_state(
            grid,
            &k,
            &surface,
            Family::R1,
            None,
            DEFAULT_MAX_CONDITION
        ))
    }

    #[test]
    fn pair_passes_equal_the_list_passes_in_2d_and_3d() {
        for kind in [
            KernelKind::WendlandC2,
            KernelKind::CubicSpline,
            KernelKind::QuinticSpline,
        ] {
            assert_matches_lists::<2, 3>(23, kind);
        }
        assert_matches_lists::<3, 4>(9, KernelKind::WendlandC4);
    }

    #[test]
    fn own_sums_have_the_bits_of_the_loop_for_every_length() {
        let mut rng = Lcg::new(7);
        let w: Vec<f64> = (0..3 * OWN_SPAN).map(|_| rng.uniform()).collect();
        for n in 0..=2 * OWN_SPAN {
            let looped = lane_sum(&w[..n]);
            assert_eq!(own_sum(&w, n).to_bits(), looped.to_bits(), "n = {n}");
        }
    }

    #[test]
    fn pair_sums_are_the_same_bit_for_bit_on_any_number_of_threads() {
        let mut rng = Lcg::new(8);
        let points = jittered::<2>(60, &mut rng);
        let kernel = Kernel::new(KernelKind::WendlandC2, 1.3 / 60.0, 2).unwrap();
        let run = || {
            let grid = CellGrid::build(&points, kernel.support()).unwrap();
            let surface = vec![[0.0; 2]; points.len()];
            let of = |family| {
                crate::with_fixed_kernel!(&kernel, |k| grid_state(
                    &grid,
                    &k,
                    &surface,
                    family,
                    None,
                    DEFAULT_MAX_CONDITION
                ))
                .unwrap()
                .defect
            };
            let mut defects = r1_state(&grid, &kernel).unwrap().defect;
            for family in [Family::Sph, Family::Adami] {
                defects.extend(of(family));
            }
            defects
        };
        let many = run();
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            assert_eq!(pool.install(run), many, "{threads} threads");
        }
    }

    /// The portable, AVX2 and AVX-512 builds of the first pass and of a pair sum give
    /// the same pairs, slopes and sums bit for bit (those this CPU runs), in 2D and 3D.
    #[test]
    fn pair_passes_are_the_same_bit_for_bit_in_every_simd_build() {
        assert_same_in_every_simd_build::<2>(40);
        assert_same_in_every_simd_build::<3>(14);
    }

    fn assert_same_in_every_simd_build<const D: usize>(m: usize) {
        let mut rng = Lcg::new(9);
        let points = jittered::<D>(m, &mut rng);
        let kernel = Kernel::new(KernelKind::WendlandC2, 1.3 / m as f64, D).unwrap();
        let grid = CellGrid::build(&points, kernel.support()).unwrap();
        let volumes: Vec<f64> = (0..points.len()).map(|_| 0.5 + rng.uniform()).collect();
        let run = |simd: Simd| {
            let (pairs, shepard, closest) =
                crate::with_fixed_kernel!(&kernel, |k| grid.half_pairs_with(simd, &k));
            let mut sums = vec![
                Moments {
                    moment: [[0.0; D]; D],
                    gradient: [0.0; D],
                };
                points.len()
            ];
            pairs.for_each_with(simd, &grid, &mut sums, &MomentSum { volumes: &volumes });
            let mut sph = vec![[0.0; D]; points.len()];
            pairs.gradient_sums_with::<D, false>(simd, &grid, &volumes, &mut sph);
            let mut adami = vec![[0.0; D]; points.len()];
            pairs.gradient_sums_with::<D, true>(simd, &grid, &volumes, &mut adami);
            let bits = |v: &mut dyn Iterator<Item = f64>| v.map(f64::to_bits).collect::<Vec<_>>();
            let flat = bits(
                &mut sums
                    .iter()
                    .flat_map(|m| m.moment.iter().flatten().chain(&m.gradient).copied())
                    .chain(sph.iter().chain(&adami).flatten().copied()),
            );
            let lists: Vec<(Vec<u32>, Vec<u64>)> = pairs
                .blocks
                .iter()
                .map(|b| (b.later.clone(), bits(&mut b.slopes.iter().copied())))
                .collect();
            (
                lists,
                bits(&mut shepard.into_iter()),
                closest.to_bits(),
                flat,
            )
        };
        let builds = Simd::available();
        let portable = run(Simd::PORTABLE);
        for &simd in &builds[1..] {
            let other = run(simd);
            assert!(
                other == portable,
                "{simd:?} differs from the portable build"
            );
        }
    }

    /// The vectorised last pass ([`GridSums::defect_run`], and its scatter to input
    /// order) has the bits of [`GridSums::defect_at`] node by node, for every family,
    /// on runs of every length.
    #[test]
    fn runs_of_the_last_pass_have_the_bits_of_the_node_formula() {
        let mut rng = Lcg::new(21);
        let points = jittered::<2>(23, &mut rng);
        let kernel = Kernel::new(KernelKind::WendlandC2, 1.3 / 23.0, 2).unwrap();
        let grid = CellGrid::build(&points, kernel.support()).unwrap();
        let n = points.len();
        let surface: Vec<[f64; 2]> = (0..n)
            .map(|_| [rng.uniform() - 0.5, rng.uniform() - 0.5])
            .collect();
        for family in Family::ALL.into_iter().filter(|&f| supports(f)) {
            let sums = crate::with_fixed_kernel!(&kernel, |k| grid_sums(
                &grid,
                &k,
                family,
                None,
                DEFAULT_MAX_CONDITION
            ))
            .unwrap();
            let bits =
                |v: &[[f64; 2]]| -> Vec<u64> { v.iter().flatten().map(|x| x.to_bits()).collect() };
            let want: Vec<[f64; 2]> = (0..n)
                .map(|s| sums.defect_at(s, &surface[grid.perm[s] as usize]))
                .collect();
            for len in [1, 7, 8, 9, 100, n] {
                let first = n - len;
                let gamma: Vec<[f64; 2]> =
                    (first..n).map(|s| surface[grid.perm[s] as usize]).collect();
                let mut got = vec![[f64::NAN; 2]; len];
                sums.defect_run(first, &gamma, &mut got);
                assert_eq!(bits(&got), bits(&want[first..]), "{family:?} run of {len}");
            }
            let by_perm = sums.defect_by_perm(&grid.perm, &surface);
            for (s, &o) in grid.perm.iter().enumerate() {
                assert_eq!(
                    bits(&by_perm[o as usize..][..1]),
                    bits(&want[s..][..1]),
                    "{family:?} node {o}"
                );
            }
        }
    }

    /// A node with one neighbour fails R1 as "too few neighbours" with its count (the
    /// counts are taken only on failure), a well-surrounded cloud does not fail.
    #[test]
    fn r1_names_a_node_with_too_few_neighbours_and_its_count() {
        let mut rng = Lcg::new(10);
        let m = 20;
        let mut points = jittered::<2>(m, &mut rng);
        let h = 1.3 / m as f64;
        points.push([3.0, 3.0]);
        points.push([3.0 + 0.5 * h, 3.0]);
        let kernel = Kernel::new(KernelKind::WendlandC2, h, 2).unwrap();
        let grid = CellGrid::build(&points, kernel.support()).expect("the grid suits this cloud");
        let result = r1_state(&grid, &kernel);
        let lonely: Vec<usize> = (0..points.len())
            .filter(|&s| grid.perm[s] as usize >= m * m)
            .collect();
        match result {
            Err(crate::CoreError::DegenerateNodes { nodes, detail, .. }) => {
                assert_eq!(nodes, lonely);
                assert!(detail.contains("too few neighbours: 1"), "{detail}");
            }
            Err(other) => panic!("unexpected error {other}"),
            Ok(_) => panic!("the two lonely nodes must fail"),
        }
    }
}
