//! The ablation's variants on the development set and on the held-out dev sequence (static and
//! video landmarks) side by side, overall MAE vs truth; `--per-pose` adds the dev set's poses,
//! `--depth` prints each arm's lifted and MediaPipe-world out-of-plane sines against the true
//! joints' (the evidence behind eval/RESULTS.md's "What limits it").
//! `cargo run -p mimic-eval --release --example probe [-- --per-pose | --depth]`.
use mimic_eval::{ablation, read_manifest, LandmarkFile};
use mimic_reconstruct::ReconstructOptions;

fn main() {
    let shared = mimic_common::config::shared_dir();
    if std::env::args().any(|a| a == "--depth") {
        use mimic_reconstruct::improved::{DepthMagnitude, DepthSign, LiftParams};
        for magnitude in [DepthMagnitude::Fused, DepthMagnitude::Lengths, DepthMagnitude::WorldSlope] {
            println!("== {magnitude:?}");
            depth_report(&LiftParams {
                sign: DepthSign::World,
                length_bound: true,
                magnitude,
                calibration: None,
                depth_noise_debias: false,
            });
        }
        return;
    }
    if std::env::args().any(|a| a == "--hands") {
        hand_report();
        return;
    }
    if std::env::args().any(|a| a == "--no-hand") {
        no_hand_report();
        return;
    }
    let sets = [
        ("dev", "data/dev/manifest.jsonl", "data/dev/mediapipe_reference.jsonl"),
        (
            "dev-sequence static",
            "data/dev-sequence/manifest.jsonl",
            "data/dev-sequence/mediapipe_reference_static.jsonl",
        ),
        ("dev-sequence video", "data/dev-sequence/manifest.jsonl", "data/dev-sequence/mediapipe_reference_video.jsonl"),
    ];
    let variants = ablation::variants(None);
    let per_pose = std::env::args().any(|a| a == "--per-pose");
    for (name, m, l) in sets {
        let manifest = read_manifest(&shared.join(m)).expect("manifest");
        let lm = LandmarkFile::read(&shared.join(l)).expect("landmarks");
        let mut rows =
            ablation::run(&manifest, |r| lm.observe(r), &ReconstructOptions::default(), &variants, &Default::default());
        if name.starts_with("dev-sequence") {
            // Consecutive frames (30 fps): the temporal sign consistency applies.
            use mimic_reconstruct::improved::Ingredients;
            for (label, ing) in [
                ("improved (all), video sign tracking", Ingredients::default()),
                (
                    "improved (all), video sign tracking - held palm",
                    Ingredients { hold_unobserved_palm: false, ..Default::default() },
                ),
                (
                    "improved - anatomical depth signs, video sign tracking",
                    Ingredients { anatomical_signs: false, ..Default::default() },
                ),
            ] {
                let m = mimic_eval::filtered::SignTrackedMethod::new(ReconstructOptions::default(), ing, 30.0);
                let out = mimic_eval::evaluate(&manifest, |r| lm.observe(r), &m, &indicatif::ProgressBar::hidden());
                rows.push((label.to_string(), mimic_eval::summary::Summary::new(label, "", "", &out)));
            }
        }
        println!("== {name}: pitch roll elbow forearm wrist (MAE vs truth, degrees)");
        for (v, s) in &rows {
            let a = &s.overall.vs_truth;
            let j: Vec<String> = (0..5).map(|k| format!("{:6.2}", a.mae_deg(k).unwrap_or(f64::NAN))).collect();
            println!("{:62} {}  mean {:5.2}", v, j.join(" "), a.mean_of_joints_deg().unwrap_or(f64::NAN));
            if per_pose && name == "dev" {
                for (p, g) in &s.per_pose {
                    let j: Vec<String> =
                        (0..5).map(|k| format!("{:5.1}", g.vs_truth.mae_deg(k).unwrap_or(f64::NAN))).collect();
                    println!("    pose {:3} {}", p, j.join(" "));
                }
            }
        }
    }
}

/// Lifted vs true out-of-plane sine (dz / L) of the upper arm and forearm, per arm of the dev set.
fn depth_report(params: &mimic_reconstruct::improved::LiftParams) {
    use mimic_eval::Observation;
    let shared = mimic_common::config::shared_dir();
    let manifest_path = shared.join("data/dev/manifest.jsonl");
    let manifest = read_manifest(&manifest_path).unwrap();
    let lm = LandmarkFile::read(&shared.join("data/dev/mediapipe_reference.jsonl")).unwrap();
    let text = std::fs::read_to_string(&manifest_path).unwrap();
    let joints: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let (mut sum, mut n) = ([0.0f64; 4], 0usize);
    for (rec, js) in manifest.iter().zip(joints.iter()) {
        let Observation::Detected { pose, .. } = lm.observe(rec) else { continue };
        let Some((lifted, _)) = mimic_reconstruct::improved::lift::lift_pose_with_sigma(&pose, params) else {
            continue;
        };
        let (w, h) = (pose.image_width as f64, pose.image_height as f64);
        let p = |i: usize| {
            let l = &lifted.landmarks[i];
            [l.x as f64 * w, l.y as f64 * h, l.z as f64 * w]
        };
        let wl = |i: usize| {
            let l = &pose.world_landmarks_m[i];
            [l.x as f64, l.y as f64, l.z as f64]
        };
        let j = &js["joints_3d_cam_m"];
        let t = |name: &str| -> [f64; 3] { std::array::from_fn(|k| j[name][k].as_f64().unwrap()) };
        let sine = |a: [f64; 3], b: [f64; 3]| {
            let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            d[2] / (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
        };
        let ts = sine(t("left_shoulder"), t("right_shoulder"));
        let th = sine(t("left_hip"), t("right_hip"));
        let mut line = format!(
            "{} SH true {ts:5.2} lift {:5.2} world {:5.2} HIP true {th:5.2} world {:5.2} ",
            rec.image,
            sine(p(11), p(12)),
            sine(wl(11), wl(12)),
            sine(wl(23), wl(24))
        );
        for (side, [s, e, wr]) in [("left", [11, 13, 15]), ("right", [12, 14, 16])] {
            let tu = sine(t(&format!("{side}_shoulder")), t(&format!("{side}_elbow")));
            let tf = sine(t(&format!("{side}_elbow")), t(&format!("{side}_wrist")));
            let (lu, lf) = (sine(p(s), p(e)), sine(p(e), p(wr)));
            let (wu, wf) = (sine(wl(s), wl(e)), sine(wl(e), wl(wr)));
            sum[0] += (lu - tu).abs();
            sum[1] += (lf - tf).abs();
            sum[2] += (wu - tu).abs();
            sum[3] += (wf - tf).abs();
            n += 1;
            line += &format!(
                "| {side} UA true {tu:5.2} lift {lu:5.2} world {wu:5.2} FA true {tf:5.2} lift {lf:5.2} world {wf:5.2} "
            );
        }
        println!("{line}");
    }
    let n = n as f64;
    println!(
        "mean |d sin|: UA lift {:.3} world {:.3}, FA lift {:.3} world {:.3}",
        sum[0] / n,
        sum[2] / n,
        sum[1] / n,
        sum[3] / n
    );
}

/// Every arm of the dev set without a matched hand: its pose, true and predicted forearm rotation
/// and wrist bend (degrees), the default method with and without the neutral-palm gating.
fn no_hand_report() {
    use mimic_eval::evaluate::{evaluate, Reference, Run};
    use mimic_reconstruct::improved::Ingredients;
    let shared = mimic_common::config::shared_dir();
    for (name, m, l) in [
        ("dev", "data/dev/manifest.jsonl", "data/dev/mediapipe_reference.jsonl"),
        ("dev-sequence video", "data/dev-sequence/manifest.jsonl", "data/dev-sequence/mediapipe_reference_video.jsonl"),
    ] {
        let manifest = read_manifest(&shared.join(m)).expect("manifest");
        let lm = LandmarkFile::read(&shared.join(l)).expect("landmarks");
        let ungated = Ingredients { neutral_unobserved_wrist: false, ..Default::default() };
        let method = ablation::ImprovedVariant {
            opts: ReconstructOptions::default(),
            ingredients: ungated,
            calibration_by_body: Default::default(),
        };
        let outcomes = evaluate(&manifest, |r| lm.observe(r), &method, &indicatif::ProgressBar::hidden());
        println!("== {name}: arms without a hand (pose arm: true / predicted forearm rot., wrist; |err|)");
        let (mut n, mut sum_pred, mut sum_neutral) = (0usize, [0.0f64; 2], [0.0f64; 2]);
        for o in outcomes.iter().filter(|o| o.detected() && !o.hand_used) {
            let e = o.errors_deg(Reference::Truth, Run::WithHands);
            let (Some(tf), Some(tw)) = (o.truth_deg[3], o.truth_deg[4]) else { continue };
            let ef = e[3].unwrap_or(f64::NAN);
            let ew = e[4].unwrap_or(f64::NAN);
            let nf = mimic_eval::metrics::angle_error_deg(mimic_common::ArmJoint::ForearmRotation, 180.0, tf);
            let nw = (tw - 180.0).abs();
            n += 1;
            sum_pred[0] += ef;
            sum_pred[1] += ew;
            sum_neutral[0] += nf;
            sum_neutral[1] += nw;
            println!(
                "{:28} {:?} truth {tf:6.1} {tw:6.1} pred {:6.1} {:6.1} err {ef:6.1} {ew:6.1} neutral err {nf:6.1} {nw:6.1}",
                o.image,
                o.arm,
                o.predicted_deg[3].unwrap_or(f64::NAN),
                o.predicted_deg[4].unwrap_or(f64::NAN)
            );
        }
        let k = n as f64;
        println!(
            "{n} arms: MAE forearm/wrist predicted {:.1} / {:.1}, neutral {:.1} / {:.1}",
            sum_pred[0] / k,
            sum_pred[1] / k,
            sum_neutral[0] / k,
            sum_neutral[1] / k
        );
    }
}

/// Every arm of the dev set with a matched hand: the hand's presence and handedness scores,
/// whether its label names the arm, and the default method's forearm rotation / wrist errors;
/// then the errors pooled by label agreement and presence.
fn hand_report() {
    use mimic_eval::evaluate::{evaluate, Reference, Run};
    use mimic_eval::Observation;
    let shared = mimic_common::config::shared_dir();
    let manifest = read_manifest(&shared.join("data/dev/manifest.jsonl")).expect("manifest");
    let lm = LandmarkFile::read(&shared.join("data/dev/mediapipe_reference.jsonl")).expect("landmarks");
    let opts = ReconstructOptions::default();
    let method = mimic_eval::ReconstructMethod(opts);
    let outcomes = evaluate(&manifest, |r| lm.observe(r), &method, &indicatif::ProgressBar::hidden());
    let mut pooled: std::collections::BTreeMap<String, (usize, f64, f64)> = Default::default();
    for (k, rec) in manifest.iter().enumerate() {
        let Observation::Detected { pose, hands } = lm.observe(rec) else { continue };
        let slots = mimic_reconstruct::prepare::match_hands(&pose, &hands, &opts);
        for arm in mimic_common::Arm::BOTH {
            let Some(slot) = slots[arm.index()] else { continue };
            let hand = &hands.hands[slot];
            let agrees =
                hand.handedness().map(|l| mimic_reconstruct::prepare::arm_of_label(l, opts.image_mirrored) == arm);
            let o = &outcomes[2 * k + arm.index()];
            let e = o.errors_deg(Reference::Truth, Run::WithHands);
            let (ef, ew) = (e[3].unwrap_or(f64::NAN), e[4].unwrap_or(f64::NAN));
            println!(
                "{:28} {:?} presence {:.2} handedness {:.2} label agrees {:?} err forearm {ef:6.1} wrist {ew:6.1}",
                rec.image, arm, hand.presence_score, hand.handedness_score, agrees
            );
            let keys = [
                format!("label agrees {agrees:?}"),
                format!("presence {}", if hand.presence_score >= 0.9 { ">= 0.9" } else { "< 0.9" }),
                format!("handedness score {}", if hand.handedness_score >= 0.9 { ">= 0.9" } else { "< 0.9" }),
            ];
            for key in keys {
                let p = pooled.entry(key).or_default();
                p.0 += 1;
                p.1 += ef;
                p.2 += ew;
            }
        }
    }
    for (key, (n, f, w)) in pooled {
        println!("{key:28} {n:3} arms: MAE forearm {:.1} wrist {:.1}", f / n as f64, w / n as f64);
    }
}
