//! Hot loops compiled for the widest vector unit the CPU has, chosen at run time.
//!
//! A loop is written once, as plain Rust over slices or fixed-size arrays, in an
//! `#[inline(always)]` function; [`multiversion!`] compiles that function again inside wrappers
//! with AVX-512 and with AVX2 + FMA enabled, and picks one per call. The loops use only
//! operations that round the same way on every instruction set (fused multiply-adds are exact
//! roundings everywhere; no reassociation), so every path gives the same bits, which the tests
//! of each hot loop check on every [`Isa::available`] path.

/// An instruction set a [`multiversion!`] function can run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512F (with AVX2 and FMA).
    Avx512,
    /// AVX2 and FMA.
    Avx2,
    /// Whatever the compilation target has.
    Portable,
}

impl Isa {
    /// Whether this CPU runs code compiled for `self`.
    pub fn supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx512 | Isa::Avx2 => false,
            Isa::Portable => true,
        }
    }

    /// Every instruction set this CPU runs, widest first.
    pub fn available() -> impl Iterator<Item = Isa> {
        [Isa::Avx512, Isa::Avx2, Isa::Portable]
            .into_iter()
            .filter(|isa| isa.supported())
    }

    /// The widest instruction set this CPU runs (the detection is cached by the standard
    /// library, so this is cheap enough to call per block of work).
    pub fn widest() -> Isa {
        Isa::available().next().unwrap_or(Isa::Portable)
    }
}

/// `multiversion! { fn name(args) -> T => body; }` defines `fn name(isa: Isa, args) -> T`,
/// which runs `body(args)` compiled for `isa` when the CPU supports it, and the portable
/// build otherwise. `body` must be `#[inline(always)]` so that each wrapper compiles its own
/// copy with the wider instructions.
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:path;) => {
        $(#[$meta])*
        $vis fn $name(isa: $crate::math::simd::Isa, $($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                use $crate::math::simd::Isa;
                #[target_feature(enable = "avx512f,avx2,fma")]
                fn avx512($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $body($($arg),*)
                }
                if isa == Isa::Avx512 && isa.supported() {
                    // SAFETY: the CPU supports AVX-512F, checked just above.
                    return unsafe { avx512($($arg),*) };
                }
                if isa == Isa::Avx2 && isa.supported() {
                    // SAFETY: the CPU supports AVX2 and FMA, checked just above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            let _ = isa;
            $body($($arg),*)
        }
    };
}

pub(crate) use multiversion;
