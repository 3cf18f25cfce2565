//! The CPU this process runs on: its model, the instruction-set features that decide how
//! ONNX Runtime's integer convolutions behave, and so which int8 form is correct and fast here.
//!
//! Detected once at run time (`is_x86_feature_detected!` reads CPUID, as ONNX Runtime's own
//! kernel dispatch does), never at build time: one binary runs on every x86-64 with AVX2.

use std::sync::OnceLock;

/// How ONNX Runtime's u8 x s8 integer convolutions accumulate on a CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Int8Arithmetic {
    /// Dot-product instructions that sum u8 x s8 products in 32 bits: AVX512-VNNI or AVX-VNNI
    /// on x86-64, the dot-product extension on aarch64. Signed 8-bit weights are exact, and int8
    /// convolutions run faster than float32.
    DotProduct,
    /// x86-64 without VNNI (AVX2, or AVX-512BW alone): ONNX Runtime's u8 x s8 kernels add pairs
    /// of products in 16 bits (`vpmaddubsw`), which saturate with 8-bit weights
    /// (255 x 127 x 2 > 32767) and moved the hand landmarks by 17 px of 224 on an AVX2 CPU.
    /// Its u8 x u8 kernels widen to 16 bits before multiplying and sum in 32 bits: exact.
    /// Not measured faster than float32 there (on an AMD EPYC Zen 1 the hands stage took
    /// 54.4 ms a frame with u8 x s8 int8 against 46.1 ms with float32), so `auto` runs float32.
    SixteenBitPairs,
    /// Any other CPU (aarch64 without the dot-product extension, other architectures): no fast
    /// integer path is known; u8 x u8 is the form that cannot overflow.
    Generic,
}

impl Int8Arithmetic {
    pub fn name(self) -> &'static str {
        match self {
            Self::DotProduct => "dot-product (32-bit sums)",
            Self::SixteenBitPairs => "16-bit pair sums (no VNNI)",
            Self::Generic => "generic",
        }
    }

    /// The weight type int8 graphs must use on this arithmetic to be exact.
    pub fn weights(self) -> Int8Weights {
        match self {
            Self::DotProduct => Int8Weights::Signed,
            Self::SixteenBitPairs | Self::Generic => Int8Weights::Unsigned,
        }
    }

    /// Whether int8 landmark models are worth running: exact and faster than float32.
    pub fn int8_is_faster(self) -> bool {
        self == Self::DotProduct
    }
}

/// The integer type of quantised weights (symmetric, one scale per output channel, 255 levels).
///
/// Weights limited to 7 bits (ONNX Runtime's `reduce_range`) would also keep u8 x s8 pair sums
/// from saturating, but at half the resolution they moved the hand model's handedness score on an
/// unseen crop by 0.14 (0.875 -> 0.736), past the 0.1 that 8-bit weights of either type keep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Int8Weights {
    /// int8, -127..=127 (zero point 0): u8 x s8 kernels, for CPUs whose integer dot products
    /// sum in 32 bits.
    #[default]
    Signed,
    /// uint8, 1..=255 around a zero point of 128: u8 x u8 kernels, which cannot saturate.
    Unsigned,
}

impl Int8Weights {
    pub fn name(self) -> &'static str {
        match self {
            Self::Signed => "u8 x s8",
            Self::Unsigned => "u8 x u8",
        }
    }
}

/// What matters about the CPU for inference.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CpuInfo {
    /// The model as the CPU names itself (CPUID brand string on x86-64).
    pub model: String,
    pub arch: &'static str,
    /// The detected features among those that decide ONNX Runtime's kernels, e.g.
    /// `["avx2", "fma", "avx512f", "avx512bw", "avx512vnni"]`.
    pub features: Vec<&'static str>,
    pub int8: Int8Arithmetic,
}

impl CpuInfo {
    /// One line for logs and reports: `Intel(R) Xeon(R) ... (x86_64: avx2 fma avx512vnni; int8: dot-product ...)`.
    pub fn summary(&self) -> String {
        format!("{} ({}: {}; int8: {})", self.model, self.arch, self.features_text(), self.int8.name())
    }

    /// The features, space-separated ("none" when none of interest was found).
    pub fn features_text(&self) -> String {
        if self.features.is_empty() {
            "none".into()
        } else {
            self.features.join(" ")
        }
    }
}

/// The CPU this process runs on (detected once).
pub fn host() -> &'static CpuInfo {
    static HOST: OnceLock<CpuInfo> = OnceLock::new();
    HOST.get_or_init(detect)
}

/// The x86-64 features that decide ONNX Runtime's float and integer kernels.
#[cfg(target_arch = "x86_64")]
fn detect() -> CpuInfo {
    let mut features = Vec::new();
    macro_rules! probe {
        ($($f:tt),*) => {$( if std::arch::is_x86_feature_detected!($f) { features.push($f); } )*};
    }
    probe!("avx2", "fma", "avx512f", "avx512bw", "avx512vnni", "avxvnni");
    CpuInfo {
        model: x86_brand().unwrap_or_else(|| "unknown x86-64 CPU".into()),
        arch: "x86_64",
        int8: int8_of(&features),
        features,
    }
}

#[cfg(target_arch = "aarch64")]
fn detect() -> CpuInfo {
    let mut features = Vec::new();
    macro_rules! probe {
        ($($f:tt),*) => {$( if std::arch::is_aarch64_feature_detected!($f) { features.push($f); } )*};
    }
    probe!("neon", "dotprod", "i8mm");
    CpuInfo {
        model: proc_cpuinfo_model().unwrap_or_else(|| "unknown aarch64 CPU".into()),
        arch: "aarch64",
        int8: int8_of(&features),
        features,
    }
}

#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
fn detect() -> CpuInfo {
    CpuInfo {
        model: proc_cpuinfo_model().unwrap_or_else(|| "unknown CPU".into()),
        arch: std::env::consts::ARCH,
        features: Vec::new(),
        int8: Int8Arithmetic::Generic,
    }
}

/// The integer arithmetic a feature set gives ONNX Runtime's u8 x s8 kernels.
pub fn int8_of(features: &[&str]) -> Int8Arithmetic {
    let has = |f: &str| features.contains(&f);
    if has("avx512vnni") || has("avxvnni") || has("dotprod") {
        Int8Arithmetic::DotProduct
    } else if has("avx2") {
        Int8Arithmetic::SixteenBitPairs
    } else {
        Int8Arithmetic::Generic
    }
}

/// CPUID's processor brand string (leaves 0x80000002..=0x80000004). Read from the CPU itself,
/// not /proc/cpuinfo, so an emulated CPU (`qemu-x86_64 -cpu Haswell`) names itself.
#[cfg(target_arch = "x86_64")]
#[allow(unused_unsafe)] // `__cpuid` is safe from Rust 1.87 on, unsafe in the 1.85 the workspace supports
fn x86_brand() -> Option<String> {
    use std::arch::x86_64::__cpuid;
    // SAFETY: CPUID exists on every x86-64 CPU; leaf 0x80000000 reports the highest extended leaf.
    let max_extended = unsafe { __cpuid(0x8000_0000) }.eax;
    if max_extended < 0x8000_0004 {
        return None;
    }
    let mut bytes = Vec::with_capacity(48);
    for leaf in 0x8000_0002u32..=0x8000_0004 {
        // SAFETY: the leaf is within the range checked above.
        let r = unsafe { __cpuid(leaf) };
        for word in [r.eax, r.ebx, r.ecx, r.edx] {
            bytes.extend_from_slice(&word.to_le_bytes());
        }
    }
    let text =
        String::from_utf8_lossy(&bytes).trim_matches(char::from(0)).split_whitespace().collect::<Vec<_>>().join(" ");
    (!text.is_empty()).then_some(text)
}

#[cfg(not(target_arch = "x86_64"))]
fn proc_cpuinfo_model() -> Option<String> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    text.lines()
        .filter_map(|l| l.split_once(':'))
        .find(|(k, _)| matches!(k.trim(), "model name" | "Model" | "Hardware"))
        .map(|(_, v)| v.trim().to_string())
        .filter(|v| !v.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vnni_or_dotprod_sum_in_32_bits_and_avx2_alone_in_16() {
        let xeon = ["avx2", "fma", "avx512f", "avx512bw", "avx512vnni"];
        assert_eq!(int8_of(&xeon), Int8Arithmetic::DotProduct);
        assert_eq!(int8_of(&["avx2", "fma", "avxvnni"]), Int8Arithmetic::DotProduct);
        // Zen 1 / Haswell, and Skylake-X (AVX-512BW without VNNI still uses vpmaddubsw).
        assert_eq!(int8_of(&["avx2", "fma"]), Int8Arithmetic::SixteenBitPairs);
        assert_eq!(int8_of(&["avx2", "fma", "avx512f", "avx512bw"]), Int8Arithmetic::SixteenBitPairs);
        assert_eq!(int8_of(&["neon", "dotprod"]), Int8Arithmetic::DotProduct);
        assert_eq!(int8_of(&["neon"]), Int8Arithmetic::Generic);
    }

    #[test]
    fn only_dot_product_cpus_keep_signed_weights_and_choose_int8() {
        assert_eq!(Int8Arithmetic::DotProduct.weights(), Int8Weights::Signed);
        assert_eq!(Int8Arithmetic::SixteenBitPairs.weights(), Int8Weights::Unsigned);
        assert_eq!(Int8Arithmetic::Generic.weights(), Int8Weights::Unsigned);
        assert!(Int8Arithmetic::DotProduct.int8_is_faster());
        assert!(!Int8Arithmetic::SixteenBitPairs.int8_is_faster());
        assert!(!Int8Arithmetic::Generic.int8_is_faster());
    }

    #[test]
    fn the_host_names_itself() {
        let cpu = host();
        assert!(!cpu.model.is_empty());
        assert_eq!(cpu.arch, std::env::consts::ARCH);
        assert_eq!(cpu.int8, int8_of(&cpu.features));
        let s = cpu.summary();
        assert!(s.contains(&cpu.model) && s.contains(cpu.int8.name()), "{s}");
    }
}
