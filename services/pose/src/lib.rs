//! The pose stage of NICO Mimic: MediaPipe 0.10.14's legacy Pose pipeline
//! (`mp.solutions.pose.Pose(model_complexity=1)`) re-implemented around the same models.
//!
//! [`PoseEstimator::process`] takes an RGB8 [`ImageView`] and returns
//! [`mimic_common::PoseLandmarks`] (33 image landmarks with visibility/presence, 33 world
//! landmarks in metres). Steps, each a pure function in [`pipeline`]:
//! person detection on the letterboxed image (SSD anchors, decoding, weighted NMS, padding
//! removed) -> rotated ROI (mid-hip centre, x1.25, squared) -> 256x256 crop -> landmark model ->
//! sigmoid visibility/presence, heatmap refinement (kernel 9), projection to the image, world
//! landmarks rotated by the ROI -> presence threshold. Video mode tracks: the next ROI comes from
//! the smoothed auxiliary landmarks and the detector runs only when tracking is lost; MediaPipe's
//! one-euro / low-pass filters smooth the output ([`filters`], switchable).
//!
//! Models run through `mimic_vision`'s runtime ([`PoseEstimator::new`]);
//! [`PoseEstimator::with_models`] takes any model runners (tests replay recorded tensors).
//! `mimic landmarks` (this estimator beside the hands estimator over files) is
//! `mimic_perception::landmarks`.
//!
//! Equivalence with MediaPipe 0.10.14 (tests/golden.rs needs no runtime; tests/
//! mediapipe_equivalence.rs runs the real models):
//! - crops: the letterbox equals MediaPipe's tensor exactly, the ROI crop within 1 uint8 level on
//!   a few values (OpenCV's fixed-point `warpPerspective` is emulated);
//! - from MediaPipe's tensors, detections, ROIs, landmarks, world landmarks and the next ROI are
//!   reproduced to float precision;
//! - dev images, static mode: worst mean landmark distance 0.003 % of the diagonal, visibility
//!   within 0.001; dev sequence, video mode (tracking + smoothing): 0.02 %.
//! - Remaining differences are float rounding (ONNX Runtime vs TFLite/XNNPACK). They need the
//!   same input pixels: JPEGs are decoded with libjpeg-turbo like OpenCV
//!   ([`mimic_vision::image_ops::decode_image_file`]); another decoder moved visibilities by
//!   up to 0.18. Smoothing is fed the caller's timestamps; MediaPipe's legacy API uses
//!   33 333 us per frame, which `mimic_perception::landmarks` reproduces.
//! - With a user's `.task` the legacy pipeline parameters are kept (NMS 0.3, heatmap kernel 9,
//!   aux-landmark tracking), not the Tasks API's.

pub mod config;
pub mod estimator;
pub mod filters;
pub mod models;
pub mod pipeline;

pub use config::{PoseConfig, PoseModelChoice, RunMode};
pub use estimator::{ModelRunner, PoseError, PoseEstimator, PoseTiming};
pub use mimic_vision::image_ops::ImageView;
