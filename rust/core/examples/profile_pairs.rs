//! The symmetric pair passes of the cell grid against the passes over neighbour lists,
//! alternately, best of 5: `cargo run --release --example profile_pairs [N]`.
use compatcloud_core::grid::CellGrid;
use compatcloud_core::kernel::{Kernel, KernelKind, PairKernel};
use compatcloud_core::neighbours::TreeNeighbours;
use std::time::Instant;

fn best(mut f: impl FnMut()) -> f64 {
    (0..5)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1_000_000);
    let m = (n as f64).sqrt() as usize;
    let mut state = 12345u64;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let dx = 1.0 / m as f64;
    let pts: Vec<[f64; 2]> = (0..m * m)
        .map(|k| {
            [
                ((k % m) as f64 + 0.5 + 0.5 * (next() - 0.5)) * dx,
                ((k / m) as f64 + 0.5 + 0.5 * (next() - 0.5)) * dx,
            ]
        })
        .collect();
    let kernel = Kernel::new(KernelKind::WendlandC2, 1.3 * dx, 2).unwrap();
    let k = compatcloud_core::kernel::FixedKernel::<0>::new(&kernel);
    let r = kernel.support();
    let grid = CellGrid::build(&pts, r).unwrap();
    let tn = TreeNeighbours::new(&pts, r).unwrap();
    let t_build = best(|| drop(CellGrid::build(&pts, r).unwrap()));
    let t_lists = best(|| drop(TreeNeighbours::new(&pts, r).unwrap()));
    let mut density = vec![0.0; pts.len()];
    let t_pair = best(|| {
        density.iter_mut().for_each(|d| *d = 0.0);
        grid.for_each_pair(r * r, &mut density, |i, j, _, r2, acc| {
            let w = k.value_r2(r2);
            *acc.at(i) += w;
            *acc.at(j) += w;
        });
    });
    let t_list = best(|| {
        drop(
            compatcloud_core::volumes::shepard_volumes(&tn.points, tn.csr.view(), &kernel).unwrap(),
        )
    });
    let mut s = vec![[0.0; 2]; pts.len()];
    let t_pair_grad = best(|| {
        grid.for_each_pair(r * r, &mut s, |i, j, d, r2, acc| {
            let f = k.grad_factor_r2(r2);
            let a = acc.at(i);
            a[0] += d[0] * f;
            a[1] += d[1] * f;
            let b = acc.at(j);
            b[0] -= d[0] * f;
            b[1] -= d[1] * f;
        });
    });
    println!(
        "grid build {t_build:.3} s | lists (tree order) {t_lists:.3} s\n\
         Σ W: pairs {t_pair:.3} s, lists {t_list:.3} s | Σ ∇W pairs {t_pair_grad:.3} s"
    );
}
