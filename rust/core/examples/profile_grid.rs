//! The cell-grid search against the kd-tree search (both in tree order), alternately,
//! best of 7: `cargo run --release --example profile_grid [N] [D]`.
use compatcloud_core::neighbours::grid::CellGrid;
use std::time::Instant;

mod common;

fn cloud<const D: usize>(n: usize) -> (Vec<[f64; D]>, f64) {
    let (points, dx) = common::jittered::<D>(n);
    (points, 2.6 * dx)
}

fn run<const D: usize>(n: usize) {
    let (pts, r) = cloud::<D>(n);
    let (mut tg, mut tt, mut tb) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    for _ in 0..7 {
        let t = Instant::now();
        let g = CellGrid::build(&pts, r).unwrap();
        tb = tb.min(t.elapsed().as_secs_f64());
        let a = g.neighbours(r * r);
        tg = tg.min(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let tn =
            compatcloud_core::neighbours::search::TreeNeighbours::<D>::by_kd_tree(&pts, r).unwrap();
        tt = tt.min(t.elapsed().as_secs_f64());
        assert_eq!(a.indices.len(), tn.csr.indices.len());
    }
    println!(
        "{D}D N={}: grid {tg:.3} s (build {tb:.3} s), kd-tree {tt:.3} s, ratio {:.2}",
        pts.len(),
        tt / tg
    );
}

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map(|s| s.parse().unwrap()).unwrap_or(1_000_000);
    match args.next().as_deref() {
        Some("3") => run::<3>(n),
        _ => run::<2>(n),
    }
}
