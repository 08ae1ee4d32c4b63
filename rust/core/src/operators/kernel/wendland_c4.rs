//! Wendland C4: f(q) = (1 − q/2)⁶ (35q²/12 + 3q + 1) on [0, 2], σ_2D = 9/(4π),
//! σ_3D = 495/(256π).

use std::f64::consts::PI;

use super::Shape;

/// The Wendland C4 kernel.
#[derive(Clone, Copy, Debug)]
pub struct WendlandC4;

impl Shape for WendlandC4 {
    const NAME: &'static str = "wendland_c4";

    fn sigma(dim: usize) -> f64 {
        if dim == 2 {
            9.0 / (4.0 * PI)
        } else {
            495.0 / (256.0 * PI)
        }
    }

    #[inline(always)]
    fn value(q: f64) -> f64 {
        let t = 1.0 - 0.5 * q;
        let t2 = t * t;
        t2 * t2 * t2 * ((35.0 / 12.0) * q * q + 3.0 * q + 1.0)
    }

    #[inline(always)]
    fn slope_over_q(q: f64) -> f64 {
        let t = 1.0 - 0.5 * q;
        let t2 = t * t;
        -(14.0 / 3.0) * t2 * t2 * t * (1.0 + 2.5 * q)
    }
}
