//! The cell-grid search against the kd-tree search (both in tree order), alternately,
//! best of 7: `cargo run --release --example profile_grid [N] [D]`.
use compatcloud_core::grid::CellGrid;
use std::time::Instant;

fn cloud<const D: usize>(n: usize) -> (Vec<[f64; D]>, f64) {
    let m = (n as f64).powf(1.0 / D as f64).round() as usize;
    let mut state = 12345u64;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let dx = 1.0 / m as f64;
    let pts = (0..m.pow(D as u32))
        .map(|k| {
            let mut p = [0.0; D];
            let mut rest = k;
            for c in p.iter_mut() {
                *c = ((rest % m) as f64 + 0.5 + 0.5 * (next() - 0.5)) * dx;
                rest /= m;
            }
            p
        })
        .collect();
    (pts, 2.6 * dx)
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
        let tn = compatcloud_core::neighbours::TreeNeighbours::<D>::by_kd_tree(&pts, r).unwrap();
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
