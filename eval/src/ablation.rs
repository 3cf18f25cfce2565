//! Ablation of the improved method's ingredients: the same dataset under each variant, one
//! table row per variant (overall MAE vs truth).

use mimic_reconstruct::improved::{
    self, BodyCalibration, DepthMagnitude, DepthSign, HandLiftScale, Ingredients, PalmarCue, PartnerBound,
};
use mimic_reconstruct::ReconstructOptions;
use std::collections::HashMap;
use std::fmt::Write;

use crate::evaluate::{evaluate, Observation, Reconstructor};
use crate::manifest::ManifestRecord;
use crate::metrics::JOINTS;
use crate::summary::Summary;

/// The improved method with chosen ingredients, as a [`Reconstructor`]; with per-body T-pose
/// calibrations when given (bodies without one stay uncalibrated) and, with `manifest_focal`, each
/// record's camera focal length where the ingredients name none.
#[derive(Debug, Clone)]
pub struct ImprovedVariant {
    pub opts: ReconstructOptions,
    pub ingredients: Ingredients,
    pub calibration_by_body: HashMap<String, BodyCalibration>,
    pub manifest_focal: bool,
}

impl ImprovedVariant {
    /// The ingredients for one record: its body's calibration and its camera's focal length.
    pub fn ingredients_for(&self, record: &ManifestRecord) -> Ingredients {
        Ingredients {
            calibration: self.calibration_by_body.get(&record.body).copied().or(self.ingredients.calibration),
            focal_px: self.ingredients.focal_px.or(if self.manifest_focal { record.focal_px } else { None }),
            ..self.ingredients
        }
    }
}

impl Reconstructor for ImprovedVariant {
    fn reconstruct(
        &self,
        pose: &mimic_common::PoseLandmarks,
        hands: &mimic_common::HandLandmarks,
    ) -> mimic_common::ArmAngles {
        improved::reconstruct_with(pose, Some(hands), &self.opts, &self.ingredients)
    }

    fn reconstruct_record(
        &self,
        record: &ManifestRecord,
        pose: &mimic_common::PoseLandmarks,
        hands: &mimic_common::HandLandmarks,
    ) -> mimic_common::ArmAngles {
        improved::reconstruct_with(pose, Some(hands), &self.opts, &self.ingredients_for(record))
    }
}

/// Per-body calibration from each body's T-poses, found by the image alone: the mean of
/// [`BodyCalibration::from_t_pose`] over the body's detected records that pass
/// [`BodyCalibration::is_t_pose`] (arms straight out sideways, facing the camera); for a body seen
/// only turned, over its T-pose records nearest to facing the camera (world yaw within the most
/// frontal one's). Bodies without a T-pose, and records without a body label, stay uncalibrated.
/// Returns the calibrations and the images used.
pub fn t_pose_calibrations(
    manifest: &[ManifestRecord],
    observations: &HashMap<String, Observation>,
) -> (HashMap<String, BodyCalibration>, Vec<String>) {
    // Every body's T-pose records at any yaw: (world yaw, image, calibration).
    let mut by_body: HashMap<String, Vec<(f64, String, BodyCalibration)>> = HashMap::new();
    // A calibration is one person's: records without a body label name nobody.
    for rec in manifest.iter().filter(|r| r.body != crate::manifest::UNKNOWN) {
        let Some(Observation::Detected { pose, .. }) = observations.get(&rec.image) else { continue };
        let Some(yaw) = BodyCalibration::t_pose_world_yaw_rad(pose) else { continue };
        if let Some(c) = BodyCalibration::from_t_pose(pose) {
            by_body.entry(rec.body.clone()).or_default().push((yaw, rec.image.clone(), c));
        }
    }
    let mut out = HashMap::new();
    let mut used = Vec::new();
    for (body, cands) in by_body {
        // The frontal ones; a body seen only turned, its most frontal ones (the far shoulder of a
        // turned body is partly hidden, so a turned T-pose measures it worse).
        let nearest = cands.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
        let limit = nearest.max(improved::lift::T_POSE_MAX_WORLD_YAW_DEG.to_radians());
        let chosen: Vec<_> = cands.into_iter().filter(|c| c.0 <= limit).collect();
        if let Some(c) = BodyCalibration::mean(&chosen.iter().map(|c| c.2).collect::<Vec<_>>()) {
            out.insert(body, c);
            used.extend(chosen.into_iter().map(|c| c.1));
        }
    }
    used.sort();
    (out, used)
}

/// Per-body calibration from each body's calibration frame: the detected record with pose
/// label `pose_label` nearest to a frontal view (the person facing the camera in a T-pose, arms in
/// the image plane). Returns the calibrations and the images used.
pub fn calibrations(
    manifest: &[ManifestRecord],
    observations: &HashMap<String, Observation>,
    pose_label: &str,
) -> (HashMap<String, BodyCalibration>, Vec<String>) {
    let mut best: HashMap<String, (f64, &ManifestRecord)> = HashMap::new();
    for rec in manifest.iter().filter(|r| r.pose == pose_label) {
        if !matches!(observations.get(&rec.image), Some(Observation::Detected { .. })) {
            continue;
        }
        let view = rec.view_deg.unwrap_or(0.0).abs();
        if best.get(&rec.body).is_none_or(|(v, _)| view < *v) {
            best.insert(rec.body.clone(), (view, rec));
        }
    }
    let mut out = HashMap::new();
    let mut used = Vec::new();
    for (body, (_, rec)) in best {
        if let Some(Observation::Detected { pose, .. }) = observations.get(&rec.image) {
            if let Some(c) = BodyCalibration::from_t_pose(pose) {
                out.insert(body, c);
                used.push(rec.image.clone());
            }
        }
    }
    used.sort();
    (out, used)
}

/// The variants of the ablation: the paper, each ingredient added alone to it, the full method,
/// each ingredient removed from it; and, when a focal length is given, perspective lifting of every
/// angle.
pub fn variants(focal_px: Option<f64>) -> Vec<(String, Ingredients)> {
    let none = Ingredients::none();
    let all = Ingredients::default();
    let mut v = vec![
        ("paper (no ingredient)".to_string(), none),
        (
            "+ lifted depth only".into(),
            Ingredients { lift_depth: true, length_bound: true, depth_magnitude: DepthMagnitude::Fused, ..none },
        ),
        ("+ hand depth from hand 3D only".into(), Ingredients { hand_world_depth: true, ..none }),
        ("+ knuckle line constraint only".into(), Ingredients { knuckle_line: true, ..none }),
        ("+ frontal band only".into(), Ingredients { frontal_band_sin: all.frontal_band_sin, ..none }),
        (
            "+ continuous forearm reference only".into(),
            Ingredients { straight_blend_deg: all.straight_blend_deg, ..none },
        ),
        ("+ hand chirality check only".into(), Ingredients { hand_chirality: all.hand_chirality, ..none }),
        ("+ elbow noise-bias correction only".into(), Ingredients { elbow_noise_debias: true, ..none }),
        ("+ neutral wrist without a hand only".into(), Ingredients { neutral_unobserved_wrist: true, ..none }),
        (
            "+ anatomical depth signs (with lifted depth)".into(),
            Ingredients {
                anatomical_signs: true,
                lift_depth: true,
                length_bound: true,
                depth_magnitude: DepthMagnitude::Fused,
                ..none
            },
        ),
        ("improved (all)".into(), all),
        ("improved - lifted depth".into(), Ingredients { lift_depth: false, ..all }),
        (
            "improved, bounded lengths (symmetric, at least their projection) for every angle (session 4)".into(),
            Ingredients { length_bound: true, ..all },
        ),
        (
            "improved, depth fused linearised (previous rounds)".into(),
            Ingredients { depth_magnitude: DepthMagnitude::Fused, ..all },
        ),
        (
            "improved + image length noise in the depth fusion".into(),
            Ingredients { depth_image_length_noise: true, ..all },
        ),
        (
            "improved - pitch's own lift (pitch from the own world lengths too)".into(),
            Ingredients { pitch_partner_bound: None, ..all },
        ),
        (
            "improved, bounded lengths and the partner's image for every angle (session 2)".into(),
            Ingredients {
                length_bound: true,
                partner_image_bound: PartnerBound::Always,
                pitch_partner_bound: None,
                ..all
            },
        ),
        (
            "improved, bounded lengths, farther partner's image only for all but pitch".into(),
            Ingredients { length_bound: true, partner_image_bound: PartnerBound::FartherOnly, ..all },
        ),
        (
            "improved, bounded lengths, farther partner's image only for every angle".into(),
            Ingredients {
                length_bound: true,
                partner_image_bound: PartnerBound::FartherOnly,
                pitch_partner_bound: None,
                ..all
            },
        ),
        (
            "improved + anthropometric arm lengths (bounded lengths for every angle)".into(),
            Ingredients { anthropometric_length: true, length_bound: true, ..all },
        ),
        (
            "improved + anthropometric arm lengths for pitch only".into(),
            Ingredients { anthropometric_length: true, ..all },
        ),
        (
            "improved + anthropometric arm lengths, bounded, partner's image for no angle".into(),
            Ingredients { anthropometric_length: true, length_bound: true, pitch_partner_bound: None, ..all },
        ),
        (
            "improved + anthropometric arm lengths, bounded, partner's image for every angle".into(),
            Ingredients {
                anthropometric_length: true,
                length_bound: true,
                partner_image_bound: PartnerBound::Always,
                pitch_partner_bound: None,
                ..all
            },
        ),
        ("improved, depth from lengths only".into(), Ingredients { depth_magnitude: DepthMagnitude::Lengths, ..all }),
        (
            "improved, depth from lengths only, bounded lengths".into(),
            Ingredients { depth_magnitude: DepthMagnitude::Lengths, length_bound: true, ..all },
        ),
        (
            "improved, depth from world slope only".into(),
            Ingredients { depth_magnitude: DepthMagnitude::WorldSlope, ..all },
        ),
        ("improved, depth sign from image z".into(), Ingredients { depth_sign: DepthSign::Image, ..all }),
        ("improved - hand depth from hand 3D".into(), Ingredients { hand_world_depth: false, ..all }),
        ("improved + knuckle line constraint".into(), Ingredients { knuckle_line: true, ..all }),
        ("improved + palm shape from hand 3D".into(), Ingredients { hand_world_shape: true, ..all }),
        ("improved - hand chirality check".into(), Ingredients { hand_chirality: None, ..all }),
        (
            "improved, hand chirality from the thumb only".into(),
            Ingredients { hand_chirality: Some(PalmarCue::Thumb), ..all },
        ),
        (
            "improved, hand chirality from all five tips (no agreement needed)".into(),
            Ingredients { hand_chirality: Some(PalmarCue::AllTips), ..all },
        ),
        ("improved - frontal band".into(), Ingredients { frontal_band_sin: None, ..all }),
        ("improved - continuous forearm reference".into(), Ingredients { straight_blend_deg: None, ..all }),
        (
            "improved - elbow-uncertainty band (fixed 10-30 deg band)".into(),
            Ingredients { elbow_uncertainty_band: false, ..all },
        ),
        ("improved - neutral wrist without a hand".into(), Ingredients { neutral_unobserved_wrist: false, ..all }),
        (
            "improved + neutral forearm rotation without a hand".into(),
            Ingredients { neutral_unobserved_forearm: true, ..all },
        ),
        ("improved - anatomical depth signs".into(), Ingredients { anatomical_signs: false, ..all }),
        ("improved - generic viewpoint in the depth signs".into(), Ingredients { generic_view_signs: false, ..all }),
        (
            "improved + pose palm solution nearest neutral".into(),
            Ingredients { pose_palm_nearest_neutral: true, ..all },
        ),
        ("improved - elbow noise-bias correction".into(), Ingredients { elbow_noise_debias: false, ..all }),
        ("improved + depth noise-bias correction".into(), Ingredients { depth_noise_debias: true, ..all }),
        ("improved + pose palm mirror average".into(), Ingredients { pose_palm_mirror_average: true, ..all }),
        ("improved + hand depth in the hand's own scale".into(), Ingredients { hand_own_scale: true, ..all }),
        ("improved + hand depth lifted from its lengths".into(), Ingredients { hand_lift: true, ..all }),
        (
            "improved + hand depth lifted from its lengths, exact fusion".into(),
            Ingredients { hand_lift_exact: Some(HandLiftScale::Body), ..all },
        ),
        (
            "improved + hand depth lifted from its lengths, exact fusion, anatomical hand scale".into(),
            Ingredients { hand_lift_exact: Some(HandLiftScale::Anthropometric), ..all },
        ),
        (
            "improved + hand depth in the anatomical hand scale".into(),
            Ingredients { hand_anthropometric_scale: true, ..all },
        ),
        ("improved + roll noise-bias correction".into(), Ingredients { roll_noise_debias: true, ..all }),
    ];
    if let Some(f) = focal_px {
        v.push((
            format!("improved + perspective lifting of every angle (f = {f} px)"),
            Ingredients { focal_px: Some(f), perspective_all_angles: true, ..all },
        ));
    }
    v
}

/// Runs every variant uncalibrated, and each improved variant also with the per-body calibrations
/// when some are given (rows marked "+ T-pose calibration"; with `manifest_focal` these take each
/// record's camera focal length, which only a calibrated or all-perspective variant uses, and the
/// full method is also run calibrated without it and calibrated with the calibration's lengths);
/// returns (name, summary) in order.
pub fn run(
    manifest: &[ManifestRecord],
    mut observe: impl FnMut(&ManifestRecord) -> Observation,
    opts: &ReconstructOptions,
    variants: &[(String, Ingredients)],
    calibration_by_body: &HashMap<String, BodyCalibration>,
    manifest_focal: bool,
) -> Vec<(String, Summary)> {
    // Observe once: inference (or the landmark file) is the same for every variant.
    let observations: Vec<Observation> = manifest.iter().map(&mut observe).collect();
    let mut jobs: Vec<(String, Ingredients, HashMap<String, BodyCalibration>, bool)> =
        variants.iter().map(|(n, i)| (n.clone(), *i, HashMap::new(), manifest_focal)).collect();
    if !calibration_by_body.is_empty() {
        for (n, i) in variants.iter().filter(|(n, _)| n.starts_with("improved")) {
            jobs.push((format!("{n} + T-pose calibration"), *i, calibration_by_body.clone(), manifest_focal));
        }
        let all = Ingredients::default();
        if manifest_focal {
            jobs.push((
                "improved (all) + T-pose calibration, scaled orthographic (no focal length)".into(),
                all,
                calibration_by_body.clone(),
                false,
            ));
        }
        jobs.push((
            "improved (all) + T-pose calibration with its limb lengths".into(),
            Ingredients { calibrated_lengths: true, ..all },
            calibration_by_body.clone(),
            manifest_focal,
        ));
    }
    jobs.into_iter()
        .map(|(name, ing, cal, manifest_focal)| {
            let method = ImprovedVariant { opts: *opts, ingredients: ing, calibration_by_body: cal, manifest_focal };
            let mut i = 0;
            let outcomes = evaluate(
                manifest,
                |_| {
                    i += 1;
                    observations[i - 1].clone()
                },
                &method,
                &indicatif::ProgressBar::hidden(),
            );
            let summary = Summary::new(&name, "", "", &outcomes);
            (name, summary)
        })
        .collect()
}

/// The ablation as a markdown table (MAE vs truth, degrees).
pub fn markdown(rows: &[(String, Summary)]) -> String {
    let mut s = String::from("| variant |");
    for j in JOINTS {
        let _ = write!(s, " {} |", j.name());
    }
    s.push_str(" mean |\n|---|");
    for _ in 0..=JOINTS.len() {
        s.push_str("---:|");
    }
    s.push('\n');
    let cell = |x: Option<f64>| x.map(|v| format!("{v:.1}")).unwrap_or_else(|| "–".into());
    for (name, sum) in rows {
        let acc = &sum.overall.vs_truth;
        let _ = write!(s, "| {name} |");
        for k in 0..JOINTS.len() {
            let _ = write!(s, " {} |", cell(acc.mae_deg(k)));
        }
        let _ = writeln!(s, " {} |", cell(acc.mean_of_joints_deg()));
    }
    s
}

/// The ablation as JSON text: `[{variant, mae_vs_truth_deg, mean_mae_vs_truth_deg}]`.
pub fn json(rows: &[(String, Summary)]) -> String {
    let v: Vec<serde_json::Value> = rows
        .iter()
        .map(|(n, s)| {
            serde_json::json!({
                "variant": n,
                "mae_vs_truth_deg": s.overall.vs_truth.to_map(),
                "mean_mae_vs_truth_deg": s.overall.vs_truth.mean_of_joints_deg().map(crate::metrics::round3),
            })
        })
        .collect();
    serde_json::to_string_pretty(&v).expect("JSON values always serialise")
}
