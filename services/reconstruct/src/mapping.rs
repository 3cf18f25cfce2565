//! The paper's angle -> motor mapping (Sect. 3.4) onto NICO's joints, from `config/nico.toml`:
//! clamp to the analytic interval, map linearly onto [m(theta_min), m(theta_max)], round to an
//! integer degree, clamp to the joint limits, convert to servo ticks.

use mimic_common::samples::{ArmAngles, MotorGoal, MotorGoals};
use mimic_common::NicoJoint;
use mimic_nico::{JointConfig, NicoConfig};

/// NICO joint degrees for a reconstructed angle (degrees), before rounding: clamped to
/// `analytic_deg`, then linear onto `motor_deg` (reversed endpoints reverse the map).
pub fn linear_map_deg(joint: &JointConfig, theta_deg: f64) -> f64 {
    let [t0, t1] = joint.analytic_deg;
    let [m0, m1] = joint.motor_deg;
    let theta = theta_deg.clamp(t0, t1);
    m0 + (theta - t0) / (t1 - t0) * (m1 - m0)
}

/// The goal in NICO degrees the paper sends: [`linear_map_deg`] rounded to an integer (halves
/// away from zero), then clamped to the joint limits. None for a non-finite angle.
pub fn goal_deg(joint: &JointConfig, theta_deg: f64) -> Option<f64> {
    if !theta_deg.is_finite() {
        return None;
    }
    Some(joint.clamp_to_limits(linear_map_deg(joint, theta_deg).round()))
}

/// Turns angle samples into motor goals, holding each joint's previous goal (its neutral before
/// the first valid angle) when its angle is invalid.
#[derive(Debug, Clone)]
pub struct GoalMapper {
    joints: Vec<JointConfig>,
    previous_deg: [f64; NicoJoint::COUNT],
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("nico config has no joint {0}")]
pub struct MissingJoint(pub String);

impl GoalMapper {
    /// A mapper starting at every joint's neutral goal. (A validated [`NicoConfig`] has all
    /// twelve joints; an unvalidated one may not.)
    pub fn new(config: &NicoConfig) -> Result<Self, MissingJoint> {
        let mut joints = Vec::with_capacity(NicoJoint::COUNT);
        for joint in NicoJoint::all() {
            joints.push(config.joint(joint).cloned().ok_or_else(|| MissingJoint(joint.name()))?);
        }
        let mut previous_deg = [0.0; NicoJoint::COUNT];
        for (p, j) in previous_deg.iter_mut().zip(&joints) {
            *p = j.clamp_to_limits(j.neutral_deg);
        }
        Ok(Self { joints, previous_deg })
    }

    /// The joint configs, in [`NicoJoint::index`] order.
    pub fn joints(&self) -> &[JointConfig] {
        &self.joints
    }

    /// Goals for one frame; the meta is copied from the angles.
    pub fn map(&mut self, angles: &ArmAngles) -> MotorGoals {
        let mut out = MotorGoals { meta: angles.meta, ..Default::default() };
        for (i, joint) in NicoJoint::all().enumerate() {
            let cfg = &self.joints[i];
            let fresh_deg = angles.arm(joint.arm).get_deg(joint.joint).and_then(|theta| goal_deg(cfg, theta));
            let deg = match fresh_deg {
                Some(d) => {
                    self.previous_deg[i] = d;
                    d
                }
                None => self.previous_deg[i],
            };
            out.goals[i] = MotorGoal {
                goal_deg: deg as f32,
                goal_ticks: cfg.deg_to_ticks(deg),
                servo_id: cfg.servo_id,
                fresh: fresh_deg.is_some() as u8,
                hand_data: angles.arm(joint.arm).hand_data() as u8,
                _reserved: 0,
            };
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mimic_common::{Arm, ArmJoint};
    use mimic_nico::{Orientation, ServoModel};

    fn joint(analytic: [f64; 2], motor: [f64; 2], limits: [f64; 2]) -> JointConfig {
        JointConfig {
            name: "l_elbow_y".into(),
            servo_id: 6,
            model: ServoModel::Mx64,
            limits_deg: limits,
            analytic_deg: analytic,
            motor_deg: motor,
            offset_deg: 0.0,
            orientation: Orientation::Direct,
            neutral_deg: 0.0,
            rest_deg: None,
            max_velocity_dps: 100.0,
        }
    }

    #[test]
    fn clamps_to_the_analytic_interval() {
        let j = joint([80.0, 180.0], [100.0, 0.0], [-100.0, 100.0]);
        assert_eq!(linear_map_deg(&j, 30.0), 100.0);
        assert_eq!(linear_map_deg(&j, 250.0), 0.0);
        assert_eq!(linear_map_deg(&j, 130.0), 50.0);
    }

    #[test]
    fn reversed_endpoints_reverse_the_map() {
        let forward = joint([0.0, 180.0], [0.0, 180.0], [-180.0, 180.0]);
        let reversed = joint([0.0, 180.0], [0.0, -180.0], [-180.0, 180.0]);
        assert_eq!(linear_map_deg(&forward, 45.0), 45.0);
        assert_eq!(linear_map_deg(&reversed, 45.0), -45.0);
        let j = joint([90.0, 270.0], [90.0, -90.0], [-90.0, 90.0]);
        assert_eq!(linear_map_deg(&j, 90.0), 90.0);
        assert_eq!(linear_map_deg(&j, 270.0), -90.0);
        assert_eq!(linear_map_deg(&j, 225.0), -45.0);
    }

    #[test]
    fn rounds_to_integers_then_clamps_to_limits() {
        let j = joint([0.0, 100.0], [0.0, 10.0], [-5.0, 8.0]);
        assert_eq!(goal_deg(&j, 24.0), Some(2.0)); // 2.4 -> 2
        assert_eq!(goal_deg(&j, 25.0), Some(3.0)); // 2.5 -> 3 (half away from zero)
        assert_eq!(goal_deg(&j, 26.0), Some(3.0));
        assert_eq!(goal_deg(&j, 95.0), Some(8.0)); // 9.5 -> 10 -> limit 8
        assert_eq!(goal_deg(&j, f64::NAN), None);
        let j = joint([0.0, 100.0], [0.0, -10.0], [-10.0, 8.0]);
        assert_eq!(goal_deg(&j, 25.0), Some(-3.0)); // -2.5 -> -3
    }

    #[test]
    fn repository_config_maps_and_holds_invalid_goals() {
        let cfg = NicoConfig::load_default().unwrap();
        let mut mapper = GoalMapper::new(&cfg).unwrap();
        let mut angles = ArmAngles::default();
        angles.meta.frame_id = 9;
        // elbow straight (180) and shoulder pitch horizontal (90) on the left arm
        angles.arm_mut(Arm::Left).set_rad(ArmJoint::ElbowBend, Some(std::f64::consts::PI));
        angles.arm_mut(Arm::Left).set_rad(ArmJoint::ShoulderPitch, Some(std::f64::consts::FRAC_PI_2));
        let goals = mapper.map(&angles);
        assert_eq!(goals.meta.frame_id, 9);
        let elbow = NicoJoint::new(Arm::Left, ArmJoint::ElbowBend);
        let pitch = NicoJoint::new(Arm::Left, ArmJoint::ShoulderPitch);
        let jc = cfg.joint(pitch).unwrap();
        let expected_pitch = goal_deg(jc, 90.0).unwrap();
        assert_eq!(goals.goal(pitch).goal_deg as f64, expected_pitch);
        assert_eq!(goals.goal(pitch).goal_ticks, jc.deg_to_ticks(expected_pitch));
        assert_eq!(goals.goal(pitch).servo_id, jc.servo_id);
        assert_eq!(goals.goal(pitch).fresh, 1);
        let ec = cfg.joint(elbow).unwrap();
        assert_eq!(goals.goal(elbow).goal_deg as f64, goal_deg(ec, 180.0).unwrap());
        // an invalid joint starts at neutral, not fresh
        let wrist = NicoJoint::new(Arm::Right, ArmJoint::WristBend);
        let wc = cfg.joint(wrist).unwrap();
        assert_eq!(goals.goal(wrist).goal_deg as f64, wc.neutral_deg);
        assert_eq!(goals.goal(wrist).goal_ticks, wc.deg_to_ticks(wc.neutral_deg));
        assert_eq!(goals.goal(wrist).fresh, 0);
        // next frame: the pitch goes invalid and keeps its previous goal
        let mut next = ArmAngles::default();
        next.arm_mut(Arm::Left).set_rad(ArmJoint::ElbowBend, Some(2.0));
        let goals2 = mapper.map(&next);
        assert_eq!(goals2.goal(pitch).goal_deg as f64, expected_pitch);
        assert_eq!(goals2.goal(pitch).fresh, 0);
        assert_eq!(goals2.goal(elbow).fresh, 1);
        assert_ne!(goals2.goal(elbow).goal_deg, goals.goal(elbow).goal_deg);
    }

    #[test]
    fn ticks_follow_offset_and_orientation() {
        let cfg = NicoConfig::load_default().unwrap();
        let mut mapper = GoalMapper::new(&cfg).unwrap();
        let mut angles = ArmAngles::default();
        // l_arm_x has offset +32: joint 0 deg -> servo 32 deg -> round(4095 * 212 / 360)
        let roll = NicoJoint::new(Arm::Left, ArmJoint::ShoulderRoll);
        let jc = cfg.joint(roll).unwrap().clone();
        let theta_for_zero = jc.analytic_deg[0]
            + (0.0 - jc.motor_deg[0]) / (jc.motor_deg[1] - jc.motor_deg[0]) * (jc.analytic_deg[1] - jc.analytic_deg[0]);
        angles.arm_mut(Arm::Left).set_rad(ArmJoint::ShoulderRoll, Some(theta_for_zero.to_radians()));
        let g = mapper.map(&angles);
        assert_eq!(g.goal(roll).goal_deg, 0.0);
        let servo_deg = jc.orientation.sign() * (0.0 + jc.offset_deg);
        assert_eq!(g.goal(roll).goal_ticks, (4095.0 * (180.0 + servo_deg) / 360.0_f64).round() as u32);
    }
}
