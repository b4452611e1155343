//! Which copy of the kernels runs: chosen once per process from the CPU's features.

use crate::CoreError;

/// A copy of the GEMM kernel this build contains, chosen at run time by the CPU's features.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelPath {
    /// Portable code, 8×4 register blocks, no FMA.
    Generic,
    /// AVX2 + FMA, 8×4 blocks (x86-64 only).
    Avx2Fma,
    /// AVX-512F + FMA, 24×8 and 32×4 blocks (x86-64 only).
    Avx512Fma,
}

impl KernelPath {
    /// Every path compiled into this build, the generic one first.
    pub fn compiled() -> &'static [KernelPath] {
        if cfg!(target_arch = "x86_64") {
            &[Self::Generic, Self::Avx2Fma, Self::Avx512Fma]
        } else {
            &[Self::Generic]
        }
    }

    /// Whether this CPU can run the path.
    pub fn is_supported(self) -> bool {
        match self {
            Self::Generic => true,
            #[cfg(target_arch = "x86_64")]
            Self::Avx2Fma => std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Self::Avx512Fma => std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The path every product takes: the one [`KernelPath::select`]ed, else the widest this CPU
    /// supports.
    pub fn detected() -> Self {
        *CHOSEN.get_or_init(|| {
            [Self::Avx512Fma, Self::Avx2Fma].into_iter().find(|p| p.is_supported()).unwrap_or(Self::Generic)
        })
    }

    /// Makes this the path of every product of the process, before the first product (so a
    /// bench can time a narrower path on a wider CPU); an error if the CPU cannot run it or
    /// another path was already taken.
    pub fn select(self) -> crate::Result<()> {
        let unusable = |expected| CoreError::UnknownName { field: "kernel", value: self.name().into(), expected };
        if !self.is_supported() {
            return Err(unusable("a path this CPU supports"));
        }
        match CHOSEN.set(self) {
            Ok(()) => Ok(()),
            Err(_) if Self::detected() == self => Ok(()),
            Err(_) => Err(unusable("the path the products already took")),
        }
    }

    /// Whether the detected path's CPU has AVX2, so element-wise loops may be compiled for it.
    pub(crate) fn avx2() -> bool {
        Self::detected() != Self::Generic
    }

    /// Whether the detected path is AVX-512's, so element-wise loops may take eight lanes.
    pub(crate) fn avx512() -> bool {
        Self::detected() == Self::Avx512Fma
    }
}

crate::named_enum!(KernelPath, "kernel" { Generic => "generic", Avx2Fma => "avx2+fma", Avx512Fma => "avx512f+fma" });

/// The path of every product, chosen once per process.
static CHOSEN: std::sync::OnceLock<KernelPath> = std::sync::OnceLock::new();
