//! Model runtime and image operations shared by the pose and hands stages.
//!
//! What belongs here: what both landmark stages need and neither owns.
//! - `tflite`, `onnx`, `convert`, `runtime`: MediaPipe's TFLite models converted to ONNX in Rust
//!   and run with ort (model-runtime work).
//! - `image_ops`, `ssd`: letterbox / rotated affine crops and SSD anchor decoding + NMS
//!   (perception work).
//! - [`stage`]: run mode, the model-runner seam, model files and the errors of loading, running
//!   and decoding a model, as the pose and hands pipelines use them.
//! - `testing` (cargo feature `testing`): the pose and hands tests' and benches' helpers.
//!
//! What does not: either stage's pipeline (`mimic-pose`, `mimic-hands`) or running both over
//! files (`mimic-perception`).

pub mod calibrate;
pub mod catalog;
pub mod convert;
pub use mimic_common::cpu;
pub mod densify;
pub mod image_ops;
pub mod onnx;
pub mod quantize;
pub mod runtime;
pub mod ssd;
pub mod stage;
#[cfg(feature = "testing")]
pub mod testing;
pub mod tflite;

pub use catalog::ModelCatalog;
pub use runtime::{LandmarkPrecision, Model, Optimization, Precision, RuntimeError, RuntimeOptions, TensorInfo};
pub mod cli;
