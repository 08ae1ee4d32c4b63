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

/// The first `n` points of the Halton sequence in the unit box (bases 2, 3, 5; points
/// 1..=n), and the spacing dx = n^(−1/D): the irregular cloud of the unit-square study.
pub fn halton<const D: usize>(n: usize) -> (Vec<[f64; D]>, f64) {
    let radical = |mut k: usize, base: usize| {
        let (mut value, mut scale) = (0.0, 1.0 / base as f64);
        while k > 0 {
            value += (k % base) as f64 * scale;
            k /= base;
            scale /= base as f64;
        }
        value
    };
    let bases = [2, 3, 5];
    let points = (1..=n)
        .map(|k| std::array::from_fn(|c| radical(k, bases[c])))
        .collect();
    (points, (n as f64).powf(-1.0 / D as f64))
}

/// The least wall time of `reps` runs of `f`, in milliseconds.
pub fn best_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps)
        .map(|_| {
            let t = std::time::Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .fold(f64::INFINITY, f64::min)
}
