//! Which SIMD kernel the lane filters and the lane transposes run: a value passed down from the
//! caller, not a global. A [`Kernel`] can only be made for instruction sets the CPU has, so the
//! `unsafe` calls into `#[target_feature]` code that take one are sound by construction; every
//! kernel computes the same bits (the tests run each one the CPU has against the scalar path).

/// The instruction sets a kernel can use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum KernelKind {
    /// One 512-bit register per sample of eight lanes (x86-64 with AVX-512F).
    Avx512,
    /// Two 256-bit registers per sample (x86-64 with AVX and FMA: every x86-64 CPU since 2013).
    Avx,
    /// Plain arrays and `f64::mul_add`: any target (a native FMA on aarch64).
    Portable,
}

impl KernelKind {
    /// The name `EMGPIPE_LANES_KERNEL` takes and the benchmarks print.
    pub const fn name(self) -> &'static str {
        match self {
            KernelKind::Avx512 => "avx512",
            KernelKind::Avx => "avx",
            KernelKind::Portable => "portable",
        }
    }

    /// Whether this CPU can run the kind.
    fn supported(self) -> bool {
        match self {
            KernelKind::Portable => true,
            #[cfg(target_arch = "x86_64")]
            KernelKind::Avx => {
                std::arch::is_x86_feature_detected!("avx")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            KernelKind::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// A kernel this CPU supports (the private field: made only by the constructors, which check).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Kernel(KernelKind);

impl Kernel {
    /// The portable kernel, which every CPU runs.
    pub const PORTABLE: Kernel = Kernel(KernelKind::Portable);

    /// The kernel of `kind`, or `None` when this CPU lacks its instructions.
    pub fn new(kind: KernelKind) -> Option<Kernel> {
        kind.supported().then_some(Kernel(kind))
    }

    /// The widest kernel this CPU supports (detected once).
    pub fn best() -> Kernel {
        static BEST: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *BEST.get_or_init(|| Kernel::available()[0])
    }

    /// Every kernel this CPU supports, widest first; the portable one is always last.
    pub fn available() -> Vec<Kernel> {
        [KernelKind::Avx512, KernelKind::Avx, KernelKind::Portable]
            .into_iter()
            .filter_map(Kernel::new)
            .collect()
    }

    /// The kernel `EMGPIPE_LANES_KERNEL` (`avx512`, `avx` or `portable`) names, for the
    /// benchmarks and the profiling example that compare kernels; [`Kernel::best`] when unset.
    /// An unknown name, or one this CPU cannot run, is an error naming the variable.
    pub fn from_env() -> Result<Kernel, String> {
        let Ok(name) = std::env::var("EMGPIPE_LANES_KERNEL") else {
            return Ok(Kernel::best());
        };
        let kind = [KernelKind::Avx512, KernelKind::Avx, KernelKind::Portable]
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| {
                format!("EMGPIPE_LANES_KERNEL={name:?}: not one of avx512, avx, portable")
            })?;
        Kernel::new(kind)
            .ok_or_else(|| format!("EMGPIPE_LANES_KERNEL={name}: this CPU cannot run it"))
    }

    /// What the kernel uses.
    pub fn kind(self) -> KernelKind {
        self.0
    }

    /// [`KernelKind::name`].
    pub fn name(self) -> &'static str {
        self.0.name()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_portable_kernel_is_always_available_and_last() {
        let all = Kernel::available();
        assert_eq!(all.last(), Some(&Kernel::PORTABLE));
        assert_eq!(Kernel::best(), all[0]);
        assert_eq!(Kernel::new(KernelKind::Portable), Some(Kernel::PORTABLE));
    }
}
