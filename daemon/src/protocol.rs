//! What the real-time loop and the supervisor exchange: [`RtCommand`]s in, [`RtEvent`]s and
//! [`Retired`] boxes out, over lock-free queues; plus the per-tick context ([`TickInfo`]) and the
//! loop-owned outputs ([`Outbox`]) the executor writes to.
//!
//! Everything here is plain data or a boxed plan: the loop never allocates or frees. Boxes it is
//! done with go back to the supervisor as [`Retired`] to be dropped there.

use crossbeam::queue::ArrayQueue;
use mimic_shm_schema::Name;

use crate::feasibility::{CheckedChange, CheckedPlan};
use crate::limits::MotionLimitExceeded;
use crate::plan::LinearPlan;

/// The skill name a linear move reports (in [`RunResult::skill`] and its events).
pub const LINEAR_MOVE_NAME: &str = "linear";

/// A command to the loop.
#[derive(Debug)]
pub enum RtCommand {
    /// Approach the plan's checked start, then execute the ProMP (accepted when idle or holding).
    Run(Box<CheckedPlan>),
    /// Straight Cartesian line from the current commanded pose (accepted when idle or holding).
    Linear(Box<LinearPlan>),
    /// Change the running ProMP run from a run tick on (a retarget or a speed change); applied
    /// at that tick or refused.
    Change(Box<CheckedChange>),
    /// Set the gripper opening, m (within `Arm::gripper_width_range`).
    Gripper {
        /// Opening between the fingers, m.
        width_m: f64,
    },
    /// Smooth jerk-limited stop to rest; the run is abandoned.
    Stop,
    /// Fastest jerk-limited stop (full limits); the run is abandoned.
    EStop,
    /// Start a new statistics window (`mimic jitter`).
    ResetWindow,
    /// End the loop.
    Shutdown,
}

/// A consumed box returned to the supervisor, to be dropped off the real-time thread.
#[derive(Debug)]
pub enum Retired {
    /// A finished, stopped or rejected plan.
    Plan(Box<CheckedPlan>),
    /// A finished, stopped or rejected linear move.
    Linear(Box<LinearPlan>),
    /// An applied, refused or abandoned change of a run (a retarget's plan that was blended
    /// out comes back as [`Retired::Plan`]).
    Change(Box<CheckedChange>),
}

/// Why the loop stopped a motion on its own.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum FaultReason {
    /// The IK residual stayed above the fault threshold.
    IkDiverged {
        /// Position residual, m.
        residual_pos_m: f64,
        /// Orientation residual, rad.
        residual_rot_rad: f64,
    },
    /// NaN or infinity in a target, the IK or the simulated state.
    NonFinite,
    /// MuJoCo reported an error or an instability warning (it may have reset the state).
    Simulator,
    /// The arm did not come to rest at the plan's start.
    SettleTimeout {
        /// Joint error when giving up, rad.
        error_rad: f64,
    },
    /// Ruckig could not compute a motion.
    Motion,
    /// A commanded joint step would exceed a velocity or acceleration limit: the loop stops
    /// rather than slow the motion down behind its target.
    JointMotion(MotionLimitExceeded),
    /// The TCP target left the workspace box (for z below: the floor).
    OutsideWorkspace {
        /// Axis, 0 = x, 1 = y, 2 = z.
        axis: usize,
        /// The target's coordinate, m.
        value_m: f64,
        /// The bound it crossed, m.
        bound_m: f64,
        /// Whether it is the lower bound.
        below: bool,
    },
}

impl std::fmt::Display for FaultReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FaultReason::IkDiverged { residual_pos_m, residual_rot_rad } => write!(
                f,
                "IK diverged (residual {:.1} mm, {:.3} rad): the target left the reachable workspace",
                residual_pos_m * 1e3,
                residual_rot_rad
            ),
            FaultReason::NonFinite => write!(f, "NaN or infinity in the target or the simulated state"),
            FaultReason::Simulator => write!(f, "MuJoCo reported an instability; the state was reset"),
            FaultReason::SettleTimeout { error_rad } => {
                write!(f, "arm did not settle at the start pose (error {error_rad:.4} rad): blocked or in contact?")
            }
            FaultReason::Motion => write!(f, "the jerk-limited motion generator refused the move"),
            FaultReason::JointMotion(e) => write!(
                f,
                "commanded {e}: the target moves faster than the arm can follow, or out of its reach"
            ),
            FaultReason::OutsideWorkspace { axis, value_m, bound_m, below } => write!(
                f,
                "TCP target at {} = {:.1} mm, {}",
                mimic_sim::scene::AXES.get(*axis).copied().unwrap_or("?"),
                value_m * 1e3,
                mimic_sim::scene::outside_workspace_phrase(*axis, *bound_m, *below)
            ),
        }
    }
}

/// Why the loop refused a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum RejectReason {
    /// A motion is in progress; stop it first or wait.
    Busy,
    /// The plan failed its structural checks (`Plan::validate`) or its start lies outside the
    /// joint limits: the loop's last line of defence behind the feasibility check.
    InvalidPlan,
    /// Gripper width outside the model's range (`Arm::gripper_width_range`).
    InvalidGripperWidth,
    /// A change names a run that is not the one approaching or executing.
    ChangeNotRunning,
    /// A change does not follow the last one the loop accepted (its revision is not the next),
    /// or too many wait.
    ChangeOutOfOrder,
    /// The run was past a change's tick when the change arrived (or an earlier one was refused).
    ChangeLate,
}

impl RejectReason {
    /// Whether it refuses a change of a run (the run goes on).
    pub fn is_change(self) -> bool {
        matches!(
            self,
            RejectReason::ChangeNotRunning
                | RejectReason::ChangeOutOfOrder
                | RejectReason::ChangeLate
        )
    }
}

/// Summary of a completed run (ProMP or linear).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunResult {
    /// The run's id.
    pub run_id: u64,
    /// Skill name; [`LINEAR_MOVE_NAME`] for linear moves.
    pub skill: Name,
    /// True for a linear move.
    pub linear: bool,
    /// Executed (tracked) ticks.
    pub ticks: u64,
    /// Tracked duration, s.
    pub duration_s: f64,
    /// Approach and settling time before executing, s.
    pub approach_s: f64,
    /// RMS of the TCP position error (actual vs target), m.
    pub tracking_rms_m: f64,
    /// Largest TCP position error, m.
    pub tracking_max_m: f64,
    /// RMS of the TCP orientation error, rad.
    pub orientation_rms_rad: f64,
    /// Largest TCP orientation error, rad.
    pub orientation_max_rad: f64,
    /// Largest IK position residual, m.
    pub ik_residual_max_m: f64,
    /// Loop overruns during the run.
    pub overruns: u64,
    /// Largest joint correction of the canonical start state, rad (see `executor`).
    pub start_correction_rad: f64,
    /// Final measured TCP pose `[x, y, z, qw, qx, qy, qz]`.
    pub final_tcp: [f64; 7],
    /// blake3 of the deterministic telemetry fields of the tracked phase.
    pub telemetry_hash: [u8; 32],
}

impl RunResult {
    /// The skill name as text.
    pub fn skill_name(&self) -> &str {
        self.skill.as_str().unwrap_or_default()
    }

    /// The telemetry hash as 64 lower-case hex digits (for logs and `--json`; allocates).
    pub fn hash_hex(&self) -> String {
        self.telemetry_hash
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

/// Something the loop reports.
// Events are plain Copy values in a preallocated queue; boxing the large `Finished` variant
// would allocate on the real-time thread.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RtEvent {
    /// A run or linear move was accepted and its motion began.
    Started {
        /// Run id.
        run_id: u64,
        /// Loop tick.
        tick: u64,
    },
    /// The approach finished and the ProMP phase started.
    Executing {
        /// Run id.
        run_id: u64,
        /// Canonical-state correction, rad.
        start_correction_rad: f64,
    },
    /// The run completed.
    Finished(RunResult),
    /// The loop stopped the run on its own (it keeps running and holds the arm).
    Faulted {
        /// Run id.
        run_id: u64,
        /// Why.
        reason: FaultReason,
    },
    /// A Stop/EStop brought the arm to rest (or it already was).
    Stopped {
        /// Run id of the abandoned motion.
        run_id: u64,
        /// True for an emergency stop.
        estop: bool,
    },
    /// A command was refused.
    Rejected {
        /// Run id of the refused plan (0 for non-motion commands).
        run_id: u64,
        /// Why.
        reason: RejectReason,
    },
    /// A change of a run applied.
    Changed {
        /// Run id.
        run_id: u64,
        /// The plan revision it made.
        revision: u32,
        /// The run tick it applied at.
        run_tick: u64,
    },
    /// A gripper command was accepted.
    GripperCommanded {
        /// New target opening, m.
        width_m: f64,
    },
    /// The loop fell behind (reported at most once per second).
    Overrun {
        /// Loop tick of the latest overrun.
        tick: u64,
        /// Overruns since the previous `Overrun` event.
        overruns: u64,
        /// Periods skipped since the previous `Overrun` event.
        skipped: u64,
        /// Largest lateness in that interval, ns.
        max_late_ns: u64,
    },
}

/// Per-tick context from the loop.
#[derive(Clone, Copy, Debug, Default)]
pub struct TickInfo {
    /// Executed ticks before this one.
    pub tick: u64,
    /// Loop overruns so far.
    pub overruns: u64,
    /// Wake-up lateness of this tick, ns.
    pub wakeup_lateness_ns: i64,
    /// Compute time of the previous tick, ns.
    pub compute_ns: u64,
}

/// Loop-owned outputs the executor writes to: events, retired boxes, counters.
pub struct Outbox<'a> {
    /// Events to the supervisor.
    pub events: &'a ArrayQueue<RtEvent>,
    /// Consumed boxes to be freed by the supervisor.
    pub retired: &'a ArrayQueue<Retired>,
    /// Boxes that did not fit into `retired` yet (retried every tick).
    pub pending: &'a mut [Option<Retired>; 4],
    /// Events dropped because `events` was full.
    pub events_dropped: &'a mut u64,
}

impl Outbox<'_> {
    /// Queues an event for the supervisor; counts it as dropped when the queue is full.
    pub fn emit(&mut self, e: RtEvent) {
        if self.events.push(e).is_err() {
            *self.events_dropped += 1;
        }
    }

    /// Hands a consumed box back to the supervisor (parked when the queue is full).
    pub fn retire(&mut self, r: Retired) {
        if let Err(r) = self.retired.push(r) {
            for slot in self.pending.iter_mut() {
                if slot.is_none() {
                    *slot = Some(r);
                    return;
                }
            }
            // All spare slots are taken: keep the box alive forever rather than free it here.
            std::mem::forget(r);
        }
    }

    /// Retries handing parked boxes to the supervisor.
    pub fn flush(&mut self) {
        for slot in self.pending.iter_mut() {
            if let Some(r) = slot.take() {
                if let Err(r) = self.retired.push(r) {
                    *slot = Some(r);
                    return;
                }
            }
        }
    }
}
