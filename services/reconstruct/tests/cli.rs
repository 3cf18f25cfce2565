//! `mimic angles`' logic on the dev set's MediaPipe records and on hand-made ones.

use mimic_common::config::shared_dir;
use mimic_common::{Arm, ArmJoint, NicoJoint};
use mimic_nico::NicoConfig;
use mimic_reconstruct::cli::{run_angles, AnglesRequest, OutputFormat};
use mimic_reconstruct::mapping::goal_deg;
use serde_json::Value;

fn dev_records() -> std::path::PathBuf {
    shared_dir().join("data/dev/mediapipe_reference.jsonl")
}

fn run_json(req: &AnglesRequest) -> Vec<Value> {
    let mut out = Vec::new();
    run_angles(req, &mut out).unwrap();
    String::from_utf8(out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn json_lines_have_the_documented_shape() {
    let lines = run_json(&AnglesRequest { landmarks: dev_records(), ..Default::default() });
    assert_eq!(lines.len(), 66);
    let nico = NicoConfig::load_default().unwrap();
    for (i, line) in lines.iter().enumerate() {
        assert_eq!(line["frame"].as_u64(), Some(i as u64));
        for arm in ["left", "right"] {
            let a = &line[arm];
            for joint in
                ["shoulder_pitch", "shoulder_roll", "elbow_bend", "forearm_rotation", "wrist_bend", "shoulder_yaw"]
            {
                assert!(a[joint].is_f64(), "{i} {arm} {joint}: {}", a[joint]);
            }
            assert!(a["hand_used"].is_boolean());
        }
        let goals = line["goals"].as_object().unwrap();
        assert_eq!(goals.len(), 12);
        // each goal is the mapping of the printed angle (printed to 1e-4 degree)
        for joint in NicoJoint::all() {
            let g = &goals[&joint.name()];
            let cfg = nico.joint(joint).unwrap();
            let deg = g["deg"].as_f64().unwrap();
            assert_eq!(g["ticks"].as_u64(), Some(cfg.deg_to_ticks(deg) as u64));
            assert_eq!(g["fresh"].as_bool(), Some(true));
            let angle = line[joint.arm.name()][joint.joint.name()].as_f64().unwrap();
            let expect = goal_deg(cfg, angle).unwrap();
            assert!((deg - expect).abs() <= 1.0, "{} {deg} vs {expect}", joint.name());
            assert_eq!(deg.fract(), 0.0, "goals are whole degrees");
        }
    }
    // the first record is a T-pose: pitch and roll near 90/180 on both arms
    for arm in ["left", "right"] {
        let pitch = lines[0][arm]["shoulder_pitch"].as_f64().unwrap();
        let roll = lines[0][arm]["shoulder_roll"].as_f64().unwrap();
        assert!((pitch - 90.0).abs() < 15.0 && (roll - 180.0).abs() < 30.0, "{arm}: {pitch} {roll}");
    }
}

#[test]
// The paper's method, selected explicitly: the flags' effects are pinned on its formulas.
fn flags_change_the_reconstruction() {
    let base = run_json(&AnglesRequest {
        landmarks: dev_records(),
        method: Some(mimic_reconstruct::Method::Paper),
        ..Default::default()
    });
    let no_hands = run_json(&AnglesRequest {
        landmarks: dev_records(),
        method: Some(mimic_reconstruct::Method::Paper),
        no_hands: true,
        ..Default::default()
    });
    assert!(base.iter().any(|l| l["left"]["hand_used"] == Value::Bool(true)));
    assert!(no_hands
        .iter()
        .all(|l| l["left"]["hand_used"] == Value::Bool(false) && l["right"]["hand_used"] == Value::Bool(false)));
    assert_eq!(base[0]["left"]["elbow_bend"], no_hands[0]["left"]["elbow_bend"]);
    let world = run_json(&AnglesRequest {
        landmarks: dev_records(),
        method: Some(mimic_reconstruct::Method::Paper),
        world: true,
        ..Default::default()
    });
    assert_ne!(base[0]["left"]["shoulder_pitch"], world[0]["left"]["shoulder_pitch"]);
    // a mirrored reading swaps which detected arm drives which side
    let mirrored = run_json(&AnglesRequest {
        landmarks: dev_records(),
        method: Some(mimic_reconstruct::Method::Paper),
        mirrored: true,
        no_hands: true,
        ..Default::default()
    });
    let d = |a: &Value, b: &Value| (a.as_f64().unwrap() - b.as_f64().unwrap()).abs();
    assert!(d(&mirrored[5]["left"]["elbow_bend"], &no_hands[5]["right"]["elbow_bend"]) < 1e-3);
}

#[test]
fn records_without_a_person_print_nulls_and_hold_goals() {
    let dir = tempfile_dir();
    let path = dir.join("two.jsonl");
    let first = std::fs::read_to_string(dev_records()).unwrap().lines().next().unwrap().to_string();
    let empty = r#"{"frame": 1, "source": "none.jpg", "image_size": [1280, 720], "pose": null, "hands": []}"#;
    let failed = r#"{"frame": 2, "source": "bad.jpg", "error": "cannot decode"}"#;
    std::fs::write(&path, format!("{first}\n{empty}\n{failed}\n")).unwrap();
    let lines = run_json(&AnglesRequest { landmarks: path.clone(), ..Default::default() });
    assert_eq!(lines.len(), 3);
    for line in &lines[1..] {
        for arm in ["left", "right"] {
            assert!(line[arm]["elbow_bend"].is_null() && line[arm]["shoulder_yaw"].is_null());
        }
        for (name, g) in line["goals"].as_object().unwrap() {
            assert_eq!(g["fresh"], Value::Bool(false));
            assert_eq!(g["deg"], lines[0]["goals"][name]["deg"], "{name} held");
        }
    }
    let mut table = Vec::new();
    run_angles(&AnglesRequest { landmarks: path, format: OutputFormat::Table, ..Default::default() }, &mut table)
        .unwrap();
    let table = String::from_utf8(table).unwrap();
    assert!(table.contains("frame 1  none.jpg  (no person)"), "{table}");
    assert!(table.contains("l_elbow_y") && table.contains("hand_used"));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = (Arm::Left, ArmJoint::ElbowBend);
}

#[test]
fn bad_config_names_the_file_and_field() {
    let dir = tempfile_dir();
    let cfg = dir.join("reconstruct.toml");
    std::fs::write(&cfg, "method = \"paper\"\nlandmark_source = \"image\"\nimage_mirrored = false\nuse_hands = true\nhand_match_radius = -1\n").unwrap();
    let err = run_angles(
        &AnglesRequest { landmarks: dev_records(), config: Some(cfg.clone()), ..Default::default() },
        &mut Vec::new(),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("hand_match_radius") && err.contains("reconstruct.toml"), "{err}");
    let missing =
        run_angles(&AnglesRequest { landmarks: dir.join("nope.jsonl"), ..Default::default() }, &mut Vec::new())
            .unwrap_err()
            .to_string();
    assert!(missing.contains("nope.jsonl"), "{missing}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A fresh folder under the system temp dir (no tempfile dependency for two files).
fn tempfile_dir() -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "mimic-reconstruct-cli-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}
