//! Points as fixed-size arrays `[f64; D]`: views of flat row-major arrays, the dispatch
//! of a run-time dimension (2 or 3) to code generic in `D`, and the two vector operations
//! every pass shares (the squared distance and the difference of two points).

use nalgebra::SVector;

use crate::error::{CoreError, Result};

/// Views a flat row-major array as points of dimension D.
pub fn as_points<const D: usize>(values: &[f64]) -> Result<&[[f64; D]]> {
    rows_of::<D>(values, "points")
}

/// Views the flat row-major array `argument` as rows of D values, or an error naming it.
pub fn rows_of<'a, const D: usize>(
    values: &'a [f64],
    argument: &'static str,
) -> Result<&'a [[f64; D]]> {
    let (rows, rest) = values.as_chunks::<D>();
    if rest.is_empty() {
        Ok(rows)
    } else {
        Err(CoreError::InvalidArgument {
            argument,
            message: format!(
                "{} values do not make whole points of dimension {D}",
                values.len()
            ),
        })
    }
}

/// `values` as points of dimension B, for code generic in A that has checked A = B
/// (a dimension dispatched at run time to a fixed-size implementation).
pub(crate) fn cast_dim<const A: usize, const B: usize>(values: &[[f64; A]]) -> &[[f64; B]] {
    assert_eq!(A, B);
    values.as_flattened().as_chunks::<B>().0
}

/// [`cast_dim`] of a mutable slice.
pub(crate) fn cast_dim_mut<const A: usize, const B: usize>(
    values: &mut [[f64; A]],
) -> &mut [[f64; B]] {
    assert_eq!(A, B);
    values.as_flattened_mut().as_chunks_mut::<B>().0
}

/// The error for a dimension other than 2 or 3.
pub fn bad_dim(dim: usize) -> CoreError {
    CoreError::InvalidArgument {
        argument: "points",
        message: format!("the dimension must be 2 or 3, got {dim}"),
    }
}

/// Runs `$body` with `const $D` = dim and `const $P` = dim + 1 for dim 2 or 3.
#[macro_export]
macro_rules! by_dim {
    ($dim:expr, |$D:ident, $P:ident| $body:expr) => {
        match $dim {
            2 => {
                const $D: usize = 2;
                #[allow(dead_code)]
                const $P: usize = 3;
                $body
            }
            3 => {
                const $D: usize = 3;
                #[allow(dead_code)]
                const $P: usize = 4;
                $body
            }
            d => Err($crate::points::bad_dim(d)),
        }
    };
}

/// The squared distance as every search in this crate evaluates it.
#[inline(always)]
pub fn dist_sq<const D: usize>(a: &[f64; D], b: &[f64; D]) -> f64 {
    let mut s = 0.0;
    for k in 0..D {
        let t = a[k] - b[k];
        s += t * t;
    }
    s
}

/// r = x_i − x_j as a vector.
#[inline(always)]
pub(crate) fn diff<const D: usize>(a: &[f64; D], b: &[f64; D]) -> SVector<f64, D> {
    SVector::<f64, D>::from_fn(|k, _| a[k] - b[k])
}

/// The number of `dim`-D points (dim = 2 or 3) in the row-major `points`, after checking
/// that they are whole and finite.
pub fn count_points(points: &[f64], dim: usize) -> Result<usize> {
    if dim != 2 && dim != 3 {
        return Err(bad_dim(dim));
    }
    if !points.len().is_multiple_of(dim) {
        return Err(CoreError::InvalidArgument {
            argument: "points",
            message: format!("{} values do not make whole {dim}D points", points.len()),
        });
    }
    crate::error::check_finite("points", points, dim)?;
    Ok(points.len() / dim)
}
