//! Smoothing kernels W(r; h) with compact support radius 2h (q = |r|/h ∈ [0, 2]),
//! normalised so that ∫ W = 1 in the cloud's dimension (2 or 3).
//!
//! | kernel | shape f(q) on [0, 2] | σ_2D | σ_3D |
//! |---|---|---|---|
//! | Wendland C2 (Wendland 1995) | (1 − q/2)⁴ (2q + 1) | 7/(4π) | 21/(16π) |
//! | Wendland C4 | (1 − q/2)⁶ (35q²/12 + 3q + 1) | 9/(4π) | 495/(256π) |
//! | cubic spline (Monaghan & Lattanzio 1985) | 1 − 3q²/2 + 3q³/4 (q<1), (2 − q)³/4 | 10/(7π) | 1/π |
//! | quintic spline (Morris 1996), s = 3q/2 | (3−s)⁵₊ − 6(2−s)⁵₊ + 15(1−s)⁵₊ | 7/(478π) | 1/(120π) |
//!
//! W(r) = σ_d f(q) / h^d (for the quintic spline the constants refer to h' = 2h/3 and
//! s = |r|/h'). The gradient with respect to the argument is
//! ∇W(r) = W'(|r|) r/|r| = F(|r|²) r, and `grad_factor` returns F, which is finite at
//! r = 0 (so ∇W(0) = 0 exactly).

use std::f64::consts::PI;

use crate::error::{CoreError, Result};

/// The kernel families.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelKind {
    WendlandC2,
    WendlandC4,
    CubicSpline,
    QuinticSpline,
}

impl KernelKind {
    /// Every kernel, named by the entry of [`KernelKind::NAMES`] at the same place.
    pub const ALL: [KernelKind; 4] = [
        Self::WendlandC2,
        Self::WendlandC4,
        Self::CubicSpline,
        Self::QuinticSpline,
    ];

    /// The names of [`KernelKind::ALL`]: what [`KernelKind::from_name`] accepts and what
    /// `compatcloud._core.KERNELS` lists.
    pub const NAMES: [&'static str; 4] = [
        "wendland_c2",
        "wendland_c4",
        "cubic_spline",
        "quintic_spline",
    ];

    /// Parses one of [`KernelKind::NAMES`].
    pub fn from_name(name: &str) -> Result<Self> {
        match Self::NAMES.iter().position(|&known| known == name) {
            Some(k) => Ok(Self::ALL[k]),
            None => Err(CoreError::UnknownName {
                what: "kernel",
                given: name.to_string(),
                expected: &Self::NAMES,
            }),
        }
    }

    /// The normalisation constant σ_d of the shape function (before dividing by h^d).
    fn sigma(self, dim: usize) -> f64 {
        match (self, dim) {
            (Self::WendlandC2, 2) => 7.0 / (4.0 * PI),
            (Self::WendlandC2, _) => 21.0 / (16.0 * PI),
            (Self::WendlandC4, 2) => 9.0 / (4.0 * PI),
            (Self::WendlandC4, _) => 495.0 / (256.0 * PI),
            (Self::CubicSpline, 2) => 10.0 / (7.0 * PI),
            (Self::CubicSpline, _) => 1.0 / PI,
            (Self::QuinticSpline, 2) => 7.0 / (478.0 * PI),
            (Self::QuinticSpline, _) => 1.0 / (120.0 * PI),
        }
    }
}

/// A kernel of a given family, smoothing length and dimension.
#[derive(Clone, Copy, Debug)]
pub struct Kernel {
    kind: KernelKind,
    h: f64,
    dim: usize,
    /// 1/ℓ with ℓ the length the shape function is scaled by (h, or 2h/3 for the quintic).
    inv_len: f64,
    /// σ_d / ℓ^d: W = value_scale · f.
    value_scale: f64,
    /// σ_d / ℓ^(d+2): F = grad_scale · f'(q)/q.
    grad_scale: f64,
    support_sq: f64,
    /// The support in units of the scaling length (2, or 3 for the quintic).
    q_max: f64,
}

impl Kernel {
    /// A kernel with smoothing length `h > 0` in dimension 2 or 3.
    pub fn new(kind: KernelKind, h: f64, dim: usize) -> Result<Self> {
        if !(h.is_finite() && h > 0.0) {
            return Err(CoreError::InvalidArgument {
                argument: "h",
                message: format!("the smoothing length must be positive and finite, got {h}"),
            });
        }
        if dim != 2 && dim != 3 {
            return Err(CoreError::InvalidArgument {
                argument: "dim",
                message: format!("the dimension must be 2 or 3, got {dim}"),
            });
        }
        let len = if kind == KernelKind::QuinticSpline {
            2.0 * h / 3.0
        } else {
            h
        };
        let sigma = kind.sigma(dim);
        let value_scale = sigma / len.powi(dim as i32);
        let grad_scale = value_scale / (len * len);
        let support = 2.0 * h;
        Ok(Self {
            kind,
            h,
            dim,
            inv_len: 1.0 / len,
            value_scale,
            grad_scale,
            support_sq: support * support,
            q_max: support / len,
        })
    }

    /// The family.
    pub fn kind(&self) -> KernelKind {
        self.kind
    }

    /// The smoothing length h.
    pub fn h(&self) -> f64 {
        self.h
    }

    /// The dimension the kernel is normalised in.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The support radius 2h: W(r) = 0 for |r| ≥ 2h.
    pub fn support(&self) -> f64 {
        2.0 * self.h
    }

    /// True when r² = |r|² lies strictly inside the support (|r| < 2h).
    #[inline]
    pub fn in_support(&self, r2: f64) -> bool {
        r2 < self.support_sq
    }

    /// W as a function of r² = |r|² (units: 1/length^d).
    #[inline]
    pub fn value_r2(&self, r2: f64) -> f64 {
        if r2 >= self.support_sq {
            return 0.0;
        }
        let q = r2.sqrt() * self.inv_len;
        self.value_scale * shape(self.kind, q)
    }

    /// F(r²) such that ∇W(r) = F r (units: 1/length^(d+2)); finite at r = 0.
    #[inline]
    pub fn grad_factor_r2(&self, r2: f64) -> f64 {
        if r2 >= self.support_sq {
            return 0.0;
        }
        let q = r2.sqrt() * self.inv_len;
        self.grad_scale * shape_slope_over_q(self.kind, q)
    }

    /// (W, F) together, sharing the square root.
    #[inline]
    pub fn value_and_grad_factor_r2(&self, r2: f64) -> (f64, f64) {
        if r2 >= self.support_sq {
            return (0.0, 0.0);
        }
        let q = r2.sqrt() * self.inv_len;
        (
            self.value_scale * shape(self.kind, q),
            self.grad_scale * shape_slope_over_q(self.kind, q),
        )
    }

    /// dW/dr at distance r ≥ 0 (units: 1/length^(d+1)).
    pub fn derivative(&self, r: f64) -> f64 {
        self.grad_factor_r2(r * r) * r
    }
}

/// The per-pair evaluations of a kernel, for the loops over neighbour pairs. [`Kernel`]
/// implements it with its family chosen at run time; [`FixedKernel`] with the family
/// fixed at compile time, so that the loops carry no dispatch (see
/// [`with_fixed_kernel`](crate::with_fixed_kernel)). Both evaluate the same expressions.
pub trait PairKernel: Copy + Send + Sync {
    /// W as a function of r² (units: 1/length^d).
    fn value_r2(&self, r2: f64) -> f64;
    /// F(r²) with ∇W(r) = F r (units: 1/length^(d+2)).
    fn grad_factor_r2(&self, r2: f64) -> f64;
    /// The squared support radius (units: length²).
    fn support_sq(&self) -> f64;
    /// r² strictly inside the support.
    #[inline(always)]
    fn in_support(&self, r2: f64) -> bool {
        r2 < self.support_sq()
    }
    /// The smoothing length h.
    fn h(&self) -> f64;
}

impl PairKernel for Kernel {
    #[inline(always)]
    fn value_r2(&self, r2: f64) -> f64 {
        Kernel::value_r2(self, r2)
    }
    #[inline(always)]
    fn grad_factor_r2(&self, r2: f64) -> f64 {
        Kernel::grad_factor_r2(self, r2)
    }
    #[inline(always)]
    fn support_sq(&self) -> f64 {
        self.support_sq
    }
    #[inline(always)]
    fn h(&self) -> f64 {
        self.h
    }
}

/// A [`Kernel`] whose family is the constant `K` (0 Wendland C2, 1 Wendland C4, 2 cubic
/// spline, 3 quintic spline).
#[derive(Clone, Copy, Debug)]
pub struct FixedKernel<const K: u8>(Kernel);

impl<const K: u8> FixedKernel<K> {
    const KIND: KernelKind = match K {
        0 => KernelKind::WendlandC2,
        1 => KernelKind::WendlandC4,
        2 => KernelKind::CubicSpline,
        _ => KernelKind::QuinticSpline,
    };

    /// Fixes the family of `kernel`, which must be `K`'s.
    pub fn new(kernel: &Kernel) -> Self {
        assert_eq!(kernel.kind, Self::KIND, "FixedKernel of another family");
        Self(*kernel)
    }
}

/// Branch-free: q is clamped to the support (where the shapes vanish) and the value
/// outside the support replaced by 0 with a select, so that loops over candidates that
/// may lie outside pay no mispredicted branch; inside, the same expressions as
/// [`Kernel`].
impl<const K: u8> PairKernel for FixedKernel<K> {
    #[inline(always)]
    fn value_r2(&self, r2: f64) -> f64 {
        let k = &self.0;
        let w = k.value_scale * shape(Self::KIND, (r2.sqrt() * k.inv_len).min(k.q_max));
        if r2 < k.support_sq {
            w
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn grad_factor_r2(&self, r2: f64) -> f64 {
        let k = &self.0;
        let f = k.grad_scale * shape_slope_over_q(Self::KIND, (r2.sqrt() * k.inv_len).min(k.q_max));
        if r2 < k.support_sq {
            f
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn support_sq(&self) -> f64 {
        self.0.support_sq
    }
    #[inline(always)]
    fn h(&self) -> f64 {
        self.0.h
    }
}

/// Runs `$body` with `$k` bound to a [`FixedKernel`] of the family of `$kernel` (a
/// `&Kernel`): the body is compiled once per family, with no dispatch inside.
#[macro_export]
macro_rules! with_fixed_kernel {
    ($kernel:expr, |$k:ident| $body:expr) => {{
        let kernel: &$crate::kernel::Kernel = $kernel;
        match kernel.kind() {
            $crate::kernel::KernelKind::WendlandC2 => {
                let $k = $crate::kernel::FixedKernel::<0>::new(kernel);
                $body
            }
            $crate::kernel::KernelKind::WendlandC4 => {
                let $k = $crate::kernel::FixedKernel::<1>::new(kernel);
                $body
            }
            $crate::kernel::KernelKind::CubicSpline => {
                let $k = $crate::kernel::FixedKernel::<2>::new(kernel);
                $body
            }
            $crate::kernel::KernelKind::QuinticSpline => {
                let $k = $crate::kernel::FixedKernel::<3>::new(kernel);
                $body
            }
        }
    }};
}

/// The shape function f(q) (q in units of the scaling length).
#[inline(always)]
fn shape(kind: KernelKind, q: f64) -> f64 {
    match kind {
        KernelKind::WendlandC2 => {
            let t = 1.0 - 0.5 * q;
            let t2 = t * t;
            t2 * t2 * (2.0 * q + 1.0)
        }
        KernelKind::WendlandC4 => {
            let t = 1.0 - 0.5 * q;
            let t2 = t * t;
            t2 * t2 * t2 * ((35.0 / 12.0) * q * q + 3.0 * q + 1.0)
        }
        KernelKind::CubicSpline => {
            if q < 1.0 {
                1.0 - 1.5 * q * q + 0.75 * q * q * q
            } else {
                let t = 2.0 - q;
                0.25 * t * t * t
            }
        }
        KernelKind::QuinticSpline => {
            let p5 = |t: f64| {
                if t > 0.0 {
                    let t2 = t * t;
                    t2 * t2 * t
                } else {
                    0.0
                }
            };
            p5(3.0 - q) - 6.0 * p5(2.0 - q) + 15.0 * p5(1.0 - q)
        }
    }
}

/// f'(q)/q, written so that it is finite (and exact) at q = 0.
#[inline(always)]
fn shape_slope_over_q(kind: KernelKind, q: f64) -> f64 {
    match kind {
        KernelKind::WendlandC2 => {
            let t = 1.0 - 0.5 * q;
            -5.0 * t * t * t
        }
        KernelKind::WendlandC4 => {
            let t = 1.0 - 0.5 * q;
            let t2 = t * t;
            -(14.0 / 3.0) * t2 * t2 * t * (1.0 + 2.5 * q)
        }
        KernelKind::CubicSpline => {
            if q < 1.0 {
                -3.0 + 2.25 * q
            } else {
                let t = 2.0 - q;
                -0.75 * t * t / q
            }
        }
        KernelKind::QuinticSpline => {
            if q < 1.0 {
                // f'(s) = −5 (24 s − 24 s³ + 10 s⁴) on [0, 1): divide by s exactly.
                -5.0 * (24.0 - 24.0 * q * q + 10.0 * q * q * q)
            } else {
                let p4 = |t: f64| {
                    if t > 0.0 {
                        let t2 = t * t;
                        t2 * t2
                    } else {
                        0.0
                    }
                };
                -5.0 * (p4(3.0 - q) - 6.0 * p4(2.0 - q)) / q
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KINDS: [KernelKind; 4] = [
        KernelKind::WendlandC2,
        KernelKind::WendlandC4,
        KernelKind::CubicSpline,
        KernelKind::QuinticSpline,
    ];

    /// ∫ W over R^d by the radial integral ∫_0^{2h} W(r) |S^{d−1}| r^{d−1} dr (Simpson).
    fn radial_integral(k: &Kernel) -> f64 {
        let m = 200_000;
        let b = k.support();
        let step = b / m as f64;
        let sphere = if k.dim() == 2 { 2.0 * PI } else { 4.0 * PI };
        let f = |r: f64| k.value_r2(r * r) * sphere * r.powi(k.dim() as i32 - 1);
        let mut s = f(0.0) + f(b);
        for i in 1..m {
            s += f(i as f64 * step) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * step / 3.0
    }

    #[test]
    fn kernels_integrate_to_one_in_2d_and_3d() {
        for kind in KINDS {
            for dim in [2, 3] {
                for h in [0.37, 1.0, 2.5] {
                    let k = Kernel::new(kind, h, dim).unwrap();
                    let integral = radial_integral(&k);
                    assert!(
                        (integral - 1.0).abs() < 1e-6,
                        "{kind:?} dim {dim} h {h}: ∫W = {integral}"
                    );
                }
            }
        }
    }

    #[test]
    fn support_is_two_h_and_kernel_is_positive_inside() {
        for kind in KINDS {
            let k = Kernel::new(kind, 0.5, 2).unwrap();
            assert_eq!(k.value_r2(1.0), 0.0);
            assert_eq!(k.value_r2(1.5 * 1.5), 0.0);
            assert_eq!(k.grad_factor_r2(1.0), 0.0);
            let just_inside = 0.999_999_f64;
            assert!(k.value_r2(just_inside * just_inside) >= 0.0);
            for r in [0.0, 0.1, 0.3, 0.5, 0.7, 0.9] {
                assert!(k.value_r2(r * r) > 0.0, "{kind:?} W({r}) must be positive");
                assert!(
                    k.grad_factor_r2(r * r) < 0.0,
                    "{kind:?} F({r}) must be negative"
                );
            }
        }
    }

    #[test]
    fn derivative_matches_finite_difference() {
        for kind in KINDS {
            for dim in [2, 3] {
                let k = Kernel::new(kind, 0.8, dim).unwrap();
                for i in 1..40 {
                    let r = 1.6 * i as f64 / 40.0;
                    let e = 1e-6;
                    let fd =
                        (k.value_r2((r + e) * (r + e)) - k.value_r2((r - e) * (r - e))) / (2.0 * e);
                    let an = k.derivative(r);
                    assert!(
                        (fd - an).abs() <= 1e-6 * (1.0 + an.abs()),
                        "{kind:?} r={r}: fd {fd} vs {an}"
                    );
                }
            }
        }
    }

    #[test]
    fn gradient_factor_is_finite_at_origin() {
        for kind in KINDS {
            let k = Kernel::new(kind, 1.0, 3).unwrap();
            assert!(k.grad_factor_r2(0.0).is_finite());
        }
    }

    #[test]
    fn bad_parameters_are_errors() {
        assert!(Kernel::new(KernelKind::WendlandC2, 0.0, 2).is_err());
        assert!(Kernel::new(KernelKind::WendlandC2, f64::NAN, 2).is_err());
        assert!(Kernel::new(KernelKind::WendlandC2, 1.0, 4).is_err());
        assert!(KernelKind::from_name("gaussian").is_err());
    }
}
