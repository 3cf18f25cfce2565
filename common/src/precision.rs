//! The arithmetic a landmark model runs in, as config/pose.toml and hands.toml choose it, and
//! the rule that resolves `auto` from the CPU ([`crate::cpu`]).

/// Arithmetic a model runs in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// The converted float32 graph (what MediaPipe computes, to float rounding).
    #[default]
    Float32,
    /// Convolutions in int8 with calibrated activation ranges (mimic-vision's `quantize`).
    Int8,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Self::Float32 => "float32",
            Self::Int8 => "int8",
        }
    }
}

/// A stage's landmark model precision by mode, as config/pose.toml and hands.toml give it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LandmarkPrecision {
    /// Chosen from the CPU ([`crate::cpu`]): `Int8InVideo` where its integer dot products make
    /// int8 correct and faster than float32 (AVX512-VNNI, AVX-VNNI, aarch64's dot product),
    /// `Float32` elsewhere. What config/hands.toml ships.
    Auto,
    /// MediaPipe's float32 model in both modes (the default: the stages' defaults are
    /// MediaPipe's graph).
    #[default]
    Float32,
    /// int8 in both modes (u8 x u8 on a CPU without integer dot products, where u8 x s8
    /// saturates).
    Int8,
    /// int8 in video mode (the live pipeline, where the time per frame is bounded), float32 in
    /// static-image mode (`mimic eval`, `mimic landmarks`: accuracy first).
    Int8InVideo,
}

impl LandmarkPrecision {
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Float32 => "float32",
            Self::Int8 => "int8",
            Self::Int8InVideo => "int8_in_video",
        }
    }

    /// The precision for a stage running in video (`true`) or static-image mode on this CPU.
    pub fn for_mode(self, video: bool) -> Precision {
        self.for_mode_on(video, crate::cpu::host().int8)
    }

    /// [`Self::for_mode`] on a CPU with the given integer arithmetic.
    pub fn for_mode_on(self, video: bool, int8: crate::cpu::Int8Arithmetic) -> Precision {
        match self {
            Self::Auto if int8.int8_is_faster() => Self::Int8InVideo.for_mode_on(video, int8),
            Self::Auto | Self::Float32 => Precision::Float32,
            Self::Int8 => Precision::Int8,
            Self::Int8InVideo if video => Precision::Int8,
            Self::Int8InVideo => Precision::Float32,
        }
    }

    /// What a stage runs, for its ready line and the recording: e.g. `int8 (u8 x u8;
    /// configured "int8")` or `float32 (configured "auto")`.
    pub fn describe(self, video: bool) -> String {
        match self.for_mode(video) {
            Precision::Int8 => {
                format!("int8 ({}; configured \"{}\")", crate::cpu::host().int8.weights().name(), self.name())
            }
            Precision::Float32 => format!("float32 (configured \"{}\")", self.name()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::Int8Arithmetic::{DotProduct, Generic, SixteenBitPairs};

    #[test]
    fn auto_runs_int8_in_video_only_where_integer_dot_products_make_it_pay() {
        use Precision::{Float32, Int8};
        assert_eq!(LandmarkPrecision::Auto.for_mode_on(true, DotProduct), Int8);
        assert_eq!(LandmarkPrecision::Auto.for_mode_on(false, DotProduct), Float32);
        for cpu in [SixteenBitPairs, Generic] {
            assert_eq!(LandmarkPrecision::Auto.for_mode_on(true, cpu), Float32);
            assert_eq!(LandmarkPrecision::Auto.for_mode_on(false, cpu), Float32);
            // Explicit choices hold on every CPU (the weights' form follows the CPU instead).
            assert_eq!(LandmarkPrecision::Int8.for_mode_on(false, cpu), Int8);
            assert_eq!(LandmarkPrecision::Int8InVideo.for_mode_on(true, cpu), Int8);
            assert_eq!(LandmarkPrecision::Float32.for_mode_on(true, cpu), Float32);
        }
        assert_eq!(LandmarkPrecision::Int8InVideo.for_mode_on(false, DotProduct), Float32);
    }

    #[test]
    fn the_description_names_the_choice_and_the_setting() {
        let d = LandmarkPrecision::Float32.describe(true);
        assert_eq!(d, "float32 (configured \"float32\")");
        let d = LandmarkPrecision::Int8.describe(false);
        assert!(d.starts_with("int8 (u8 x ") && d.ends_with("configured \"int8\")"), "{d}");
    }
}
