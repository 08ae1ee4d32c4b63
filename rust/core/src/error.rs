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
    #[error("unknown {what} {given:?}; expected one of {expected}")]
    UnknownName {
        what: &'static str,
        given: String,
        expected: &'static str,
    },

    /// Nodes whose operator cannot be built: too few neighbours or a singular /
    /// badly conditioned renormalisation or moment matrix. `nodes` lists every
    /// offending node in increasing order; `detail` describes node `first`, one of them.
    #[error("{operator}: {count} node(s) cannot be treated; node {first}: {detail}", count = nodes.len())]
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
    let first_bad = |part: &[f64]| part.iter().position(|v| !v.is_finite());
    let found = if values.len() <= 4 * CHUNK {
        first_bad(values)
    } else {
        // the first bad value of the first chunk holding one (chunks in parallel)
        values
            .par_chunks(CHUNK)
            .position_first(|part| first_bad(part).is_some())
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
