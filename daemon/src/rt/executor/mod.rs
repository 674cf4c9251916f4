//! The executor state machine: what the arm does on each tick.
//!
//! ```text
//! Idle ─Run─► Approaching (Ruckig, jerk-limited, to q_start; over a lift near the table) ─► Settling ─► Executing (z: 0 → 1) ─► Holding
//!   └─Linear─► Linear (Cartesian line, min-jerk) ─► Holding
//! any motion ─Stop─► Stopping (Ruckig to rest, reduced limits) ─► Holding
//! any motion ─EStop / fault─► EStopping (Ruckig to rest, full limits) ─► Holding
//! ```
//!
//! Each state carries its own data (the plan it follows, its progress); [`Executor::tick`]
//! dispatches to one small function per state (`states`); commands change the state
//! (`commands`). Per tick: target pose → IK (DLS, warm start from
//! the last command) → actuator position targets (+ velocity feed-forward through the servo's
//! damping term, [`crate::rt::actuation`], and the arm's gravity/Coriolis compensation through
//! `qfrc_applied`, [`Arm::compensate_gravity`]) → `mj_step` → measured TCP → one
//! [`TelemetrySample`], recorded by the [`Recorder`] while a motion is tracked. No allocation, no
//! locks, no blocking.
//!
//! # Canonical start state (simulator only)
//! A run's physical start state would depend on history (how long the arm idled, what it did
//! before), which would make telemetry differ between runs of the same plan. Once the approach
//! has finished and the arm has settled within [`ExecutorConfig::settle_tol_rad`], the executor
//! therefore puts the simulator into a canonical rest state: arm `qpos = q_start`, all
//! `qvel = 0`, fingers at their commanded opening (unless an object they hold stops them
//! wider: then where they are), no applied forces, MuJoCo's solver warm start
//! cleared,
//! `ctrl = q_start`, then `mj_forward`. The correction is micro-radians and is reported as
//! [`RunResult::start_correction_rad`](crate::protocol::RunResult::start_correction_rad). This
//! is a simulator-only canonicalisation — a real robot would start from its measured state.
//! Loose objects stay where earlier motions left them, unless the run asks for them back
//! ([`Plan::reset_objects`](crate::plan::Plan::reset_objects), `mimic run --reset-objects`):
//! then every free joint also returns to its pose at the scene's start.

use mimic_shm_schema::ExecState;
use mimic_sim::panda::{Arm, Vector7};
use mimic_sim::scene::Workspace;
use mimic_sim::{step, Data, Model};
use nalgebra::{UnitQuaternion, Vector3};

use crate::ik::{residuals, Ik, IkConfig};
use crate::limits::JointLimits;
use crate::motion::{JointMotion, APPROACH_SCALE};
use crate::plan::leaves_workspace;
use crate::protocol::{FaultReason, Outbox, RtCommand, RtEvent, TickInfo};
use crate::rt::actuation::{Actuation, ActuationError};
use crate::rt::objects::LooseObjects;
use crate::rt::recorder::Recorder;
use crate::rt::telemetry::TelemetrySample;
use mimic_sim::pose::pose7;

mod changes;
mod commands;
mod states;

pub use changes::MAX_PENDING_CHANGES;
use changes::{ChangeWindows, PendingChanges};
use states::{Command, Motion, Pose, Tracked};

/// Tuning of the executor (motions, settling, fault thresholds, control law).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ExecutorConfig {
    /// Fraction of Franka's velocity/acceleration/jerk limits used by approach moves.
    pub approach_scale: f64,
    /// Fraction of the limits used by a `Stop` (smooth).
    pub stop_scale: f64,
    /// Fraction of the limits used by an `EStop` or a fault stop (1.0 = fastest).
    pub estop_scale: f64,
    /// Largest joint error, rad, at which the settled arm is canonicalised.
    pub settle_tol_rad: f64,
    /// Largest joint speed, rad/s, at which the arm counts as at rest.
    pub settle_vel_tol: f64,
    /// Ticks the arm must stay settled before executing.
    pub settle_ticks: u32,
    /// Ticks after which settling gives up with a fault.
    pub settle_timeout_ticks: u32,
    /// IK position residual that counts as divergence, m.
    pub fault_residual_pos_m: f64,
    /// IK orientation residual that counts as divergence, rad.
    pub fault_residual_rot_rad: f64,
    /// Consecutive diverged ticks before a fault.
    pub fault_ticks: u32,
    /// Fraction of Franka's joint velocity and acceleration limits a commanded step may use;
    /// beyond it the motion stops with a fault (the feasibility check keeps plans within 90 %).
    pub guard_scale: f64,
    /// Apply `qfrc_applied = qfrc_bias` on the robot's joints (gravity and Coriolis
    /// compensation, [`Arm::compensate_gravity`]).
    pub gravity_compensation: bool,
    /// Add `kv/kp · q̇_cmd` to the actuator targets (cancels the servo's damping lag).
    pub velocity_feedforward: bool,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        ExecutorConfig {
            approach_scale: APPROACH_SCALE,
            stop_scale: 0.5,
            estop_scale: 1.0,
            settle_tol_rad: 2e-5,
            settle_vel_tol: 1e-3,
            settle_ticks: 20,
            settle_timeout_ticks: 3000,
            fault_residual_pos_m: 0.01,
            fault_residual_rot_rad: 0.05,
            fault_ticks: 20,
            guard_scale: 1.0,
            gravity_compensation: true,
            velocity_feedforward: true,
        }
    }
}

/// The executor: the arm's binding, the IK, the Ruckig generator and the current motion.
pub struct Executor {
    cfg: ExecutorConfig,
    dt: f64,
    arm: Arm,
    actuation: Actuation,
    objects: LooseObjects,
    ik: Ik,
    limits: JointLimits,
    /// The box the TCP target must stay in while the arm moves.
    workspace: Workspace,
    /// How far outside the workspace the current motion started, m (0 inside): a motion may
    /// bring the arm back in from there, never further out.
    workspace_start: f64,
    ruckig: JointMotion,
    motion: Motion,
    cmd: Command,
    /// The TCP pose the command aims at: the tracked target, or the FK of the command outside
    /// tracked motions.
    target: Pose,
    /// The command `target` is the FK of, outside tracked motions (NaN: none): while the arm
    /// holds, the FK of an unchanged command is not computed again.
    target_of: Vector7,
    /// IK residual (position, orientation) of this tick's target.
    residual: (f64, f64),
    /// Current or last run id.
    run_id: u64,
    recorder: Recorder,
    /// Changes of the run waiting for their tick.
    changes: PendingChanges,
    windows: ChangeWindows,
}

impl std::fmt::Debug for Executor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Executor")
            .field("state", &self.state())
            .field("run_id", &self.run_id)
            .finish()
    }
}

impl Executor {
    /// Builds the executor for `arm` in model `m`, keeping the TCP inside `workspace`, and puts
    /// the arm at rest at its current `d.qpos`.
    pub fn new(
        m: &Model,
        d: &Data,
        arm: &Arm,
        cfg: ExecutorConfig,
        ik_cfg: IkConfig,
        workspace: Workspace,
    ) -> Result<Executor, ActuationError> {
        let dt = m.timestep();
        let ik = Ik::new(m, arm, ik_cfg);
        Ok(Executor {
            cfg,
            dt,
            arm: *arm,
            actuation: Actuation::new(m, arm)?,
            objects: LooseObjects::new(m, d),
            limits: *ik.limits(),
            workspace,
            workspace_start: 0.0,
            ik,
            ruckig: JointMotion::new(dt),
            motion: Motion::Idle,
            cmd: Command {
                q: arm.q(d),
                qd: Vector7::zeros(),
                qdd: Vector7::zeros(),
                // Sum of both fingers (twice the mean is exact).
                gripper_width: 2.0 * arm.gripper_opening(d),
            },
            target: (Vector3::zeros(), UnitQuaternion::identity()),
            target_of: Vector7::from_element(f64::NAN),
            residual: (0.0, 0.0),
            run_id: 0,
            recorder: Recorder::default(),
            changes: PendingChanges::default(),
            windows: ChangeWindows {
                blend_ticks: crate::plan::window_ticks(crate::plan::BLEND_S, dt),
                ramp_ticks: crate::plan::window_ticks(crate::plan::SPEED_RAMP_S, dt),
            },
        })
    }

    /// Current state.
    pub fn state(&self) -> ExecState {
        self.motion.state()
    }

    /// Current or last run id.
    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// Commanded joint positions.
    pub fn q_cmd(&self) -> &Vector7 {
        &self.cmd.q
    }

    /// Whether the arm is held where it is: no motion in progress (idle or holding).
    pub fn is_resting(&self) -> bool {
        matches!(self.motion, Motion::Idle | Motion::Holding)
    }

    /// One tick of a world at rest (the loop decides when, `crate::rt`): the arm held, every
    /// body still, no command. A step would change nothing, so MuJoCo is not stepped and no
    /// kinematics run; simulated time advances one timestep as a step would advance it, and
    /// `sample`, last tick's, gets this tick's counters. No allocation.
    pub fn hold(&mut self, m: &Model, d: &mut Data, info: &TickInfo, sample: &mut TelemetrySample) {
        d.advance_time(m);
        sample.tick = info.tick;
        sample.run_tick = 0;
        sample.phase = 0.0;
        sample.sim_time = d.time();
        sample.state = self.state();
        sample.plan_revision = 0;
        sample.run_id = self.run_id;
        sample.wakeup_lateness_ns = info.wakeup_lateness_ns;
        sample.compute_ns = info.compute_ns;
    }

    /// Handles one command. Returns `true` for `Shutdown`. `ResetWindow` is the loop's business
    /// and ignored here.
    pub fn command(&mut self, cmd: RtCommand, info: &TickInfo, out: &mut Outbox<'_>) -> bool {
        match cmd {
            RtCommand::Run(plan) => self.start_run(plan, info, out),
            RtCommand::Linear(plan) => self.start_linear(plan, info, out),
            RtCommand::Change(change) => self.accept_change(change, out),
            RtCommand::Gripper { width_m } => self.command_gripper(width_m, out),
            RtCommand::Stop => self.stop(false, out),
            RtCommand::EStop => self.stop(true, out),
            RtCommand::ResetWindow => {}
            RtCommand::Shutdown => return true,
        }
        false
    }

    /// Runs one tick: advances the state machine, writes the actuators, steps the simulator and
    /// fills `sample`. `scratch` is a second `Data` of the same model used for IK and FK.
    pub fn tick(
        &mut self,
        m: &Model,
        d: &mut Data,
        scratch: &mut Data,
        info: &TickInfo,
        out: &mut Outbox<'_>,
        sample: &mut TelemetrySample,
    ) {
        // Samples report the state the tick ran in (transitions show on the next sample).
        let tick_state = self.state();
        let tracked = match &self.motion {
            Motion::Idle | Motion::Holding | Motion::Terminated => {
                self.cmd.rest();
                Tracked::No
            }
            Motion::Approaching { .. } | Motion::Stopping | Motion::EStopping { .. } => {
                self.follow_ruckig(out);
                Tracked::No
            }
            Motion::Settling { .. } => {
                self.settle(m, d, info, out);
                Tracked::No
            }
            Motion::Executing { .. } | Motion::Linear { .. } => self.track(m, scratch, out),
        };
        if matches!(tracked, Tracked::No)
            && !matches!(
                self.motion,
                Motion::Executing { .. } | Motion::Linear { .. }
            )
        {
            // Outside tracked motions the target is the commanded pose (FK of the command).
            if self.cmd.q != self.target_of {
                self.target = self.arm.tcp_pose_at(m, scratch, &self.cmd.q);
                self.target_of = self.cmd.q;
            }
            self.residual = (0.0, 0.0);
            if matches!(self.motion, Motion::Approaching { .. }) {
                // The approach is a joint-space move: its TCP path is checked as it goes.
                if let Some(reason) = self.outside_workspace(&self.target.0) {
                    self.fault(reason, out);
                }
            }
        }

        self.actuate(d);
        if self.cfg.gravity_compensation {
            // qfrc_bias is from the last forward pass (start of the previous step): one step
            // stale, which is far below the servo's resolution at 1 kHz.
            self.arm.compensate_gravity(d);
        }
        let stepped = step(m, d);

        let q = self.arm.q(d);
        let qd = self.arm.qd(d);
        let actual = self.arm.tcp_pose_at(m, scratch, &q);
        let (run_tick, phase) = match tracked {
            Tracked::Yes { tick, phase, .. } => (tick, phase),
            Tracked::No => (0, 0.0),
        };
        *sample = TelemetrySample {
            tick: info.tick,
            run_tick,
            sim_time: d.time(),
            run_id: self.run_id,
            phase,
            state: tick_state,
            plan_revision: match &self.motion {
                Motion::Executing { reference, .. } => reference.revision(),
                _ => 0,
            },
            q: q.into(),
            qd: qd.into(),
            q_cmd: self.cmd.q.into(),
            tcp_target: pose7(&self.target.0, &self.target.1),
            tcp_actual: pose7(&actual.0, &actual.1),
            ik_residual_pos: self.residual.0,
            ik_residual_rot: self.residual.1,
            gripper_width: 2.0 * self.arm.gripper_opening(d),
            wakeup_lateness_ns: info.wakeup_lateness_ns,
            compute_ns: info.compute_ns,
            object_pos: self.objects.tracked_position(d),
        };

        if stepped.is_err() {
            // MuJoCo may have reset the state: hold wherever the simulator now is.
            self.cmd.q = q;
            self.hold_after_fault(FaultReason::Simulator, out);
            return;
        }
        if !q.iter().chain(qd.iter()).all(|v| v.is_finite()) {
            self.fault(FaultReason::NonFinite, out);
            return;
        }
        if let Tracked::Yes { finished, .. } = tracked {
            let (e_pos, e_rot) = residuals(&self.target.0, &self.target.1, &actual.0, &actual.1);
            self.recorder.record(sample, e_pos, e_rot, self.residual.0);
            if finished {
                let result =
                    self.recorder
                        .result(self.run_id, self.dt, info.overruns, sample.tcp_actual);
                out.emit(RtEvent::Finished(result));
                self.cmd.rest();
                self.enter(Motion::Holding, out);
            }
        }
    }

    /// Notes how far outside the workspace a motion starting at `p` starts (0 inside).
    fn start_in_workspace(&mut self, p: &Vector3<f64>) {
        self.workspace_start = self.workspace.distance_outside([p.x, p.y, p.z]);
    }

    /// The fault of a TCP target `p` further outside the workspace than the motion started, if
    /// it is.
    fn outside_workspace(&self, p: &Vector3<f64>) -> Option<FaultReason> {
        let p = [p.x, p.y, p.z];
        if !leaves_workspace(&self.workspace, p, self.workspace_start) {
            return None;
        }
        self.workspace
            .outside(p)
            .map(|o| FaultReason::OutsideWorkspace {
                axis: o.axis,
                value_m: o.value,
                bound_m: o.bound,
                below: o.below,
            })
    }

    /// Marks the executor as terminated (the loop is ending).
    pub fn terminate(&mut self, out: &mut Outbox<'_>) {
        self.enter(Motion::Terminated, out);
    }

    /// Switches to `next`; whatever the current motion followed is retired, and with the run
    /// the changes still waiting for it.
    fn enter(&mut self, next: Motion, out: &mut Outbox<'_>) {
        std::mem::replace(&mut self.motion, next).retire(out);
        if !self.runs_skill() {
            self.changes
                .refuse_all(crate::protocol::RejectReason::ChangeLate, false, out);
        }
    }

    /// Whether a ProMP run is approaching, settling or executing (what changes apply to).
    fn runs_skill(&self) -> bool {
        matches!(
            self.motion,
            Motion::Approaching { .. } | Motion::Settling { .. } | Motion::Executing { .. }
        )
    }

    /// Writes the commanded joint targets and gripper opening into the actuators.
    fn actuate(&self, d: &mut Data) {
        self.actuation.write(
            d,
            &self.arm,
            &self.cmd.q,
            &self.cmd.qd,
            self.cmd.gripper_width,
            self.cfg.velocity_feedforward,
        );
    }
}
