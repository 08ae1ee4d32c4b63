//! The set bits of a byte as lane indices: the table that packs the lanes a comparison
//! mask keeps to the front of a vector (the neighbour search's row kernels, the pair
//! passes' candidate filter).

/// `BYTE_BITS[b]` lists the set bits of the byte b, lowest first (padded with 0).
pub(crate) static BYTE_BITS: [[u32; 8]; 256] = {
    let mut t = [[0u32; 8]; 256];
    let mut b = 0;
    while b < 256 {
        let mut k = 0;
        let mut j = 0;
        while j < 8 {
            if b & (1 << j) != 0 {
                t[b][k] = j as u32;
                k += 1;
            }
            j += 1;
        }
        b += 1;
    }
    t
};
