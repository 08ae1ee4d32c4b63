//! The cubic spline (Monaghan & Lattanzio 1985): f(q) = 1 − 3q²/2 + 3q³/4 on [0, 1),
//! (2 − q)³/4 on [1, 2], σ_2D = 10/(7π), σ_3D = 1/π.

use std::f64::consts::PI;

use super::Shape;

/// The cubic spline kernel.
#[derive(Clone, Copy, Debug)]
pub struct CubicSpline;

impl Shape for CubicSpline {
    const NAME: &'static str = "cubic_spline";

    fn sigma(dim: usize) -> f64 {
        if dim == 2 {
            10.0 / (7.0 * PI)
        } else {
            1.0 / PI
        }
    }

    #[inline(always)]
    fn value(q: f64) -> f64 {
        if q < 1.0 {
            1.0 - 1.5 * q * q + 0.75 * q * q * q
        } else {
            let t = 2.0 - q;
            0.25 * t * t * t
        }
    }

    #[inline(always)]
    fn slope_over_q(q: f64) -> f64 {
        if q < 1.0 {
            -3.0 + 2.25 * q
        } else {
            let t = 2.0 - q;
            -0.75 * t * t / q
        }
    }
}
