//! Ablation of the improved method's ingredients: the same dataset under each variant, one
//! table row per variant (overall MAE vs truth).

use mimic_reconstruct::improved::{Ingredients, StraightArmDepth};
use mimic_reconstruct::ReconstructOptions;
use std::collections::HashMap;
use std::fmt::Write;

use crate::evaluate::{evaluate, Observation, Reconstructor};
use crate::filtered::SignTrackedMethod;
use crate::manifest::ManifestRecord;
use crate::metrics::JOINTS;
use crate::summary::Summary;
use crate::variant::ImprovedVariant;

/// The variants of the ablation: the paper, each ingredient added alone to it (with the
/// ingredients it needs), the full method, each ingredient removed from it. `video`: the
/// ingredients that act only over a sequence too.
pub fn variants(video: bool) -> Vec<(String, Ingredients)> {
    let none = Ingredients::none();
    let all = Ingredients::default();
    let lifted = Ingredients { lift_depth: true, ..none };
    let mut v = vec![
        ("paper (no ingredient)".to_string(), none),
        ("+ lifted depth only".into(), lifted),
        (
            "+ shoulder pitch's own lift (with lifted depth)".into(),
            Ingredients { pitch_bilateral_lift: true, ..lifted },
        ),
        (
            "+ torso yaw from the world landmarks (with lifted depth)".into(),
            Ingredients { world_torso_yaw: true, ..lifted },
        ),
        ("+ hand depth from hand 3D only".into(), Ingredients { hand_world_depth: true, ..none }),
        (
            "+ pose hand points' world depth (with lifted depth)".into(),
            Ingredients { pose_hand_world_depth: true, ..lifted },
        ),
        ("+ frontal band only".into(), Ingredients { frontal_band: true, ..none }),
        ("+ continuous forearm reference only".into(), Ingredients { continuous_reference: true, ..none }),
        (
            "+ elbow-uncertainty band (with the continuous reference)".into(),
            Ingredients { continuous_reference: true, elbow_uncertainty_band: true, ..none },
        ),
        ("+ hand chirality check only".into(), Ingredients { hand_chirality: true, ..none }),
        ("+ elbow noise-bias correction only".into(), Ingredients { elbow_noise_debias: true, ..none }),
        ("+ neutral wrist without a hand only".into(), Ingredients { neutral_unobserved_wrist: true, ..none }),
        ("+ anatomical depth signs (with lifted depth)".into(), Ingredients { anatomical_signs: true, ..lifted }),
        (
            "+ straight-arm depth (with lifted depth)".into(),
            Ingredients { straight_arm_depth: StraightArmDepth::UpperArm, ..lifted },
        ),
        ("improved (all)".into(), all),
        ("improved - lifted depth".into(), Ingredients { lift_depth: false, ..all }),
        ("improved - shoulder pitch's own lift".into(), Ingredients { pitch_bilateral_lift: false, ..all }),
        ("improved - torso yaw from the world landmarks".into(), Ingredients { world_torso_yaw: false, ..all }),
        ("improved - hand depth from hand 3D".into(), Ingredients { hand_world_depth: false, ..all }),
        ("improved - pose hand points' world depth".into(), Ingredients { pose_hand_world_depth: false, ..all }),
        ("improved - hand chirality check".into(), Ingredients { hand_chirality: false, ..all }),
        ("improved - frontal band".into(), Ingredients { frontal_band: false, ..all }),
        ("improved - continuous forearm reference".into(), Ingredients { continuous_reference: false, ..all }),
        ("improved - elbow-uncertainty band".into(), Ingredients { elbow_uncertainty_band: false, ..all }),
        ("improved - elbow noise-bias correction".into(), Ingredients { elbow_noise_debias: false, ..all }),
        ("improved - neutral wrist without a hand".into(), Ingredients { neutral_unobserved_wrist: false, ..all }),
        ("improved - anatomical depth signs".into(), Ingredients { anatomical_signs: false, ..all }),
        ("improved - generic viewpoint in the depth signs".into(), Ingredients { generic_view_signs: false, ..all }),
        ("improved - straight-arm depth".into(), Ingredients { straight_arm_depth: StraightArmDepth::Off, ..all }),
        (
            "improved, straight-arm depth for both limbs".into(),
            Ingredients { straight_arm_depth: StraightArmDepth::BothLimbs, ..all },
        ),
    ];
    if video {
        v.push(("improved - temporal depth-sign consistency".into(), Ingredients { temporal_signs: false, ..all }));
        v.push(("improved - held palm of a lost hand".into(), Ingredients { hold_unobserved_palm: false, ..all }));
    }
    v
}

/// How the ablation runs each variant: the evaluation's calibrations and focal length, and for a
/// sequence the frame rate of the temporal tracking (`None`: every record on its own).
#[derive(Debug, Clone)]
pub struct AblationSetup {
    pub opts: ReconstructOptions,
    pub calibration_by_body: HashMap<String, mimic_reconstruct::improved::BodyCalibration>,
    pub manifest_focal: bool,
    pub focal_px: Option<f64>,
    pub track_signs_fps: Option<f64>,
}

/// Runs every variant under `setup` (the ingredient-free one, the paper's method, uncalibrated), and
/// the full method also without the calibration and without the focal length where the setup has
/// them; returns (name, summary) in order.
/// `observations[i]` is `manifest[i]`'s.
pub fn run(
    manifest: &[ManifestRecord],
    observations: &[Observation],
    variants: &[(String, Ingredients)],
    setup: &AblationSetup,
) -> Vec<(String, Summary)> {
    let variant = |ing: Ingredients, cal: bool, manifest_focal: bool| ImprovedVariant {
        opts: setup.opts,
        ingredients: Ingredients { focal_px: setup.focal_px, ..ing },
        calibration_by_body: if cal { setup.calibration_by_body.clone() } else { HashMap::new() },
        manifest_focal,
    };
    // The ingredient-free row is the paper's method exactly: no calibration either.
    let mut jobs: Vec<(String, ImprovedVariant)> = variants
        .iter()
        .map(|(n, i)| (n.clone(), variant(*i, *i != Ingredients::none(), setup.manifest_focal)))
        .collect();
    let all = Ingredients::default();
    if !setup.calibration_by_body.is_empty() {
        jobs.push(("improved (all) without the T-pose calibration".into(), variant(all, false, setup.manifest_focal)));
        if setup.manifest_focal || setup.focal_px.is_some() {
            let mut v = variant(all, true, false);
            v.ingredients.focal_px = None;
            jobs.push(("improved (all), scaled orthographic (no focal length)".into(), v));
        }
    }
    jobs.into_iter()
        .map(|(name, method)| {
            let outcomes = match setup.track_signs_fps {
                Some(fps) => evaluate(manifest, observations, &SignTrackedMethod::new(method, fps)),
                None => evaluate(manifest, observations, &method as &dyn Reconstructor),
            };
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
