//! The accelerated builds and their one dispatch. A pass is written once, as portable
//! Rust whose lanes ([`crate::simd::lanes`]) the compiler vectorises; [`builds!`] compiles the
//! same source again with AVX2 (and, where asked, AVX-512) enabled and picks the build a
//! [`Simd`] names. The builds perform the same floating-point operations in the same
//! order (Rust contracts nothing into fused multiply-adds it is not asked for), so their
//! results are the same bits: the tests compare every build the CPU runs with the
//! portable one ([`Simd::available`]). Hand-written intrinsics remain only where they
//! measured a gain: the pair passes' candidate filter ([`crate::simd::lanes::within`]) and
//! the neighbour search's distance and row kernels ([`crate::neighbours::search`]).

pub mod lanes;
pub mod masks;

/// The builds of the passes: the portable one, or one compiled for an x86-64 extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    Portable,
    /// AVX2 (with POPCNT, which every AVX2 CPU has).
    Avx2,
    /// AVX-512 F, VL and DQ, with FMA, POPCNT, BMI1 and BMI2.
    Avx512,
}

/// A build this CPU runs. The only ways to make one are [`Simd::detect`],
/// [`Simd::widest`], [`Simd::available`], [`Simd::PORTABLE`] and [`Simd::at_most`], so
/// a safe function that takes a `Simd` can run the build it names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Simd(Level);

/// The environment variable that caps the build the passes run: `portable` or `avx2`
/// (to measure what each build gains; the results are the same bits in every build).
pub const SIMD_VARIABLE: &str = "COMPATCLOUD_SIMD";

impl Simd {
    /// The portable build, which every CPU runs.
    pub const PORTABLE: Simd = Simd(Level::Portable);

    /// The build the passes run: the widest this CPU runs, capped by
    /// [`SIMD_VARIABLE`] when it is set (read once).
    pub fn detect() -> Self {
        static BUILD: std::sync::OnceLock<Simd> = std::sync::OnceLock::new();
        *BUILD.get_or_init(|| {
            let cpu = Self::widest();
            match std::env::var(SIMD_VARIABLE).as_deref() {
                Ok("portable") => Simd::PORTABLE,
                Ok("avx2") => cpu.at_most(Level::Avx2),
                _ => cpu,
            }
        })
    }

    /// The widest build this CPU runs (std caches the feature checks).
    pub fn widest() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use std::is_x86_feature_detected as has;
            let avx2 = has!("avx2") && has!("popcnt");
            let avx512 = has!("avx512f")
                && has!("avx512vl")
                && has!("avx512dq")
                && has!("fma")
                && has!("bmi1")
                && has!("bmi2");
            if avx2 && avx512 {
                return Simd(Level::Avx512);
            }
            if avx2 {
                return Simd(Level::Avx2);
            }
        }
        Simd::PORTABLE
    }

    /// Every build this CPU runs, the portable one first (for the tests: they must agree
    /// bit for bit).
    pub fn available() -> Vec<Self> {
        let best = Self::widest();
        [Level::Portable, Level::Avx2, Level::Avx512]
            .into_iter()
            .filter(|&level| level <= best.0)
            .map(Simd)
            .collect()
    }

    /// This build, or the one `widest` names if it is narrower (for passes with no wider
    /// build); every CPU that runs a build runs the narrower ones.
    pub fn at_most(self, widest: Level) -> Self {
        Simd(self.0.min(widest))
    }

    /// Which build this is.
    pub fn level(self) -> Level {
        self.0
    }
}

/// Declares `fn name(simd: Simd, args…) -> R`, which runs `body(args…)` compiled for the
/// build `simd` names. The list in brackets says which builds exist, widest first:
/// `[avx512, avx2]`, `[avx2]` (an AVX-512 CPU runs the AVX2 build) or `[avx512]` (an AVX2
/// CPU runs the portable one). `body` is an `#[inline(always)]` function with the same
/// arguments, so that each build inlines the whole pass. The generic parameters go in
/// square brackets, declared and then as arguments (the builds are called with them
/// explicitly). With `unsafe fn`, the body and the declared function are unsafe, with
/// the body's contract.
///
/// ```ignore
/// builds! {
///     /// [`row_sum`] in the build `simd` names.
///     [avx2] fn row_sum_in[const D: usize][D](points: &[[f64; D]], i: usize) -> f64 = row_sum;
/// }
/// ```
///
/// A [`Simd`] always names a build the CPU runs, so the dispatch is sound.
macro_rules! builds {
    ($(#[$doc:meta])* [avx512, avx2] $($rest:tt)*) => {
        $crate::simd::builds!(@with true true $(#[$doc])* $($rest)*);
    };
    ($(#[$doc:meta])* [avx2] $($rest:tt)*) => {
        $crate::simd::builds!(@with false true $(#[$doc])* $($rest)*);
    };
    ($(#[$doc:meta])* [avx512] $($rest:tt)*) => {
        $crate::simd::builds!(@with true false $(#[$doc])* $($rest)*);
    };
    (@with $wide:literal $narrow:literal $(#[$doc:meta])* $vis:vis fn $name:ident
        [$($gen:tt)*] [$($param:tt),*] ($($arg:ident : $ty:ty),* $(,)?) -> $ret:ty = $body:path;) => {
        $(#[$doc])*
        #[inline(always)]
        #[allow(clippy::unused_unit)]
        $vis fn $name<$($gen)*>(simd: $crate::simd::Simd, $($arg: $ty),*) -> $ret {
            // SAFETY: a Simd names a build the CPU runs (it can only be made so)
            $crate::simd::builds!(@dispatch $wide $narrow simd [$($gen)*] [$($param),*]
                ($($arg: $ty),*) -> $ret = $body);
            let _ = simd;
            $body($($arg),*)
        }
    };
    (@with $wide:literal $narrow:literal $(#[$doc:meta])* $vis:vis unsafe fn $name:ident
        [$($gen:tt)*] [$($param:tt),*] ($($arg:ident : $ty:ty),* $(,)?) -> $ret:ty = $body:path;) => {
        $(#[$doc])*
        ///
        /// # Safety
        /// `simd` is a build the CPU runs, and the contract of the body holds.
        #[inline(always)]
        #[allow(clippy::unused_unit)]
        $vis unsafe fn $name<$($gen)*>(simd: $crate::simd::Simd, $($arg: $ty),*) -> $ret {
            // SAFETY: the caller's promise (a build the CPU runs, the body's contract)
            $crate::simd::builds!(@dispatch $wide $narrow simd [$($gen)*] [$($param),*]
                ($($arg: $ty),*) -> $ret = $body);
            let _ = simd;
            // SAFETY: the caller's promise, the body's contract
            unsafe { $body($($arg),*) }
        }
    };
    (@dispatch $wide:literal $narrow:literal $simd:ident [$($gen:tt)*] [$($param:tt),*]
        ($($arg:ident : $ty:ty),*) -> $ret:ty = $body:path) => {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2,fma,avx512f,avx512vl,avx512dq,popcnt,bmi1,bmi2")]
            #[allow(clippy::unused_unit, unused_unsafe)]
            unsafe fn avx512<$($gen)*>($($arg: $ty),*) -> $ret {
                // SAFETY: the body's contract, for an unsafe body (held by the caller)
                unsafe { $body($($arg),*) }
            }
            #[target_feature(enable = "avx2")]
            #[allow(clippy::unused_unit, unused_unsafe)]
            unsafe fn avx2<$($gen)*>($($arg: $ty),*) -> $ret {
                // SAFETY: as above
                unsafe { $body($($arg),*) }
            }
            if $wide && $simd.level() == $crate::simd::Level::Avx512 {
                // SAFETY: the CPU runs AVX-512 (the Simd says so)
                return unsafe { avx512::<$($param),*>($($arg),*) };
            }
            if $narrow && $simd.level() != $crate::simd::Level::Portable {
                // SAFETY: the CPU runs AVX2 (every Simd but Portable implies it)
                return unsafe { avx2::<$($param),*>($($arg),*) };
            }
        }
    };
}

pub(crate) use builds;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_builds_run_widest_first_and_portable_is_always_there() {
        let available = Simd::available();
        assert_eq!(available[0], Simd::PORTABLE);
        assert_eq!(*available.last().unwrap(), Simd::widest());
        assert!(Simd::detect() <= Simd::widest());
        let widest = Simd::widest();
        assert_eq!(
            widest.at_most(Level::Avx2).level(),
            widest.level().min(Level::Avx2)
        );
        assert_eq!(Simd::PORTABLE.at_most(Level::Avx2), Simd::PORTABLE);
    }
}
