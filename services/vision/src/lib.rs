//! Model runtime and image operations shared by the pose and hands stages.
//!
//! - `tflite`, `onnx`, `convert`, `runtime`: MediaPipe's TFLite models converted to ONNX in Rust
//!   and run with ort (model-runtime work).
//! - `image_ops`, `ssd`: letterbox / rotated affine crops and SSD anchor decoding + NMS
//!   (perception work).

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
pub mod tflite;

pub use catalog::ModelCatalog;
pub use runtime::{LandmarkPrecision, Model, Optimization, Precision, RuntimeError, RuntimeOptions, TensorInfo};
pub mod cli;
