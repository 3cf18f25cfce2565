//! `mimic models calibrate`, the real command: a few frames of the bundled sample through the
//! pose and hands stages, then loadable ranges for both landmark models.

use std::path::PathBuf;
use std::process::{Command, Output};

use mimic_tests::{bin_dir, repo_root};

fn calibrate(inputs: &[PathBuf], out_dir: &std::path::Path, extra: &[&str]) -> Output {
    Command::new(bin_dir().join("mimic"))
        .args(["models", "calibrate"])
        .args(inputs)
        .arg("--out-dir")
        .arg(out_dir)
        .args(extra)
        .current_dir(repo_root())
        .output()
        .expect("running mimic models calibrate")
}

#[test]
fn calibrate_writes_ranges_for_both_landmark_models_and_skips_when_they_are_up_to_date() {
    let out = tempfile::tempdir().unwrap();
    let frames: Vec<PathBuf> =
        [0, 20, 40].iter().map(|i| repo_root().join(format!("samples/gesture/frame_{i:03}.jpg"))).collect();
    let o = calibrate(&frames, out.path(), &[]);
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("hand_landmark_full.tflite:") && stdout.contains("pose_landmark_full.tflite:"), "{stdout}");
    let files: Vec<PathBuf> = std::fs::read_dir(out.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    assert_eq!(files.len(), 2, "{files:?}");
    for f in &files {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(f).unwrap()).unwrap();
        // Static mode (with the flip average) and video mode over 3 frames: at least 3 crops each.
        assert!(v["samples"].as_u64().unwrap() >= 3, "{f:?}: {}", v["samples"]);
        let ranges = v["ranges"].as_object().unwrap();
        assert!(ranges.len() > 40, "{f:?}: {} ranges", ranges.len());
        assert!(ranges.values().all(|r| r["min"].as_f64().unwrap() <= r["max"].as_f64().unwrap()));
        assert!(v["source"].as_str().unwrap().contains("3 files"), "{}", v["source"]);
    }
    let again = calibrate(&frames, out.path(), &["--if-missing"]);
    assert!(again.status.success());
    assert!(String::from_utf8_lossy(&again.stdout).contains("up to date"));

    // Nothing usable to calibrate on: an error, no file.
    let empty = tempfile::tempdir().unwrap();
    let o = calibrate(&[repo_root().join("samples/README.md")], empty.path(), &[]);
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("none of the 1 inputs could be read") && stderr.contains("README.md"), "{stderr}");
    assert_eq!(std::fs::read_dir(empty.path()).unwrap().count(), 0);
}
