//! `PoseEstimator`: MediaPipe's legacy Pose graph (`pose_landmark_cpu`) as a stateful object.

use std::time::Instant;

use mimic_common::samples::{Landmark, PoseLandmarks, POSE_LANDMARK_COUNT};
use mimic_vision::image_ops::{crop_to_tensor, letterbox, mirror_tensor, ImageError, ImageView, NormRect, TensorSpec};
use mimic_vision::ssd::{generate_anchors, Anchor, AnchorOptions};
use mimic_vision::stage::ModelError;

use crate::config::{PoseConfig, RunMode};
use crate::filters::{LandmarksSmoother, OneEuroParams, VisibilitySmoother};
use crate::pipeline::{self, DecodeError, PoseLandmark, PoseModelOutputs, AUX_CENTER, AUX_SCALE, BODY_LANDMARK_COUNT};

pub use mimic_vision::stage::ModelRunner;

#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// Loading or running one of the models.
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Decode(#[from] DecodeError),
    #[error(transparent)]
    Image(#[from] ImageError),
}

/// Wall-clock time of the last `process` call's stages, in milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PoseTiming {
    /// Letterbox + detector + decoding (0 when tracking skipped it).
    pub detection_ms: f64,
    /// Crop + landmark model + decoding + smoothing.
    pub landmarks_ms: f64,
    pub detector_ran: bool,
}

/// One-euro parameters of MediaPipe 0.10.14's pose filtering (mediapipe-pipeline.md 8.1).
const LANDMARK_FILTER: OneEuroParams = OneEuroParams { min_cutoff: 0.05, beta: 80.0, derivate_cutoff: 1.0 };
const WORLD_FILTER: OneEuroParams = OneEuroParams { min_cutoff: 0.1, beta: 40.0, derivate_cutoff: 1.0 };
const AUX_FILTER: OneEuroParams = OneEuroParams { min_cutoff: 0.01, beta: 10.0, derivate_cutoff: 1.0 };
const VISIBILITY_ALPHA: f32 = 0.1;

pub struct PoseEstimator {
    cfg: PoseConfig,
    detector: ModelRunner,
    landmark_model: ModelRunner,
    landmark_input: TensorSpec,
    anchors: Vec<Anchor>,
    detector_buf: Vec<f32>,
    landmark_buf: Vec<f32>,
    /// The mirrored crop of the flip average.
    mirrored_buf: Vec<f32>,
    /// Video mode: the ROI tracked from the previous frame's landmarks.
    tracked_roi: Option<NormRect>,
    track_detection_score: f32,
    landmark_smoother: LandmarksSmoother,
    world_smoother: LandmarksSmoother,
    aux_smoother: LandmarksSmoother,
    visibility_smoother: VisibilitySmoother,
    timing: PoseTiming,
    /// The ROIs of the last frame (detection-derived or tracked), for debugging.
    last_roi: Option<NormRect>,
}

impl PoseEstimator {
    /// Loads the configured models with the model runtime.
    pub fn new(cfg: &PoseConfig) -> Result<Self, PoseError> {
        let (detector, landmark_model, landmark_size) = crate::models::load(cfg)?;
        Ok(Self::with_models(cfg, detector, landmark_model, landmark_size))
    }

    /// With explicit model runners; `landmark_input_size` is the landmark model's square input
    /// side (256 for MediaPipe's pose landmark models).
    pub fn with_models(
        cfg: &PoseConfig,
        detector: ModelRunner,
        landmark_model: ModelRunner,
        landmark_input_size: u32,
    ) -> Self {
        let landmark_input =
            TensorSpec { width: landmark_input_size, height: landmark_input_size, ..pipeline::LANDMARK_INPUT };
        Self {
            cfg: cfg.clone(),
            detector,
            landmark_model,
            landmark_input,
            anchors: generate_anchors(&AnchorOptions::pose_detection()),
            detector_buf: vec![0.0; pipeline::DETECTOR_INPUT.len()],
            landmark_buf: vec![0.0; landmark_input.len()],
            mirrored_buf: Vec::new(),
            tracked_roi: None,
            track_detection_score: 0.0,
            landmark_smoother: LandmarksSmoother::new(LANDMARK_FILTER, false),
            world_smoother: LandmarksSmoother::new(WORLD_FILTER, true),
            aux_smoother: LandmarksSmoother::new(AUX_FILTER, false),
            visibility_smoother: VisibilitySmoother::new(VISIBILITY_ALPHA),
            timing: PoseTiming::default(),
            last_roi: None,
        }
    }

    pub fn config(&self) -> &PoseConfig {
        &self.cfg
    }
    pub fn last_timing(&self) -> PoseTiming {
        self.timing
    }
    /// The ROI the landmark model ran on in the last frame.
    pub fn last_roi(&self) -> Option<NormRect> {
        self.last_roi
    }

    /// Forgets the track and the filters (next frame detects).
    pub fn reset(&mut self) {
        self.tracked_roi = None;
        self.landmark_smoother.reset();
        self.aux_smoother.reset();
        self.world_smoother.reset();
        self.visibility_smoother = VisibilitySmoother::new(VISIBILITY_ALPHA);
    }

    fn lost(&mut self) {
        // MediaPipe resets the image-landmark smoothers on a frame without landmarks; the world
        // and visibility smoothers only run on frames with landmarks and keep their state.
        self.tracked_roi = None;
        self.landmark_smoother.reset();
        self.aux_smoother.reset();
    }

    /// Runs the person detector on the whole image: the landmark ROI, or None.
    pub fn detect(&mut self, image: ImageView<'_>) -> Result<Option<(NormRect, f32)>, PoseError> {
        let pad = letterbox(image, &pipeline::DETECTOR_INPUT, &mut self.detector_buf)?;
        let out = (self.detector)(&[&self.detector_buf])
            .map_err(|source| ModelError::Inference { what: "pose detection", source })?;
        if out.len() < 2 {
            return Err(ModelError::Outputs { what: "pose detection", got: out.len(), expected: 2 }.into());
        }
        let det = pipeline::decode_person_detection(
            &out[0],
            &out[1],
            &self.anchors,
            self.cfg.min_detection_confidence,
            &pad,
        )?;
        Ok(det.map(|d| (pipeline::roi_from_detection(&d, image.width(), image.height()), d.score)))
    }

    /// One frame. `timestamp_ns` drives the smoothing filters in video mode (MediaPipe's legacy
    /// API advances 33 333 us per frame). Returns `person_present = 0` when no pose passed.
    pub fn process(&mut self, image: ImageView<'_>, timestamp_ns: u64) -> Result<PoseLandmarks, PoseError> {
        let (w, h) = (image.width(), image.height());
        let mut result = PoseLandmarks { image_width: w, image_height: h, ..PoseLandmarks::default() };
        self.timing = PoseTiming::default();
        self.last_roi = None;
        let video = self.cfg.mode == RunMode::Video;
        let t0 = Instant::now();
        let roi = match self.tracked_roi.filter(|_| video) {
            Some(r) => r,
            None => {
                self.timing.detector_ran = true;
                let found = self.detect(image);
                self.timing.detection_ms = t0.elapsed().as_secs_f64() * 1e3;
                match found? {
                    Some((roi, score)) => {
                        self.track_detection_score = score;
                        roi
                    }
                    None => {
                        self.lost();
                        return Ok(result);
                    }
                }
            }
        };
        let t1 = Instant::now();
        self.last_roi = Some(roi);
        let decoded = self.landmarks_for_roi(image, &roi);
        let decoded = match decoded {
            Ok(Some(d)) => d,
            Ok(None) => {
                self.lost();
                self.timing.landmarks_ms = t1.elapsed().as_secs_f64() * 1e3;
                return Ok(result);
            }
            Err(e) => {
                self.lost();
                return Err(e);
            }
        };
        let mut lms = decoded.landmarks;
        let mut world = decoded.world;
        if video {
            let ts = timestamp_ns as i64;
            // Object scale: side of the aux alignment rect (unfiltered, before x1.25), pixels.
            let scale_rect = pipeline::aux_alignment_rect(&lms[AUX_CENTER], &lms[AUX_SCALE], w, h);
            let object_scale = (scale_rect.width * w as f32 + scale_rect.height * h as f32) / 2.0;
            if self.cfg.smooth_landmarks {
                let mut vis: Vec<f32> = lms[..BODY_LANDMARK_COUNT].iter().map(|l| l.visibility).collect();
                self.visibility_smoother.apply(&mut vis);
                let mut px = to_pixels(&lms[..BODY_LANDMARK_COUNT], w, h);
                self.landmark_smoother.apply(&mut px, ts, object_scale);
                from_pixels(&px, &mut lms[..BODY_LANDMARK_COUNT], w, h);
                let mut metres: Vec<[f32; 3]> = world.iter().map(|l| [l.x, l.y, l.z]).collect();
                self.world_smoother.apply(&mut metres, ts, 1.0);
                for (i, (l, m)) in world.iter_mut().zip(&metres).enumerate() {
                    l.x = m[0];
                    l.y = m[1];
                    l.z = m[2];
                    l.visibility = vis[i];
                    lms[i].visibility = vis[i];
                }
            }
            let mut aux = to_pixels(&lms[AUX_CENTER..=AUX_SCALE], w, h);
            self.aux_smoother.apply(&mut aux, ts, object_scale);
            let mut aux_lms = [lms[AUX_CENTER], lms[AUX_SCALE]];
            from_pixels(&aux, &mut aux_lms, w, h);
            self.tracked_roi = Some(pipeline::roi_from_aux(&aux_lms[0], &aux_lms[1], w, h));
        }
        result.person_present = 1;
        result.detection_score = self.track_detection_score;
        for i in 0..POSE_LANDMARK_COUNT {
            result.landmarks[i] = to_sample(&lms[i]);
            result.world_landmarks_m[i] = to_sample(&world[i]);
        }
        self.timing.landmarks_ms = t1.elapsed().as_secs_f64() * 1e3;
        Ok(result)
    }

    /// Crop + landmark model(s) + decoding for one ROI (the step `process` runs after the
    /// detector or the tracker chose the ROI); None when the presence flag fails.
    pub fn landmarks_for_roi(
        &mut self,
        image: ImageView<'_>,
        roi: &NormRect,
    ) -> Result<Option<pipeline::PoseLandmarkResult>, PoseError> {
        let pad = crop_to_tensor(image, Some(roi), &self.landmark_input, &mut self.landmark_buf)?;
        let kernel = (self.cfg.heatmap_kernel > 0).then_some(self.cfg.heatmap_kernel);
        let size = self.landmark_input.width;
        let out = (self.landmark_model)(&[&self.landmark_buf])
            .map_err(|source| ModelError::Inference { what: "pose landmark", source })?;
        let mut crop = pipeline::decode_in_crop(&PoseModelOutputs::from_outputs(&out)?, size, kernel)?;
        if self.cfg.flip_average.applies(self.cfg.mode == RunMode::Video) {
            mirror_tensor(&self.landmark_buf, &self.landmark_input, &mut self.mirrored_buf);
            let out = (self.landmark_model)(&[&self.mirrored_buf])
                .map_err(|source| ModelError::Inference { what: "pose landmark (mirrored)", source })?;
            let mirrored = pipeline::decode_in_crop(&PoseModelOutputs::from_outputs(&out)?, size, kernel)?;
            crop = crop.average(&mirrored.unmirrored());
        }
        let decoded = crop.project(roi, &pad);
        // Strict: a flag equal to the threshold fails (ThresholdingCalculator).
        Ok((decoded.flag > self.cfg.min_tracking_confidence).then_some(decoded))
    }
}

fn to_pixels(lms: &[PoseLandmark], w: u32, h: u32) -> Vec<[f32; 3]> {
    lms.iter().map(|l| [l.x * w as f32, l.y * h as f32, l.z * w as f32]).collect()
}

fn from_pixels(px: &[[f32; 3]], lms: &mut [PoseLandmark], w: u32, h: u32) {
    for (l, p) in lms.iter_mut().zip(px) {
        l.x = p[0] / w as f32;
        l.y = p[1] / h as f32;
        l.z = p[2] / w as f32;
    }
}

fn to_sample(l: &PoseLandmark) -> Landmark {
    Landmark { x: l.x, y: l.y, z: l.z, visibility: l.visibility, presence: l.presence }
}
