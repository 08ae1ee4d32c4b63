//! Wendland C2 (Wendland 1995): f(q) = (1 − q/2)⁴ (2q + 1) on [0, 2], σ_2D = 7/(4π),
//! σ_3D = 21/(16π). compatcloud's default kernel.

use std::f64::consts::PI;

use super::Shape;

/// The Wendland C2 kernel.
#[derive(Clone, Copy, Debug)]
pub struct WendlandC2;

impl Shape for WendlandC2 {
    const NAME: &'static str = "wendland_c2";

    fn sigma(dim: usize) -> f64 {
        if dim == 2 {
            7.0 / (4.0 * PI)
        } else {
            21.0 / (16.0 * PI)
        }
    }

    #[inline(always)]
    fn value(q: f64) -> f64 {
        let t = 1.0 - 0.5 * q;
        let t2 = t * t;
        t2 * t2 * (2.0 * q + 1.0)
    }

    #[inline(always)]
    fn slope_over_q(q: f64) -> f64 {
        let t = 1.0 - 0.5 * q;
        -5.0 * t * t * t
    }
}
