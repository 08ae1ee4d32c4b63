//! A uniform cell grid for the neighbour lists of quasi-uniform clouds (the clouds of
//! the studies: Halton, jittered and regular lattices, their advected and relaxed forms).
//!
//! The cells are cubes of side c = radius/2 · (1 + 10⁻⁸), numbered row-major (x fastest),
//! and the points are sorted by cell (a stable counting sort: the order is a function of
//! the positions alone). A pair closer than the radius lies at most two cells apart on
//! every axis, so the candidates of a point are the 5 × 5 (2D) or 5 × 5 × 5 (3D) cells
//! around its own; along x those are consecutive, so a point scans 5 (2D) or 25 (3D)
//! contiguous runs of the sorted points. The test itself is the crate's [`dist_sq`] `<`
//! radius², so the pairs are exactly those of the kd-tree search and of brute force; the
//! grid only chooses the candidates. The rows come out sorted in grid order.
//!
//! The margin 10⁻⁸ on the cell side covers the rounding of the cell coordinates
//! ((x − lo)/c, at most 2²⁴ cells per axis): two points closer than the radius never get
//! cell coordinates three apart.
//!
//! Clouds the grid does not suit — clustered (Σ_cells n_c² > [`MAX_MEAN_OCCUPANCY`] N),
//! or spread thinly over a large box (more than [`MAX_CELLS_PER_POINT`] N cells) — are
//! left to the kd-tree ([`CellGrid::build`] returns `None`).

use rayon::prelude::*;

use crate::csr::{par_offsets, Csr};
use crate::neighbours::permutation::DisjointSlots;
use crate::points::dist_sq;

/// Cells per point above which the grid is not built (a sparse cloud in a large box).
pub const MAX_CELLS_PER_POINT: usize = 8;

/// Mean number of points sharing a point's cell above which the grid is not built.
pub const MAX_MEAN_OCCUPANCY: usize = 12;

/// Cells a pair closer than the radius can be apart on one axis.
pub(crate) const REACH: usize = 2;

/// Largest number of cells along one axis.
const MAX_AXIS_CELLS: usize = 1 << 24;

/// Points per parallel task of the per-point passes of a build.
const CHUNK: usize = 1 << 13;

/// The points sorted by cell, and where each cell's points start.
pub struct CellGrid<const D: usize> {
    /// The points in grid order.
    pub points: Vec<[f64; D]>,
    /// `perm[s]` is the input index of the point at grid position s.
    pub perm: Vec<u32>,
    /// Grid positions of the points of cell c: `starts[c]..starts[c + 1]`.
    pub(crate) starts: Vec<u32>,
    /// Cells along each axis.
    pub(crate) dims: [usize; D],
    /// The cell of the point at each grid position (the first pass's candidate runs
    /// come from it point by point, see [`crate::operators::pairs`]).
    pub(crate) cells: Vec<u32>,
}

impl<const D: usize> CellGrid<D> {
    /// Sorts `points` (finite, at most u32::MAX of them) into cells for a search within
    /// `radius` (> 0), or `None` when the cloud does not suit a grid.
    pub fn build(points: &[[f64; D]], radius: f64) -> Option<Self> {
        let n = points.len();
        if n == 0 {
            return None;
        }
        let (lo, hi) = bounds(points);
        let inv_cell = REACH as f64 / (radius * (1.0 + 1e-8));
        let mut dims = [1usize; D];
        let mut cells = 1usize;
        for k in 0..D {
            let extent = ((hi[k] - lo[k]) * inv_cell).floor();
            // (extents are finite: the points are)
            if extent >= MAX_AXIS_CELLS as f64 {
                return None;
            }
            dims[k] = extent as usize + 1;
            cells = cells.checked_mul(dims[k])?;
            if cells > MAX_CELLS_PER_POINT * n + 64 {
                return None;
            }
        }
        let last: [f64; D] = std::array::from_fn(|k| (dims[k] - 1) as f64);
        let cell_of = |p: &[f64; D]| {
            let mut c = 0usize;
            for k in (0..D).rev() {
                // clamped to 0..=dims − 1 < MAX_AXIS_CELLS (a NaN goes to 0: f64::max
                // ignores it), so that the plain truncation below is defined
                let offset = ((p[k] - lo[k]) * inv_cell).max(0.0).min(last[k]);
                // SAFETY: 0 ≤ offset < MAX_AXIS_CELLS, which i32 holds (a plain
                // truncation, which vectorises: a saturating `as` does not)
                let ck = unsafe { offset.to_int_unchecked::<i32>() } as usize;
                c = c * dims[k] + ck;
            }
            c
        };
        let mut cell: Vec<u32> = Vec::with_capacity(n);
        cell.spare_capacity_mut()
            .par_chunks_mut(CHUNK)
            .zip(points.par_chunks(CHUNK))
            .for_each(|(out, chunk)| {
                for (slot, p) in out.iter_mut().zip(chunk) {
                    slot.write(cell_of(p) as u32);
                }
            });
        // SAFETY: the n slots were written above, chunk by chunk
        unsafe { cell.set_len(n) };
        let (starts, perm, cells) = counting_sort(&cell, cells)?;
        let points = perm.par_iter().map(|&i| points[i as usize]).collect();
        Some(Self {
            points,
            perm,
            starts,
            dims,
            cells,
        })
    }

    /// The runs of grid positions holding the candidates of the points of cell
    /// `coords`, in increasing order (at most 5^(D−1) of them).
    fn candidate_runs(&self, coords: [usize; D], runs: &mut Vec<(usize, usize)>) {
        runs.clear();
        self.rows_within_reach(coords, |row| runs.extend(self.run_near(row, coords[0])));
    }

    /// The cells x − REACH ..= x + REACH of a row, clipped to the grid, as the offsets
    /// `from..to` from the row's first cell.
    #[inline(always)]
    pub(crate) fn cells_near(&self, x: usize) -> (usize, usize) {
        (
            x.saturating_sub(REACH),
            (x + REACH).min(self.dims[0] - 1) + 1,
        )
    }

    /// The grid positions of the points of the cells x − REACH ..= x + REACH of `row`
    /// (consecutive), or `None` when they hold none.
    #[inline(always)]
    pub(crate) fn run_near(&self, row: usize, x: usize) -> Option<(usize, usize)> {
        let base = row * self.dims[0];
        let (from, to) = self.cells_near(x);
        let a = self.starts[base + from] as usize;
        let b = self.starts[base + to] as usize;
        (b > a).then_some((a, b))
    }

    /// Calls `f(row)` for every row of cells (all axes but x) within REACH of the cell
    /// `coords` on every axis, in increasing row-major order.
    pub(crate) fn rows_within_reach(&self, coords: [usize; D], mut f: impl FnMut(usize)) {
        let mut lo = [0usize; D];
        let mut hi = [0usize; D];
        for k in 1..D {
            lo[k] = coords[k].saturating_sub(REACH);
            hi[k] = (coords[k] + REACH).min(self.dims[k] - 1);
        }
        let mut at = lo;
        loop {
            let mut row = 0usize;
            for k in (1..D).rev() {
                row = row * self.dims[k] + at[k];
            }
            f(row);
            // next row: the odometer over axes 1..D
            let mut k = 1;
            while k < D {
                if at[k] < hi[k] {
                    at[k] += 1;
                    break;
                }
                at[k] = lo[k];
                k += 1;
            }
            if k == D {
                return;
            }
        }
    }

    /// Cells per row (along x) and the number of rows.
    fn rows(&self) -> (usize, usize) {
        (self.dims[0], self.dims[1..].iter().product())
    }

    /// The coordinates of cell `x` of row `row`.
    pub(crate) fn coords(&self, row: usize, x: usize) -> [usize; D] {
        let mut c = [0usize; D];
        c[0] = x;
        let mut rest = row;
        for k in 1..D {
            c[k] = rest % self.dims[k];
            rest /= self.dims[k];
        }
        c
    }

    /// Visits the rows in `rows` of the grid: `visit(s, p, runs)` for every point (grid
    /// position s, position p) with the candidate runs of its cell.
    fn for_points_in(
        &self,
        rows: std::ops::Range<usize>,
        mut visit: impl FnMut(usize, &[f64; D], &[(usize, usize)]),
    ) {
        let mut runs = Vec::with_capacity(25);
        self.for_cells_in(rows, |row, x, points| {
            self.candidate_runs(self.coords(row, x), &mut runs);
            for s in points {
                visit(s, &self.points[s], &runs);
            }
        });
    }

    /// Calls `visit(row, x, grid positions of its points)` for every non-empty cell of the
    /// rows `rows`, in grid order.
    #[inline(always)]
    pub(crate) fn for_cells_in(
        &self,
        rows: std::ops::Range<usize>,
        mut visit: impl FnMut(usize, usize, std::ops::Range<usize>),
    ) {
        let nx = self.dims[0];
        for row in rows {
            for x in 0..nx {
                let c = row * nx + x;
                let (a, b) = (self.starts[c] as usize, self.starts[c + 1] as usize);
                if a < b {
                    visit(row, x, a..b);
                }
            }
        }
    }

    /// The row blocks searched as parallel tasks: about 16 per thread.
    fn blocks(&self) -> Vec<std::ops::Range<usize>> {
        let (_, n_rows) = self.rows();
        let size = n_rows.div_ceil(rayon::current_num_threads() * 16).max(1);
        (0..n_rows.div_ceil(size))
            .map(|b| b * size..((b + 1) * size).min(n_rows))
            .collect()
    }

    /// Grid position of the first point of row `row` (or N for `row` = number of rows).
    fn first_of_row(&self, row: usize) -> usize {
        self.starts[row * self.dims[0]] as usize
    }

    /// All pairs closer than √radius_sq, rows and indices in grid order, every row
    /// increasing.
    pub fn neighbours(&self, radius_sq: f64) -> Csr {
        let n = self.points.len();
        let blocks = self.blocks();
        let pts = &self.points;
        // pass 1: the row lengths
        let mut counts = vec![0u32; n];
        {
            let pieces = split_into(
                &mut counts,
                blocks
                    .iter()
                    .map(|rows| self.first_of_row(rows.end) - self.first_of_row(rows.start)),
            );
            pieces
                .into_par_iter()
                .zip(&blocks)
                .for_each(|(piece, rows)| {
                    let s0 = self.first_of_row(rows.start);
                    self.for_points_in(rows.clone(), |s, p, runs| {
                        let mut hits = 0u32;
                        for &(a, b) in runs {
                            for q in &pts[a..b] {
                                hits += (dist_sq(p, q) < radius_sq) as u32;
                            }
                        }
                        piece[s - s0] = hits;
                    });
                });
        }
        let offsets = par_offsets(n, |s| counts[s] as usize);
        drop(counts);
        // pass 2: the rows
        let mut indices = vec![0u32; offsets[n]];
        let pieces = split_into(
            &mut indices,
            blocks.iter().map(|rows| {
                offsets[self.first_of_row(rows.end)] - offsets[self.first_of_row(rows.start)]
            }),
        );
        pieces
            .into_par_iter()
            .zip(&blocks)
            .for_each(|(piece, rows)| {
                let base = offsets[self.first_of_row(rows.start)];
                let mut row = Vec::with_capacity(256);
                self.for_points_in(rows.clone(), |s, p, runs| {
                    row.clear();
                    let total: usize = runs.iter().map(|(a, b)| b - a).sum();
                    row.resize(total + 1, 0);
                    let mut k = 0usize;
                    for &(a, b) in runs {
                        for (t, q) in (a..b).zip(&pts[a..b]) {
                            // branch-free append: the slot is kept only on a hit
                            row[k] = t as u32;
                            k += (dist_sq(p, q) < radius_sq) as usize;
                        }
                    }
                    piece[offsets[s] - base..offsets[s + 1] - base].copy_from_slice(&row[..k]);
                });
            });
        Csr { offsets, indices }
    }
}

/// `data` cut into consecutive pieces of the given lengths (their sum at most its length).
fn split_into<T>(data: &mut [T], lengths: impl Iterator<Item = usize>) -> Vec<&mut [T]> {
    let mut rest = data;
    lengths
        .map(|len| {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(len);
            rest = tail;
            head
        })
        .collect()
}

/// The stable counting sort of the points by cell: (`starts`, `perm`, the cells in grid
/// order), or `None` when the cells are crowded (Σ_c n_c² > MAX_MEAN_OCCUPANCY · N).
/// The input is cut into chunks, counted and placed in parallel; the order does not
/// depend on the chunks (a stable sort has one result).
fn counting_sort(cell: &[u32], cells: usize) -> Option<(Vec<u32>, Vec<u32>, Vec<u32>)> {
    let n = cell.len();
    // one histogram of all cells per chunk: chunks only when the cells are few
    let chunks = if cells <= 2 * n {
        rayon::current_num_threads()
            .clamp(1, 8)
            .min(n.div_ceil(1 << 15))
    } else {
        1
    };
    let size = n.div_ceil(chunks.max(1)).max(1);
    let mut next: Vec<Vec<u32>> = cell
        .par_chunks(size)
        .map(|part| {
            let mut counts = vec![0u32; cells];
            for &c in part {
                counts[c as usize] += 1;
            }
            counts
        })
        .collect();
    // starts[c]: the points before cell c; next[t][c]: where chunk t's first point of
    // cell c goes
    let mut starts = vec![0u32; cells + 1];
    let mut crowding = 0usize;
    let mut total = 0u32;
    for c in 0..cells {
        starts[c] = total;
        let first = total;
        for counts in next.iter_mut() {
            let k = counts[c];
            counts[c] = total;
            total += k;
        }
        let m = (total - first) as usize;
        crowding += m * m;
    }
    starts[cells] = total;
    if crowding > MAX_MEAN_OCCUPANCY * n {
        return None;
    }
    let mut perm: Vec<u32> = Vec::with_capacity(n);
    let mut sorted: Vec<u32> = Vec::with_capacity(n);
    let (out, out_cell) = (
        DisjointSlots(perm.as_mut_ptr()),
        DisjointSlots(sorted.as_mut_ptr()),
    );
    cell.par_chunks(size)
        .zip(next.par_iter_mut())
        .enumerate()
        .for_each(move |(t, (part, next))| {
            for (k, &c) in part.iter().enumerate() {
                let slot = &mut next[c as usize];
                // SAFETY: slot < n, and every slot is handed out once over all chunks
                // (the next[t][c] ranges do not overlap)
                unsafe {
                    *out.at(*slot as usize) = (t * size + k) as u32;
                    *out_cell.at(*slot as usize) = c;
                }
                *slot += 1;
            }
        });
    // SAFETY: the n slots of both were each written once above
    unsafe {
        perm.set_len(n);
        sorted.set_len(n);
    }
    Some((starts, perm, sorted))
}

/// The bounding box of the points (N ≥ 1, finite), by chunks of [`CHUNK`] points (plain
/// comparisons, which the compiler vectorises; min and max are exact in any order).
fn bounds<const D: usize>(points: &[[f64; D]]) -> ([f64; D], [f64; D]) {
    let merge = |(mut lo, mut hi): ([f64; D], [f64; D]), (a, b): ([f64; D], [f64; D])| {
        for k in 0..D {
            lo[k] = if a[k] < lo[k] { a[k] } else { lo[k] };
            hi[k] = if b[k] > hi[k] { b[k] } else { hi[k] };
        }
        (lo, hi)
    };
    points
        .par_chunks(CHUNK)
        .map(|chunk| {
            chunk
                .iter()
                .fold((chunk[0], chunk[0]), |box_, p| merge(box_, (*p, *p)))
        })
        .reduce(|| ([f64::INFINITY; D], [f64::NEG_INFINITY; D]), merge)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Lcg;

    fn assert_matches_brute_force<const D: usize>(points: &[[f64; D]], radius: f64) {
        let grid = CellGrid::build(points, radius).expect("a uniform cloud suits the grid");
        // every grid position knows its cell
        for (c, bounds) in grid.starts.windows(2).enumerate() {
            for s in bounds[0] as usize..bounds[1] as usize {
                assert_eq!(grid.cells[s] as usize, c, "grid position {s}");
            }
        }
        let csr = grid.neighbours(radius * radius);
        let flat: Vec<f64> = points.iter().flatten().copied().collect();
        let brute = crate::neighbours::search::brute_force_neighbours(&flat, D, radius).unwrap();
        let n = points.len();
        for s in 0..n {
            let row = csr.row(s);
            assert!(
                row.windows(2).all(|w| w[0] < w[1]),
                "row {s} not increasing"
            );
            let mut mapped: Vec<u32> = row.iter().map(|&t| grid.perm[t as usize]).collect();
            mapped.sort_unstable();
            assert_eq!(
                mapped,
                brute.row(grid.perm[s] as usize),
                "node {}",
                grid.perm[s]
            );
        }
    }

    #[test]
    fn grid_pairs_equal_brute_force_in_2d_and_3d() {
        let mut rng = Lcg::new(11);
        let p2: Vec<[f64; 2]> = (0..1500)
            .map(|_| [rng.uniform(), 0.3 * rng.uniform()])
            .collect();
        assert_matches_brute_force(&p2, 0.05);
        let p3: Vec<[f64; 3]> = (0..1200)
            .map(|_| [rng.uniform(), rng.uniform(), rng.uniform()])
            .collect();
        assert_matches_brute_force(&p3, 0.12);
    }

    #[test]
    fn pairs_on_the_radius_and_on_cell_faces_are_exact() {
        // a lattice of spacing 0.1 with radius 0.2: the pairs at distance 0.2 are on the
        // radius (excluded), every point lies on cell faces
        let m = 21;
        let pts: Vec<[f64; 2]> = (0..m * m)
            .map(|k| [(k % m) as f64 * 0.1, (k / m) as f64 * 0.1])
            .collect();
        assert_matches_brute_force(&pts, 0.2);
        assert_matches_brute_force(&pts, 0.2 * (1.0 + 1e-15));
    }

    #[test]
    fn clustered_and_sparse_clouds_are_left_to_the_tree() {
        let mut pts = vec![[0.5, 0.5]; 200];
        pts.push([0.0, 0.0]);
        assert!(CellGrid::<2>::build(&pts, 0.1).is_none());
        let far = vec![[0.0, 0.0], [1e6, 1e6]];
        assert!(CellGrid::<2>::build(&far, 0.1).is_none());
    }

    /// The cell of a point is clamped into the grid even when the point is not finite
    /// (callers check first; the build stays defined without that check).
    #[test]
    fn a_non_finite_point_lands_in_a_cell_of_the_grid() {
        let points = [[0.0, 0.0], [1.0, 1.0], [f64::NAN, 0.5], [0.5, 0.5]];
        let grid = CellGrid::build(&points, 0.5).expect("a grid");
        let mut perm = grid.perm.clone();
        perm.sort_unstable();
        assert_eq!(perm, [0, 1, 2, 3]);
        assert_eq!(*grid.starts.last().unwrap(), 4);
        assert!(CellGrid::build(&[[0.0, 0.0], [f64::INFINITY, 0.0]], 0.5).is_none());
    }

    #[test]
    fn grid_order_is_a_function_of_the_positions() {
        let mut rng = Lcg::new(5);
        let pts: Vec<[f64; 2]> = (0..800).map(|_| [rng.uniform(), rng.uniform()]).collect();
        let a = CellGrid::build(&pts, 0.08).unwrap();
        let b = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| CellGrid::build(&pts, 0.08).unwrap());
        assert_eq!(a.perm, b.perm);
        assert_eq!(a.neighbours(0.0064), b.neighbours(0.0064));
    }
}
