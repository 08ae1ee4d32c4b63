//! Times the phases of the neighbour search on uniform random points, radius 2h with
//! h = 1.3 dx, dx = N^(-1/d), in 2D and 3D, on 1 and 2 threads (best of the repeats):
//!
//! `cargo run --release -p compatcloud-core --example profile_neighbours -- [N] [repeats] [dims] [threads]`
//!
//! e.g. `-- 1000000 5 2,3 1,2`. Phases: `build` (KdTree::build), `tree` (build + search
//! in tree order, TreeNeighbours::new), `to input` (TreeNeighbours::into_input_order),
//! `sorted` / `unsorted` (search::neighbours_ordered end to end, rows sorted or in
//! tree order).
use compatcloud_core::neighbours::search::{neighbours_ordered, TreeNeighbours};
use compatcloud_core::neighbours::tree::KdTree;
use std::time::Instant;

mod common;

fn best<T>(repeats: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..repeats {
        let t = Instant::now();
        let out = f();
        best = best.min(t.elapsed().as_secs_f64());
        last = Some(out);
    }
    (best, last.unwrap())
}

fn run<const D: usize>(n: usize, repeats: usize) {
    let mut next = common::lcg(12345);
    let pts: Vec<[f64; D]> = (0..n).map(|_| std::array::from_fn(|_| next())).collect();
    let flat: Vec<f64> = pts.iter().flatten().copied().collect();
    let r = 2.6 * (n as f64).powf(-1.0 / D as f64);
    if let Ok(only) = std::env::var("ONLY") {
        // one phase repeatedly, for profilers: ONLY=build|tree|sorted|unsorted
        let (t, _) = best(repeats, || match only.as_str() {
            "build" => drop(KdTree::build(&pts)),
            "tree" => drop(TreeNeighbours::new(&pts, r).unwrap()),
            "sorted" => drop(neighbours_ordered(&flat, D, r, true).unwrap()),
            _ => drop(neighbours_ordered(&flat, D, r, false).unwrap()),
        });
        println!(
            "{D}D N={n} threads={}: {only} {t:.3}s",
            rayon::current_num_threads()
        );
        return;
    }
    let (tb, _) = best(repeats, || KdTree::build(&pts));
    let (ts, _) = best(repeats, || TreeNeighbours::new(&pts, r).unwrap());
    let mut ti = f64::INFINITY;
    let mut nnz = 0;
    for _ in 0..repeats {
        let tn = TreeNeighbours::new(&pts, r).unwrap();
        let t = Instant::now();
        let csr = tn.into_input_order();
        ti = ti.min(t.elapsed().as_secs_f64());
        nnz = csr.indices.len();
    }
    let (tsorted, sorted) = best(repeats, || neighbours_ordered(&flat, D, r, true).unwrap());
    let (tunsorted, unsorted) = best(repeats, || neighbours_ordered(&flat, D, r, false).unwrap());
    assert_eq!(sorted.indices.len(), nnz);
    assert_eq!(sorted.offsets, unsorted.offsets);
    println!(
        "{D}D N={n} threads={}: build {tb:.3}s  tree {ts:.3}s (search {:.3}s)  to input {ti:.3}s  \
         | sorted {tsorted:.3}s  unsorted {tunsorted:.3}s  nnz {nnz}",
        rayon::current_num_threads(),
        ts - tb,
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(1_000_000, |s| s.parse().unwrap());
    let repeats: usize = args.get(2).map_or(3, |s| s.parse().unwrap());
    let list = |i: usize, default: &str| -> Vec<usize> {
        args.get(i)
            .map_or(default, |s| s.as_str())
            .split(',')
            .map(|s| s.parse().unwrap())
            .collect()
    };
    for threads in list(4, "1,2") {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        for dim in list(3, "2,3") {
            pool.install(|| match dim {
                2 => run::<2>(n, repeats),
                3 => run::<3>(n, repeats),
                _ => panic!("dims are 2 or 3"),
            });
        }
    }
}
