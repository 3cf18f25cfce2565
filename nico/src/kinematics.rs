//! Forward kinematics of NICO's arms from NICO joint angles, with the joint origins, axes and
//! fixed rotations of NICO's URDF (`NICO-software/urdf/complete.urdf`, see nico.md). The torso
//! frame is URDF's base: x forward, y to the robot's left, z up, metres.
//!
//! Assumption: a NICO joint angle in degrees (NICO's API / `JointConfig` convention, offsets
//! applied) equals the URDF joint angle. The "hand" point is the middle of the index and ring
//! finger bases (the knuckles) of the URDF palm link.

use mimic_common::{Arm, ArmJoint, NicoJoint};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

/// One URDF joint: origin (xyz, rpy) in the parent frame and rotation axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrdfJoint {
    pub xyz_m: [f64; 3],
    pub rpy_rad: [f64; 3],
    pub axis: [f64; 3],
}

const fn j(xyz_m: [f64; 3], rpy_rad: [f64; 3], axis: [f64; 3]) -> UrdfJoint {
    UrdfJoint { xyz_m, rpy_rad, axis }
}

/// Chain order from the torso: shoulder_z, shoulder_y, arm_x, elbow_y, wrist_z, wrist_x.
pub const CHAIN_ORDER: [ArmJoint; 6] = [
    ArmJoint::ShoulderYaw,
    ArmJoint::ShoulderPitch,
    ArmJoint::ShoulderRoll,
    ArmJoint::ElbowBend,
    ArmJoint::ForearmRotation,
    ArmJoint::WristBend,
];

pub const RIGHT_CHAIN: [UrdfJoint; 6] = [
    j([0.026783, -0.049912, 0.748809], [0.0, 0.0, -0.20444], [0.0, 0.0, 1.0]),
    j([0.026211, -0.018056, 0.037], [0.0, 0.0, 0.20444], [0.0, -1.0, 0.0]),
    j([0.0245, -0.073664, -0.022853], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
    j([-0.023001, -0.024001, -0.1732], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
    j([0.0, 0.0102, -0.12605], [0.0, 0.0, 0.028946], [0.0, 0.0, 1.0]),
    j([0.023416, 0.006052, -0.070337], [-0.433097, 0.0, 0.0], [1.0, 0.0, 0.0]),
];

// 3.141593 is the URDF's own (rounded) value, kept as written.
#[allow(clippy::approx_constant)]
pub const LEFT_CHAIN: [UrdfJoint; 6] = [
    j([0.026783, 0.049488, 0.748809], [0.0, 0.0, 0.019617], [0.0, 0.0, 1.0]),
    j([0.022445, 0.022567, 0.037], [0.0, -0.00445, -0.019538], [0.0, 1.0, 0.0]),
    j([0.0245, 0.073663, -0.022853], [0.000683, -0.051282, -0.000035], [1.0, 0.0, 0.0]),
    j([-0.034583, 0.023066, -0.169859], [0.0, 0.055976, 0.0], [0.0, -1.0, 0.0]),
    j([0.0, -0.010201, -0.12555], [3.141593, 0.0, 0.028703], [0.0, 0.0, -1.0]),
    j([0.023416, 0.006052, 0.070837], [0.460941, 0.0, 0.0], [1.0, 0.0, 0.0]),
];

/// The knuckles in the palm frame (middle of the index and ring finger joint origins).
pub const RIGHT_HAND_M: [f64; 3] = [-0.018509, 0.006226, -0.0402865];
pub const LEFT_HAND_M: [f64; 3] = [-0.018809, 0.006226, 0.040287];

pub fn chain(arm: Arm) -> &'static [UrdfJoint; 6] {
    match arm {
        Arm::Left => &LEFT_CHAIN,
        Arm::Right => &RIGHT_CHAIN,
    }
}

fn hand_offset(arm: Arm) -> [f64; 3] {
    match arm {
        Arm::Left => LEFT_HAND_M,
        Arm::Right => RIGHT_HAND_M,
    }
}

/// Points of one arm in the torso frame (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmPoints {
    /// Origin of the shoulder roll joint (arm_x), where the upper arm starts.
    pub shoulder: [f64; 3],
    pub elbow: [f64; 3],
    /// Origin of the wrist flexion joint (wrist_x).
    pub wrist: [f64; 3],
    pub hand: [f64; 3],
}

/// A transform of the chain, for `foxglove.FrameTransforms`: `child` expressed in `parent`.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTransform {
    pub parent: String,
    pub child: String,
    pub translation_m: [f64; 3],
    /// Quaternion x, y, z, w.
    pub rotation_xyzw: [f64; 4],
}

/// Name of the torso (root) frame used by [`arm_frames`].
pub const TORSO_FRAME: &str = "torso";

fn joint_transform(u: &UrdfJoint, angle_rad: f64) -> Isometry3<f64> {
    let origin = UnitQuaternion::from_euler_angles(u.rpy_rad[0], u.rpy_rad[1], u.rpy_rad[2]);
    let axis = Unit::new_normalize(Vector3::from(u.axis));
    let rotation = origin * UnitQuaternion::from_axis_angle(&axis, if angle_rad.is_finite() { angle_rad } else { 0.0 });
    Isometry3::from_parts(Translation3::from(Vector3::from(u.xyz_m)), rotation)
}

/// Angles of one arm in chain order from NICO joint degrees indexed by [`ArmJoint::index`].
fn chain_angles_rad(arm_deg: &[f64; 6]) -> [f64; 6] {
    std::array::from_fn(|k| arm_deg[CHAIN_ORDER[k].index()].to_radians())
}

/// Pose of every joint frame (after its rotation) in the torso frame, in chain order.
fn frames(arm: Arm, arm_deg: &[f64; 6]) -> [Isometry3<f64>; 6] {
    let angles = chain_angles_rad(arm_deg);
    let mut pose = Isometry3::identity();
    std::array::from_fn(|k| {
        pose *= joint_transform(&chain(arm)[k], angles[k]);
        pose
    })
}

/// Shoulder, elbow, wrist and hand of `arm` from its six NICO joint angles (degrees, indexed by
/// [`ArmJoint::index`]). A pure function.
pub fn arm_points(arm: Arm, arm_deg: &[f64; 6]) -> ArmPoints {
    let f = frames(arm, arm_deg);
    let p = |iso: &Isometry3<f64>, local: [f64; 3]| {
        let v = iso * Point3::from(local);
        [v.x, v.y, v.z]
    };
    ArmPoints {
        shoulder: p(&f[2], [0.0; 3]),
        elbow: p(&f[3], [0.0; 3]),
        wrist: p(&f[5], [0.0; 3]),
        hand: p(&f[5], hand_offset(arm)),
    }
}

/// The six angles of `arm` out of a twelve-joint array indexed by [`NicoJoint::index`].
pub fn arm_slice(all_deg: &[f64; 12], arm: Arm) -> [f64; 6] {
    std::array::from_fn(|k| all_deg[NicoJoint::new(arm, ArmJoint::ALL[k]).index()])
}

/// The chain's transforms for one arm: torso -> `l_shoulder_z` -> ... -> `l_wrist_x` ->
/// `l_hand` (frame names are NICO's joint names; each joint's frame is its child link).
pub fn arm_frames(arm: Arm, arm_deg: &[f64; 6]) -> Vec<FrameTransform> {
    let angles = chain_angles_rad(arm_deg);
    let mut parent = TORSO_FRAME.to_string();
    let mut out = Vec::with_capacity(7);
    for k in 0..6 {
        let t = joint_transform(&chain(arm)[k], angles[k]);
        let child = NicoJoint::new(arm, CHAIN_ORDER[k]).name();
        let q = t.rotation.quaternion();
        out.push(FrameTransform {
            parent: parent.clone(),
            child: child.clone(),
            translation_m: [t.translation.x, t.translation.y, t.translation.z],
            rotation_xyzw: [q.i, q.j, q.k, q.w],
        });
        parent = child;
    }
    out.push(FrameTransform {
        parent,
        child: format!("{}hand", arm.prefix()),
        translation_m: hand_offset(arm),
        rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }
    fn norm(a: [f64; 3]) -> f64 {
        (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
    }
    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        norm(sub(a, b)) < tol
    }

    #[test]
    fn zero_pose_of_the_right_arm_is_the_sum_of_urdf_offsets() {
        // The right chain's fixed yaws (-0.20444, +0.20444) cancel, so at zero the upper arm
        // and forearm offsets add up in the torso frame (up to the small wrist yaw).
        let p = arm_points(Arm::Right, &[0.0; 6]);
        let c = &RIGHT_CHAIN;
        let rz = |v: [f64; 3], a: f64| [v[0] * a.cos() - v[1] * a.sin(), v[0] * a.sin() + v[1] * a.cos(), v[2]];
        let sy = rz(c[1].xyz_m, c[0].rpy_rad[2]);
        let shoulder = [
            c[0].xyz_m[0] + sy[0] + c[2].xyz_m[0],
            c[0].xyz_m[1] + sy[1] + c[2].xyz_m[1],
            c[0].xyz_m[2] + sy[2] + c[2].xyz_m[2],
        ];
        assert!(close(p.shoulder, shoulder, 1e-9), "{:?} vs {shoulder:?}", p.shoulder);
        let elbow = [shoulder[0] + c[3].xyz_m[0], shoulder[1] + c[3].xyz_m[1], shoulder[2] + c[3].xyz_m[2]];
        assert!(close(p.elbow, elbow, 1e-9));
        let wz = [elbow[0] + c[4].xyz_m[0], elbow[1] + c[4].xyz_m[1], elbow[2] + c[4].xyz_m[2]];
        let wx = rz(c[5].xyz_m, c[4].rpy_rad[2]);
        let wrist = [wz[0] + wx[0], wz[1] + wx[1], wz[2] + wx[2]];
        assert!(close(p.wrist, wrist, 1e-9), "{:?} vs {wrist:?}", p.wrist);
        // Arm hangs down: the right arm on the right (negative y), upper arm ~17.6 cm.
        assert!(p.hand[2] < p.wrist[2] && p.wrist[2] < p.elbow[2] && p.elbow[2] < p.shoulder[2]);
        assert!(p.shoulder[1] < -0.1);
        assert!((norm(sub(p.elbow, p.shoulder)) - 0.1763).abs() < 1e-3);
    }

    #[test]
    fn arms_mirror_each_other_at_zero() {
        let l = arm_points(Arm::Left, &[0.0; 6]);
        let r = arm_points(Arm::Right, &[0.0; 6]);
        for (a, b) in [(l.shoulder, r.shoulder), (l.elbow, r.elbow), (l.wrist, r.wrist)] {
            assert!(a[1] > 0.0 && b[1] < 0.0);
            // The URDF is not perfectly symmetric; a couple of centimetres at most.
            assert!(close([a[0], -a[1], a[2]], b, 0.03), "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn bending_the_elbow_moves_only_the_forearm_forward() {
        let straight = arm_points(Arm::Right, &[0.0; 6]);
        let mut deg = [0.0; 6];
        deg[ArmJoint::ElbowBend.index()] = -90.0;
        let bent = arm_points(Arm::Right, &deg);
        assert!(close(bent.shoulder, straight.shoulder, 1e-12) && close(bent.elbow, straight.elbow, 1e-12));
        let forearm_straight = sub(straight.wrist, straight.elbow);
        let forearm_bent = sub(bent.wrist, bent.elbow);
        assert!((norm(forearm_straight) - norm(forearm_bent)).abs() < 1e-9, "a rotation keeps lengths");
        // Straight: forearm points down. Bent by 90 deg: it points forward (+x), roughly level.
        assert!(forearm_straight[2] < -0.15);
        assert!(forearm_bent[0] > 0.15 && forearm_bent[2].abs() < 0.05, "{forearm_bent:?}");
        // The left elbow bends forward for positive angles (its axis is -y).
        let mut deg = [0.0; 6];
        deg[ArmJoint::ElbowBend.index()] = 90.0;
        let l = arm_points(Arm::Left, &deg);
        assert!(sub(l.wrist, l.elbow)[0] > 0.15);
    }

    #[test]
    fn shoulder_pitch_raises_the_arm_forward() {
        let mut deg = [0.0; 6];
        // r_shoulder_y's axis is -y: a positive angle swings the arm forward (URDF convention).
        deg[ArmJoint::ShoulderPitch.index()] = 90.0;
        let p = arm_points(Arm::Right, &deg);
        let reach = sub(p.hand, p.shoulder);
        assert!(reach[0] > 0.3 && reach[2].abs() < 0.08, "{reach:?}");
        // l_shoulder_y's axis is +y: the mirror image needs the opposite sign.
        let l = arm_points(Arm::Left, &deg.map(|d| -d));
        assert!(sub(l.hand, l.shoulder)[0] > 0.3);
    }

    #[test]
    fn frames_compose_to_the_same_points() {
        let deg = [10.0, -20.0, 30.0, -40.0, 15.0, 5.0];
        for arm in Arm::BOTH {
            let frames = arm_frames(arm, &deg);
            assert_eq!(frames.len(), 7);
            assert_eq!(frames[0].parent, TORSO_FRAME);
            let mut pose = Isometry3::identity();
            for f in &frames {
                let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    f.rotation_xyzw[3],
                    f.rotation_xyzw[0],
                    f.rotation_xyzw[1],
                    f.rotation_xyzw[2],
                ));
                pose *= Isometry3::from_parts(Translation3::from(Vector3::from(f.translation_m)), q);
            }
            let hand = arm_points(arm, &deg).hand;
            assert!(close([pose.translation.x, pose.translation.y, pose.translation.z], hand, 1e-9));
        }
    }
}
