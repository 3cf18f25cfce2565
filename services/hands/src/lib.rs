//! The hands stage of NICO Mimic: MediaPipe 0.10.14's legacy Hands pipeline
//! (`mp.solutions.hands.Hands(model_complexity=1)`) re-implemented around the same models.
//!
//! [`HandEstimator::process`] takes an RGB8 [`ImageView`] and returns
//! [`mimic_common::HandLandmarks`] (up to two hands: 21 image landmarks, 21 world landmarks in
//! metres, handedness with the legacy API's mirrored-image labels, presence score);
//! [`HandEstimator::process_all`] returns every hand MediaPipe would report. Steps (pure
//! functions in [`pipeline`]): palm detection on the letterboxed image (SSD anchors, decoding,
//! weighted NMS, padding removed, clipped to `max_num_hands`) -> hand ROI (x2.6, shifted toward
//! the fingers) -> 224x224 crop -> landmark model -> projection, world landmarks, handedness ->
//! presence threshold. Video mode: the next ROIs come from the landmarks; palm detection reruns
//! while fewer than `max_num_hands` hands are tracked and its ROIs are associated with the
//! tracked ones (IoU > 0.5 replaced). Legacy Hands has no smoothing.
//!
//! Hands from the pose ([`from_pose`], [`HandEstimator::hands_from_pose`]): MediaPipe Holistic's
//! hand path (pose wrist/pinky/index -> ROI -> `hand_recrop` -> landmark model) for sides no
//! palm-path hand covers: [`HandEstimator::process_with_pose`] (static),
//! [`HandEstimator::add_hands_from_pose`] (the frame's own pose; tracked on in video mode),
//! [`HandEstimator::seed_from_pose`] (an earlier pose: ROIs tried on the next frame, never
//! counted as tracked). Matches Holistic on the dev images (tests/holistic_equivalence.rs: same
//! sides and labels, ROIs within 0.06 px, landmarks within 0.05 % of the diagonal). With no pose
//! given, `process` and `process_all` are the legacy Hands graph exactly.
//!
//! A frame's hand ROIs can run the landmark model two at a time (`landmark_workers = 2`): a
//! persistent worker thread owns a second session of the same model and takes every second ROI;
//! results are used in ROI order, so the hands are bit-identical to one thread's.
//!
//! Models run through `mimic_vision`'s runtime ([`HandEstimator::new`]);
//! [`HandEstimator::with_models`] takes any model runners (tests replay recorded tensors).
//!
//! Equivalence with MediaPipe 0.10.14: from its tensors everything is reproduced to float
//! precision (tests/golden.rs); with the real models (tests/mediapipe_equivalence.rs) the dev
//! images in static mode give the same hands and labels (112 hands, worst mean distance under
//! 0.01 % of the diagonal). Video mode re-synchronised each frame on MediaPipe's tracked ROIs
//! (from its previous-frame landmarks) matches on every frame of the dev sequence: same count,
//! same labels, worst mean distance 0.0006 % of the diagonal; so the tracking rules (palm
//! detection while fewer than `max_num_hands` are tracked, association, presence threshold,
//! landmarks -> ROI) are MediaPipe's. Free-running, the chain ROI -> uint8 crop -> landmarks ->
//! ROI is chaotic at the float level (MediaPipe's own landmarks move 0.015 px when its ROI moves
//! 1e-4 px), so ONNX Runtime vs XNNPACK rounding grows to ~0.1 px of ROI in three frames and a
//! presence flag or handedness sitting at 0.5 can fall the other way (dev sequence frame 3: the
//! fading right hand, MediaPipe 0.498, ours 0.556; frame 4 follows). See the docs of
//! tests/mediapipe_equivalence.rs.

pub mod config;
pub mod estimator;
pub mod frame_budget;
pub mod from_pose;
mod landmark_worker;
pub mod models;
pub mod pipeline;
pub mod pose_feed;

pub use config::{FromPoseConfig, HandModelChoice, HandsConfig, RunMode};
pub use estimator::{HandEstimator, HandFromPose, HandResult, HandsError, HandsTiming, ModelRunner};
pub use mimic_vision::image_ops::ImageView;
