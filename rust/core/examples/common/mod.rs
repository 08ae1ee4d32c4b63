//! The clouds the profiling examples time (each example has `mod common;`).
#![allow(dead_code)]

/// A seeded uniform generator on [0, 1) (a 64-bit LCG, its top 53 bits).
pub fn lcg(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed;
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// About `n` points of the unit box in D dimensions: a lattice of m^D cells
/// (m = round(n^(1/D))), one point per cell jittered by ±dx/4 on each axis (x fastest),
/// and the spacing dx = 1/m.
pub fn jittered<const D: usize>(n: usize) -> (Vec<[f64; D]>, f64) {
    let m = (n as f64).powf(1.0 / D as f64).round() as usize;
    let mut next = lcg(12345);
    let dx = 1.0 / m as f64;
    let points = (0..m.pow(D as u32))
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
    (points, dx)
}
