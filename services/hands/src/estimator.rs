//! `HandEstimator`: MediaPipe's legacy Hands graph as a stateful object.

use std::time::Instant;

use mimic_common::samples::{Hand, HandLandmarks, Handedness, Landmark, PoseLandmarks, HAND_LANDMARK_COUNT, MAX_HANDS};
use mimic_common::Arm;
use mimic_vision::image_ops::{
    crop_to_tensor, letterbox, mirror_tensor, rect_iou, ImageError, ImageView, NormRect, TensorSpec,
};
use mimic_vision::ssd::{generate_anchors, Anchor, AnchorOptions};
use mimic_vision::stage::ModelError;

use crate::config::{HandsConfig, RunMode};
use crate::from_pose;
use crate::landmark_worker::LandmarkWorker;
use crate::pipeline::{self, DecodeError, HandLandmarkResult};

pub use mimic_vision::stage::ModelRunner;

#[derive(Debug, thiserror::Error)]
pub enum HandsError {
    /// Loading or running one of the models.
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Decode(#[from] DecodeError),
    #[error(transparent)]
    Image(#[from] ImageError),
    /// The landmark worker thread (`landmark_workers = 2`) could not start.
    #[error("hand landmark worker: cannot start the landmark thread: {source}")]
    WorkerStart { source: std::io::Error },
    /// The landmark worker thread has stopped, or holds the input buffer.
    #[error("hand landmark worker: {message}")]
    Worker { message: String },
}

/// One hand of a frame, in MediaPipe's output order.
#[derive(Debug, Clone, PartialEq)]
pub struct HandResult {
    pub decoded: HandLandmarkResult,
    /// The ROI the landmark model ran on.
    pub roi: NormRect,
}

impl HandResult {
    /// MediaPipe's label (mirrored-image convention, see `mimic_common::Hand::handedness`).
    pub fn handedness(&self) -> Handedness {
        if self.decoded.is_left() {
            Handedness::Left
        } else {
            Handedness::Right
        }
    }

    pub fn to_sample(&self) -> Hand {
        let mut h = Hand {
            present: 1,
            handedness: self.handedness() as u8,
            handedness_score: self.decoded.handedness_score(),
            presence_score: self.decoded.flag,
            ..Hand::default()
        };
        for i in 0..HAND_LANDMARK_COUNT {
            let [x, y, z] = self.decoded.landmarks[i];
            h.landmarks[i] = Landmark::new(x, y, z);
            let [x, y, z] = self.decoded.world[i];
            h.world_landmarks_m[i] = Landmark::new(x, y, z);
        }
        h
    }
}

/// A hand found from the pose ([`HandEstimator::hands_from_pose`]), with Holistic's ROIs.
#[derive(Debug, Clone, PartialEq)]
pub struct HandFromPose {
    /// The pose side it was derived from (the pose's left = landmarks 15/17/19).
    pub arm: Arm,
    /// `HandLandmarksFromPoseToRecropRoi`: the ROI the re-crop model searched.
    pub roi_from_pose: NormRect,
    /// The hand: `roi` is the re-crop ROI the landmark model ran on.
    pub hand: HandResult,
}

/// Whether one of `hands` is the hand `candidate` found: the ROIs from their landmarks (what
/// each would track next) overlap by IoU > 0.5, MediaPipe's association threshold.
fn same_hand_found<'a>(
    hands: impl IntoIterator<Item = &'a HandResult>,
    candidate: &HandLandmarkResult,
    image: ImageView<'_>,
) -> bool {
    let (w, h) = (image.width(), image.height());
    let roi = pipeline::roi_from_landmarks(&candidate.landmarks, w, h);
    hands.into_iter().any(|x| {
        rect_iou(&pipeline::roi_from_landmarks(&x.decoded.landmarks, w, h), &roi) > pipeline::ASSOCIATION_IOU_THRESHOLD
    })
}

/// Wall-clock time of the last `process` call's stages, in milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HandsTiming {
    /// Letterbox + palm detector + decoding (0 when tracking skipped it).
    pub palm_ms: f64,
    /// Crops + landmark model runs + decoding, all hands.
    pub landmarks_ms: f64,
    pub palm_detector_ran: bool,
    pub rois: usize,
    /// ROIs the landmark worker ran (`landmark_workers = 2`; a job it had not started when the
    /// caller finished its own ROI is run by the caller instead).
    pub worker_rois: usize,
}

pub struct HandEstimator {
    cfg: HandsConfig,
    palm_model: ModelRunner,
    landmark_model: ModelRunner,
    landmark_input: TensorSpec,
    anchors: Vec<Anchor>,
    /// Holistic's `hand_recrop` (hands from the pose); `None`: not loaded.
    recrop_model: Option<ModelRunner>,
    recrop_buf: Vec<f32>,
    palm_buf: Vec<f32>,
    landmark_buf: Vec<f32>,
    /// The mirrored crop of the flip average.
    mirrored_buf: Vec<f32>,
    /// `landmark_workers = 2`: the thread running a frame's second ROI (its own session of the
    /// landmark model); `None`: every ROI on the caller's thread. Dropped (the estimator goes on
    /// sequentially) after it died.
    worker: Option<LandmarkWorker>,
    /// Video mode: next-frame ROIs from this frame's landmarks.
    tracked: Vec<NormRect>,
    /// Video mode: ROIs from the pose for the next frame ([`Self::seed_from_pose`]); unconfirmed,
    /// so they do not stop palm detection and yield to an overlapping palm or tracked ROI.
    seeded: Vec<NormRect>,
    /// Every ROI of the last frame with its presence flag, rejected ones included.
    roi_flags: Vec<(NormRect, f32)>,
    timing: HandsTiming,
}

impl HandEstimator {
    /// Loads the configured models (and `hand_recrop` when `from_pose.enabled`).
    /// With `landmark_workers` 2 (or `"auto"` resolving to 2 on this machine), a second session
    /// of the landmark model on a worker thread, unless the flip average applies.
    pub fn new(cfg: &HandsConfig) -> Result<Self, HandsError> {
        let (palm, landmarks, side) = crate::models::load(cfg)?;
        let mut est = Self::with_models(cfg, palm, landmarks, side);
        if cfg.landmark_workers.resolve() >= 2 && !est.flip_average() {
            est = est.with_landmark_worker(crate::models::load_landmark(cfg)?)?;
        }
        Ok(if cfg.from_pose.enabled { est.with_recrop_model(crate::models::load_recrop(cfg)?) } else { est })
    }

    /// Runs every second ROI of a frame on a worker thread owning `landmark_model`, a second
    /// runner of the same landmark model (it must give the same outputs as the estimator's own:
    /// results are used in ROI order as if computed on one thread). Where the flip average
    /// applies, both passes of a ROI run on this thread and the runner is dropped unused.
    pub fn with_landmark_worker(mut self, landmark_model: ModelRunner) -> Result<Self, HandsError> {
        if !self.flip_average() {
            self.worker = Some(LandmarkWorker::spawn(landmark_model, self.landmark_input.len())?);
        }
        Ok(self)
    }

    /// Threads running the landmark model for a frame: 2 with a live worker, else 1.
    pub fn landmark_threads(&self) -> usize {
        1 + self.worker.is_some() as usize
    }

    /// Whether the landmark model also runs on each crop's mirror image
    /// ([`mimic_vision::image_ops::FlipAverage`]).
    fn flip_average(&self) -> bool {
        self.cfg.flip_average.applies(self.cfg.mode == RunMode::Video)
    }

    /// Adds the `hand_recrop` model runner (1x256x256x3 in, 4 floats out) for
    /// [`Self::hands_from_pose`].
    pub fn with_recrop_model(mut self, recrop_model: ModelRunner) -> Self {
        self.recrop_model = Some(recrop_model);
        self.recrop_buf = vec![0.0; from_pose::RECROP_INPUT.len()];
        self
    }

    /// With explicit model runners; `landmark_input_size` is the landmark model's input side
    /// (224 for MediaPipe's hand landmark models).
    pub fn with_models(
        cfg: &HandsConfig,
        palm_model: ModelRunner,
        landmark_model: ModelRunner,
        landmark_input_size: u32,
    ) -> Self {
        let landmark_input =
            TensorSpec { width: landmark_input_size, height: landmark_input_size, ..pipeline::LANDMARK_INPUT };
        Self {
            cfg: cfg.clone(),
            palm_model,
            landmark_model,
            landmark_input,
            anchors: generate_anchors(&AnchorOptions::palm_detection()),
            recrop_model: None,
            recrop_buf: Vec::new(),
            palm_buf: vec![0.0; pipeline::PALM_INPUT.len()],
            landmark_buf: vec![0.0; landmark_input.len()],
            mirrored_buf: Vec::new(),
            worker: None,
            tracked: Vec::new(),
            seeded: Vec::new(),
            roi_flags: Vec::new(),
            timing: HandsTiming::default(),
        }
    }

    pub fn config(&self) -> &HandsConfig {
        &self.cfg
    }
    pub fn last_timing(&self) -> HandsTiming {
        self.timing
    }
    pub fn reset(&mut self) {
        self.tracked.clear();
        self.seeded.clear();
    }
    /// Video mode: the ROIs the next frame will track (from this frame's landmarks).
    pub fn tracked_rois(&self) -> &[NormRect] {
        &self.tracked
    }
    /// Video mode: replaces the ROIs the next frame tracks, e.g. to re-synchronise on another
    /// tracker's state (the equivalence test steps frame by frame from MediaPipe's landmarks).
    pub fn set_tracked_rois(&mut self, rois: &[NormRect]) {
        self.tracked = rois.to_vec();
    }
    /// Every ROI the landmark model ran on in the last frame, with its presence flag (hands
    /// below `min_tracking_confidence` included), in MediaPipe's order.
    pub fn last_roi_flags(&self) -> &[(NormRect, f32)] {
        &self.roi_flags
    }

    /// Palm detection on the whole image: hand ROIs, best first, at most `max_num_hands`.
    pub fn detect_palms(&mut self, image: ImageView<'_>) -> Result<Vec<NormRect>, HandsError> {
        let pad = letterbox(image, &pipeline::PALM_INPUT, &mut self.palm_buf)?;
        let out = (self.palm_model)(&[&self.palm_buf])
            .map_err(|source| ModelError::Inference { what: "palm detection", source })?;
        if out.len() < 2 {
            return Err(ModelError::Outputs { what: "palm detection", got: out.len(), expected: 2 }.into());
        }
        let palms = pipeline::decode_palms(
            &out[0],
            &out[1],
            &self.anchors,
            self.cfg.min_detection_confidence,
            &pad,
            self.cfg.max_num_hands,
        )?;
        Ok(palms.iter().map(|d| pipeline::roi_from_palm(d, image.width(), image.height())).collect())
    }

    /// The landmark model on one ROI (crop, model, decoding), whatever its presence flag: the
    /// step `process_all` runs per ROI, exposed to trace decisions against MediaPipe's ROIs.
    pub fn landmarks_in_roi(&mut self, image: ImageView<'_>, roi: &NormRect) -> Result<HandLandmarkResult, HandsError> {
        let pad = crop_to_tensor(image, Some(roi), &self.landmark_input, &mut self.landmark_buf)?;
        let mut out = (self.landmark_model)(&[&self.landmark_buf])
            .map_err(|source| ModelError::Inference { what: "hand landmark", source })?;
        if self.flip_average() {
            mirror_tensor(&self.landmark_buf, &self.landmark_input, &mut self.mirrored_buf);
            let mirrored = (self.landmark_model)(&[&self.mirrored_buf])
                .map_err(|source| ModelError::Inference { what: "hand landmark (mirrored)", source })?;
            out = pipeline::average_outputs(&out, &pipeline::unmirror_outputs(&mirrored, self.landmark_input.width));
        }
        Ok(pipeline::decode_hand_landmarks(&out, self.landmark_input.width, roi, &pad)?)
    }

    /// [`Self::landmarks_in_roi`] on each of `rois`, results in their order. With a worker the
    /// ROIs go in pairs: the worker runs the second's model while this thread runs the first.
    /// The first error in ROI order is returned, as one thread would have.
    pub fn landmarks_in_rois(
        &mut self,
        image: ImageView<'_>,
        rois: &[NormRect],
    ) -> Result<Vec<HandLandmarkResult>, HandsError> {
        let mut out = Vec::with_capacity(rois.len());
        let mut rest = rois;
        while !rest.is_empty() {
            match (rest, self.worker.take()) {
                ([a, b, ..], Some(mut worker)) => {
                    let (ra, rb) = self.landmarks_pair(image, a, b, &mut worker);
                    // A worker that stopped is reported once; later frames run on this thread.
                    if !matches!(rb, Err(HandsError::Worker { .. })) {
                        self.worker = Some(worker);
                    }
                    out.push(ra?);
                    out.push(rb?);
                    rest = &rest[2..];
                }
                (_, worker) => {
                    self.worker = worker;
                    out.push(self.landmarks_in_roi(image, &rest[0])?);
                    rest = &rest[1..];
                }
            }
        }
        Ok(out)
    }

    /// `a` on this thread, `b` on `worker` at the same time. Always waits for a submitted job,
    /// so the worker's next answer belongs to the next job.
    fn landmarks_pair(
        &mut self,
        image: ImageView<'_>,
        a: &NormRect,
        b: &NormRect,
        worker: &mut LandmarkWorker,
    ) -> (Result<HandLandmarkResult, HandsError>, Result<HandLandmarkResult, HandsError>) {
        let Some(buf) = worker.input_buffer() else {
            let e = HandsError::Worker { message: "no input buffer (a job still in flight)".into() };
            return (self.landmarks_in_roi(image, a), Err(e));
        };
        let pad_b = match crop_to_tensor(image, Some(b), &self.landmark_input, buf) {
            Ok(pad) => pad,
            Err(e) => return (self.landmarks_in_roi(image, a), Err(e.into())),
        };
        if let Err(e) = worker.submit() {
            return (self.landmarks_in_roi(image, a), Err(e));
        }
        let ra = self.landmarks_in_roi(image, a);
        // Not started yet (no core was free for the worker): run it here rather than wait for it.
        let out_b = match worker.take_back() {
            Some(input) => {
                let out = (self.landmark_model)(&[&input])
                    .map_err(|source| HandsError::from(ModelError::Inference { what: "hand landmark", source }));
                worker.give_back(input);
                out
            }
            None => {
                self.timing.worker_rois += 1;
                worker.collect()
            }
        };
        let rb = out_b.and_then(|out| Ok(pipeline::decode_hand_landmarks(&out, self.landmark_input.width, b, &pad_b)?));
        (ra, rb)
    }

    /// One frame: every hand that passed the presence flag, in MediaPipe's order (palm-derived
    /// ROIs first, then tracked ones). Like MediaPipe's legacy graph this can hold more than
    /// `max_num_hands` hands in video mode (a new palm next to a tracked hand).
    pub fn process_all(&mut self, image: ImageView<'_>) -> Result<Vec<HandResult>, HandsError> {
        self.timing = HandsTiming::default();
        let video = self.cfg.mode == RunMode::Video;
        let previous = if video { std::mem::take(&mut self.tracked) } else { Vec::new() };
        let seeded = if video { std::mem::take(&mut self.seeded) } else { Vec::new() };
        let t0 = Instant::now();
        let palms = if previous.len() < self.cfg.max_num_hands {
            self.timing.palm_detector_ran = true;
            let p = self.detect_palms(image)?;
            self.timing.palm_ms = t0.elapsed().as_secs_f64() * 1e3;
            p
        } else {
            Vec::new()
        };
        let t1 = Instant::now();
        let rois = pipeline::associate(&[&palms, &previous], pipeline::ASSOCIATION_IOU_THRESHOLD);
        self.timing.rois = rois.len();
        self.roi_flags.clear();
        // ROIs seeded from the pose (none without hands from the pose: then this is MediaPipe's
        // legacy graph exactly) come after, only where no palm or tracked ROI overlaps them; the
        // landmark model runs on all of them at once (in parallel with a worker), the decisions
        // below take the results in order as one thread would have.
        let seeded: Vec<NormRect> = seeded
            .into_iter()
            .filter(|s| !rois.iter().any(|r| rect_iou(r, s) > pipeline::ASSOCIATION_IOU_THRESHOLD))
            .collect();
        let all: Vec<NormRect> = rois.iter().chain(&seeded).copied().collect();
        let mut decoded_all = self.landmarks_in_rois(image, &all)?.into_iter();
        let mut hands = Vec::with_capacity(rois.len());
        for (roi, decoded) in rois.iter().zip(decoded_all.by_ref()) {
            self.roi_flags.push((*roi, decoded.flag));
            if decoded.flag > self.cfg.min_tracking_confidence {
                if video {
                    self.tracked.push(pipeline::roi_from_landmarks(&decoded.landmarks, image.width(), image.height()));
                }
                hands.push(HandResult { decoded, roi: *roi });
            }
        }
        // A seeded ROI's hand is kept only if not found already: it never displaces a legacy hand.
        for (roi, decoded) in seeded.into_iter().zip(decoded_all) {
            self.timing.rois += 1;
            self.roi_flags.push((roi, decoded.flag));
            if decoded.flag > self.cfg.min_tracking_confidence && !same_hand_found(&hands, &decoded, image) {
                self.tracked.push(pipeline::roi_from_landmarks(&decoded.landmarks, image.width(), image.height()));
                hands.push(HandResult { decoded, roi });
            }
        }
        self.timing.landmarks_ms = t1.elapsed().as_secs_f64() * 1e3;
        Ok(hands)
    }

    /// `HandRecropByRoiCpu`: the refined hand ROI within `roi` (a ROI from the pose).
    pub fn recrop_roi(&mut self, image: ImageView<'_>, roi: &NormRect) -> Result<NormRect, HandsError> {
        let Some(model) = self.recrop_model.as_mut() else {
            return Err(ModelError::NotLoaded { what: "hand re-crop" }.into());
        };
        let pad = crop_to_tensor(image, Some(roi), &from_pose::RECROP_INPUT, &mut self.recrop_buf)?;
        let out =
            model(&[&self.recrop_buf]).map_err(|source| ModelError::Inference { what: "hand re-crop", source })?;
        let first = out.first().map(Vec::as_slice).unwrap_or(&[]);
        Ok(from_pose::decode_recrop(first, roi, &pad, image.width(), image.height())?)
    }

    /// Hands from the pose, as MediaPipe Holistic finds them: for each side whose pose wrist is
    /// visible, the ROI from the pose's wrist, pinky and index, refined by `hand_recrop`, then
    /// the landmark model there, kept when its presence flag passes `min_tracking_confidence`
    /// (Holistic's `HandLandmarkCpu` threshold, 0.5 as legacy Hands'). A side is skipped where
    /// one of `existing` (this frame's palm-path hands) is the same hand: its ROI overlaps the
    /// re-crop ROI, or the ROIs from the two hands' landmarks overlap, by IoU > 0.5
    /// (`AssociationNormRectCalculator`'s threshold).
    pub fn hands_from_pose(
        &mut self,
        image: ImageView<'_>,
        pose: &PoseLandmarks,
        existing: &[HandResult],
    ) -> Result<Vec<HandFromPose>, HandsError> {
        // The re-crop ROIs of both sides first, then the landmark model on them at once (in
        // parallel with a worker); the decisions take the results in side order.
        let mut sides: Vec<(Arm, NormRect, NormRect)> = Vec::with_capacity(2);
        for arm in Arm::BOTH {
            let Some(palm) = from_pose::pose_palm(pose, arm) else { continue };
            let roi_from_pose = from_pose::roi_from_pose(&palm, image.width(), image.height());
            let roi = self.recrop_roi(image, &roi_from_pose)?;
            if existing.iter().any(|h| rect_iou(&h.roi, &roi) > pipeline::ASSOCIATION_IOU_THRESHOLD) {
                continue;
            }
            sides.push((arm, roi_from_pose, roi));
        }
        let rois: Vec<NormRect> = sides.iter().map(|s| s.2).collect();
        let decoded_all = self.landmarks_in_rois(image, &rois)?;
        let mut out: Vec<HandFromPose> = Vec::new();
        for ((arm, roi_from_pose, roi), decoded) in sides.into_iter().zip(decoded_all) {
            let found = existing.iter().chain(out.iter().map(|h| &h.hand));
            if decoded.flag > self.cfg.min_tracking_confidence && !same_hand_found(found, &decoded, image) {
                out.push(HandFromPose { arm, roi_from_pose, hand: HandResult { decoded, roi } });
            }
        }
        Ok(out)
    }

    /// Video mode: for each pose side that no tracked hand covers (IoU > 0.5), Holistic's
    /// re-crop ROI from this frame's pose is tried on the next frame: the landmark model runs
    /// there and, if the hand is present, it is tracked from then on. Seeded ROIs are not
    /// tracked hands: palm detection still runs while fewer than `max_num_hands` hands are
    /// tracked, and a palm or tracked ROI overlapping a seeded one replaces it. Returns how many
    /// ROIs were seeded; none when `max_num_hands` hands are tracked already.
    pub fn seed_from_pose(&mut self, image: ImageView<'_>, pose: &PoseLandmarks) -> Result<usize, HandsError> {
        let mut added = 0;
        for arm in Arm::BOTH {
            if self.tracked.len() + self.seeded.len() >= self.cfg.max_num_hands {
                break;
            }
            let Some(palm) = from_pose::pose_palm(pose, arm) else { continue };
            let roi = self.recrop_roi(image, &from_pose::roi_from_pose(&palm, image.width(), image.height()))?;
            let covered = |rs: &[NormRect]| rs.iter().any(|t| rect_iou(t, &roi) > pipeline::ASSOCIATION_IOU_THRESHOLD);
            if !covered(&self.tracked) && !covered(&self.seeded) {
                self.seeded.push(roi);
                added += 1;
            }
        }
        Ok(added)
    }

    /// Video mode: the ROIs [`Self::seed_from_pose`] seeded for the next frame.
    pub fn seeded_rois(&self) -> &[NormRect] {
        &self.seeded
    }

    /// Adds to `hands` (this frame's palm-path hands) the [`Self::hands_from_pose`] of `pose`,
    /// the same frame's pose; in video mode they are tracked from the next frame on, like
    /// Holistic, which takes a hand's ROI from the pose whenever tracking has none. Needs the
    /// re-crop model (`from_pose.enabled` at construction). Returns how many were added; none,
    /// without running a model, when `hands` already holds `max_num_hands` (as the service).
    pub fn add_hands_from_pose(
        &mut self,
        image: ImageView<'_>,
        pose: &PoseLandmarks,
        hands: &mut Vec<HandResult>,
    ) -> Result<usize, HandsError> {
        if hands.len() >= self.cfg.max_num_hands {
            return Ok(0);
        }
        let found = self.hands_from_pose(image, pose, hands)?;
        let n = found.len();
        for h in found {
            if self.cfg.mode == RunMode::Video {
                self.tracked.push(pipeline::roi_from_landmarks(
                    &h.hand.decoded.landmarks,
                    image.width(),
                    image.height(),
                ));
            }
            hands.push(h.hand);
        }
        Ok(n)
    }

    /// One frame with hands from the pose: the palm path's hands, then, when they are fewer than
    /// `max_num_hands` (as the service does), those [`Self::add_hands_from_pose`] finds for sides
    /// they do not cover (when `from_pose.enabled` and the re-crop model is loaded), as the
    /// fixed-layout sample (first [`MAX_HANDS`]).
    pub fn process_with_pose(
        &mut self,
        image: ImageView<'_>,
        pose: &PoseLandmarks,
    ) -> Result<HandLandmarks, HandsError> {
        let mut hands = self.process_all(image)?;
        if self.cfg.from_pose.enabled && self.recrop_model.is_some() {
            self.add_hands_from_pose(image, pose, &mut hands)?;
        }
        Ok(Self::sample(&hands, image.width(), image.height()))
    }

    /// The fixed-layout sample of a frame's hands (the first [`MAX_HANDS`], in order).
    pub fn sample(hands: &[HandResult], image_width: u32, image_height: u32) -> HandLandmarks {
        let mut out = HandLandmarks { image_width, image_height, ..HandLandmarks::default() };
        for (slot, h) in out.hands.iter_mut().zip(hands.iter().take(MAX_HANDS)) {
            *slot = h.to_sample();
        }
        out.hand_count = hands.len().min(MAX_HANDS) as u32;
        out
    }

    /// One frame as the fixed-layout sample (the first [`MAX_HANDS`] hands). `_timestamp_ns` is
    /// accepted for symmetry with pose: legacy Hands has no time-dependent filter.
    pub fn process(&mut self, image: ImageView<'_>, _timestamp_ns: u64) -> Result<HandLandmarks, HandsError> {
        let hands = self.process_all(image)?;
        Ok(Self::sample(&hands, image.width(), image.height()))
    }
}
