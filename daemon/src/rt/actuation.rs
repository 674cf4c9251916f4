//! How the executor's commands reach the simulated actuators: joint position targets (with the
//! servos' velocity feed-forward) and the gripper opening, calibrated once from the model's
//! actuator parameters.

use mimic_sim::panda::{Arm, Vector7, ACTUATOR_NAMES, NJ};
use mimic_sim::{Data, Model};

/// Why the model's actuators cannot take the executor's commands.
#[derive(Debug, thiserror::Error)]
pub enum ActuationError {
    /// An arm actuator is not an affine position servo.
    #[error(
        "actuator `{name}` is not a position servo (gainprm[0]={gain}, biasprm[1]={bias}); \
         the executor writes joint position targets"
    )]
    NotAPositionServo {
        /// The actuator.
        name: &'static str,
        /// Its `gainprm[0]`.
        gain: f64,
        /// Its `biasprm[1]`.
        bias: f64,
    },
}

/// The actuator calibration the executor needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// `kv/kp` per arm joint: the target offset per rad/s that cancels the servo's damping.
    kv_over_kp: [f64; NJ],
    /// Gripper `ctrl` per metre of opening between the fingers.
    gripper_ctrl_per_m: f64,
    /// The gripper's control range.
    gripper_ctrl_range: (f64, f64),
}

impl Actuation {
    /// Reads the servo parameters of `arm`'s actuators in `m`.
    pub fn new(m: &Model, arm: &Arm) -> Result<Actuation, ActuationError> {
        let mut kv_over_kp = [0.0; NJ];
        for (i, a) in arm.actuator.iter().enumerate() {
            let (gain, bias) = (m.actuator_gainprm(*a), m.actuator_biasprm(*a));
            let (kp, b1, b2) = (gain[0], bias[1], bias[2]);
            // Affine position servo: force = kp·ctrl − kp·q − kv·q̇ (biasprm = [0, −kp, −kv]).
            if !(kp > 0.0 && (b1 + kp).abs() < 1e-9 * kp) {
                return Err(ActuationError::NotAPositionServo {
                    name: ACTUATOR_NAMES[i],
                    gain: kp,
                    bias: b1,
                });
            }
            kv_over_kp[i] = -b2 / kp;
        }
        let (gain, b1) = (
            m.actuator_gainprm(arm.gripper)[0],
            m.actuator_biasprm(arm.gripper)[1],
        );
        // Equilibrium gain·ctrl + b1·L = 0 with L = one finger's travel = width / 2.
        let gripper_ctrl_per_m = if gain > 0.0 && b1 < 0.0 {
            -b1 / gain * 0.5
        } else {
            0.0
        };
        Ok(Actuation {
            kv_over_kp,
            gripper_ctrl_per_m,
            gripper_ctrl_range: m
                .actuator_ctrl_range(arm.gripper)
                .unwrap_or((f64::MIN, f64::MAX)),
        })
    }

    /// Writes the actuator targets: joint positions `q` (plus `kv/kp · qd` when `feedforward`)
    /// and the gripper opening `gripper_width` (m between the fingers).
    pub fn write(
        &self,
        d: &mut Data,
        arm: &Arm,
        q: &Vector7,
        qd: &Vector7,
        gripper_width: f64,
        feedforward: bool,
    ) {
        let ctrl = d.ctrl_mut();
        for i in 0..NJ {
            let ff = if feedforward {
                self.kv_over_kp[i] * qd[i]
            } else {
                0.0
            };
            ctrl[arm.actuator[i].index()] = q[i] + ff;
        }
        ctrl[arm.gripper.index()] = (gripper_width * self.gripper_ctrl_per_m)
            .clamp(self.gripper_ctrl_range.0, self.gripper_ctrl_range.1);
    }
}
