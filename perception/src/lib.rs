//! Perception over files: the pose and hands estimators together on image files and videos, one
//! record per frame in MediaPipe's reference JSON-lines schema ([`landmarks`], the logic of
//! `mimic landmarks`; `mimic eval` and `mimic angles` read what it writes).
//!
//! What belongs here: what runs pose and hands side by side outside the pipeline's processes,
//! and reads frames from files the way the capture stage does (JPEGs through libjpeg-turbo like
//! OpenCV; videos through capture's decoder, so that offline and live runs decode a file the same
//! way). What does not: either estimator (`mimic-pose`, `mimic-hands`), the shared model runtime
//! (`mimic-vision`), or the pipeline's processes and transport.

pub mod landmarks;

pub use landmarks::{median_p95, run, RunError, RunOptions, RunSummary, FRAME_INTERVAL_US};
