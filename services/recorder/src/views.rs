//! Foxglove views of the samples: images, image annotations, 3D skeleton, and JSON (with JSON
//! schema) for angles, goals and robot state.

use foxglove::messages::{
    line_primitive, points_annotation, Color, CompressedImage, FrameTransform, FrameTransforms, ImageAnnotations,
    LinePrimitive, Point2, Point3, PointsAnnotation, Pose, Quaternion, RawImage, SceneEntity, SceneUpdate, Timestamp,
    Vector3,
};
use mimic_common::{Arm, HAND_EDGES, POSE_EDGES};
use mimic_common::{ArmAngles, ArmJoint, FrameHeader, HandLandmarks, MotorGoals, NicoJoint, PoseLandmarks, RobotState};
use mimic_nico::kinematics;
use serde_json::{json, Value};

/// Foxglove timestamp of a monotonic ns stamp (Foxglove only needs a consistent time base).
pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

pub const CAMERA_FRAME: &str = "camera";
pub const BODY_FRAME: &str = "body";

pub fn raw_image(header: &FrameHeader, pixels: &[u8]) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(header.capture_ns)),
        frame_id: CAMERA_FRAME.into(),
        width: header.width,
        height: header.height,
        encoding: match header.pixel_format() {
            Some(mimic_common::PixelFormat::Bgr8) => "bgr8",
            Some(mimic_common::PixelFormat::Gray8) => "mono8",
            _ => "rgb8",
        }
        .into(),
        step: header.stride,
        data: foxglove::bytes::Bytes::copy_from_slice(pixels),
    }
}

/// JPEG of an RGB8 frame.
pub fn compressed_image(header: &FrameHeader, pixels: &[u8], quality: u8) -> std::io::Result<CompressedImage> {
    let mut jpeg = Vec::with_capacity(pixels.len() / 8);
    let rows = header.height as usize;
    let row_bytes = header.width as usize * 3;
    // Tightly packed copy only when the stride has padding.
    let packed: std::borrow::Cow<[u8]> = if header.stride as usize == row_bytes {
        std::borrow::Cow::Borrowed(pixels)
    } else {
        std::borrow::Cow::Owned(
            (0..rows).flat_map(|r| &pixels[r * header.stride as usize..][..row_bytes]).copied().collect(),
        )
    };
    // libjpeg-turbo at its fastest settings: a 1280x720 frame in a few ms.
    let encoded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> std::io::Result<Vec<u8>> {
        let mut c = mozjpeg::Compress::new(mozjpeg::ColorSpace::JCS_RGB);
        c.set_fastest_defaults();
        c.set_size(header.width as usize, header.height as usize);
        c.set_quality(quality as f32);
        let mut started = c.start_compress(std::mem::take(&mut jpeg))?;
        started.write_scanlines(&packed)?;
        started.finish()
    }));
    jpeg = match encoded {
        Ok(result) => result?,
        Err(_) => return Err(std::io::Error::other("libjpeg failed")),
    };
    Ok(jpeg_image(header, jpeg))
}

/// A frame's JPEG (encoded here, or the source's own) as a Foxglove image.
pub fn jpeg_image(header: &FrameHeader, jpeg: Vec<u8>) -> CompressedImage {
    CompressedImage {
        timestamp: Some(timestamp(header.capture_ns)),
        frame_id: CAMERA_FRAME.into(),
        data: foxglove::bytes::Bytes::from(jpeg),
        format: "jpeg".into(),
    }
}

fn color(r: f64, g: f64, b: f64) -> Color {
    Color { r, g, b, a: 1.0 }
}

fn line_list(points: Vec<Point2>, c: Color, ts: Timestamp) -> PointsAnnotation {
    PointsAnnotation {
        timestamp: Some(ts),
        r#type: points_annotation::Type::LineList as i32,
        points,
        outline_color: Some(c),
        thickness: 2.0,
        ..Default::default()
    }
}

/// Pose and hand landmarks drawn over the image (pixel coordinates).
pub fn image_annotations(pose: Option<&PoseLandmarks>, hands: Option<&HandLandmarks>) -> ImageAnnotations {
    let mut out = ImageAnnotations::default();
    if let Some(p) = pose.filter(|p| p.is_present()) {
        let ts = timestamp(p.meta.capture_ns);
        let (w, h) = (p.image_width as f64, p.image_height as f64);
        let px = |i: usize| Point2 { x: p.landmarks[i].x as f64 * w, y: p.landmarks[i].y as f64 * h };
        let pts = POSE_EDGES.iter().flat_map(|&(a, b)| [px(a), px(b)]).collect();
        out.points.push(line_list(pts, color(0.1, 0.9, 0.2), ts));
        out.points.push(PointsAnnotation {
            timestamp: Some(ts),
            r#type: points_annotation::Type::Points as i32,
            points: (0..p.landmarks.len()).map(px).collect(),
            outline_color: Some(color(1.0, 1.0, 1.0)),
            thickness: 4.0,
            ..Default::default()
        });
    }
    if let Some(hl) = hands {
        let ts = timestamp(hl.meta.capture_ns);
        let (w, h) = (hl.image_width as f64, hl.image_height as f64);
        for hand in hl.present_hands() {
            let px = |i: usize| Point2 { x: hand.landmarks[i].x as f64 * w, y: hand.landmarks[i].y as f64 * h };
            let pts = HAND_EDGES.iter().flat_map(|&(a, b)| [px(a), px(b)]).collect();
            let c = if hand.handedness == 0 { color(1.0, 0.6, 0.1) } else { color(0.2, 0.6, 1.0) };
            out.points.push(line_list(pts, c, ts));
        }
    }
    out
}

/// The pose's world landmarks (metres, MediaPipe: x right, y down, z towards the camera) as a
/// 3D line skeleton in a z-up body frame.
pub fn pose_scene(pose: &PoseLandmarks) -> SceneUpdate {
    let ts = timestamp(pose.meta.capture_ns);
    if !pose.is_present() {
        return SceneUpdate { entities: vec![], ..Default::default() };
    }
    let p3 = |i: usize| {
        let l = &pose.world_landmarks_m[i];
        z_up(l.x, l.y, l.z)
    };
    let line = line_list_3d(POSE_EDGES.iter().flat_map(|&(a, b)| [p3(a), p3(b)]).collect(), 0.02, color(0.1, 0.9, 0.2));
    SceneUpdate {
        entities: vec![SceneEntity {
            timestamp: Some(ts),
            frame_id: BODY_FRAME.into(),
            id: "pose".into(),
            frame_locked: false,
            lines: vec![line],
            ..Default::default()
        }],
        ..Default::default()
    }
}

/// MediaPipe's world axes (x right, y down, z towards the camera) to the body frame's z-up axes.
fn z_up(x: f32, y: f32, z: f32) -> Point3 {
    Point3 { x: -z as f64, y: -x as f64, z: -y as f64 }
}

/// Line segments (point pairs) in their entity's frame, fixed width in metres.
fn line_list_3d(points: Vec<Point3>, thickness_m: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineList as i32,
        pose: Some(Pose {
            position: Some(Vector3 { x: 0.0, y: 0.0, z: 0.0 }),
            orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
        }),
        thickness: thickness_m,
        scale_invariant: false,
        points,
        color: Some(color),
        ..Default::default()
    }
}

/// MediaPipe pose indices of the wrists (left, right).
const POSE_WRISTS: [usize; 2] = [15, 16];

/// The hands' world landmarks (metres, origin near the hand's centre) as 3D line skeletons in
/// the pose's body frame: each hand is moved so that its wrist sits on the pose's wrist nearest
/// to it in the image (the same frame's pose; handedness labels are mirrored, positions are
/// not). Without a person in the pose the hands have no anchor and the entity is empty.
pub fn hands_scene(pose: &PoseLandmarks, hands: &HandLandmarks) -> SceneUpdate {
    let ts = timestamp(hands.meta.capture_ns);
    let mut lines = Vec::new();
    if pose.is_present() {
        let (w, h) = (pose.image_width.max(1) as f32, pose.image_height.max(1) as f32);
        for hand in hands.present_hands() {
            let (hx, hy) = (
                hand.landmarks[0].x * hands.image_width.max(1) as f32,
                hand.landmarks[0].y * hands.image_height.max(1) as f32,
            );
            let image_distance = |i: usize| {
                let l = &pose.landmarks[i];
                (l.x * w - hx).powi(2) + (l.y * h - hy).powi(2)
            };
            let wrist = if image_distance(POSE_WRISTS[0]) <= image_distance(POSE_WRISTS[1]) {
                POSE_WRISTS[0]
            } else {
                POSE_WRISTS[1]
            };
            let anchor = pose.world_landmarks_m[wrist];
            let origin = hand.world_landmarks_m[0];
            let p3 = |i: usize| {
                let l = &hand.world_landmarks_m[i];
                z_up(anchor.x + l.x - origin.x, anchor.y + l.y - origin.y, anchor.z + l.z - origin.z)
            };
            let c = if wrist == POSE_WRISTS[0] { color(1.0, 0.6, 0.1) } else { color(0.2, 0.6, 1.0) };
            lines.push(line_list_3d(HAND_EDGES.iter().flat_map(|&(a, b)| [p3(a), p3(b)]).collect(), 0.006, c));
        }
    }
    SceneUpdate {
        entities: vec![SceneEntity {
            timestamp: Some(ts),
            frame_id: BODY_FRAME.into(),
            id: "hands".into(),
            frame_locked: false,
            lines,
            ..Default::default()
        }],
        ..Default::default()
    }
}

fn joint_values(get: impl Fn(ArmJoint) -> Option<f64>) -> Value {
    let mut m = serde_json::Map::new();
    for j in ArmJoint::ALL {
        m.insert(format!("{}_deg", j.name()), get(j).map(Value::from).unwrap_or(Value::Null));
    }
    Value::Object(m)
}

fn meta_json(meta: &mimic_common::SampleMeta) -> Value {
    json!({
        "frame_id": meta.frame_id,
        "capture_ns": meta.capture_ns,
        "received_ns": meta.received_ns,
        "published_ns": meta.published_ns,
    })
}

/// Angles per arm and joint in degrees (null where invalid), for plotting.
pub fn angles_json(a: &ArmAngles) -> Value {
    let mut v = meta_json(&a.meta);
    for arm in mimic_common::Arm::BOTH {
        let set = a.arm(arm);
        let mut joints = joint_values(|j| set.get_deg(j));
        joints["source"] = Value::from(if set.source == 1 { "hand_substituted" } else { "pose_only" });
        v[arm.name()] = joints;
    }
    v
}

pub fn goals_json(g: &MotorGoals) -> Value {
    let mut v = meta_json(&g.meta);
    let mut goals = serde_json::Map::new();
    for joint in NicoJoint::all() {
        let goal = g.goal(joint);
        goals.insert(
            joint.name(),
            json!({"goal_deg": goal.goal_deg, "goal_ticks": goal.goal_ticks, "servo_id": goal.servo_id, "fresh": goal.fresh}),
        );
    }
    v["goals"] = Value::Object(goals);
    v
}

pub fn robot_state_json(s: &RobotState) -> Value {
    let mut v = meta_json(&s.meta);
    v["mode"] = Value::from(s.mode);
    let mut servos = serde_json::Map::new();
    for joint in NicoJoint::all() {
        let st = &s.servos[joint.index()];
        servos.insert(
            joint.name(),
            json!({
                "present_position_deg": st.present_position_deg, "goal_deg": st.goal_deg,
                "present_velocity_dps": st.present_velocity_dps, "present_load_pct": st.present_load_pct,
                "voltage_v": st.voltage_v, "temperature_c": st.temperature_c, "fault_flags": st.fault_flags,
                "torque_enabled": st.torque_enabled, "fresh": st.fresh, "servo_id": st.servo_id,
            }),
        );
    }
    v["servos"] = Value::Object(servos);
    v
}

fn meta_schema() -> serde_json::Map<String, Value> {
    let mut m = serde_json::Map::new();
    for k in ["frame_id", "capture_ns", "received_ns", "published_ns"] {
        m.insert(k.into(), json!({"type": "integer", "description": "ns of CLOCK_MONOTONIC, or the frame id"}));
    }
    m
}

/// JSON schema of [`angles_json`].
pub fn angles_schema() -> Value {
    let mut arm = serde_json::Map::new();
    for j in ArmJoint::ALL {
        arm.insert(format!("{}_deg", j.name()), json!({"type": ["number", "null"]}));
    }
    arm.insert("source".into(), json!({"type": "string", "enum": ["pose_only", "hand_substituted"]}));
    let mut props = meta_schema();
    props.insert("left".into(), json!({"type": "object", "properties": arm.clone()}));
    props.insert("right".into(), json!({"type": "object", "properties": arm}));
    json!({"title": "mimic.ArmAngles", "type": "object", "properties": props})
}

pub fn goals_schema() -> Value {
    let goal = json!({"type": "object", "properties": {
        "goal_deg": {"type": "number"}, "goal_ticks": {"type": "integer"},
        "servo_id": {"type": "integer"}, "fresh": {"type": "integer"}}});
    let mut goals = serde_json::Map::new();
    for joint in NicoJoint::all() {
        goals.insert(joint.name(), goal.clone());
    }
    let mut props = meta_schema();
    props.insert("goals".into(), json!({"type": "object", "properties": goals}));
    json!({"title": "mimic.MotorGoals", "type": "object", "properties": props})
}

pub fn robot_state_schema() -> Value {
    let servo = json!({"type": "object", "properties": {
        "present_position_deg": {"type": "number"}, "goal_deg": {"type": "number"},
        "present_velocity_dps": {"type": "number"}, "present_load_pct": {"type": "number"},
        "voltage_v": {"type": "number"}, "temperature_c": {"type": "integer"},
        "fault_flags": {"type": "integer"}, "torque_enabled": {"type": "integer"},
        "fresh": {"type": "integer"}, "servo_id": {"type": "integer"}}});
    let mut servos = serde_json::Map::new();
    for joint in NicoJoint::all() {
        servos.insert(joint.name(), servo.clone());
    }
    let mut props = meta_schema();
    props.insert("mode".into(), json!({"type": "integer"}));
    props.insert("servos".into(), json!({"type": "object", "properties": servos}));
    json!({"title": "mimic.RobotState", "type": "object", "properties": props})
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::Arm;

    #[test]
    fn angles_json_names_joints_in_degrees() {
        let mut a = ArmAngles::default();
        a.meta.frame_id = 9;
        a.arm_mut(Arm::Left).set_rad(ArmJoint::ElbowBend, Some(std::f64::consts::FRAC_PI_2));
        let v = angles_json(&a);
        assert_eq!(v["frame_id"], 9);
        assert!((v["left"]["elbow_bend_deg"].as_f64().unwrap() - 90.0).abs() < 1e-4);
        assert!(v["right"]["elbow_bend_deg"].is_null());
        assert!(angles_schema()["properties"]["left"]["properties"]["elbow_bend_deg"].is_object());
    }

    #[test]
    fn hands_sit_on_the_nearest_pose_wrist_in_3d() {
        let mut pose = PoseLandmarks { image_width: 100, image_height: 100, person_present: 1, ..Default::default() };
        // Left wrist on the image's left, right wrist on its right; world wrists apart in x.
        pose.landmarks[15].x = 0.2;
        pose.landmarks[16].x = 0.8;
        pose.world_landmarks_m[15].x = 0.3;
        pose.world_landmarks_m[16].x = -0.3;
        let mut hands = HandLandmarks { image_width: 100, image_height: 100, hand_count: 1, ..Default::default() };
        let hand = &mut hands.hands[0];
        hand.present = 1;
        hand.landmarks[0].x = 0.75; // near the right wrist in the image
        hand.world_landmarks_m[0].x = 0.05; // hand-centred: the wrist is off the origin
        hand.world_landmarks_m[4].x = 0.15; // thumb tip 10 cm right of the wrist
        let scene = hands_scene(&pose, &hands);
        let lines = &scene.entities[0].lines;
        assert_eq!(lines.len(), 1);
        // Hand edge (0, 1) starts at the wrist: on the pose's right wrist (y = -x in the scene).
        let wrist = lines[0].points[0];
        assert!((wrist.y - 0.3).abs() < 1e-6 && wrist.x.abs() < 1e-6 && wrist.z.abs() < 1e-6, "{wrist:?}");
        let thumb_tip = HAND_EDGES.iter().position(|&(_, b)| b == 4).map(|i| lines[0].points[2 * i + 1]).unwrap();
        assert!((thumb_tip.y - (0.3 - 0.10)).abs() < 1e-6, "{thumb_tip:?}");
        // No person: no anchor, an empty entity (clears the previous hands).
        assert!(hands_scene(&PoseLandmarks::default(), &hands).entities[0].lines.is_empty());
    }

    #[test]
    fn annotations_scale_to_pixels() {
        let mut p = PoseLandmarks { image_width: 100, image_height: 50, person_present: 1, ..Default::default() };
        p.landmarks[11].x = 0.5;
        p.landmarks[11].y = 0.5;
        let ann = image_annotations(Some(&p), None);
        assert_eq!(ann.points.len(), 2);
        assert_eq!(ann.points[0].points[0], Point2 { x: 50.0, y: 25.0 });
        assert!(image_annotations(Some(&PoseLandmarks::default()), None).points.is_empty());
    }
}

/// NICO joint degrees of every arm servo, in [`NicoJoint::index`] order: the present position where
/// the last read succeeded, else the goal (so a silent servo still shows where it was sent).
fn robot_joint_deg(s: &RobotState) -> [f64; 12] {
    std::array::from_fn(|i| {
        let servo = &s.servos[i];
        let deg = if servo.fresh != 0 { servo.present_position_deg } else { servo.goal_deg };
        if deg.is_finite() {
            deg as f64
        } else {
            0.0
        }
    })
}

/// NICO's arm chains (torso -> shoulder_z -> ... -> wrist_x -> hand, from the URDF) at the
/// servos' present positions, as `foxglove.FrameTransforms`.
pub fn robot_transforms(s: &RobotState) -> FrameTransforms {
    let ts = timestamp(s.meta.published_ns.max(s.meta.capture_ns));
    let all = robot_joint_deg(s);
    let transforms = Arm::BOTH
        .iter()
        .flat_map(|&arm| kinematics::arm_frames(arm, &kinematics::arm_slice(&all, arm)))
        .map(|t| FrameTransform {
            timestamp: Some(ts),
            parent_frame_id: t.parent,
            child_frame_id: t.child,
            translation: Some(Vector3 { x: t.translation_m[0], y: t.translation_m[1], z: t.translation_m[2] }),
            rotation: Some(Quaternion {
                x: t.rotation_xyzw[0],
                y: t.rotation_xyzw[1],
                z: t.rotation_xyzw[2],
                w: t.rotation_xyzw[3],
            }),
        })
        .collect();
    FrameTransforms { transforms }
}

/// NICO's arms (shoulder -> elbow -> wrist -> hand per arm, in the torso frame) at the servos'
/// present positions, as a 3D line skeleton.
pub fn robot_scene(s: &RobotState) -> SceneUpdate {
    let ts = timestamp(s.meta.published_ns.max(s.meta.capture_ns));
    let all = robot_joint_deg(s);
    let p3 = |v: [f64; 3]| Point3 { x: v[0], y: v[1], z: v[2] };
    let points = Arm::BOTH
        .iter()
        .flat_map(|&arm| {
            let a = kinematics::arm_points(arm, &kinematics::arm_slice(&all, arm));
            [a.shoulder, a.elbow, a.elbow, a.wrist, a.wrist, a.hand].map(p3)
        })
        .collect();
    let line = line_list_3d(points, 0.015, color(0.9, 0.3, 0.2));
    SceneUpdate {
        entities: vec![SceneEntity {
            timestamp: Some(ts),
            frame_id: kinematics::TORSO_FRAME.into(),
            id: "nico_arms".into(),
            frame_locked: false,
            lines: vec![line],
            ..Default::default()
        }],
        ..Default::default()
    }
}

#[cfg(test)]
mod robot_view_tests {
    use super::*;

    #[test]
    fn robot_view_follows_the_present_positions() {
        let mut state = RobotState::default();
        let zero = robot_transforms(&state);
        // Seven transforms per arm: six joints and the hand.
        assert_eq!(zero.transforms.len(), 14);
        assert_eq!(zero.transforms[0].parent_frame_id, kinematics::TORSO_FRAME);
        let scene = robot_scene(&state);
        assert_eq!(scene.entities[0].lines[0].points.len(), 12);

        // Bending the left elbow (fresh read) moves the left wrist, not the right one.
        let elbow = NicoJoint::new(Arm::Left, ArmJoint::ElbowBend).index();
        state.servos[elbow].fresh = 1;
        state.servos[elbow].present_position_deg = 90.0;
        let bent = robot_scene(&state);
        let (before, after) = (&scene.entities[0].lines[0].points, &bent.entities[0].lines[0].points);
        let moved = |k: usize| {
            (before[k].x - after[k].x).abs() + (before[k].y - after[k].y).abs() + (before[k].z - after[k].z).abs()
        };
        assert!(moved(3) > 0.05, "left wrist moves with the left elbow");
        assert!(moved(9) < 1e-12, "right wrist stays");
        assert!(moved(0) < 1e-12, "left shoulder stays");

        // A servo that did not answer shows its goal.
        state.servos[elbow].fresh = 0;
        state.servos[elbow].goal_deg = 90.0;
        assert_eq!(robot_scene(&state).entities[0].lines[0].points, bent.entities[0].lines[0].points);
    }
}
