//! Neighbour rows in chunks of [`LANES`] pairs, for the per-pair passes: the distance
//! vectors and squared distances of a chunk are laid out lane by lane so that the kernel
//! evaluations of a chunk (square root, polynomial, select) compile to SIMD code, and
//! sums are kept in LANES partial sums combined in a fixed order at the end of the row.
//! The order of the floating-point operations is set by the lanes, not by the SIMD
//! width, so the results are the same in every build ([`crate::simd`]). [`within`]
//! filters a run of candidates by distance, with AVX2 and AVX-512 builds that keep exactly
//! the candidates and r² bits of the scalar loop.

#[cfg(target_arch = "x86_64")]
use crate::simd::masks::BYTE_BITS;
use crate::simd::{Level, Simd};

/// Pairs per chunk.
pub const LANES: usize = 4;

/// Calls `chunk(js, r, r2)` for the neighbours `row` of the node at `xi`, LANES at a
/// time: `js` their indices, `r[k][l]` = (x_i − x_j)_k and `r2[l]` = |r|² (evaluated as
/// [`crate::points::dist_sq`] does). The last chunk is padded with lanes that stand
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

/// Spare slots a [`within`] call may write past the candidates it keeps.
pub(crate) const WITHIN_SLACK: usize = 8;

/// The candidates t in `lo..hi` closer to `p` than the support (|x_t − p|² < `support_sq`,
/// evaluated as [`crate::points::dist_sq`] does), written in increasing order at the
/// front of `later` (t) and `r2s` (|x_t − p|²); returns how many. Both must have
/// `hi − lo + WITHIN_SLACK` slots: the SIMD builds store whole vectors. Every build
/// keeps the same candidates with the same bits.
#[inline(always)]
pub(crate) fn within<const D: usize>(
    simd: Simd,
    p: &[f64; D],
    points: &[[f64; D]],
    (lo, hi): (usize, usize),
    support_sq: f64,
    later: &mut [std::mem::MaybeUninit<u32>],
    r2s: &mut [std::mem::MaybeUninit<f64>],
) -> usize {
    assert!(hi <= points.len() && later.len() >= hi - lo + WITHIN_SLACK);
    assert!(r2s.len() >= hi - lo + WITHIN_SLACK);
    #[cfg(target_arch = "x86_64")]
    if simd.level() != Level::Portable && (D == 2 || D == 3) {
        let (later, r2s) = (later.as_mut_ptr().cast(), r2s.as_mut_ptr().cast());
        let run = (lo, hi);
        // SAFETY: `simd` is a build the CPU runs; the bounds are checked above
        return unsafe {
            if simd.level() == Level::Avx512 {
                within_avx512(p, points, run, support_sq, later, r2s)
            } else {
                within_avx2(p, points, run, support_sq, later, r2s)
            }
        };
    }
    let _ = simd;
    within_scalar(p, points, (lo, hi), support_sq, later, r2s)
}

/// [`within`] one candidate at a time (no SIMD), branch-free: every candidate is written,
/// and the next one overwrites it unless it is kept.
#[inline(always)]
fn within_scalar<const D: usize>(
    p: &[f64; D],
    points: &[[f64; D]],
    (lo, hi): (usize, usize),
    support_sq: f64,
    later: &mut [std::mem::MaybeUninit<u32>],
    r2s: &mut [std::mem::MaybeUninit<f64>],
) -> usize {
    let mut k = 0usize;
    for (t, q) in (lo..hi).zip(&points[lo..hi]) {
        let r2 = crate::points::dist_sq(p, q);
        later[k].write(t as u32);
        r2s[k].write(r2);
        k += (r2 < support_sq) as usize;
    }
    k
}

/// For each 4-bit mask m, the number of its set bits (no POPCNT in the AVX2 builds).
#[cfg(target_arch = "x86_64")]
const KEPT_COUNT: [usize; 16] = [0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4];

/// For each 4-bit mask m, the lanes a [`within_avx2`] vector keeps (the set bits of m,
/// [`BYTE_BITS`]) packed to the front, for a vector of four doubles seen as eight 32-bit
/// halves (the indices of `_mm256_permutevar8x32_ps`): lane l becomes halves 2l, 2l + 1.
#[cfg(target_arch = "x86_64")]
static KEPT_HALVES: [[u32; 8]; 16] = {
    let mut table = [[0u32; 8]; 16];
    let mut m = 0;
    while m < 16 {
        let mut k = 0;
        while k < 4 {
            table[m][2 * k] = 2 * BYTE_BITS[m][k];
            table[m][2 * k + 1] = 2 * BYTE_BITS[m][k] + 1;
            k += 1;
        }
        m += 1;
    }
    table
};

/// [`within`] four candidates at a time with AVX2: the coordinates of four points taken
/// by 128-bit halves and deinterleaved in-lane (no gathers, no cross-lane shuffles),
/// r² = (dx² + dy²) + dz² as the scalar loop adds them, the kept lanes packed to the
/// front by table ([`BYTE_BITS`], [`KEPT_HALVES`]) and stored as whole vectors. A last,
/// partial vector reads past the run (its extra lanes masked off) unless that would read
/// past the points: then the scalar loop takes the rest.
///
/// # Safety
/// The CPU runs AVX2; `points[lo..hi]` exists; `later` and `r2s` have
/// `hi − lo + WITHIN_SLACK` slots; D is 2 or 3.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn within_avx2<const D: usize>(
    p: &[f64; D],
    points: &[[f64; D]],
    (lo, hi): (usize, usize),
    support_sq: f64,
    later: *mut u32,
    r2s: *mut f64,
) -> usize {
    use std::arch::x86_64::*;
    let base = points.as_ptr().cast::<f64>();
    let limit = _mm256_set1_pd(support_sq);
    let px = _mm256_set1_pd(p[0]);
    let py = _mm256_set1_pd(p[1]);
    let pz = _mm256_set1_pd(p[D - 1]);
    let mut k = 0usize;
    let mut t = lo;
    while t < hi {
        let n = (hi - t).min(4);
        if t + 4 > points.len() {
            // the last points of the cloud: no whole vector to read
            let (later, r2s) = unsafe {
                (
                    std::slice::from_raw_parts_mut(later.add(k).cast(), hi - t),
                    std::slice::from_raw_parts_mut(r2s.add(k).cast(), hi - t),
                )
            };
            return k + within_scalar(p, points, (t, hi), support_sq, later, r2s);
        }
        // SAFETY: points t..t + 4 exist (checked above)
        let r2 = unsafe {
            let at = base.add(D * t);
            if D == 2 {
                // a = (x0 y0 | x2 y2), b = (x1 y1 | x3 y3)
                let a = _mm256_loadu2_m128d(at.add(4), at);
                let b = _mm256_loadu2_m128d(at.add(6), at.add(2));
                let dx = _mm256_sub_pd(px, _mm256_unpacklo_pd(a, b));
                let dy = _mm256_sub_pd(py, _mm256_unpackhi_pd(a, b));
                _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy))
            } else {
                // a = (x0 y0 | x2 y2), b = (x1 y1 | x3 y3), c = (z0 x1 | z2 x3),
                // e = (y1 z1 | y3 z3)
                let a = _mm256_loadu2_m128d(at.add(6), at);
                let b = _mm256_loadu2_m128d(at.add(9), at.add(3));
                let c = _mm256_loadu2_m128d(at.add(8), at.add(2));
                let e = _mm256_loadu2_m128d(at.add(10), at.add(4));
                let dx = _mm256_sub_pd(px, _mm256_unpacklo_pd(a, b));
                let dy = _mm256_sub_pd(py, _mm256_unpackhi_pd(a, b));
                let dz = _mm256_sub_pd(pz, _mm256_shuffle_pd::<0b1010>(c, e));
                _mm256_add_pd(
                    _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)),
                    _mm256_mul_pd(dz, dz),
                )
            }
        };
        let close = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(r2, limit)) as usize;
        let keep = close & ((1 << n) - 1);
        // SAFETY: k + 4 ≤ t − lo + 4 ≤ hi − lo + 3 slots (WITHIN_SLACK ≥ 4)
        unsafe {
            // (the first four entries of BYTE_BITS[m] are the set bits of m < 16)
            let lanes = _mm_loadu_si128(BYTE_BITS[keep].as_ptr().cast());
            let ids = _mm_add_epi32(_mm_set1_epi32(t as u32 as i32), lanes);
            _mm_storeu_si128(later.add(k).cast(), ids);
            let halves = _mm256_loadu_si256(KEPT_HALVES[keep].as_ptr().cast());
            let packed = _mm256_permutevar8x32_ps(_mm256_castpd_ps(r2), halves);
            _mm256_storeu_pd(r2s.add(k), _mm256_castps_pd(packed));
        }
        k += KEPT_COUNT[keep];
        t += n;
    }
    k
}

/// [`within`] eight candidates at a time with AVX-512: the coordinates deinterleaved
/// (2D) or gathered (3D), r² = (dx² + dy²) + dz² as the scalar loop adds them, the kept
/// lanes compressed to the front and stored as whole vectors. The full vectors of a run
/// take plain loads and a plain comparison; only its last, partial vector is masked.
///
/// # Safety
/// The CPU runs AVX-512 F, VL and DQ, POPCNT, BMI1 and BMI2; `points[lo..hi]` exists;
/// `later` and `r2s` have `hi − lo + WITHIN_SLACK` slots; D is 2 or 3.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512vl,avx512dq,popcnt,bmi1,bmi2")]
unsafe fn within_avx512<const D: usize>(
    p: &[f64; D],
    points: &[[f64; D]],
    (lo, hi): (usize, usize),
    support_sq: f64,
    later: *mut u32,
    r2s: *mut f64,
) -> usize {
    use std::arch::x86_64::*;
    let base = points.as_ptr().cast::<f64>();
    let limit = _mm512_set1_pd(support_sq);
    let step = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let even = _mm512_setr_epi64(0, 2, 4, 6, 8, 10, 12, 14);
    let odd = _mm512_setr_epi64(1, 3, 5, 7, 9, 11, 13, 15);
    let stride = _mm512_setr_epi64(0, 3, 6, 9, 12, 15, 18, 21);
    let mut k = 0usize;
    let mut t = lo;
    // one vector of candidates t..t + n (n ≤ 8), masked past the run when n < 8 (the
    // full vectors expand it with n = 8: plain loads, no masks to compute)
    macro_rules! eight {
        ($n:expr) => {{
            let n: usize = $n;
            let live = if n == 8 {
                0xff
            } else {
                ((1u32 << n) - 1) as u8
            };
            let at = unsafe { base.add(D * t) };
            let r2 = if D == 2 {
                // points t..t+n: 2n doubles over two vectors
                let (a, b) = if n == 8 {
                    unsafe { (_mm512_loadu_pd(at), _mm512_loadu_pd(at.add(8))) }
                } else {
                    let (na, nb) = (n.min(4), n.saturating_sub(4));
                    unsafe {
                        (
                            _mm512_maskz_loadu_pd(((1u32 << (2 * na)) - 1) as u8, at),
                            _mm512_maskz_loadu_pd(((1u32 << (2 * nb)) - 1) as u8, at.add(8)),
                        )
                    }
                };
                let dx = _mm512_sub_pd(_mm512_set1_pd(p[0]), _mm512_permutex2var_pd(a, even, b));
                let dy = _mm512_sub_pd(_mm512_set1_pd(p[1]), _mm512_permutex2var_pd(a, odd, b));
                _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy))
            } else {
                let mut r2 = _mm512_setzero_pd();
                for c in 0..3 {
                    let x = unsafe {
                        _mm512_mask_i64gather_pd::<8>(_mm512_setzero_pd(), live, stride, at.add(c))
                    };
                    let d = _mm512_sub_pd(_mm512_set1_pd(p[c]), x);
                    let d2 = _mm512_mul_pd(d, d);
                    r2 = if c == 0 { d2 } else { _mm512_add_pd(r2, d2) };
                }
                r2
            };
            let keep = if n == 8 {
                _mm512_cmp_pd_mask::<_CMP_LT_OQ>(r2, limit)
            } else {
                _mm512_mask_cmp_pd_mask::<_CMP_LT_OQ>(live, r2, limit)
            };
            let ids = _mm256_add_epi32(_mm256_set1_epi32(t as u32 as i32), step);
            unsafe {
                _mm256_storeu_si256(later.add(k).cast(), _mm256_maskz_compress_epi32(keep, ids));
                _mm512_storeu_pd(r2s.add(k), _mm512_maskz_compress_pd(keep, r2));
            }
            k += keep.count_ones() as usize;
        }};
    }
    while hi - t >= 8 {
        eight!(8);
        t += 8;
    }
    if t < hi {
        eight!(hi - t);
    }
    k
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::Lcg;
    use std::mem::MaybeUninit;

    /// [`within`] in every build this CPU runs keeps exactly the candidates closer than
    /// the support (one on it excluded, duplicates of the centre kept), with the same r²
    /// bits as [`crate::points::dist_sq`], for every run `lo..hi` (every tail length).
    fn assert_within_is_exact<const D: usize>() {
        let mut rng = Lcg::new(11);
        let centre = [0.5; D];
        let support_sq = 0.0625;
        let mut points: Vec<[f64; D]> = (0..37)
            .map(|_| std::array::from_fn(|_| 0.2 + 0.6 * rng.uniform()))
            .collect();
        // exactly on the support (|r|² = 0.25² = support_sq), and on the centre
        points[5] = std::array::from_fn(|k| if k == 0 { 0.75 } else { 0.5 });
        points[6] = centre;
        points[20] = std::array::from_fn(|k| if k == D - 1 { 0.25 } else { 0.5 });
        let run = |simd: Simd, lo: usize, hi: usize| {
            let mut later = vec![MaybeUninit::new(u32::MAX); hi - lo + WITHIN_SLACK];
            let mut r2s = vec![MaybeUninit::new(f64::NAN); hi - lo + WITHIN_SLACK];
            let k = within(
                simd,
                &centre,
                &points,
                (lo, hi),
                support_sq,
                &mut later,
                &mut r2s,
            );
            // SAFETY: every slot was initialised (within wrote the first k)
            let kept: Vec<u32> = later[..k]
                .iter()
                .map(|v| unsafe { v.assume_init() })
                .collect();
            let bits: Vec<u64> = r2s[..k]
                .iter()
                .map(|v| unsafe { v.assume_init() }.to_bits())
                .collect();
            (kept, bits)
        };
        for lo in 0..points.len() {
            for hi in lo..=points.len() {
                let want: Vec<u32> = (lo..hi)
                    .filter(|&t| crate::points::dist_sq(&centre, &points[t]) < support_sq)
                    .map(|t| t as u32)
                    .collect();
                let portable = run(Simd::PORTABLE, lo, hi);
                assert_eq!(portable.0, want, "{D}D run {lo}..{hi}");
                for (&t, &bits) in portable.0.iter().zip(&portable.1) {
                    let r2 = crate::points::dist_sq(&centre, &points[t as usize]);
                    assert_eq!(bits, r2.to_bits());
                }
                for simd in Simd::available() {
                    assert_eq!(run(simd, lo, hi), portable, "{simd:?} {D}D run {lo}..{hi}");
                }
            }
        }
    }

    #[test]
    fn within_keeps_the_same_candidates_in_every_build_in_2d_and_3d() {
        assert_within_is_exact::<2>();
        assert_within_is_exact::<3>();
    }
}
