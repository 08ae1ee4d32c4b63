//! The two pair passes of ∇^{SPH*}1 alone, per pair, at N = 10^4 … 3·10^5 2D nodes:
//! the first pass (candidates, W and F, the Shepard sums) and the gradient pass over
//! its list, best of REPS (default 100). Where the per-pair cost is the same at 10^4
//! (the list in L2) as at 10^5 (13 MB, beyond L2), the passes are not bound by memory.
//!
//! `cargo run --release --example profile_passes` (CLOUD=lattice: a regular lattice,
//! CLOUD=jittered: a jittered one, else Halton points in grid order, as advect keeps
//! its nodes).
use compatcloud_core::neighbours::grid::CellGrid;
use compatcloud_core::operators::kernel::{Kernel, KernelKind};

mod common;
use common::best_ms as best;

#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// About `n` points of the unit square (the cloud CLOUD names) and their spacing.
fn cloud(n: usize) -> (Vec<[f64; 2]>, f64) {
    match std::env::var("CLOUD").as_deref() {
        Ok("lattice") => {
            let m = (n as f64).sqrt().round() as usize;
            let dx = 1.0 / m as f64;
            let points = (0..m * m)
                .map(|k| [((k % m) as f64 + 0.5) * dx, ((k / m) as f64 + 0.5) * dx])
                .collect();
            (points, dx)
        }
        Ok("jittered") => common::jittered::<2>(n),
        _ => common::halton::<2>(n),
    }
}

fn main() {
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    for n in [10_000usize, 30_000, 100_000, 300_000] {
        let (points, dx) = cloud(n);
        let kernel = Kernel::new(KernelKind::WendlandC2, 1.3 * dx, 2).unwrap();
        // the points in grid order first (advect keeps its nodes in cell order)
        let sorted = CellGrid::build(&points, kernel.support()).unwrap().points;
        let grid = CellGrid::build(&sorted, kernel.support()).unwrap();
        let (pairs, shepard, _) =
            compatcloud_core::with_fixed_kernel!(&kernel, |k| grid.half_pairs(&k));
        let own = kernel.value_r2(0.0);
        let volumes: Vec<f64> = shepard.iter().map(|s| 1.0 / (own + s)).collect();
        let t_first = best(reps, || {
            std::hint::black_box(
                compatcloud_core::with_fixed_kernel!(&kernel, |k| grid.half_pairs(&k))
            );
        });
        let mut sums = vec![[0.0; 2]; grid.points.len()];
        let t_gradient = best(reps, || {
            sums.iter_mut().for_each(|s| *s = [0.0; 2]);
            pairs.gradient_sums::<2, false>(&grid, &volumes, &mut sums);
            std::hint::black_box(&sums);
        });
        let m = pairs.len() as f64;
        println!(
            "N {:>7} pairs {:>8}: first pass {t_first:.3} ms ({:.2} ns/pair)  gradient pass \
             {t_gradient:.3} ms ({:.2} ns/pair)",
            grid.points.len(),
            pairs.len(),
            t_first * 1e6 / m,
            t_gradient * 1e6 / m
        );
    }
}
