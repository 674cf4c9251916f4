//! What the real-time thread executes: a ProMP [`Plan`] or a straight-line [`LinearPlan`].
//!
//! Plans are built by the supervisor; a ProMP plan reaches the loop only as the
//! [`crate::feasibility::CheckedPlan`] its feasibility check produced. Boxed, they travel through
//! the command queue, and the loop returns the boxes ([`crate::protocol::Retired`]) so they are
//! freed off the real-time thread.
//!
//! The rules every plan obeys are defined here once: which task spaces the executor drives
//! ([`is_executable_dims`]), how long a motion may take ([`check_duration`]), how many ticks it
//! takes ([`tick_count`]), how its phase advances with them ([`progress`], [`promp_phase`]) and
//! when it leaves the workspace ([`leaves_workspace`]): the loop follows these, and the
//! feasibility dry run predicts the loop with them.

use mimic_promp::timing::{min_jerk, ramped_phase};
use mimic_promp::{task_space::pose_from_task, Evaluator};
use mimic_shm_schema::{is_motion_duration, Name, MAX_DURATION_S, MIN_DURATION_S};
use mimic_sim::scene::Workspace;
use nalgebra::{UnitQuaternion, Vector3};

/// The task spaces the executor drives, for messages: 3 dims (position; the orientation is the
/// reference) or 6 (position and a rotation vector).
pub const EXECUTABLE_DIMS: &str = "3 (x,y,z) or 6 (x,y,z,rx,ry,rz)";

/// Whether the executor drives a task space of `dims` dimensions ([`EXECUTABLE_DIMS`]).
pub fn is_executable_dims(dims: usize) -> bool {
    dims == 3 || dims == 6
}

/// Fraction of a ProMP run's time over which its phase rate rises from zero at the start and
/// falls back to zero at the end ([`mimic_promp::timing::ramped_phase`]). A ProMP's mean rarely
/// starts or ends at rest; without the ramps the arm would jump from rest to the skill's start
/// velocity in one tick (and back at the end). Over 10 % of the time the phase runs 11 % faster
/// in between, so the run takes the same time and follows the same path.
pub const PHASE_RAMP: f64 = 0.1;

/// Whether a target at `p` leaves the workspace `ws` for a motion that started
/// `start_outside_m` outside it (0 inside): a motion may bring the arm back in from where it is,
/// never take it further out (by more than rounding). The loop's rule and the check's.
pub fn leaves_workspace(ws: &Workspace, p: [f64; 3], start_outside_m: f64) -> bool {
    // `distance_outside` is infinite for a NaN coordinate.
    ws.distance_outside(p) > start_outside_m + 1e-9
}

/// Ticks of `dt` a motion of `duration_s` takes (at least one).
pub fn tick_count(duration_s: f64, dt: f64) -> u64 {
    ((duration_s / dt).round() as u64).max(1)
}

/// Fraction of a motion's time done after tick `tick` (0-based) of `ticks`, in (0, 1].
pub fn progress(tick: u64, ticks: u64) -> f64 {
    ((tick + 1) as f64 / ticks as f64).min(1.0)
}

/// The ProMP phase at time fraction `tau` of a run: [`PHASE_RAMP`] at both ends.
pub fn promp_phase(tau: f64) -> f64 {
    ramped_phase(tau, PHASE_RAMP).0
}

/// A ProMP motion: everything the loop needs, preallocated.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Caller-chosen id, echoed in every event and telemetry sample of this motion.
    pub run_id: u64,
    /// Skill name.
    pub skill: Name,
    /// Configured evaluator of the weights to execute (mean or a seeded sample).
    pub evaluator: Evaluator,
    /// Task dimensions: 3 (position; orientation = reference) or 6 (position + rotation vector).
    pub dims: usize,
    /// Execution time of phase 0 → 1, s.
    pub duration_s: f64,
    /// Reference orientation R_ref of the task space (`R = R_ref · Exp(r)`).
    pub reference_orientation: UnitQuaternion<f64>,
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

/// A target TCP pose at one phase.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetPose {
    /// Position, m.
    pub pos: Vector3<f64>,
    /// Orientation.
    pub quat: UnitQuaternion<f64>,
}

/// Why a plan cannot be executed at all (checked before feasibility).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// `dims` must be executable ([`is_executable_dims`]).
    #[error("plan has {dims} task dimensions; the executor needs {EXECUTABLE_DIMS}")]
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
    /// A non-finite number in the reference orientation or the targets.
    #[error("plan field `{field}` contains NaN or infinity")]
    NonFinite {
        /// Which field.
        field: &'static str,
    },
}

/// Checks a motion duration against the limits every motion obeys
/// ([`mimic_shm_schema::is_motion_duration`]).
pub fn check_duration(d: f64) -> Result<(), PlanError> {
    if is_motion_duration(d) {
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
    /// A plan for `evaluator` (the skill name is cut to the wire's [`Name`] capacity).
    pub fn new(
        run_id: u64,
        skill: &str,
        evaluator: Evaluator,
        duration_s: f64,
        reference_orientation: UnitQuaternion<f64>,
    ) -> Plan {
        Plan {
            run_id,
            skill: Name::truncated(skill),
            dims: evaluator.dims(),
            evaluator,
            duration_s,
            reference_orientation,
            reset_objects: false,
        }
    }

    /// The skill name as text.
    pub fn skill_name(&self) -> &str {
        self.skill.as_str().unwrap_or_default()
    }

    /// Structural checks (dims, duration, finiteness); no kinematics.
    pub fn validate(&self) -> Result<(), PlanError> {
        if !is_executable_dims(self.dims) {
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
        Ok(())
    }

    /// Target TCP pose at phase `z` ∈ [0, 1] (allocation-free; runs every tick).
    pub fn target_at(&mut self, z: f64) -> TargetPose {
        let (y, _) = self.evaluator.update(z);
        let n = self.dims.min(6);
        let (pos, quat) = pose_from_task(&y.as_slice()[..n], &self.reference_orientation);
        TargetPose { pos, quat }
    }
}

impl LinearPlan {
    /// Target TCP pose at time fraction `tau` of a line that starts at `from`: minimum-jerk
    /// timing along the segment, orientation slerped (allocation-free; runs every tick).
    pub fn target_at(&self, from: &(Vector3<f64>, UnitQuaternion<f64>), tau: f64) -> TargetPose {
        let (s, _) = min_jerk(tau);
        TargetPose {
            pos: from.0 + (self.target_pos - from.0) * s,
            quat: from.1.slerp(&self.target_quat, s),
        }
    }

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
    fn skill_names_are_cut_to_the_wire_capacity() {
        let plan =
            |name: &str| Plan::new(1, name, Evaluator::empty(), 1.0, UnitQuaternion::identity());
        assert_eq!(plan("Angle").skill_name(), "Angle");
        let long = "é".repeat(40); // 80 bytes; cut at a character boundary
        assert_eq!(plan(&long).skill_name().len(), 62);
    }

    #[test]
    fn durations_obey_the_wire_limits() {
        for (d, ok) in [
            (MIN_DURATION_S, true),
            (MAX_DURATION_S, true),
            (0.01, false),
            (f64::NAN, false),
        ] {
            assert_eq!(check_duration(d).is_ok(), ok, "{d}");
        }
    }
}
