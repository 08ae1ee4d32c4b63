//! Times the phases of the neighbour search: `cargo run --release --example profile_neighbours`.
use compatcloud_core::neighbours::TreeNeighbours;
use compatcloud_core::tree::KdTree;
use std::time::Instant;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1_000_000);
    let mut state = 12345u64;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let pts: Vec<[f64; 2]> = (0..n).map(|_| [next(), next()]).collect();
    let r = 2.6 / (n as f64).sqrt();
    for _ in 0..3 {
        let t = Instant::now();
        let tree = KdTree::build(&pts);
        let tb = t.elapsed().as_secs_f64();
        drop(tree);
        let t = Instant::now();
        let tn = TreeNeighbours::new(&pts, r).unwrap();
        let ts = t.elapsed().as_secs_f64();
        let nnz = tn.csr.indices.len();
        let t = Instant::now();
        let csr = tn.into_input_order();
        let ti = t.elapsed().as_secs_f64();
        println!(
            "build {tb:.3}s  build+search {ts:.3}s  to input order {ti:.3}s  nnz {nnz} {}",
            csr.indices.len()
        );
    }
}
