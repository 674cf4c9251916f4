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
//!
//! A ProMP run's executing phase follows a [`Reference`]: its plan, the [`PhaseClock`] that
//! advances its phase tick by tick, and, for a short while after a `retarget`, the plan it
//! blends from. The loop and the dry run both step a `Reference`, so a change applied at a tick
//! gives the motion the check predicted, bit for bit.
//!
//! # Changing a running skill
//! A `retarget` switches to a new plan at a run tick with a minimum-jerk blend of the two
//! references over [`BLEND_S`]: `r = r_old + w·(r_new − r_old)`, `w = s((k − k₀ + 1)/W)` with
//! the min-jerk `s`, so `w`, `ẇ` and `ẅ` start at 0 and end with `w = 1`, `ẇ = ẅ = 0`: position,
//! velocity and acceleration of the reference stay continuous at both ends, and the jerk is the
//! two references' plus terms in `(r_new − r_old)` and its rates over the window, which the dry
//! run checks against the jerk limit. (Ruckig from the current state was the other choice: it
//! reaches a state, not a trajectory that keeps moving, so it would need a meeting point on the
//! new plan and would leave the ProMP's path in between.) A `speed` change ramps the phase rate
//! from its value to the new one along the same min-jerk profile over [`SPEED_RAMP_S`].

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

/// How long a `retarget` blends the old reference into the new one, s.
pub const BLEND_S: f64 = 0.1;

/// How long a `speed` change ramps the phase rate from its value to the new one, s.
pub const SPEED_RAMP_S: f64 = 0.5;

/// Ticks of `dt` in a window of `seconds` (at least one).
pub fn window_ticks(seconds: f64, dt: f64) -> u64 {
    tick_count(seconds, dt)
}

/// The phase clock of a ProMP run's executing phase: the time fraction τ it has reached, advanced
/// every tick by the phase rate (1: the run's own duration), and the ramp of the rate after a
/// `speed` change. At rate 1 it gives `τ = k / ticks` on run tick k, the [`progress`] of every
/// other motion, to the bit. Fixed size; no allocation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseClock {
    ticks_total: u64,
    /// Run ticks' worth of the run's own duration done so far.
    elapsed: f64,
    /// The rate before the ramp, the rate after it, the first run tick of the ramp and its ticks.
    from_rate: f64,
    to_rate: f64,
    ramp_start: u64,
    ramp_ticks: u64,
}

impl PhaseClock {
    /// A clock for a run of `duration_s` at rate 1, ticking every `dt` s.
    pub fn new(duration_s: f64, dt: f64) -> PhaseClock {
        PhaseClock {
            ticks_total: tick_count(duration_s, dt),
            elapsed: 0.0,
            from_rate: 1.0,
            to_rate: 1.0,
            ramp_start: u64::MAX,
            ramp_ticks: 0,
        }
    }

    /// The phase rate on run tick `run_tick` (1 on the first tick of the executing phase).
    pub fn rate_at(&self, run_tick: u64) -> f64 {
        if run_tick < self.ramp_start {
            return self.from_rate;
        }
        let into = run_tick - self.ramp_start + 1;
        if into >= self.ramp_ticks {
            return self.to_rate;
        }
        let (s, _) = min_jerk(into as f64 / self.ramp_ticks as f64);
        self.from_rate + (self.to_rate - self.from_rate) * s
    }

    /// The last run tick of the latest rate ramp (0 before any).
    pub fn ramp_end(&self) -> u64 {
        if self.ramp_ticks == 0 {
            0
        } else {
            self.ramp_start + self.ramp_ticks - 1
        }
    }

    /// Advances to run tick `run_tick` (one call per tick, in order): the time fraction τ ∈ (0, 1]
    /// reached there.
    pub fn advance(&mut self, run_tick: u64) -> f64 {
        self.elapsed += self.rate_at(run_tick);
        (self.elapsed / self.ticks_total as f64).min(1.0)
    }

    /// Whether the run's time is done (τ reached 1).
    pub fn finished(&self) -> bool {
        self.elapsed >= self.ticks_total as f64
    }

    /// From run tick `at_tick` on, ramps the rate from the one of the tick before to `rate` over
    /// `ramp_ticks` ticks.
    pub fn change_rate(&mut self, rate: f64, at_tick: u64, ramp_ticks: u64) {
        self.from_rate = self.rate_at(at_tick.saturating_sub(1));
        self.to_rate = rate;
        self.ramp_start = at_tick;
        self.ramp_ticks = ramp_ticks.max(1);
    }
}

/// Where a [`Reference`] switched plans: the first run tick on the new plan and the ticks of
/// the blend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Switch {
    /// First run tick whose reference blends in the new plan.
    pub tick: u64,
    /// Ticks of the blend ([`BLEND_S`]).
    pub ticks: u64,
}

impl Switch {
    /// The new plan's weight on run tick `run_tick` (≥ `tick`): min-jerk from 0 to 1.
    pub fn weight(&self, run_tick: u64) -> f64 {
        let into = run_tick.saturating_sub(self.tick) + 1;
        min_jerk(into as f64 / self.ticks as f64).0
    }

    /// The last run tick of the blend.
    pub fn end(&self) -> u64 {
        self.tick + self.ticks - 1
    }
}

/// The pose `w` of the way from `old` to `new`: positions interpolated, orientations slerped.
pub fn blend(old: &TargetPose, new: &TargetPose, w: f64) -> TargetPose {
    TargetPose {
        pos: old.pos + (new.pos - old.pos) * w,
        // Opposite orientations have no shortest arc: take the new one.
        quat: old.quat.try_slerp(&new.quat, w, 1e-12).unwrap_or(new.quat),
    }
}

/// What gives a ProMP run's target pose at a phase: a [`Plan`], or a plan its check made.
pub trait Targets {
    /// Target TCP pose at phase `z` ∈ [0, 1] (allocation-free; runs every tick).
    fn target_at(&mut self, z: f64) -> TargetPose;
}

impl Targets for Plan {
    fn target_at(&mut self, z: f64) -> TargetPose {
        Plan::target_at(self, z)
    }
}

impl<T: Targets + ?Sized> Targets for Box<T> {
    fn target_at(&mut self, z: f64) -> TargetPose {
        (**self).target_at(z)
    }
}

/// What the executing phase of a ProMP run follows (see the module docs): a plan, the phase
/// clock, and for [`BLEND_S`] after a switch the plan it blends from. `P` holds the plans (the
/// loop's boxes; the dry run's copies). No allocation.
#[derive(Debug)]
pub struct Reference<P> {
    plan: P,
    blend: Option<(P, Switch)>,
    clock: PhaseClock,
    revision: u32,
}

impl<P: Targets> Reference<P> {
    /// Follows `plan` over `duration_s` at rate 1, ticking every `dt` s.
    pub fn new(plan: P, duration_s: f64, dt: f64) -> Reference<P> {
        Reference {
            plan,
            blend: None,
            clock: PhaseClock::new(duration_s, dt),
            revision: 0,
        }
    }

    /// Run tick `run_tick` (one call per tick, in order, from 1): the phase and the target.
    pub fn next(&mut self, run_tick: u64) -> (f64, TargetPose) {
        let z = promp_phase(self.clock.advance(run_tick));
        let new = self.plan.target_at(z);
        let target = match &mut self.blend {
            Some((old, switch)) => blend(&old.target_at(z), &new, switch.weight(run_tick)),
            None => new,
        };
        (z, target)
    }

    /// Whether the run's time is done.
    pub fn finished(&self) -> bool {
        self.clock.finished()
    }

    /// After run tick `run_tick`: the plan blended from, once the blend is over.
    pub fn take_blended_out(&mut self, run_tick: u64) -> Option<P> {
        match &self.blend {
            Some((_, switch)) if run_tick >= switch.end() => self.blend.take().map(|(p, _)| p),
            _ => None,
        }
    }

    /// From run tick `at_tick` on, blends from the current plan into `plan` over `ticks`; gives
    /// back a plan an unfinished earlier blend still held.
    pub fn switch(&mut self, plan: P, at_tick: u64, ticks: u64) -> Option<P> {
        let old = std::mem::replace(&mut self.plan, plan);
        let earlier = self.blend.replace((
            old,
            Switch {
                tick: at_tick,
                ticks: ticks.max(1),
            },
        ));
        self.revision += 1;
        earlier.map(|(p, _)| p)
    }

    /// From run tick `at_tick` on, ramps the phase rate to `rate` over `ramp_ticks`.
    pub fn change_rate(&mut self, rate: f64, at_tick: u64, ramp_ticks: u64) {
        self.clock.change_rate(rate, at_tick, ramp_ticks);
        self.revision += 1;
    }

    /// The plan followed (blended into, during a blend).
    pub fn plan(&self) -> &P {
        &self.plan
    }

    /// The phase clock.
    pub fn clock(&self) -> &PhaseClock {
        &self.clock
    }

    /// The last run tick at which a change still acts (the end of the latest blend or rate
    /// ramp; 0 before any): a new change must come after it.
    pub fn busy_until(&self) -> u64 {
        let blend = self.blend.as_ref().map_or(0, |(_, s)| s.end());
        blend.max(self.clock.ramp_end())
    }

    /// Changes applied so far.
    pub fn revision(&self) -> u32 {
        self.revision
    }

    /// Ends the reference: the plan and the one still blended from, if any.
    pub fn into_plans(self) -> (P, Option<P>) {
        (self.plan, self.blend.map(|(p, _)| p))
    }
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
    fn the_phase_clock_at_rate_one_is_the_progress_of_every_motion() {
        let mut clock = PhaseClock::new(1.234, 1e-3);
        let ticks = tick_count(1.234, 1e-3);
        for k in 1..=ticks {
            assert_eq!(clock.advance(k).to_bits(), progress(k - 1, ticks).to_bits());
            assert_eq!(clock.finished(), k == ticks);
        }
    }

    #[test]
    fn a_rate_ramp_is_continuous_and_reaches_its_rate() {
        let mut clock = PhaseClock::new(2.0, 1e-3);
        clock.change_rate(2.0, 101, 500);
        assert_eq!(clock.rate_at(100), 1.0);
        assert!(clock.rate_at(101) > 1.0 && clock.rate_at(101) < 1.0 + 1e-6);
        assert_eq!(clock.rate_at(600), 2.0);
        assert_eq!(clock.ramp_end(), 600);
        let steps: Vec<f64> = (100..=601)
            .map(|k| clock.rate_at(k + 1) - clock.rate_at(k))
            .collect();
        assert!(steps.iter().all(|d| *d >= 0.0 && *d < 0.01), "{steps:?}");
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
