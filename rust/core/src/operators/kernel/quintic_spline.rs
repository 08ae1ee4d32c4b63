//! The quintic spline (Morris 1996): f(s) = (3 − s)⁵₊ − 6(2 − s)⁵₊ + 15(1 − s)⁵₊ in
//! s = |r|/ℓ with ℓ = 2h/3 (so that its support 3ℓ is 2h, as every kernel's),
//! σ_2D = 7/(478π), σ_3D = 1/(120π) for ℓ.

use std::f64::consts::PI;

use super::Shape;

/// The quintic spline kernel.
#[derive(Clone, Copy, Debug)]
pub struct QuinticSpline;

/// t⁵ for t > 0, else 0.
#[inline(always)]
fn p5(t: f64) -> f64 {
    if t > 0.0 {
        let t2 = t * t;
        t2 * t2 * t
    } else {
        0.0
    }
}

/// t⁴ for t > 0, else 0.
#[inline(always)]
fn p4(t: f64) -> f64 {
    if t > 0.0 {
        let t2 = t * t;
        t2 * t2
    } else {
        0.0
    }
}

impl Shape for QuinticSpline {
    const NAME: &'static str = "quintic_spline";

    fn sigma(dim: usize) -> f64 {
        if dim == 2 {
            7.0 / (478.0 * PI)
        } else {
            1.0 / (120.0 * PI)
        }
    }

    fn scaling_length(h: f64) -> f64 {
        2.0 * h / 3.0
    }

    #[inline(always)]
    fn value(q: f64) -> f64 {
        p5(3.0 - q) - 6.0 * p5(2.0 - q) + 15.0 * p5(1.0 - q)
    }

    #[inline(always)]
    fn slope_over_q(q: f64) -> f64 {
        if q < 1.0 {
            // f'(s) = −5 (24 s − 24 s³ + 10 s⁴) on [0, 1): divide by s exactly.
            -5.0 * (24.0 - 24.0 * q * q + 10.0 * q * q * q)
        } else {
            -5.0 * (p4(3.0 - q) - 6.0 * p4(2.0 - q)) / q
        }
    }
}
