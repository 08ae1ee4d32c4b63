//! Matrix-free sums over the pairs of a cell grid, every pair evaluated once, with no
//! neighbour lists: the fast path of ∇*1 from positions (SPH, R0, Adami) on the
//! clouds a [`CellGrid`] suits.
//!
//! Each pair (i, j) closer than the radius, i before j in grid order, is visited once
//! (in chunks of [`LANES`] candidates, SIMD code, see [`crate::lanes`]) and adds to both
//! ends (the sums are antisymmetric or symmetric in i, j: W_ij = W_ji,
//! ∇W_ji = −∇W_ij). The candidates of a point are the points after it in its own cell and
//! in the next two cells of its row, and the 5-cell runs of the rows after its own
//! within reach: 3 contiguous runs in 2D, 13 in 3D, half the full stencil.
//!
//! Determinism: the layers of cells along the last axis are grouped in blocks of
//! `B ≥ REACH` layers (B depends on the grid alone). The even blocks run in parallel,
//! then the odd ones; a block adds only to the points of its layers and of the REACH
//! layers after it, so the blocks of one phase write disjoint ranges, and every node
//! receives its additions in an order fixed by the grid: the sums are the same bit for
//! bit on any number of threads.

use rayon::prelude::*;

use crate::gradient::Family;
use crate::grid::{CellGrid, REACH};
use crate::kernel::PairKernel;
use crate::lanes::{separations, total, LANES};

/// The part of a per-node array a block may add to (grid positions `base..`).
pub struct Window<'a, T> {
    base: usize,
    data: &'a mut [T],
}

impl<T> Window<'_, T> {
    /// The entry of grid position s.
    #[inline(always)]
    pub fn at(&mut self, s: usize) -> &mut T {
        &mut self.data[s - self.base]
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

    /// Adds every pair closer than √radius_sq, visited once (i before j in grid order,
    /// r = x_i − x_j), into `acc` (one entry per point, grid order) as `sum` says, and
    /// returns the smallest r² below radius² (+∞ when none).
    pub fn for_each_pair<S: PairSum<D>>(&self, radius_sq: f64, acc: &mut [S::Acc], sum: &S) -> f64 {
        assert_eq!(acc.len(), self.points.len(), "one entry per point");
        let layers = self.dims[D - 1];
        let b = self.block_layers();
        let blocks = layers.div_ceil(b);
        let avx2 = crate::lanes::avx2();
        let mut closest = f64::INFINITY;
        for phase in 0..2 {
            let mut windows = Vec::new();
            let mut rest: &mut [S::Acc] = &mut *acc;
            let mut consumed = 0;
            for k in (phase..blocks).step_by(2) {
                let lo = self.layer_start(k * b);
                let hi = self.layer_start(((k + 1) * b + REACH).min(layers));
                let (_, tail) = std::mem::take(&mut rest).split_at_mut(lo - consumed);
                let (data, tail) = tail.split_at_mut(hi - lo);
                rest = tail;
                consumed = hi;
                windows.push((k * b..((k + 1) * b).min(layers), Window { base: lo, data }));
            }
            let phase_closest = windows
                .into_par_iter()
                .map(|(layers, mut window)| {
                    #[cfg(target_arch = "x86_64")]
                    if avx2 {
                        // SAFETY: the CPU runs AVX2 code (checked above).
                        return unsafe {
                            self.visit_block_avx2(layers, radius_sq, &mut window, sum)
                        };
                    }
                    let _ = avx2;
                    self.visit_block(layers, radius_sq, &mut window, sum)
                })
                .reduce(|| f64::INFINITY, f64::min);
            closest = closest.min(phase_closest);
        }
        closest
    }

    /// [`Self::visit_block`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn visit_block_avx2<S: PairSum<D>>(
        &self,
        layers: std::ops::Range<usize>,
        radius_sq: f64,
        window: &mut Window<'_, S::Acc>,
        sum: &S,
    ) -> f64 {
        self.visit_block(layers, radius_sq, window, sum)
    }

    /// The pairs whose first point lies in `layers`, LANES candidates at a time.
    #[inline(always)]
    fn visit_block<S: PairSum<D>>(
        &self,
        layers: std::ops::Range<usize>,
        radius_sq: f64,
        window: &mut Window<'_, S::Acc>,
        sum: &S,
    ) -> f64 {
        let nx = self.dims[0];
        let rows_per_layer = self.cells_per_layer() / nx;
        let pts = &self.points;
        let mut runs = Vec::with_capacity(16);
        let mut closest = [f64::INFINITY; LANES];
        let rows = layers.start * rows_per_layer..layers.end * rows_per_layer;
        self.for_cells_in(rows, |row, x, points| {
            // the rest of the own row: this cell after the point, the next REACH cells
            let row_end = self.starts[row * nx + (x + REACH).min(nx - 1) + 1] as usize;
            runs.clear();
            self.rows_within_reach(self.coords(row, x), |other| {
                if other > row {
                    runs.extend(self.run_near(other, x));
                }
            });
            for s in points {
                let p = &pts[s];
                let mut own = S::ZERO;
                for (lo, hi) in std::iter::once((s + 1, row_end)).chain(runs.iter().copied()) {
                    for t0 in (lo..hi).step_by(LANES) {
                        let live = (hi - t0).min(LANES);
                        let js: [usize; LANES] = std::array::from_fn(|l| t0 + l.min(live - 1));
                        let (r, r2) = separations(p, pts, &js, live);
                        for l in 0..LANES {
                            // branch-free: about half the candidates are beyond reach
                            let inside = if r2[l] < radius_sq {
                                r2[l]
                            } else {
                                f64::INFINITY
                            };
                            closest[l] = closest[l].min(inside);
                        }
                        sum.chunk(s, t0, live, &r, &r2, &mut own, window);
                    }
                }
                sum.finish(s, &own, window);
            }
        });
        closest.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

/// A sum over the pairs of a grid: what a chunk of candidate pairs adds to its two ends.
pub trait PairSum<const D: usize>: Sync {
    /// The per-node entry the sum fills.
    type Acc: Send;
    /// The partial sums of the node being visited, lane by lane.
    type Own;
    /// Empty partial sums.
    const ZERO: Self::Own;
    /// The candidates j = t0 + l, l < live, of node i: r[k][l] = (x_i − x_j)_k and
    /// r2[l] = |r|² (lanes ≥ live, and candidates beyond the support, must add nothing:
    /// r2 = +∞ there). Adds node i's part to `own`, node j's to `acc`.
    #[allow(clippy::too_many_arguments)]
    fn chunk(
        &self,
        i: usize,
        t0: usize,
        live: usize,
        r: &[[f64; LANES]; D],
        r2: &[f64; LANES],
        own: &mut Self::Own,
        acc: &mut Window<'_, Self::Acc>,
    );
    /// Adds node i's partial sums to its entry.
    fn finish(&self, i: usize, own: &Self::Own, acc: &mut Window<'_, Self::Acc>);
}

/// Σ_j W_ij (self excluded).
struct Density<'k, K>(&'k K);

impl<const D: usize, K: PairKernel> PairSum<D> for Density<'_, K> {
    type Acc = f64;
    type Own = [f64; LANES];
    const ZERO: Self::Own = [0.0; LANES];
    #[inline(always)]
    fn chunk(
        &self,
        _: usize,
        t0: usize,
        live: usize,
        _: &[[f64; LANES]; D],
        r2: &[f64; LANES],
        own: &mut Self::Own,
        acc: &mut Window<'_, f64>,
    ) {
        let w: [f64; LANES] = std::array::from_fn(|l| self.0.value_r2(r2[l]));
        for l in 0..LANES {
            own[l] += w[l];
        }
        for l in 0..live {
            *acc.at(t0 + l) += w[l];
        }
    }
    #[inline(always)]
    fn finish(&self, i: usize, own: &Self::Own, acc: &mut Window<'_, f64>) {
        *acc.at(i) += total(own);
    }
}

/// Σ_j c_ij F_ij r_ij with c_ij = V_j (SPH, R0), or V_i² + V_j² (Adami, symmetric).
struct GradientSum<'k, K> {
    kernel: &'k K,
    volumes: &'k [f64],
    adami: bool,
}

impl<const D: usize, K: PairKernel> PairSum<D> for GradientSum<'_, K> {
    type Acc = [f64; D];
    type Own = [[f64; LANES]; D];
    const ZERO: Self::Own = [[0.0; LANES]; D];
    #[inline(always)]
    fn chunk(
        &self,
        i: usize,
        t0: usize,
        live: usize,
        r: &[[f64; LANES]; D],
        r2: &[f64; LANES],
        own: &mut Self::Own,
        acc: &mut Window<'_, [f64; D]>,
    ) {
        let v = self.volumes;
        let js: [usize; LANES] = std::array::from_fn(|l| if l < live { t0 + l } else { i });
        let f: [f64; LANES] = std::array::from_fn(|l| self.kernel.grad_factor_r2(r2[l]));
        let (wi, wj): ([f64; LANES], [f64; LANES]) = if self.adami {
            let c = std::array::from_fn(|l| (v[i] * v[i] + v[js[l]] * v[js[l]]) * f[l]);
            (c, c)
        } else {
            (
                std::array::from_fn(|l| v[js[l]] * f[l]),
                std::array::from_fn(|l| v[i] * f[l]),
            )
        };
        for k in 0..D {
            for l in 0..LANES {
                own[k][l] += r[k][l] * wi[l];
            }
        }
        for l in 0..live {
            let a = acc.at(t0 + l);
            for k in 0..D {
                a[k] -= r[k][l] * wj[l];
            }
        }
    }
    #[inline(always)]
    fn finish(&self, i: usize, own: &Self::Own, acc: &mut Window<'_, [f64; D]>) {
        let a = acc.at(i);
        for k in 0..D {
            a[k] += total(&own[k]);
        }
    }
}

/// ∇*1 and the volumes in grid order, and the smallest distance between two nodes.
pub struct GridState<const D: usize> {
    pub defect: Vec<[f64; D]>,
    pub volumes: Vec<f64>,
    pub min_pair_distance: f64,
}

/// The families [`grid_state`] evaluates: those whose ∇*1 is one pair sum after the
/// volumes. R1 (two more pair sums, with the B_i inversions between them) and MLS go
/// through the neighbour lists, which measured faster for them (the per-pair work of a
/// list pass is vectorised over gathered neighbours, see [`crate::lanes`]).
pub fn supports(family: Family) -> bool {
    matches!(family, Family::Sph | Family::R0 | Family::Adami)
}

/// ∇*1 of `family` (see [`crate::defect`] for the formulas) on the points of `grid`,
/// with Shepard volumes when `volumes` is `None` (else given, in grid order); `surface`
/// Γ in grid order. The support radius of `kernel` must be the grid's search radius.
pub fn grid_state<const D: usize, K: PairKernel>(
    grid: &CellGrid<D>,
    kernel: &K,
    surface: &[[f64; D]],
    family: Family,
    volumes: Option<Vec<f64>>,
) -> GridState<D> {
    assert!(supports(family), "{family:?} is not a pair-pass family");
    let n = grid.points.len();
    let radius = 2.0 * kernel.h();
    let radius_sq = radius * radius;
    let volumes = volumes.unwrap_or_else(|| {
        let mut density = vec![kernel.value_r2(0.0); n];
        grid.for_each_pair(radius_sq, &mut density, &Density(kernel));
        density.into_par_iter().map(|s| 1.0 / s).collect()
    });
    let v = &volumes;
    let adami = family == Family::Adami;
    let mut sum = vec![[0.0; D]; n];
    let sums = GradientSum {
        kernel,
        volumes: v,
        adami,
    };
    // the closest pair from this pass, which visits every pair (with or without the
    // density pass before it)
    let closest = grid.for_each_pair(radius_sq, &mut sum, &sums);
    let scale = if family == Family::R0 { 2.0 } else { 1.0 };
    let defect = (0..n)
        .into_par_iter()
        .map(|i| {
            std::array::from_fn(|k| {
                if adami {
                    (surface[i][k] + sum[i][k]) / v[i]
                } else {
                    surface[i][k] / v[i] + scale * sum[i][k]
                }
            })
        })
        .collect();
    GridState {
        defect,
        volumes,
        min_pair_distance: closest.sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{Kernel, KernelKind};
    use crate::renormalisation::{node_matrices, DEFAULT_MAX_CONDITION};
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
        for family in [Family::Sph, Family::R0, Family::Adami] {
            for given in [false, true] {
                let lists_v = if given {
                    vec![1.0 / points.len() as f64; points.len()]
                } else {
                    crate::volumes::shepard_volumes(pts, nb, &kernel).unwrap()
                };
                let mats = node_matrices::<D, P>(
                    pts,
                    nb,
                    &kernel,
                    &lists_v,
                    family,
                    DEFAULT_MAX_CONDITION,
                )
                .unwrap();
                let want = crate::defect::defect::<D, P>(
                    pts,
                    nb,
                    &kernel,
                    &lists_v,
                    &surface_grid,
                    family,
                    &mats,
                );
                let state = crate::with_fixed_kernel!(&kernel, |k| grid_state(
                    &grid,
                    &k,
                    &surface_grid,
                    family,
                    given.then(|| lists_v.clone())
                ));
                let scale = want.iter().flatten().fold(0.0_f64, |a, v| a.max(v.abs()));
                let worst = want
                    .iter()
                    .flatten()
                    .zip(state.defect.iter().flatten())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(
                    worst <= 1e-12 * scale,
                    "{D}D {kind:?} {family:?} given={given}: {worst:e}"
                );
                for (a, b) in lists_v.iter().zip(&state.volumes) {
                    assert!((a - b).abs() <= 1e-14 * a, "volumes {a} vs {b}");
                }
                let closest = crate::volumes::min_pair_distance(pts, nb);
                assert_eq!(closest, state.min_pair_distance);
            }
        }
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
    fn pair_sums_are_the_same_bit_for_bit_on_any_number_of_threads() {
        let mut rng = Lcg::new(8);
        let points = jittered::<2>(60, &mut rng);
        let kernel = Kernel::new(KernelKind::WendlandC2, 1.3 / 60.0, 2).unwrap();
        let surface = vec![[0.0; 2]; points.len()];
        let run = || {
            let grid = CellGrid::build(&points, kernel.support()).unwrap();
            crate::with_fixed_kernel!(&kernel, |k| grid_state(
                &grid,
                &k,
                &surface,
                Family::Adami,
                None
            ))
            .defect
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
}
