//! Jerk-limited joint-space motions (Ruckig): the loop's approaches and stops, and the
//! feasibility check's replay of an approach.
//!
//! [`JointMotion`] has Ruckig's shape: configured once (all storage inside, stack-sized for 7
//! DOF), a new target via [`JointMotion::start_move`] / [`JointMotion::start_stop`], then one
//! [`JointMotion::update`] per tick.

use mimic_sim::panda::Vector7;
use rsruckig::prelude::*;

use crate::limits::JointLimits;

/// Fraction of the joint limits the approach to a run's start uses: the loop's approach and the
/// feasibility check's replay of it.
pub const APPROACH_SCALE: f64 = 0.3;

/// One tick of a joint motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionStep {
    /// Position for this tick, rad.
    pub q: Vector7,
    /// Velocity, rad/s.
    pub qd: Vector7,
    /// Acceleration, rad/s².
    pub qdd: Vector7,
    /// True once the motion has reached its target state.
    pub finished: bool,
}

/// Why Ruckig refused a motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum MotionError {
    /// Ruckig returned an error code (see `rsruckig::RuckigResult`).
    #[error("Ruckig could not compute a trajectory (result code {0})")]
    Ruckig(i32),
    /// `update` was called with no motion started.
    #[error("no motion is active")]
    Inactive,
}

/// A 7-DOF Ruckig generator with its input/output buffers.
pub struct JointMotion {
    otg: Ruckig<7, IgnoreErrorHandler>,
    input: InputParameter<7>,
    output: OutputParameter<7>,
    active: bool,
    last: MotionStep,
}

impl std::fmt::Debug for JointMotion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JointMotion")
            .field("active", &self.active)
            .field("last", &self.last)
            .finish()
    }
}

fn set7(dst: &mut DataArrayOrVec<f64, 7>, v: &Vector7) {
    for i in 0..7 {
        dst[i] = v[i];
    }
}

fn get7(src: &DataArrayOrVec<f64, 7>) -> Vector7 {
    Vector7::from_fn(|i, _| src[i])
}

impl JointMotion {
    /// A generator for control cycle `dt` seconds.
    pub fn new(dt: f64) -> JointMotion {
        JointMotion {
            otg: Ruckig::new(None, dt),
            input: InputParameter::new(None),
            output: OutputParameter::new(None),
            active: false,
            last: MotionStep {
                q: Vector7::zeros(),
                qd: Vector7::zeros(),
                qdd: Vector7::zeros(),
                finished: true,
            },
        }
    }

    fn set_state_and_limits(
        &mut self,
        q: &Vector7,
        qd: &Vector7,
        qdd: &Vector7,
        limits: &JointLimits,
        scale: f64,
    ) {
        set7(&mut self.input.current_position, q);
        set7(&mut self.input.current_velocity, qd);
        set7(&mut self.input.current_acceleration, qdd);
        set7(&mut self.input.max_velocity, &(limits.qd_max * scale));
        set7(&mut self.input.max_acceleration, &(limits.qdd_max * scale));
        set7(&mut self.input.max_jerk, &(limits.qddd_max * scale));
        self.input.target_velocity.iter_mut().for_each(|v| *v = 0.0);
        self.input
            .target_acceleration
            .iter_mut()
            .for_each(|v| *v = 0.0);
    }

    /// Time-synchronised jerk-limited move from the current state to `target` (at rest), under
    /// `scale` × the limits. The trajectory is computed on the first [`JointMotion::update`].
    pub fn start_move(
        &mut self,
        q: &Vector7,
        qd: &Vector7,
        qdd: &Vector7,
        target: &Vector7,
        limits: &JointLimits,
        scale: f64,
    ) {
        self.set_state_and_limits(q, qd, qdd, limits, scale);
        self.input.control_interface = ControlInterface::Position;
        self.input.synchronization = Synchronization::Time;
        set7(&mut self.input.target_position, target);
        self.active = true;
    }

    /// Decelerates from the current state to zero velocity as fast as `scale` × the limits allow
    /// (velocity interface, each joint independently: the shortest stop).
    pub fn start_stop(
        &mut self,
        q: &Vector7,
        qd: &Vector7,
        qdd: &Vector7,
        limits: &JointLimits,
        scale: f64,
    ) {
        self.set_state_and_limits(q, qd, qdd, limits, scale);
        self.input.control_interface = ControlInterface::Velocity;
        self.input.synchronization = Synchronization::None;
        set7(&mut self.input.target_position, q);
        self.active = true;
    }

    /// Whether a motion is in progress.
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// Abandons the current motion.
    pub fn cancel(&mut self) {
        self.active = false;
    }

    /// Advances one cycle. After the final state is reached, keeps returning it with
    /// `finished = true`.
    pub fn update(&mut self) -> Result<MotionStep, MotionError> {
        if !self.active {
            return if self.last.finished {
                Ok(self.last)
            } else {
                Err(MotionError::Inactive)
            };
        }
        let res = self.otg.update(&self.input, &mut self.output);
        let finished = match res {
            Ok(RuckigResult::Working) => false,
            Ok(RuckigResult::Finished) => true,
            Ok(other) => {
                self.active = false;
                return Err(MotionError::Ruckig(other as i32));
            }
            Err(_) => {
                self.active = false;
                return Err(MotionError::Ruckig(RuckigResult::Error as i32));
            }
        };
        self.output.pass_to_input(&mut self.input);
        self.last = MotionStep {
            q: get7(&self.output.new_position),
            qd: get7(&self.output.new_velocity),
            qdd: get7(&self.output.new_acceleration),
            finished,
        };
        if finished {
            self.active = false;
        }
        Ok(self.last)
    }

    /// Duration of the current trajectory, s (valid after the first update).
    pub fn duration(&self) -> f64 {
        self.output.trajectory.get_duration()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn move_respects_limits_and_arrives() {
        let l = JointLimits::panda();
        let mut m = JointMotion::new(0.001);
        let q0 = Vector7::zeros();
        let target = Vector7::from([0.5, -0.3, 0.2, -0.1, 0.4, 0.3, -0.6]);
        m.start_move(&q0, &q0, &q0, &target, &l, 0.5);
        let mut last = None;
        for _ in 0..20_000 {
            let s = m.update().expect("ruckig");
            for i in 0..7 {
                assert!(s.qd[i].abs() <= 0.5 * l.qd_max[i] + 1e-9);
                assert!(s.qdd[i].abs() <= 0.5 * l.qdd_max[i] + 1e-6);
            }
            if s.finished {
                last = Some(s);
                break;
            }
        }
        let s = last.expect("finished");
        assert!((s.q - target).amax() < 1e-9);
        assert!(s.qd.amax() < 1e-9);
    }

    #[test]
    fn stop_reaches_rest() {
        let l = JointLimits::panda();
        let mut m = JointMotion::new(0.001);
        let q0 = Vector7::zeros();
        let qd = Vector7::from([1.0, -1.0, 0.5, 0.0, 2.0, 0.1, 0.0]);
        m.start_stop(&q0, &qd, &Vector7::zeros(), &l, 1.0);
        let mut n = 0;
        loop {
            let s = m.update().expect("ruckig");
            n += 1;
            if s.finished {
                assert!(s.qd.amax() < 1e-9);
                break;
            }
            assert!(n < 5000, "stop did not finish");
        }
        // 2 rad/s at 15 rad/s² needs ≈ 0.13 s plus jerk ramps.
        assert!(n > 100 && n < 400, "{n} ticks");
    }
}
