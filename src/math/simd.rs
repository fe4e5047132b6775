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

    /// The widest instruction set this CPU runs, at most the cap set by the environment
    /// variable [`ISA_CAP_VARIABLE`] (the detection and the cap are read once, so this is
    /// cheap enough to call per block of work).
    pub fn widest() -> Isa {
        static WIDEST: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
        *WIDEST.get_or_init(|| {
            let cap = std::env::var(ISA_CAP_VARIABLE)
                .ok()
                .and_then(|name| Isa::from_name(&name));
            Isa::available()
                .find(|isa| cap.is_none_or(|cap| isa.width() <= cap.width()))
                .unwrap_or(Isa::Portable)
        })
    }

    /// The instruction set a name (`avx512`, `avx2`, `portable`) means.
    pub fn from_name(name: &str) -> Option<Isa> {
        match name.trim().to_ascii_lowercase().as_str() {
            "avx512" | "avx-512" => Some(Isa::Avx512),
            "avx2" => Some(Isa::Avx2),
            "portable" | "none" => Some(Isa::Portable),
            _ => None,
        }
    }

    /// Its name, as [`Isa::from_name`] reads it.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Portable => "portable",
        }
    }

    /// An order of the instruction sets by vector width.
    fn width(self) -> u8 {
        match self {
            Isa::Avx512 => 2,
            Isa::Avx2 => 1,
            Isa::Portable => 0,
        }
    }
}

/// The environment variable that caps the instruction set of the engine's own vectorised
/// loops: `UBO_MAX_ISA=avx2` runs an AVX-512 machine's engine on the AVX2 + FMA path (to
/// measure what an AVX2-only machine gets, or to work around a CPU whose AVX-512 clocks down),
/// `portable` on the compilation target's. Every path gives the same bits. faer's own kernels
/// (the Cholesky factorisations) are built without AVX-512 and are not affected.
pub const ISA_CAP_VARIABLE: &str = "UBO_MAX_ISA";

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
