//! The ablation's variants on the development set and on the held-out dev sequence (static and
//! video landmarks) side by side, overall MAE vs truth; `--per-pose` adds the dev set's poses,
//! `--depth` prints each arm's lifted and MediaPipe-world out-of-plane sines against the true
//! joints' (the evidence behind eval/RESULTS.md's "What limits it"); `--palm` compares every
//! hand-substituted arm's palm frame and forearm with the true joints' (where the wrist and
//! forearm-rotation errors come from; `--own-scale` / `--fingers-thumb` change the hand
//! ingredients it runs with); `--geometry` runs the hand-geometry variants instead of the ablation's;
//! `--compare` lists the dev arms whose errors differ between the default and the variant named by
//! the COMPARE environment variable (default: the second `--geometry` variant), against BASE
//! (default: the default method); ALL set lists every arm. `--pitch-floor [LANDMARKS.jsonl
//! [MANIFEST]]`: the shoulder pitch that a landmark file's 2D would give with the true joints'
//! depth (default: the dev set), under scaled
//! orthography and under perspective (what the 2D alone allows; default: MediaPipe's reference
//! landmarks; e.g. `mimic landmarks --mode static --hands-from-pose IMAGES --out L.jsonl` for ours).
//! `cargo run -p mimic-eval --release --example probe [-- --per-pose | --depth | --palm | --geometry]`.
use mimic_eval::{ablation, read_manifest, LandmarkFile, ManifestRecord};
use mimic_reconstruct::ReconstructOptions;

fn main() {
    let shared = mimic_common::config::shared_dir();
    if std::env::args().any(|a| a == "--depth") {
        use mimic_reconstruct::improved::{DepthMagnitude, Ingredients, PartnerBound};
        for (magnitude, length_bound, partner_image_bound, anthropometric_length) in [
            (DepthMagnitude::FusedExact, false, PartnerBound::Never, false),
            (DepthMagnitude::FusedExact, true, PartnerBound::Always, false),
            (DepthMagnitude::FusedExact, true, PartnerBound::Never, false),
            (DepthMagnitude::FusedExact, true, PartnerBound::Never, true),
            (DepthMagnitude::Lengths, true, PartnerBound::Always, false),
            (DepthMagnitude::WorldSlope, true, PartnerBound::Always, false),
        ] {
            println!(
                "== {magnitude:?} bounded lengths {length_bound} partner {partner_image_bound:?} anthropometric \
                 {anthropometric_length}"
            );
            depth_report(
                &Ingredients {
                    depth_magnitude: magnitude,
                    length_bound,
                    partner_image_bound,
                    anthropometric_length,
                    ..Default::default()
                }
                .lift_params(),
            );
        }
        return;
    }
    if std::env::args().any(|a| a == "--signs") {
        sign_report();
        return;
    }
    if std::env::args().any(|a| a == "--hands") {
        hand_report();
        return;
    }
    if std::env::args().any(|a| a == "--compare") {
        compare_report();
        return;
    }
    if std::env::args().any(|a| a == "--palm") {
        palm_report();
        return;
    }
    if let Some(k) = std::env::args().position(|a| a == "--pitch-floor") {
        let arg = |i: usize| std::env::args().nth(k + i).map(std::path::PathBuf::from);
        pitch_floor_report(arg(1), arg(2));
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
    let variants =
        if std::env::args().any(|a| a == "--geometry") { geometry_variants() } else { ablation::variants(None) };
    let per_pose = std::env::args().any(|a| a == "--per-pose");
    for (name, m, l) in sets {
        let manifest = read_manifest(&shared.join(m)).expect("manifest");
        let lm = LandmarkFile::read(&shared.join(l)).expect("landmarks");
        let mut rows = ablation::run(
            &manifest,
            |r| lm.observe(r),
            &ReconstructOptions::default(),
            &variants,
            &Default::default(),
            false,
        );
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
                    "improved - generic viewpoint signs, video sign tracking",
                    Ingredients { generic_view_signs: false, ..Default::default() },
                ),
                (
                    "improved - anatomical depth signs, video sign tracking",
                    Ingredients { anatomical_signs: false, ..Default::default() },
                ),
            ] {
                let variant = ablation::ImprovedVariant {
                    opts: ReconstructOptions::default(),
                    ingredients: ing,
                    calibration_by_body: Default::default(),
                    manifest_focal: false,
                };
                let m = mimic_eval::filtered::SignTrackedMethod::new(variant, 30.0);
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

/// The dev set's manifest and MediaPipe's reference landmarks for it.
fn dev_set() -> (Vec<ManifestRecord>, LandmarkFile) {
    let shared = mimic_common::config::shared_dir();
    let manifest = read_manifest(&shared.join("data/dev/manifest.jsonl")).expect("manifest");
    let lm = LandmarkFile::read(&shared.join("data/dev/mediapipe_reference.jsonl")).expect("landmarks");
    (manifest, lm)
}

/// [`dev_set`] and each manifest record as raw JSON, in the same order: the true 3D joints
/// (`joints_3d_cam_m`), which the evaluation's manifest type does not read.
fn dev_set_with_joints() -> (Vec<ManifestRecord>, LandmarkFile, Vec<serde_json::Value>) {
    let (_, lm) = dev_set();
    let (manifest, joints) = manifest_with_joints(&mimic_common::config::shared_dir().join("data/dev/manifest.jsonl"));
    (manifest, lm, joints)
}

/// A manifest's records, and each as raw JSON in the same order ([`dev_set_with_joints`]).
fn manifest_with_joints(path: &std::path::Path) -> (Vec<ManifestRecord>, Vec<serde_json::Value>) {
    let manifest = read_manifest(path).expect("manifest");
    let text = std::fs::read_to_string(path).expect("manifest");
    let joints = text.lines().map(|l| serde_json::from_str(l).expect("manifest JSON")).collect();
    (manifest, joints)
}

/// Shoulder pitch MAE on the dev set from the landmark file's 2D shoulder and elbow with the true
/// joints' depth difference: under scaled orthography (both points at the shoulder's depth, as the
/// method assumes) and under perspective (each at its true depth, the manifest's focal length).
/// The first is the floor of any depth estimate under the method's camera model.
fn pitch_floor_report(landmarks: Option<std::path::PathBuf>, manifest_path: Option<std::path::PathBuf>) {
    use mimic_eval::Observation;
    let shared = mimic_common::config::shared_dir();
    let manifest_path = manifest_path.unwrap_or_else(|| shared.join("data/dev/manifest.jsonl"));
    let (manifest, joints) = manifest_with_joints(&manifest_path);
    let lm = LandmarkFile::read(&landmarks.unwrap_or_else(|| shared.join("data/dev/mediapipe_reference.jsonl")))
        .expect("landmark file");
    let base = manifest_path.parent().map(std::path::Path::to_path_buf).unwrap_or_default();
    let pitch = |v: [f64; 3]| mimic_reconstruct::paper::shoulder_pitch(&v.into()).map(f64::to_degrees);
    let (mut ortho, mut persp, mut n) = (0.0, 0.0, 0usize);
    for (rec, js) in manifest.iter().zip(joints.iter()) {
        let Observation::Detected { pose, .. } = lm.observe_at(rec, &base.join(&rec.image)) else { continue };
        let k = &js["camera"]["K"];
        let (f, cx, cy) = (k[0][0].as_f64().unwrap(), k[0][2].as_f64().unwrap(), k[1][2].as_f64().unwrap());
        let (w, h) = (pose.image_width as f64, pose.image_height as f64);
        let j = &js["joints_3d_cam_m"];
        let t = |name: &str| -> [f64; 3] { std::array::from_fn(|i| j[name][i].as_f64().unwrap()) };
        for (side, s, e) in [("left", 11usize, 13usize), ("right", 12, 14)] {
            let Some(truth) = js["truth_deg"][side]["shoulder_pitch"].as_f64() else { continue };
            let (ts, te) = (t(&format!("{side}_shoulder")), t(&format!("{side}_elbow")));
            let (z0, dz) = (ts[2], te[2] - ts[2]);
            let px = |i: usize| [pose.landmarks[i].x as f64 * w, pose.landmarks[i].y as f64 * h];
            let (a, b) = (px(s), px(e));
            let o = [(b[0] - a[0]) * z0 / f, (b[1] - a[1]) * z0 / f, dz];
            let p = [
                ((b[0] - cx) * (z0 + dz) - (a[0] - cx) * z0) / f,
                ((b[1] - cy) * (z0 + dz) - (a[1] - cy) * z0) / f,
                dz,
            ];
            let (Some(o), Some(p)) = (pitch(o), pitch(p)) else { continue };
            ortho += (o - truth).abs();
            persp += (p - truth).abs();
            n += 1;
        }
    }
    if n == 0 {
        eprintln!("no manifest record matched the landmark file");
        return;
    }
    let n = n as f64;
    println!(
        "{} arms: shoulder pitch from the landmarks' 2D with the true depth, scaled orthographic {:.2}, perspective {:.2}",
        n,
        ortho / n,
        persp / n
    );
}

/// Lifted vs true out-of-plane sine (dz / L) of the upper arm and forearm, per arm of the dev set.
fn depth_report(params: &mimic_reconstruct::improved::LiftParams) {
    use mimic_eval::Observation;
    let (manifest, lm, joints) = dev_set_with_joints();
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
            manifest_focal: false,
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
    let (manifest, lm) = dev_set();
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

/// Every dev-set arm with a matched hand: the palm frame and forearm the default method computes
/// its wrist bend from against the true joints' (same prepared frame: our torso yaw removed, the
/// right arm mirrored), and hybrids that tell where the wrist error comes from: the true forearm
/// with our palm normal, our forearm with the true normal, our hand's 2D with the true
/// out-of-plane sines of its wrist -> index / pinky MCP vectors, and our palm mirrored in depth.
fn palm_report() {
    use mimic_eval::Observation;
    use mimic_reconstruct::geom::{unsigned_angle, Vec3};
    use mimic_reconstruct::improved::{reconstruct_detailed, Ingredients};
    let (manifest, lm, joints) = dev_set_with_joints();
    let opts = ReconstructOptions::default();
    let mut ing = Ingredients::default();
    if std::env::args().any(|a| a == "--own-scale") {
        ing.hand_own_scale = true;
    }
    if std::env::args().any(|a| a == "--fingers-thumb") {
        ing.hand_chirality = Some(mimic_reconstruct::improved::PalmarCue::FingersAndThumb);
    }
    let wrist = |f: &Vec3, n: &Vec3| unsigned_angle(n, &(-f)).map(|a| 90.0 + a.to_degrees()).unwrap_or(f64::NAN);
    let ang = |a: &Vec3, b: &Vec3| unsigned_angle(a, b).map(f64::to_degrees).unwrap_or(f64::NAN);
    let sine = |v: &Vec3| v.z / v.norm();
    let mut sums: std::collections::BTreeMap<String, (usize, [f64; 12])> = Default::default();
    println!(
        "image arm | wrist truth pred | f err n err | w(f_t,n_o) w(f_o,n_t) w(2D+true dz) w(mirror) | sin I/P/M truth -> ours | sin F truth ours"
    );
    for (rec, js) in manifest.iter().zip(joints.iter()) {
        let Observation::Detected { pose, hands } = lm.observe(rec) else { continue };
        let d = reconstruct_detailed(&pose, Some(&hands), &opts, &ing, None);
        let (s, c) = d.yaw_compensation_rad.sin_cos();
        let j = &js["joints_3d_cam_m"];
        for arm in mimic_common::Arm::BOTH {
            let Some(p) = d.points[arm.index()] else { continue };
            if p.source != mimic_common::AngleSource::HandSubstituted {
                continue;
            }
            let side = if arm == mimic_common::Arm::Left { "left" } else { "right" };
            let t = |name: &str| {
                let v = Vec3::new(
                    j[format!("{side}_{name}")][0].as_f64().unwrap(),
                    j[format!("{side}_{name}")][1].as_f64().unwrap(),
                    j[format!("{side}_{name}")][2].as_f64().unwrap(),
                );
                let r = Vec3::new(c * v.x - s * v.z, v.y, s * v.x + c * v.z);
                if arm == mimic_common::Arm::Right {
                    Vec3::new(-r.x, r.y, r.z)
                } else {
                    r
                }
            };
            let (te, tw, ti, tp, tm) = (t("elbow"), t("wrist"), t("index_mcp"), t("pinky_mcp"), t("middle_mcp"));
            let f_t = tw - te;
            let n_t = (tp - tw).cross(&(ti - tw));
            let f_o = p.forearm();
            let n_o = p.palm_normal();
            let (vi, vp) = (p.index - p.wrist, p.pinky - p.wrist);
            // Our 2D with the true out-of-plane sine of each knuckle vector.
            let with_true_dz = |v: &Vec3, truth: &Vec3| {
                let d2 = v.x.hypot(v.y);
                let st = sine(truth).clamp(-0.999, 0.999);
                Vec3::new(v.x, v.y, d2 * st / (1.0 - st * st).sqrt())
            };
            let n_h = with_true_dz(&vp, &(tp - tw)).cross(&with_true_dz(&vi, &(ti - tw)));
            let flip = |v: &Vec3| Vec3::new(v.x, v.y, -v.z);
            let n_m = flip(&vp).cross(&flip(&vi));
            // The flexion as the long axis' angle to the forearm in the plane of the normal
            // (atan2(f.n, f.d)): the same as the paper's on the forward model.
            let alt = |f: &Vec3, pts: (Vec3, Vec3, Vec3)| {
                let (w, i, p) = pts;
                let n = (p - w).cross(&(i - w)).normalize();
                let dl = 0.5 * (i + p) - w;
                let dl = (dl - n * n.dot(&dl)).normalize();
                180.0 + f.dot(&n).atan2(f.dot(&dl)).to_degrees()
            };
            let ours = (p.wrist, p.index, p.pinky);
            let d_o = 0.5 * (p.index + p.pinky) - p.wrist;
            let d_t = 0.5 * (ti + tp) - tw;
            let truth_w = rec.truth_deg[arm.index()][4].unwrap_or(f64::NAN);
            // Forearm rotation: our arm with the true palm, the true arm with our palm (true
            // directions at our lengths), the true arm and palm.
            let other = if side == "left" { "right" } else { "left" };
            let to = {
                let v = Vec3::new(
                    j[format!("{other}_shoulder")][0].as_f64().unwrap(),
                    j[format!("{other}_shoulder")][1].as_f64().unwrap(),
                    j[format!("{other}_shoulder")][2].as_f64().unwrap(),
                );
                let r = Vec3::new(c * v.x - s * v.z, v.y, s * v.x + c * v.z);
                if arm == mimic_common::Arm::Right {
                    Vec3::new(-r.x, r.y, r.z)
                } else {
                    r
                }
            };
            let ts = t("shoulder");
            let at = |v: Vec3, len: f64| v.normalize() * len;
            let rot = |q: &mimic_reconstruct::ArmPoints| {
                mimic_reconstruct::improved::arm_angles_with_elbow_band(q, &ing, d.elbow_band_deg[arm.index()])
                    .forearm_rotation
                    .map(f64::to_degrees)
            };
            let truth_r = rec.truth_deg[arm.index()][3].unwrap_or(f64::NAN);
            let circ = |x: Option<f64>| {
                x.map(|x| {
                    let d = (x - truth_r).rem_euclid(360.0);
                    d.min(360.0 - d)
                })
                .unwrap_or(f64::NAN)
            };
            let palm_scale = (p.index - p.wrist).norm() / (ti - tw).norm();
            let true_palm = mimic_reconstruct::ArmPoints {
                index: p.wrist + (ti - tw) * palm_scale,
                pinky: p.wrist + (tp - tw) * palm_scale,
                ..p
            };
            let mut true_arm = p;
            true_arm.other_shoulder = p.shoulder + at(to - ts, p.shoulder_line().norm());
            true_arm.elbow = p.shoulder + at(te - ts, p.upper_arm().norm());
            true_arm.wrist = true_arm.elbow + at(tw - te, p.forearm().norm());
            true_arm.index = true_arm.wrist + (p.index - p.wrist);
            true_arm.pinky = true_arm.wrist + (p.pinky - p.wrist);
            let mut true_both = true_arm;
            true_both.index = true_arm.wrist + (ti - tw) * palm_scale;
            true_both.pinky = true_arm.wrist + (tp - tw) * palm_scale;
            let rot_row = [circ(rot(&p)), circ(rot(&true_palm)), circ(rot(&true_arm)), circ(rot(&true_both))];
            let extra = [
                alt(&f_o, ours) - truth_w,
                alt(&f_t, ours) - truth_w,
                ang(&d_o, &d_t),
                alt(&f_t, (tw, ti, tp)) - truth_w,
            ];
            let pred = wrist(&f_o, &n_o);
            let row = [
                pred - truth_w,
                ang(&f_o, &f_t),
                ang(&n_o, &n_t),
                wrist(&f_t, &n_o) - truth_w,
                wrist(&f_o, &n_t) - truth_w,
                wrist(&f_o, &n_h) - truth_w,
                wrist(&f_o, &n_m) - truth_w,
                wrist(&f_t, &n_t) - truth_w,
            ];
            println!(
                "rot {:26} {side:5} truth {truth_r:5.0} err ours {:5.1} true palm {:5.1} true arm {:5.1} both {:5.1}",
                rec.image, rot_row[0], rot_row[1], rot_row[2], rot_row[3]
            );
            for key in ["rot all".to_string(), format!("rot pose {:>2}", rec.pose)] {
                let e = sums.entry(key).or_default();
                e.0 += 1;
                for (acc, x) in e.1.iter_mut().zip(rot_row) {
                    *acc += x;
                }
            }
            println!(
                "{:26} {side:5} | {truth_w:5.0} {pred:5.0} | alt {:6.1} {:6.1} d err {:5.1} {:4.1} | {:5.1} {:5.1} | {:6.1} {:6.1} {:6.1} {:6.1} | {:5.2}/{:5.2}/{:5.2} -> {:5.2}/{:5.2} | {:5.2} {:5.2}",
                rec.image,
                extra[0],
                extra[1],
                extra[2],
                extra[3],
                row[1],
                row[2],
                row[3],
                row[4],
                row[5],
                row[6],
                sine(&(ti - tw)),
                sine(&(tp - tw)),
                sine(&(tm - tw)),
                sine(&vi),
                sine(&vp),
                sine(&f_t),
                sine(&f_o),
            );
            for key in ["all".to_string(), format!("pose {:>2}", rec.pose)] {
                let e = sums.entry(key).or_default();
                e.0 += 1;
                // The forearm and normal angles are unsigned already; the wrist differences signed.
                for (acc, x) in e.1.iter_mut().zip(row.iter().chain(extra.iter())) {
                    *acc += x.abs();
                }
            }
        }
    }
    println!("mean |err| of wrist: pred, f angle, n angle, w(f_t,n_o), w(f_o,n_t), w(2D+true dz), w(mirror), w(truth joints), alt(f_o), alt(f_t), d angle, alt(truth)");
    for (k, (n, v)) in sums {
        let v: Vec<String> = v.iter().map(|x| format!("{:6.1}", x / n as f64)).collect();
        println!("{k:8} {n:3} {}", v.join(" "));
    }
}

/// The hand-geometry variants of issue 6's wrist work (`--geometry`), against the default.
fn geometry_variants() -> Vec<(String, mimic_reconstruct::improved::Ingredients)> {
    use mimic_reconstruct::improved::{Ingredients, PalmarCue};
    let all = Ingredients::default();
    vec![
        ("improved (all)".into(), all),
        ("chirality fingers and thumb".into(), Ingredients { hand_chirality: Some(PalmarCue::FingersAndThumb), ..all }),
        ("own scale".into(), Ingredients { hand_own_scale: true, ..all }),
        ("without the generic viewpoint signs".into(), Ingredients { generic_view_signs: false, ..all }),
        (
            "hand lift exact, body scale".into(),
            Ingredients { hand_lift_exact: Some(mimic_reconstruct::improved::HandLiftScale::Body), ..all },
        ),
        (
            "hand lift exact, hand scale".into(),
            Ingredients { hand_lift_exact: Some(mimic_reconstruct::improved::HandLiftScale::Hand), ..all },
        ),
        ("hand lift linearised (previous)".into(), Ingredients { hand_lift: true, ..all }),
        (
            "hand lift exact, anthropometric scale".into(),
            Ingredients { hand_lift_exact: Some(mimic_reconstruct::improved::HandLiftScale::Anthropometric), ..all },
        ),
        ("hand depth, anthropometric scale".into(), Ingredients { hand_anthropometric_scale: true, ..all }),
        (
            "own scale + chirality fingers and thumb".into(),
            Ingredients { hand_own_scale: true, hand_chirality: Some(PalmarCue::FingersAndThumb), ..all },
        ),
        ("own scale - chirality".into(), Ingredients { hand_own_scale: true, hand_chirality: None, ..all }),
        ("exact fusion + image length noise".into(), Ingredients { depth_image_length_noise: true, ..all }),
        (
            "bounded lengths, partner image bound for every angle (session 2)".into(),
            Ingredients {
                length_bound: true,
                partner_image_bound: mimic_reconstruct::improved::PartnerBound::Always,
                pitch_partner_bound: None,
                ..all
            },
        ),
        ("no partner image bound, pitch too".into(), Ingredients { pitch_partner_bound: None, ..all }),
        (
            "bounded lengths, partner image bound from the farther side only".into(),
            Ingredients {
                length_bound: true,
                partner_image_bound: mimic_reconstruct::improved::PartnerBound::FartherOnly,
                ..all
            },
        ),
        ("anthropometric lengths".into(), Ingredients { anthropometric_length: true, ..all }),
        (
            "linearised fusion (previous)".into(),
            Ingredients { depth_magnitude: mimic_reconstruct::improved::DepthMagnitude::Fused, ..all },
        ),
    ]
}

/// The dev set's arms whose error on some joint differs by more than 3 degrees between the first
/// two `--geometry` variants after the default (`--compare`): image, arm, errors of both.
fn compare_report() {
    use mimic_eval::evaluate::{evaluate, Reference, Run};
    let (manifest, lm) = dev_set();
    let v = geometry_variants();
    let name = std::env::var("COMPARE").unwrap_or_default();
    let b = v.iter().find(|(n, _)| *n == name).unwrap_or(&v[1]);
    let run = |ing| {
        let m = ablation::ImprovedVariant {
            opts: ReconstructOptions::default(),
            ingredients: ing,
            calibration_by_body: Default::default(),
            manifest_focal: false,
        };
        evaluate(&manifest, |r| lm.observe(r), &m, &indicatif::ProgressBar::hidden())
    };
    // BASE names the variant to compare against (default: the first, the default method).
    let base = std::env::var("BASE").unwrap_or_default();
    let a = v.iter().find(|(n, _)| *n == base).unwrap_or(&v[0]);
    let (oa, ob) = (run(a.1), run(b.1));
    println!("== {} vs {}", a.0, b.0);
    for (x, y) in oa.iter().zip(ob.iter()) {
        let (ex, ey) = (x.errors_deg(Reference::Truth, Run::WithHands), y.errors_deg(Reference::Truth, Run::WithHands));
        let f = |e: &[Option<f64>; 5]| e.map(|v| format!("{:5.1}", v.unwrap_or(f64::NAN))).join(" ");
        let all = std::env::var("ALL").is_ok();
        if all || (0..5).any(|k| (ex[k].unwrap_or(0.0) - ey[k].unwrap_or(0.0)).abs() > 3.0) {
            println!("{:26} {:?} | {} | {}", x.image, x.arm, f(&ex), f(&ey));
        }
    }
}

/// Every dev arm whose upper arm or forearm is clearly out of the image plane (|true sine| > 0.3):
/// the true, world and image-z depth signs, the elbow's and wrist's visibility, and the matched
/// hand's own out-of-plane sine of wrist -> middle MCP (hand world landmarks), as candidate cues
/// for the depth signs that world and image z get wrong together.
fn sign_report() {
    use mimic_eval::Observation;
    use mimic_reconstruct::prepare;
    let (manifest, lm, joints) = dev_set_with_joints();
    let sine = |a: [f64; 3], b: [f64; 3]| {
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        d[2] / (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    };
    let opts = ReconstructOptions::default();
    for (rec, js) in manifest.iter().zip(joints.iter()) {
        let Observation::Detected { pose, hands } = lm.observe(rec) else { continue };
        let (w, _h) = (pose.image_width as f64, pose.image_height as f64);
        let img = |i: usize| {
            let l = &pose.landmarks[i];
            [l.x as f64 * w, l.y as f64 * pose.image_height as f64, l.z as f64 * w]
        };
        let wl = |i: usize| {
            let l = &pose.world_landmarks_m[i];
            [l.x as f64, l.y as f64, l.z as f64]
        };
        let j = &js["joints_3d_cam_m"];
        let t = |name: &str| -> [f64; 3] { std::array::from_fn(|k| j[name][k].as_f64().unwrap()) };
        let slots = prepare::match_hands(&pose, &hands, &opts);
        let angles = mimic_reconstruct::improved::reconstruct_with(
            &pose,
            Some(&hands),
            &opts,
            &mimic_reconstruct::improved::Ingredients::default(),
        );
        for (arm, side, [s, e, wr]) in
            [(mimic_common::Arm::Left, "left", [11, 13, 15]), (mimic_common::Arm::Right, "right", [12, 14, 16])]
        {
            let tu = sine(t(&format!("{side}_shoulder")), t(&format!("{side}_elbow")));
            let tf = sine(t(&format!("{side}_elbow")), t(&format!("{side}_wrist")));
            let th = sine(t(&format!("{side}_wrist")), t(&format!("{side}_middle_mcp")));
            let hand = slots[arm.index()].map(|k| {
                let q = &hands.hands[k].world_landmarks_m;
                let p = |i: usize| [q[i].x as f64, q[i].y as f64, q[i].z as f64];
                let l = &hands.hands[k].landmarks;
                let pi = |i: usize| [l[i].x as f64 * w, l[i].y as f64 * pose.image_height as f64, l[i].z as f64 * w];
                (sine(p(0), p(9)), sine(pi(0), pi(9)))
            });
            if tu.abs() < 0.3 && tf.abs() < 0.3 {
                continue;
            }
            let (wu, wf) = (sine(wl(s), wl(e)), sine(wl(e), wl(wr)));
            let (iu, iff) = (sine(img(s), img(e)), sine(img(e), img(wr)));
            let flag = |tr: f64, a: f64, b: f64| {
                if tr.abs() < 0.3 {
                    "  "
                } else if tr * a < 0.0 && tr * b < 0.0 {
                    "XX"
                } else if tr * a < 0.0 || tr * b < 0.0 {
                    "x "
                } else {
                    "ok"
                }
            };
            let (hw, hi) = hand.unwrap_or((f64::NAN, f64::NAN));
            let got = angles.arm(arm);
            let err = |k: mimic_common::ArmJoint, name: &str| {
                let tr = js["truth_deg"][side][name].as_f64().unwrap_or(f64::NAN);
                got.get_rad(k)
                    .map_or(f64::NAN, |v| mimic_eval::metrics::angle_error_deg(k, (v as f64).to_degrees(), tr))
            };
            println!(
                "{:26} {side:5} UA {} t {tu:5.2} w {wu:5.2} i {iu:5.2} | FA {} t {tf:5.2} w {wf:5.2} i {iff:5.2} | vis e {:.2} w {:.2} | hand t {th:5.2} w {hw:5.2} i {hi:5.2} | err roll {:5.1} elbow {:5.1}",
                rec.image,
                flag(tu, wu, iu),
                flag(tf, wf, iff),
                pose.landmarks[e].visibility,
                pose.landmarks[wr].visibility,
                err(mimic_common::ArmJoint::ShoulderRoll, "shoulder_roll"),
                err(mimic_common::ArmJoint::ElbowBend, "elbow_bend"),
            );
        }
    }
}
