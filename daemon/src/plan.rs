//! What the real-time thread executes: a ProMP [`Plan`] or a straight-line [`LinearPlan`].
//!
//! Plans are built and checked (see [`crate::feasibility::check`]) by the supervisor, boxed,
//! and handed to the loop through the command queue; the loop returns the boxes through
//! [`crate::rt::RtHandle::retired`] so they are freed off the real-time thread.

use crate::Vector7;
use mimic_promp::{task_space::pose_from_task, Evaluator};
use nalgebra::{UnitQuaternion, Vector3};

/// Capacity of a skill name in bytes (UTF-8, NUL padded).
pub const SKILL_NAME_LEN: usize = 64;

/// A ProMP motion: everything the loop needs, preallocated.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Caller-chosen id, echoed in every event and telemetry sample of this motion.
    pub run_id: u64,
    /// Skill name, UTF-8, NUL padded (see [`skill_name_bytes`]).
    pub skill: [u8; SKILL_NAME_LEN],
    /// Configured evaluator of the weights to execute (mean or a seeded sample).
    pub evaluator: Evaluator,
    /// Task dimensions: 3 (position; orientation = reference) or 6 (position + rotation vector).
    pub dims: usize,
    /// Execution time of phase 0 → 1, s.
    pub duration_s: f64,
    /// Reference orientation R_ref of the task space (`R = R_ref · Exp(r)`).
    pub reference_orientation: UnitQuaternion<f64>,
    /// Joint configuration at phase 0; filled by [`crate::feasibility::check`].
    pub q_start: Vector7<f64>,
    /// Simulator only: put every loose object back at the scene's start when the executing phase
    /// begins (`run_flags::RESET_OBJECTS`), so repeated runs are bit-identical.
    pub reset_objects: bool,
}

/// A Cartesian straight line from wherever the TCP is commanded now, with minimum-jerk timing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearPlan {
    /// Caller-chosen id.
    pub run_id: u64,
    /// Goal TCP position, m (robot base frame).
    pub target_pos: Vector3<f64>,
    /// Goal TCP orientation (slerped from the start orientation).
    pub target_quat: UnitQuaternion<f64>,
    /// Motion time, s.
    pub duration_s: f64,
}

/// A target TCP state at one phase.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetPose {
    /// Position, m.
    pub pos: Vector3<f64>,
    /// Orientation.
    pub quat: UnitQuaternion<f64>,
    /// Linear velocity, m/s (d/dz divided by the duration).
    pub lin_vel: Vector3<f64>,
}

/// Why a plan cannot be executed at all (checked before feasibility).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// `dims` must be 3 or 6.
    #[error("plan has {dims} task dimensions; the executor needs 3 (x,y,z) or 6 (x,y,z,rx,ry,rz)")]
    Dims {
        /// What the plan said.
        dims: usize,
    },
    /// The evaluator has no weights.
    #[error("plan evaluator is not configured (no weights loaded)")]
    NotConfigured,
    /// The evaluator's dimension count differs from `dims`.
    #[error("plan says {dims} dimensions but its evaluator has {evaluator}")]
    DimsMismatch {
        /// `Plan::dims`.
        dims: usize,
        /// `Evaluator::dims()`.
        evaluator: usize,
    },
    /// Duration not finite or outside the supported range.
    #[error("duration {value} s is out of range: use {min} s ≤ duration ≤ {max} s")]
    Duration {
        /// Offending value.
        value: f64,
        /// Smallest allowed.
        min: f64,
        /// Largest allowed.
        max: f64,
    },
    /// A non-finite number in the reference orientation, targets or start configuration.
    #[error("plan field `{field}` contains NaN or infinity")]
    NonFinite {
        /// Which field.
        field: &'static str,
    },
}

/// Shortest motion the executor accepts, s.
pub const MIN_DURATION_S: f64 = 0.05;
/// Longest motion the executor accepts, s (one hour).
pub const MAX_DURATION_S: f64 = 3600.0;

/// Encodes a skill name into the fixed NUL-padded field, truncating at a UTF-8 boundary.
pub fn skill_name_bytes(name: &str) -> [u8; SKILL_NAME_LEN] {
    let mut out = [0u8; SKILL_NAME_LEN];
    let mut end = name.len().min(SKILL_NAME_LEN);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&name.as_bytes()[..end]);
    out
}

/// Decodes a NUL-padded skill name (invalid UTF-8 is cut at the first bad byte).
pub fn skill_name_str(bytes: &[u8; SKILL_NAME_LEN]) -> &str {
    let end = bytes.iter().position(|b| *b == 0).unwrap_or(SKILL_NAME_LEN);
    match std::str::from_utf8(&bytes[..end]) {
        Ok(s) => s,
        Err(e) => std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or(""),
    }
}

fn check_duration(d: f64) -> Result<(), PlanError> {
    if d.is_finite() && (MIN_DURATION_S..=MAX_DURATION_S).contains(&d) {
        Ok(())
    } else {
        Err(PlanError::Duration {
            value: d,
            min: MIN_DURATION_S,
            max: MAX_DURATION_S,
        })
    }
}

impl Plan {
    /// A plan for `evaluator` (q_start = 0 until the feasibility check fills it).
    pub fn new(
        run_id: u64,
        skill: &str,
        evaluator: Evaluator,
        duration_s: f64,
        reference_orientation: UnitQuaternion<f64>,
    ) -> Plan {
        Plan {
            run_id,
            skill: skill_name_bytes(skill),
            dims: evaluator.dims(),
            evaluator,
            duration_s,
            reference_orientation,
            q_start: Vector7::zeros(),
            reset_objects: false,
        }
    }

    /// The skill name as text.
    pub fn skill_name(&self) -> &str {
        skill_name_str(&self.skill)
    }

    /// Structural checks (dims, duration, finiteness); no kinematics.
    pub fn validate(&self) -> Result<(), PlanError> {
        if self.dims != 3 && self.dims != 6 {
            return Err(PlanError::Dims { dims: self.dims });
        }
        if !self.evaluator.is_configured() {
            return Err(PlanError::NotConfigured);
        }
        if self.evaluator.dims() != self.dims {
            return Err(PlanError::DimsMismatch {
                dims: self.dims,
                evaluator: self.evaluator.dims(),
            });
        }
        check_duration(self.duration_s)?;
        if !self
            .reference_orientation
            .coords
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(PlanError::NonFinite {
                field: "reference_orientation",
            });
        }
        if !self.q_start.iter().all(|v| v.is_finite()) {
            return Err(PlanError::NonFinite { field: "q_start" });
        }
        Ok(())
    }

    /// Target TCP pose at phase `z` ∈ [0, 1] (allocation-free; runs every tick).
    pub fn target_at(&mut self, z: f64) -> TargetPose {
        let (y, dy) = self.evaluator.update(z);
        let n = self.dims.min(6);
        let (pos, quat) = pose_from_task(&y.as_slice()[..n], &self.reference_orientation);
        let inv_t = 1.0 / self.duration_s;
        TargetPose {
            pos,
            quat,
            lin_vel: Vector3::new(dy[0], dy[1], dy[2]) * inv_t,
        }
    }
}

impl LinearPlan {
    /// Structural checks: finite target, duration in range.
    pub fn validate(&self) -> Result<(), PlanError> {
        check_duration(self.duration_s)?;
        if !self.target_pos.iter().all(|v| v.is_finite()) {
            return Err(PlanError::NonFinite {
                field: "target_pos",
            });
        }
        if !self.target_quat.coords.iter().all(|v| v.is_finite()) {
            return Err(PlanError::NonFinite {
                field: "target_quat",
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skill_names_round_trip_and_truncate() {
        let b = skill_name_bytes("Angle");
        assert_eq!(skill_name_str(&b), "Angle");
        let long = "é".repeat(40); // 80 bytes
        let b = skill_name_bytes(&long);
        assert_eq!(skill_name_str(&b).len(), 64);
    }
}
