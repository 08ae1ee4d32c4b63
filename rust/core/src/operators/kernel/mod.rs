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
//!
//! Each kernel is one type implementing [`Shape`], in a file of its own; the list in
//! [`for_each_kernel!`] names them once, and [`KernelKind`] (the name a user gives, the
//! family chosen at run time) and [`with_fixed_kernel!`] (the family fixed at compile
//! time) are generated from it.

use std::marker::PhantomData;

use crate::error::{CoreError, Result};

mod cubic_spline;
mod quintic_spline;
mod wendland_c2;
mod wendland_c4;

pub use cubic_spline::CubicSpline;
pub use quintic_spline::QuinticSpline;
pub use wendland_c2::WendlandC2;
pub use wendland_c4::WendlandC4;

/// A kernel family: its name, its normalisation and its shape function f(q), with
/// W(r) = σ_d f(|r|/ℓ) / ℓ^d and ℓ = [`Shape::scaling_length`]. The support is 2h for
/// every family: f must vanish from q = 2h/ℓ on.
pub trait Shape: Copy + Send + Sync + std::fmt::Debug + 'static {
    /// The name a user gives (`compatcloud.KERNELS`).
    const NAME: &'static str;
    /// The normalisation constant σ_d of f in dimension `dim` (2 or 3), for ∫ W = 1.
    fn sigma(dim: usize) -> f64;
    /// The length ℓ that q = |r|/ℓ is measured in, for the smoothing length h.
    fn scaling_length(h: f64) -> f64 {
        h
    }
    /// f(q).
    fn value(q: f64) -> f64;
    /// f'(q)/q, written so that it is finite (and exact) at q = 0.
    fn slope_over_q(q: f64) -> f64;
}

/// A [`Shape`] of the kernel list, with its [`KernelKind`] (implemented for every type of
/// [`for_each_kernel!`](crate::for_each_kernel)).
pub trait Listed: Shape {
    /// Its variant.
    const KIND: KernelKind;
}

/// The kernels, listed once, in the order of `compatcloud.KERNELS`:
/// `for_each_kernel!(m { args })` expands to `$crate::m! { args ; WendlandC2, … }`.
#[doc(hidden)]
#[macro_export]
macro_rules! for_each_kernel {
    ($callback:ident { $($args:tt)* }) => {
        $crate::$callback! { $($args)* ; WendlandC2, WendlandC4, CubicSpline, QuinticSpline }
    };
}

/// Defines [`KernelKind`] and its dispatch from the list of [`for_each_kernel!`].
#[doc(hidden)]
#[macro_export]
macro_rules! define_kernel_kind {
    ( ; $($variant:ident),* ) => {
        /// The kernel families, one variant per type of [`for_each_kernel!`].
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub enum KernelKind {
            $(
                #[doc = concat!("[`", stringify!($variant), "`]")]
                $variant,
            )*
        }

        $(impl Listed for $variant {
            const KIND: KernelKind = KernelKind::$variant;
        })*

        const KERNEL_COUNT: usize = [$(stringify!($variant)),*].len();

        impl KernelKind {
            /// Every kernel, named by the entry of [`KernelKind::NAMES`] at the same place.
            pub const ALL: [KernelKind; KERNEL_COUNT] = [$(Self::$variant),*];

            /// The names of [`KernelKind::ALL`]: what [`KernelKind::from_name`] accepts and
            /// what `compatcloud._core.KERNELS` lists.
            pub const NAMES: [&'static str; KERNEL_COUNT] = [$(<$variant as Shape>::NAME),*];

            /// σ_d of the family's shape function (before dividing by ℓ^d).
            fn sigma(self, dim: usize) -> f64 {
                match self {
                    $(Self::$variant => <$variant as Shape>::sigma(dim),)*
                }
            }

            /// The family's scaling length ℓ for the smoothing length h.
            fn scaling_length(self, h: f64) -> f64 {
                match self {
                    $(Self::$variant => <$variant as Shape>::scaling_length(h),)*
                }
            }

            /// The family's f(q).
            #[inline(always)]
            fn shape(self, q: f64) -> f64 {
                match self {
                    $(Self::$variant => <$variant as Shape>::value(q),)*
                }
            }

            /// The family's f'(q)/q.
            #[inline(always)]
            fn slope_over_q(self, q: f64) -> f64 {
                match self {
                    $(Self::$variant => <$variant as Shape>::slope_over_q(q),)*
                }
            }
        }
    };
}

for_each_kernel!(define_kernel_kind {});

impl KernelKind {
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
}

/// A kernel of a given family, smoothing length and dimension.
#[derive(Clone, Copy, Debug)]
pub struct Kernel {
    kind: KernelKind,
    h: f64,
    dim: usize,
    /// 1/ℓ with ℓ the length the shape function is scaled by ([`Shape::scaling_length`]).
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
        let len = kind.scaling_length(h);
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
        self.value_scale * self.kind.shape(q)
    }

    /// F(r²) such that ∇W(r) = F r (units: 1/length^(d+2)); finite at r = 0.
    #[inline]
    pub fn grad_factor_r2(&self, r2: f64) -> f64 {
        if r2 >= self.support_sq {
            return 0.0;
        }
        let q = r2.sqrt() * self.inv_len;
        self.grad_scale * self.kind.slope_over_q(q)
    }

    /// (W, F) together, sharing the square root.
    #[inline]
    pub fn value_and_grad_factor_r2(&self, r2: f64) -> (f64, f64) {
        if r2 >= self.support_sq {
            return (0.0, 0.0);
        }
        let q = r2.sqrt() * self.inv_len;
        (
            self.value_scale * self.kind.shape(q),
            self.grad_scale * self.kind.slope_over_q(q),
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

/// A [`Kernel`] whose family is the type `S` (one of [`for_each_kernel!`]).
#[derive(Clone, Copy, Debug)]
pub struct FixedKernel<S: Listed>(Kernel, PhantomData<S>);

impl<S: Listed> FixedKernel<S> {
    /// Fixes the family of `kernel`, which must be `S`'s.
    pub fn new(kernel: &Kernel) -> Self {
        assert_eq!(kernel.kind, S::KIND, "FixedKernel of another family");
        Self(*kernel, PhantomData)
    }
}

/// Branch-free: q is clamped to the support (where the shapes vanish) and the value
/// outside the support replaced by 0 with a select, so that loops over candidates that
/// may lie outside pay no mispredicted branch; inside, the same expressions as
/// [`Kernel`].
impl<S: Listed> PairKernel for FixedKernel<S> {
    #[inline(always)]
    fn value_r2(&self, r2: f64) -> f64 {
        let k = &self.0;
        let w = k.value_scale * S::value((r2.sqrt() * k.inv_len).min(k.q_max));
        if r2 < k.support_sq {
            w
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn grad_factor_r2(&self, r2: f64) -> f64 {
        let k = &self.0;
        let f = k.grad_scale * S::slope_over_q((r2.sqrt() * k.inv_len).min(k.q_max));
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
        let kernel: &$crate::operators::kernel::Kernel = $kernel;
        $crate::for_each_kernel!(fixed_kernel_match { kernel, $k, $body })
    }};
}

/// The match of [`with_fixed_kernel!`] over the list of [`for_each_kernel!`].
#[doc(hidden)]
#[macro_export]
macro_rules! fixed_kernel_match {
    ($kernel:ident, $k:ident, $body:expr ; $($variant:ident),*) => {
        match $kernel.kind() {
            $($crate::operators::kernel::KernelKind::$variant => {
                let $k = $crate::operators::kernel::FixedKernel::<$crate::operators::kernel::$variant>::new($kernel);
                $body
            })*
        }
    };
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use super::*;

    const KINDS: [KernelKind; KERNEL_COUNT] = KernelKind::ALL;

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
