//! Neighbour rows in chunks of [`LANES`] pairs, for the per-pair passes: the distance
//! vectors and squared distances of a chunk are laid out lane by lane so that the kernel
//! evaluations of a chunk (square root, polynomial, select) compile to SIMD code, and
//! sums are kept in LANES partial sums combined in a fixed order at the end of the row.
//! The order of the floating-point operations is set by the lanes, not by the SIMD
//! width, so the results are the same on every CPU; [`avx2`] tells the passes whether to
//! call their AVX2 builds (`#[target_feature]` copies of the same code).

/// Pairs per chunk.
pub const LANES: usize = 4;

/// True when the CPU runs AVX2 code (checked once, then cached by std).
#[inline]
pub fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// True when the CPU runs the AVX-512 code of the pair passes (F, VL and DQ; checked
/// once, then cached by std). Their AVX-512 builds are the same source compiled with
/// those features: the same operations in the same order as the AVX2 builds, only the
/// instructions chosen differ.
#[inline]
pub fn avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512vl")
            && std::is_x86_feature_detected!("avx512dq")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The builds of the pair passes ([`crate::pairs`]) a CPU can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Simd {
    Portable,
    Avx2,
    Avx512,
}

impl Simd {
    /// The widest build this CPU runs.
    pub fn detect() -> Self {
        if avx512() {
            Simd::Avx512
        } else if avx2() {
            Simd::Avx2
        } else {
            Simd::Portable
        }
    }

    /// Every build this CPU runs (for tests: they must agree bit for bit).
    pub fn available() -> Vec<Self> {
        let best = Self::detect();
        [Simd::Portable, Simd::Avx2, Simd::Avx512]
            .into_iter()
            .filter(|&s| s as u8 <= best as u8)
            .collect()
    }
}

/// Calls `chunk(js, r, r2)` for the neighbours `row` of the node at `xi`, LANES at a
/// time: `js` their indices, `r[k][l]` = (x_i − x_j)_k and `r2[l]` = |r|² (evaluated as
/// [`crate::neighbours::dist_sq`] does). The last chunk is padded with lanes that stand
/// for no pair: index `pad`, r = 0 and r² = +∞, where every kernel value is 0.
#[inline(always)]
pub fn for_chunks<const D: usize>(
    xi: &[f64; D],
    points: &[[f64; D]],
    row: &[u32],
    pad: usize,
    mut chunk: impl FnMut(&[usize; LANES], &[[f64; LANES]; D], &[f64; LANES]),
) {
    let mut full = row.chunks_exact(LANES);
    for c in &mut full {
        let js: [usize; LANES] = std::array::from_fn(|l| c[l] as usize);
        let (r, r2) = separations(xi, points, &js, LANES);
        chunk(&js, &r, &r2);
    }
    let rest = full.remainder();
    if !rest.is_empty() {
        let js: [usize; LANES] = std::array::from_fn(|l| rest.get(l).map_or(pad, |&j| j as usize));
        let (r, r2) = separations(xi, points, &js, rest.len());
        chunk(&js, &r, &r2);
    }
}

/// r[k][l] = (x_i − x_j)_k and r2[l] = |r|² for the lanes l < `live` (j = js[l]); r = 0
/// and r² = +∞ in the others.
#[inline(always)]
pub(crate) fn separations<const D: usize>(
    xi: &[f64; D],
    points: &[[f64; D]],
    js: &[usize; LANES],
    live: usize,
) -> ([[f64; LANES]; D], [f64; LANES]) {
    let mut r = [[0.0; LANES]; D];
    let mut r2 = [0.0; LANES];
    for l in 0..LANES {
        if l < live {
            let xj = &points[js[l]];
            for k in 0..D {
                r[k][l] = xi[k] - xj[k];
                r2[l] += r[k][l] * r[k][l];
            }
        } else {
            r2[l] = f64::INFINITY;
        }
    }
    (r, r2)
}

/// The lanes' partial sums combined in a fixed order.
#[inline(always)]
pub fn total(lanes: &[f64; LANES]) -> f64 {
    (lanes[0] + lanes[1]) + (lanes[2] + lanes[3])
}
