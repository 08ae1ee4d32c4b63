//! The error type of the numerical core. It knows nothing of Python: the binding maps
//! each variant onto a Python exception class.

use thiserror::Error;

/// Everything that can go wrong in the core, with the data that explains it.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CoreError {
    /// An argument is malformed (shape, range, length); `argument` names it.
    #[error("{argument}: {message}")]
    InvalidArgument {
        argument: &'static str,
        message: String,
    },

    /// A coordinate or value is NaN or infinite.
    #[error("{argument}[{node}, {axis}] is {value}: every value must be finite")]
    NonFinite {
        argument: &'static str,
        node: usize,
        axis: usize,
        value: f64,
    },

    /// An unknown name (kernel, gradient family, volumes) was given.
    #[error("unknown {what} {given:?}; expected one of {}", expected.join(", "))]
    UnknownName {
        what: &'static str,
        given: String,
        expected: &'static [&'static str],
    },

    /// Nodes whose operator cannot be built: too few neighbours or a singular /
    /// badly conditioned renormalisation or moment matrix. `nodes` lists every
    /// offending node in increasing order; `detail` describes node `first`, one of them.
    #[error(
        "{operator}: {count} node(s) cannot be treated; node {first}: {detail} (where the \
         support h = hfac·dx holds too few neighbours, a larger hfac, or the dx the cloud \
         was made with, helps)",
        count = nodes.len()
    )]
    DegenerateNodes {
        operator: &'static str,
        nodes: Vec<usize>,
        first: usize,
        detail: String,
    },
}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, CoreError>;

/// Checks that every value of a row-major `(n, dim)` array is finite.
pub fn check_finite(argument: &'static str, values: &[f64], dim: usize) -> Result<()> {
    use rayon::prelude::*;
    const CHUNK: usize = 1 << 14;
    // (a chunk is tested without an early exit, which vectorises; the position of the
    // first bad value is looked for only in a chunk that holds one)
    let has_bad = |part: &[f64]| part.iter().fold(false, |bad, v| bad | !v.is_finite());
    let first_bad = |part: &[f64]| part.iter().position(|v| !v.is_finite());
    let found = if values.len() <= 4 * CHUNK {
        if has_bad(values) {
            first_bad(values)
        } else {
            None
        }
    } else {
        // the first bad value of the first chunk holding one (chunks in parallel)
        values
            .par_chunks(CHUNK)
            .position_first(has_bad)
            .and_then(|c| first_bad(&values[c * CHUNK..]).map(|k| c * CHUNK + k))
    };
    match found {
        None => Ok(()),
        Some(k) => Err(CoreError::NonFinite {
            argument,
            node: k / dim,
            axis: k % dim,
            value: values[k],
        }),
    }
}

/// Checks that `values` hold `width` finite values for each of `n` nodes (or pairs).
pub fn check_per_node(
    argument: &'static str,
    values: &[f64],
    n: usize,
    width: usize,
) -> Result<()> {
    if values.len() != n * width {
        return Err(CoreError::InvalidArgument {
            argument,
            message: format!(
                "expected {} values ({n} nodes × {width}), got {}",
                n * width,
                values.len()
            ),
        });
    }
    check_finite(argument, values, width)
}

/// Checks the bound on the condition number of a node's fit or matrix (≥ 1).
pub fn check_max_condition(max_condition: f64) -> Result<()> {
    if max_condition.is_nan() || max_condition < 1.0 {
        return Err(CoreError::InvalidArgument {
            argument: "max_condition",
            message: format!("must be at least 1, got {max_condition}"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first non-finite value is reported (node and axis), in short arrays and in
    /// long ones checked by chunks in parallel, wherever it lies in its chunk.
    #[test]
    fn check_finite_reports_the_first_bad_value() {
        for n in [7, 3 * 16_384 + 5, 9 * 16_384 + 3] {
            let mut values: Vec<f64> = (0..n).map(|k| k as f64 * 0.5 - 3.0).collect();
            assert!(check_finite("x", &values, 1).is_ok());
            for (first, later) in [(n - 1, None), (n / 2, Some(n - 2)), (1, Some(n / 3))] {
                let saved = values.clone();
                values[first] = f64::NAN;
                if let Some(l) = later.filter(|&l| l > first) {
                    values[l] = f64::INFINITY;
                }
                match check_finite("x", &values, 2) {
                    Err(CoreError::NonFinite { node, axis, .. }) => {
                        assert_eq!((node, axis), (first / 2, first % 2), "n {n}")
                    }
                    other => panic!("n {n} first {first}: {other:?}"),
                }
                values = saved;
            }
            values[n / 3] = f64::NEG_INFINITY;
            assert!(check_finite("x", &values, 1).is_err());
        }
    }
}
