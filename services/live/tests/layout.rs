//! config/foxglove-layout.json names only what the viewer serves: every topic it shows is a live
//! channel, and every plotted JSON field exists in that channel's messages.

use std::collections::BTreeSet;
use std::path::Path;

use mimic_common::{MotorGoals, RobotState};
use mimic_recorder::views;
use serde_json::Value;

fn layout() -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/foxglove-layout.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Every panel id the layout tree places.
fn placed(node: &Value, out: &mut BTreeSet<String>) {
    match node {
        Value::String(id) => {
            out.insert(id.clone());
        }
        Value::Object(split) => {
            placed(&split["first"], out);
            placed(&split["second"], out);
        }
        _ => panic!("layout node {node}"),
    }
}

/// A sample message of a JSON channel, for its fields.
fn example(topic: &str) -> Value {
    let mut status = mimic_live::status::StatusTracker::new(1_000_000_000);
    match topic {
        "/goals" => views::goals_json(&MotorGoals::default()),
        "/robot_state" => views::robot_state_json(&RobotState::default()),
        "/pipeline/status" => {
            let mut s = status.snapshot(1, "d", false, Default::default());
            // Percentiles are null without samples: the schema says they are objects.
            s["capture_to_goal_ms"] = serde_json::json!({"p50": 1.0, "p95": 1.0, "max": 1.0});
            s
        }
        other => panic!("no example for {other}"),
    }
}

#[test]
fn the_layout_shows_live_channels_and_existing_fields() {
    let layout = layout();
    let channels: BTreeSet<&str> =
        mimic_live::live_channels().unwrap().iter().map(|c| c.topic).collect::<Vec<_>>().into_iter().collect();
    let configs = layout["configById"].as_object().unwrap();
    let mut ids = BTreeSet::new();
    placed(&layout["layout"], &mut ids);
    assert_eq!(ids, configs.keys().cloned().collect::<BTreeSet<_>>(), "every configured panel is placed");

    let mut topics = BTreeSet::new();
    let mut paths = Vec::new();
    for (id, cfg) in configs {
        if let Some(image) = cfg["imageMode"]["imageTopic"].as_str() {
            topics.insert(image.to_string());
            topics.extend(cfg["imageMode"]["annotations"].as_object().unwrap().keys().cloned());
        }
        if id.starts_with("3D!") {
            topics.extend(cfg["topics"].as_object().unwrap().keys().cloned());
        }
        if let Some(p) = cfg["topicPath"].as_str() {
            topics.insert(p.to_string());
        }
        for p in cfg["paths"].as_array().into_iter().flatten() {
            paths.push(p["value"].as_str().unwrap().to_string());
        }
    }
    for t in &topics {
        assert!(channels.contains(t.as_str()), "the layout shows {t}, which the viewer does not serve");
    }
    assert!(
        topics.contains("/camera/image") && topics.contains("/robot/skeleton") && topics.contains("/pipeline/status")
    );
    assert!(paths.len() >= 12);
    for path in paths {
        let (topic, fields) = channels
            .iter()
            .filter(|c| path.starts_with(&format!("{c}.")))
            .max_by_key(|c| c.len())
            .map(|c| (*c, &path[c.len() + 1..]))
            .unwrap_or_else(|| panic!("{path} names no channel"));
        let mut v = example(topic);
        for f in fields.split('.') {
            v = v.get(f).cloned().unwrap_or_else(|| panic!("{path}: no field {f}"));
        }
        assert!(v.is_number(), "{path} is not a number: {v}");
    }
}
