//! The motors stage's control cycle as library code, behind a small port: motor goals in
//! ([`MotorsPort::next_goals`]), the robot's state out every cycle
//! ([`MotorsPort::publish_state`]). The `mimic-motors` binary implements the port with the
//! transport; the tests below implement it in process, on the emulated servos.
//!
//! Whatever ends the loop (a stop request, a port error, a failed bus), [`run`] then shuts the
//! servos down as configured (`on_exit`: park the arms at their rest pose, then torque off (the
//! default); torque off at once; or hold).

use std::time::Duration;

use mimic_common::clock::monotonic_ns;
use mimic_common::port::Wake;
use mimic_common::{MotorGoals, RobotState, SampleMeta};

use crate::controller::{MotorController, MotorError};

/// What the motors stage's loop takes from and gives to the pipeline.
pub trait MotorsPort {
    type Error;
    /// Blocks until goals may have arrived, `timeout` passed (the next cycle is due), or the
    /// stage is to stop.
    fn wait(&mut self, timeout: Duration) -> Result<Wake, Self::Error>;
    /// The next queued motor goals, if any.
    fn next_goals(&mut self) -> Result<Option<MotorGoals>, Self::Error>;
    /// Publishes the state of one control cycle.
    fn publish_state(&mut self, state: &RobotState) -> Result<(), Self::Error>;
    /// The state answering the goals of frame `frame_id` is out (a finite source's last frame
    /// drains the stage).
    fn frame_done(&mut self, frame_id: u64) -> Result<(), Self::Error>;
    /// A cycle ran without new goals.
    fn idle(&mut self) -> Result<(), Self::Error>;
    /// Whether the process is being stopped (a signal interrupts a bus transfer: that is the
    /// stop, not a bus failure).
    fn stop_requested(&self) -> bool;
}

#[derive(Debug, thiserror::Error)]
pub enum StageError<E: std::error::Error + 'static> {
    #[error(transparent)]
    Port(E),
    #[error("servo bus failed")]
    Bus(#[source] MotorError),
}

/// The control period the loop runs at: the configured cycle, at most 1 kHz.
pub fn cycle_period_ns(motors: &MotorController) -> u64 {
    motors.cycle_period_ns().max(1_000_000)
}

/// Runs control cycles until the port says stop or something fails, then shuts the servos
/// down (a failure to do so is logged: the loop's own result is what the caller gets).
pub fn run<P: MotorsPort>(motors: &mut MotorController, port: &mut P) -> Result<(), StageError<P::Error>>
where
    P::Error: std::error::Error + 'static,
{
    let result = cycles(motors, port);
    if let Err(e) = motors.shutdown() {
        tracing::error!("shutting the servos down: {e}");
    }
    result
}

fn cycles<P: MotorsPort>(motors: &mut MotorController, port: &mut P) -> Result<(), StageError<P::Error>>
where
    P::Error: std::error::Error + 'static,
{
    let period_ns = cycle_period_ns(motors);
    // The goals the current state answers to (frame identity and timing for the profile).
    let mut last_goal_meta: Option<SampleMeta> = None;
    let mut pending_output: Option<u64> = None;
    let mut next_step_ns = monotonic_ns();
    loop {
        let now = monotonic_ns();
        let wait = Duration::from_nanos(next_step_ns.saturating_sub(now));
        if port.wait(wait).map_err(StageError::Port)? == Wake::Shutdown {
            return Ok(());
        }
        while let Some(goals) = port.next_goals().map_err(StageError::Port)? {
            let received_ns = monotonic_ns();
            motors.submit_goals(&goals, received_ns);
            last_goal_meta = Some(SampleMeta { received_ns, ..goals.meta });
            pending_output = Some(goals.meta.frame_id);
        }
        let now = monotonic_ns();
        if now < next_step_ns {
            continue;
        }
        next_step_ns = if now > next_step_ns + period_ns { now + period_ns } else { next_step_ns + period_ns };
        let mut state = match motors.step(now) {
            Ok(s) => s,
            // A signal can interrupt a bus transfer (poll() is never restarted): that is the stop.
            Err(_) if port.stop_requested() => return Ok(()),
            Err(e) => return Err(StageError::Bus(e)),
        };
        state.meta =
            last_goal_meta.unwrap_or(SampleMeta { received_ns: now, capture_ns: now, ..SampleMeta::default() });
        port.publish_state(&state).map_err(StageError::Port)?;
        match pending_output.take() {
            Some(frame_id) => port.frame_done(frame_id),
            None => port.idle(),
        }
        .map_err(StageError::Port)?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    use mimic_common::{robot_mode, NicoJoint};
    use mimic_nico::NicoConfig;

    use crate::MotorsConfig;

    /// An in-process port: goals are handed over at given waits, every wait lasts its timeout,
    /// and the loop is stopped after `waits` waits.
    struct ScriptedPort {
        goals_at: VecDeque<(usize, MotorGoals)>,
        waits: usize,
        queued: VecDeque<MotorGoals>,
        states: Vec<RobotState>,
        done: Vec<u64>,
        idles: usize,
        seen: usize,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("the port failed")]
    struct PortFailed;

    impl MotorsPort for ScriptedPort {
        type Error = PortFailed;
        fn wait(&mut self, timeout: Duration) -> Result<Wake, PortFailed> {
            self.seen += 1;
            if self.seen > self.waits {
                return Ok(Wake::Shutdown);
            }
            if self.goals_at.front().is_some_and(|(at, _)| *at <= self.seen) {
                self.queued.push_back(self.goals_at.pop_front().unwrap().1);
                return Ok(Wake::Notified);
            }
            std::thread::sleep(timeout);
            Ok(Wake::Timeout)
        }
        fn next_goals(&mut self) -> Result<Option<MotorGoals>, PortFailed> {
            Ok(self.queued.pop_front())
        }
        fn publish_state(&mut self, state: &RobotState) -> Result<(), PortFailed> {
            self.states.push(*state);
            Ok(())
        }
        fn frame_done(&mut self, frame_id: u64) -> Result<(), PortFailed> {
            self.done.push(frame_id);
            Ok(())
        }
        fn idle(&mut self) -> Result<(), PortFailed> {
            self.idles += 1;
            Ok(())
        }
        fn stop_requested(&self) -> bool {
            false
        }
    }

    fn elbow_goal(frame_id: u64, deg: f32) -> MotorGoals {
        let mut g = MotorGoals::default();
        let i = NicoJoint::from_name("l_elbow_y").unwrap().index();
        g.goals[i].goal_deg = deg;
        g.goals[i].fresh = 1;
        g.meta.frame_id = frame_id;
        g.meta.capture_ns = 42;
        g
    }

    /// The loop on the emulated servos: a cycle per period whether goals come or not, each
    /// state carries the frame of the goals it answers, every frame is reported done once,
    /// and the servos' torque is off when the loop ends.
    #[test]
    fn cycles_answer_goals_report_frames_once_and_end_with_torque_off() {
        let nico = NicoConfig::load_default().unwrap();
        let cfg = MotorsConfig { reply_timeout_ms: 200, ..MotorsConfig::default() };
        let mut motors = MotorController::open(&nico, &cfg).unwrap();
        let mut port = ScriptedPort {
            goals_at: VecDeque::from([(3, elbow_goal(5, 20.0)), (12, elbow_goal(6, 25.0))]),
            waits: 30,
            queued: VecDeque::new(),
            states: Vec::new(),
            done: Vec::new(),
            idles: 0,
            seen: 0,
        };
        run(&mut motors, &mut port).unwrap();
        assert_eq!(port.done, vec![5, 6]);
        assert!(port.states.len() >= 10, "{} cycles", port.states.len());
        assert_eq!(port.idles + port.done.len(), port.states.len(), "one report per cycle");
        let first_tracking = port.states.iter().position(|s| s.mode == robot_mode::TRACKING).expect("tracking");
        assert!(port.states[..first_tracking].iter().all(|s| s.meta.frame_id == 0 && s.meta.capture_ns > 0));
        let last = port.states.last().unwrap();
        assert_eq!((last.meta.frame_id, last.meta.capture_ns), (6, 42));
        let emulator = motors.emulator().unwrap();
        assert!(nico.joints.iter().all(|j| !emulator.snapshot(j.servo_id).unwrap().torque_enabled));
    }

    /// A failing port ends the loop with its error, and the servos are still shut down.
    #[test]
    fn a_port_error_ends_the_loop_and_the_servos_are_still_shut_down() {
        struct Failing;
        impl MotorsPort for Failing {
            type Error = PortFailed;
            fn wait(&mut self, _: Duration) -> Result<Wake, PortFailed> {
                Ok(Wake::Timeout)
            }
            fn next_goals(&mut self) -> Result<Option<MotorGoals>, PortFailed> {
                Ok(None)
            }
            fn publish_state(&mut self, _: &RobotState) -> Result<(), PortFailed> {
                Err(PortFailed)
            }
            fn frame_done(&mut self, _: u64) -> Result<(), PortFailed> {
                Ok(())
            }
            fn idle(&mut self) -> Result<(), PortFailed> {
                Ok(())
            }
            fn stop_requested(&self) -> bool {
                false
            }
        }
        let nico = NicoConfig::load_default().unwrap();
        let cfg = MotorsConfig { reply_timeout_ms: 200, ..MotorsConfig::default() };
        let mut motors = MotorController::open(&nico, &cfg).unwrap();
        assert!(matches!(run(&mut motors, &mut Failing), Err(StageError::Port(PortFailed))));
        let emulator = motors.emulator().unwrap();
        assert!(nico.joints.iter().all(|j| !emulator.snapshot(j.servo_id).unwrap().torque_enabled));
    }
}
