//! The executor state machine: what the arm does on each tick.
//!
//! ```text
//! Idle ─Run─► Approaching (Ruckig, jerk-limited, to q_start) ─► Settling ─► Executing (z: 0 → 1) ─► Holding
//!   └─Linear─► Linear (Cartesian line, min-jerk) ─► Holding
//! any motion ─Stop─► Stopping (Ruckig to rest, reduced limits) ─► Holding
//! any motion ─EStop / fault─► EStopping (Ruckig to rest, full limits) ─► Holding
//! ```
//!
//! Per tick ([`Executor::tick`]): target pose → IK (DLS, warm start from the last command) →
//! actuator position targets (+ velocity feed-forward through the servo's damping term, and
//! gravity/Coriolis compensation through `qfrc_applied`) → `mj_step` → measured TCP → one
//! [`TelemetrySample`]. No allocation, no locks, no blocking.
//!
//! # Canonical start state (simulator only)
//! A run's physical start state would depend on history (how long the arm idled, what it did
//! before), which would make telemetry differ between runs of the same plan. Once the approach
//! has finished and the arm has settled within [`ExecutorConfig::settle_tol_rad`], the executor
//! therefore puts the simulator into a canonical rest state: arm `qpos = q_start`, all
//! `qvel = 0`, fingers at their commanded opening, MuJoCo's solver warm start cleared,
//! `ctrl = q_start`, then `mj_forward`. The correction is micro-radians and is reported as
//! [`RunResult::start_correction_rad`]. This is a simulator-only canonicalisation — a real
//! robot would start from its measured state. Loose objects stay where earlier motions left
//! them, unless the run asks for them back ([`Plan::reset_objects`], `mimic run
//! --reset-objects`): then every free joint also returns to its pose at the scene's start.

use crate::Vector7;
use crossbeam::queue::ArrayQueue;
use mimic_sim::{forward, panda, step, ActuatorId, Data, Model};
use nalgebra::{UnitQuaternion, Vector3};

use crate::ik::{residuals, Ik, IkConfig, IkStatus};
use crate::limits::JointLimits;
use crate::motion::JointMotion;
use crate::plan::{skill_name_bytes, LinearPlan, Plan, SKILL_NAME_LEN};
use crate::rt::{FaultReason, RejectReason, Retired, RtCommand, RtEvent, RunResult};
use crate::telemetry::{pose7, ExecState, TelemetrySample};
use crate::RtError;
use mimic_promp::timing::min_jerk;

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
    /// Apply `qfrc_applied = qfrc_bias` (gravity and Coriolis compensation).
    pub gravity_compensation: bool,
    /// Add `kv/kp · q̇_cmd` to the actuator targets (cancels the servo's damping lag).
    pub velocity_feedforward: bool,
}

impl Default for ExecutorConfig {
    fn default() -> Self {
        ExecutorConfig {
            approach_scale: 0.3,
            stop_scale: 0.5,
            estop_scale: 1.0,
            settle_tol_rad: 2e-5,
            settle_vel_tol: 1e-3,
            settle_ticks: 20,
            settle_timeout_ticks: 3000,
            fault_residual_pos_m: 0.01,
            fault_residual_rot_rad: 0.05,
            fault_ticks: 20,
            gravity_compensation: true,
            velocity_feedforward: true,
        }
    }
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
    fn emit(&mut self, e: RtEvent) {
        if self.events.push(e).is_err() {
            *self.events_dropped += 1;
        }
    }

    fn retire(&mut self, r: Retired) {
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

#[derive(Default)]
struct Tracking {
    n: u64,
    sum_sq_pos: f64,
    max_pos: f64,
    sum_sq_rot: f64,
    max_rot: f64,
    max_ik_pos: f64,
}

impl Tracking {
    fn add(&mut self, e_pos: f64, e_rot: f64, ik_pos: f64) {
        self.n += 1;
        self.sum_sq_pos += e_pos * e_pos;
        self.max_pos = self.max_pos.max(e_pos);
        self.sum_sq_rot += e_rot * e_rot;
        self.max_rot = self.max_rot.max(e_rot);
        self.max_ik_pos = self.max_ik_pos.max(ik_pos);
    }
}

/// The executor: owns the IK, the Ruckig generator and the current motion.
pub struct Executor {
    cfg: ExecutorConfig,
    dt: f64,
    ik: Ik,
    limits: JointLimits,
    motion: JointMotion,
    state: ExecState,
    qpos_adr: [usize; 7],
    dof_adr: [usize; 7],
    act: [usize; 7],
    kv_over_kp: [f64; 7],
    gripper: Option<usize>,
    gripper_ctrl_per_m: f64,
    gripper_ctrl_range: (f64, f64),
    finger_qpos: Option<[usize; 2]>,
    finger_dof: Option<[usize; 2]>,
    object_qpos: Option<usize>,
    /// Every loose body's `qpos` address and its 7 coordinates when the executor was built
    /// (the scene's start), for runs that ask for their objects back ([`Plan::reset_objects`]).
    object_start: Vec<(usize, [f64; 7])>,
    gripper_width_cmd: f64,
    q_cmd: Vector7<f64>,
    qd_cmd: Vector7<f64>,
    qdd_cmd: Vector7<f64>,
    plan: Option<Box<Plan>>,
    linear: Option<Box<LinearPlan>>,
    linear_from: (Vector3<f64>, UnitQuaternion<f64>),
    run_id: u64,
    run_skill: [u8; SKILL_NAME_LEN],
    run_tick: u64,
    run_ticks_total: u64,
    phase: f64,
    settle_count: u32,
    settle_elapsed: u32,
    diverged: u32,
    start_correction: f64,
    approach_started_tick: u64,
    approach_s: f64,
    overruns_at_start: u64,
    tracking: Tracking,
    hasher: blake3::Hasher,
    target: (Vector3<f64>, UnitQuaternion<f64>),
    residual: (f64, f64),
    hold_after_stop_is_fault: bool,
}

impl std::fmt::Debug for Executor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Executor")
            .field("state", &self.state)
            .field("run_id", &self.run_id)
            .finish()
    }
}

fn model_err(e: impl std::fmt::Display) -> RtError {
    RtError::Model(e.to_string())
}

/// `gainprm[0]` and `biasprm[1..3]` of actuator `a` (MuJoCo's affine position servo).
fn actuator_params(m: &Model, a: ActuatorId) -> (f64, f64, f64) {
    let i = a.index();
    // SAFETY: actuator ids come from the model; gainprm/biasprm hold mjNGAIN/mjNBIAS (10) per actuator.
    unsafe {
        let raw = &*m.raw();
        let g = *raw.actuator_gainprm.add(i * 10);
        let b1 = *raw.actuator_biasprm.add(i * 10 + 1);
        let b2 = *raw.actuator_biasprm.add(i * 10 + 2);
        (g, b1, b2)
    }
}

impl Executor {
    /// Builds the executor for model `m` and puts the arm at rest at its current `d.qpos`.
    pub fn new(
        m: &Model,
        d: &Data,
        cfg: ExecutorConfig,
        ik_cfg: IkConfig,
    ) -> Result<Executor, RtError> {
        let dt = m.timestep();
        let ik = Ik::new(m, IkConfig { dt, ..ik_cfg }).map_err(model_err)?;
        let limits = *ik.limits();
        let qpos_adr = *ik.qpos_adr();
        let dof_adr = *ik.dof_adr();
        let mut act = [0usize; 7];
        let mut kv_over_kp = [0.0; 7];
        for (i, name) in panda::ACTUATOR_NAMES.iter().enumerate() {
            let a = m.actuator(name).map_err(model_err)?;
            act[i] = a.index();
            let (kp, b1, b2) = actuator_params(m, a);
            // Affine position servo: force = kp·ctrl − kp·q − kv·q̇ (biasprm = [0, −kp, −kv]).
            if !(kp > 0.0 && (b1 + kp).abs() < 1e-9 * kp) {
                return Err(RtError::Model(format!(
                    "actuator `{name}` is not a position servo (gainprm[0]={kp}, biasprm[1]={b1}); \
                     the executor writes joint position targets"
                )));
            }
            kv_over_kp[i] = -b2 / kp;
        }
        let gripper_id = m.actuator(panda::GRIPPER_ACTUATOR).ok();
        let gripper = gripper_id.map(|g| g.index());
        let (mut gripper_ctrl_per_m, mut gripper_ctrl_range) = (0.0, (0.0, 0.0));
        if let Some(g) = gripper_id {
            let (gain, b1, _) = actuator_params(m, g);
            // Equilibrium gain·ctrl + b1·L = 0 with L = one finger's travel = width / 2.
            if gain > 0.0 && b1 < 0.0 {
                gripper_ctrl_per_m = -b1 / gain * 0.5;
            }
            gripper_ctrl_range = m.actuator_ctrl_range(g).unwrap_or((f64::MIN, f64::MAX));
        }
        let fingers = match (
            m.joint(panda::FINGER_JOINT_NAMES[0]),
            m.joint(panda::FINGER_JOINT_NAMES[1]),
        ) {
            (Ok(a), Ok(b)) => Some((a, b)),
            _ => None,
        };
        let finger_qpos = fingers.map(|(a, b)| [m.joint_qpos_adr(a), m.joint_qpos_adr(b)]);
        let finger_dof = fingers.map(|(a, b)| [m.joint_dof_adr(a), m.joint_dof_adr(b)]);
        // The object the place demo manipulates: its free joint's x, y, z go into telemetry.
        let object_qpos = m
            .joint(&format!("{}_joint", mimic_sim::scene::CUBE_NAMES[0]))
            .ok()
            .map(|j| m.joint_qpos_adr(j));
        let object_start = m
            .free_joints()
            .into_iter()
            .map(|j| {
                let a = m.joint_qpos_adr(j);
                (a, std::array::from_fn(|k| d.qpos()[a + k]))
            })
            .collect();
        let q = Vector7::from_fn(|i, _| d.qpos()[qpos_adr[i]]);
        let gripper_width_cmd = finger_qpos
            .map(|f| d.qpos()[f[0]] + d.qpos()[f[1]])
            .unwrap_or(0.0);
        Ok(Executor {
            cfg,
            dt,
            ik,
            limits,
            motion: JointMotion::new(dt),
            state: ExecState::Idle,
            qpos_adr,
            dof_adr,
            act,
            kv_over_kp,
            gripper,
            gripper_ctrl_per_m,
            gripper_ctrl_range,
            finger_qpos,
            finger_dof,
            object_qpos,
            object_start,
            gripper_width_cmd,
            q_cmd: q,
            qd_cmd: Vector7::zeros(),
            qdd_cmd: Vector7::zeros(),
            plan: None,
            linear: None,
            linear_from: (Vector3::zeros(), UnitQuaternion::identity()),
            run_id: 0,
            run_skill: [0; SKILL_NAME_LEN],
            run_tick: 0,
            run_ticks_total: 0,
            phase: 0.0,
            settle_count: 0,
            settle_elapsed: 0,
            diverged: 0,
            start_correction: 0.0,
            approach_started_tick: 0,
            approach_s: 0.0,
            overruns_at_start: 0,
            tracking: Tracking::default(),
            hasher: blake3::Hasher::new(),
            target: (Vector3::zeros(), UnitQuaternion::identity()),
            residual: (0.0, 0.0),
            hold_after_stop_is_fault: false,
        })
    }

    /// Current state.
    pub fn state(&self) -> ExecState {
        self.state
    }

    /// Current or last run id.
    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// Commanded joint positions.
    pub fn q_cmd(&self) -> &Vector7<f64> {
        &self.q_cmd
    }

    fn busy(&self) -> bool {
        !matches!(self.state, ExecState::Idle | ExecState::Holding)
    }

    fn retire_current(&mut self, out: &mut Outbox<'_>) {
        if let Some(p) = self.plan.take() {
            out.retire(Retired::Plan(p));
        }
        if let Some(l) = self.linear.take() {
            out.retire(Retired::Linear(l));
        }
    }

    fn begin_stop(&mut self, scale: f64) {
        self.motion.start_stop(
            &self.q_cmd,
            &self.qd_cmd,
            &self.qdd_cmd,
            &self.limits,
            scale,
        );
    }

    /// Handles one command. Returns `true` for `Shutdown`. `ResetWindow` is the loop's business
    /// and ignored here.
    pub fn command(&mut self, cmd: RtCommand, info: &TickInfo, out: &mut Outbox<'_>) -> bool {
        match cmd {
            RtCommand::Run(plan) => {
                if self.busy() {
                    out.emit(RtEvent::Rejected {
                        run_id: plan.run_id,
                        reason: RejectReason::Busy,
                    });
                    out.retire(Retired::Plan(plan));
                } else if plan.validate().is_err()
                    || self
                        .limits
                        .first_position_violation(&plan.q_start, 0.0)
                        .is_some()
                {
                    // Also catches a plan whose q_start was never filled by the feasibility check.
                    out.emit(RtEvent::Rejected {
                        run_id: plan.run_id,
                        reason: RejectReason::InvalidPlan,
                    });
                    out.retire(Retired::Plan(plan));
                } else {
                    self.retire_current(out);
                    self.run_id = plan.run_id;
                    self.run_skill = plan.skill;
                    self.motion.start_move(
                        &self.q_cmd,
                        &self.qd_cmd,
                        &self.qdd_cmd,
                        &plan.q_start,
                        &self.limits,
                        self.cfg.approach_scale,
                    );
                    self.plan = Some(plan);
                    self.state = ExecState::Approaching;
                    self.approach_started_tick = info.tick;
                    self.hold_after_stop_is_fault = false;
                    out.emit(RtEvent::Started {
                        run_id: self.run_id,
                        tick: info.tick,
                    });
                }
            }
            RtCommand::Linear(lin) => {
                if self.busy() {
                    out.emit(RtEvent::Rejected {
                        run_id: lin.run_id,
                        reason: RejectReason::Busy,
                    });
                    out.retire(Retired::Linear(lin));
                } else if lin.validate().is_err() {
                    out.emit(RtEvent::Rejected {
                        run_id: lin.run_id,
                        reason: RejectReason::InvalidPlan,
                    });
                    out.retire(Retired::Linear(lin));
                } else {
                    self.retire_current(out);
                    self.run_id = lin.run_id;
                    self.run_skill = skill_name_bytes("linear");
                    // Outside tracked motions `target` is the FK of the command: the line starts there.
                    self.linear_from = self.target;
                    self.linear = Some(lin);
                    self.begin_tracked_motion(info);
                    self.state = ExecState::Linear;
                    self.hold_after_stop_is_fault = false;
                    out.emit(RtEvent::Started {
                        run_id: self.run_id,
                        tick: info.tick,
                    });
                }
            }
            RtCommand::Gripper { width_m } => match self.gripper {
                Some(_)
                    if width_m.is_finite()
                        && (0.0..=2.0 * panda::FINGER_MAX).contains(&width_m) =>
                {
                    self.gripper_width_cmd = width_m;
                    out.emit(RtEvent::GripperCommanded { width_m });
                }
                Some(_) => out.emit(RtEvent::Rejected {
                    run_id: 0,
                    reason: RejectReason::InvalidGripperWidth,
                }),
                None => out.emit(RtEvent::Rejected {
                    run_id: 0,
                    reason: RejectReason::NoGripper,
                }),
            },
            RtCommand::Stop => self.stop(self.cfg.stop_scale, ExecState::Stopping, out),
            RtCommand::EStop => self.stop(self.cfg.estop_scale, ExecState::EStopping, out),
            RtCommand::ResetWindow => {}
            RtCommand::Shutdown => return true,
        }
        false
    }

    fn stop(&mut self, scale: f64, next: ExecState, out: &mut Outbox<'_>) {
        match self.state {
            ExecState::Idle | ExecState::Holding | ExecState::Terminated => {
                out.emit(RtEvent::Stopped {
                    run_id: self.run_id,
                    estop: next == ExecState::EStopping,
                });
            }
            ExecState::Stopping | ExecState::EStopping if next == ExecState::Stopping => {}
            _ => {
                self.retire_current(out);
                self.begin_stop(scale);
                self.state = next;
            }
        }
    }

    fn begin_tracked_motion(&mut self, info: &TickInfo) {
        self.run_tick = 0;
        self.phase = 0.0;
        self.diverged = 0;
        self.tracking = Tracking::default();
        self.hasher.reset();
        self.overruns_at_start = info.overruns;
        self.run_ticks_total = 0;
    }

    fn fault(&mut self, reason: FaultReason, out: &mut Outbox<'_>) {
        out.emit(RtEvent::Faulted {
            run_id: self.run_id,
            reason,
        });
        self.retire_current(out);
        self.begin_stop(self.cfg.estop_scale);
        self.state = ExecState::EStopping;
        self.hold_after_stop_is_fault = true;
    }

    /// Simulator-only canonical rest state at `q_start` (see the module docs), with the loose
    /// objects back at the scene's start when `reset_objects`. Returns the largest joint
    /// correction applied, rad.
    fn canonicalise(
        &mut self,
        m: &Model,
        d: &mut Data,
        q_start: &Vector7<f64>,
        reset_objects: bool,
    ) -> f64 {
        let mut corr: f64 = 0.0;
        {
            let qpos = d.qpos_mut();
            if reset_objects {
                for (a, pose) in &self.object_start {
                    qpos[*a..*a + 7].copy_from_slice(pose);
                }
            }
            for i in 0..7 {
                corr = corr.max((qpos[self.qpos_adr[i]] - q_start[i]).abs());
                qpos[self.qpos_adr[i]] = q_start[i];
            }
            if let Some(f) = self.finger_qpos {
                let half = (self.gripper_width_cmd * 0.5).clamp(0.0, panda::FINGER_MAX);
                qpos[f[0]] = half;
                qpos[f[1]] = half;
            }
        }
        d.qvel_mut().iter_mut().for_each(|v| *v = 0.0);
        // SAFETY: qacc_warmstart holds nv values; `d` is exclusively borrowed.
        unsafe {
            let raw = d.raw();
            let nv = m.nv();
            let ws = (*raw).qacc_warmstart;
            if !ws.is_null() {
                std::slice::from_raw_parts_mut(ws, nv)
                    .iter_mut()
                    .for_each(|v| *v = 0.0);
            }
        }
        self.q_cmd = *q_start;
        self.qd_cmd = Vector7::zeros();
        self.qdd_cmd = Vector7::zeros();
        self.write_ctrl(d);
        // Recompute every derived quantity (qfrc_bias, contacts) from the canonical state.
        let _ = forward(m, d);
        corr
    }

    fn write_ctrl(&self, d: &mut Data) {
        {
            let ctrl = d.ctrl_mut();
            for i in 0..7 {
                let ff = if self.cfg.velocity_feedforward {
                    self.kv_over_kp[i] * self.qd_cmd[i]
                } else {
                    0.0
                };
                ctrl[self.act[i]] = self.q_cmd[i] + ff;
            }
            if let Some(g) = self.gripper {
                let c = (self.gripper_width_cmd * self.gripper_ctrl_per_m)
                    .clamp(self.gripper_ctrl_range.0, self.gripper_ctrl_range.1);
                ctrl[g] = c;
            }
        }
    }

    fn write_gravity_compensation(&self, d: &mut Data) {
        if !self.cfg.gravity_compensation {
            return;
        }
        // The robot's own joints only (arm and fingers): loose objects must keep their weight.
        // qfrc_bias is from the last forward pass (start of the previous step): one step stale,
        // which is far below the servo's resolution at 1 kHz.
        let n = d.qfrc_bias().len();
        let fingers = self.finger_dof.unwrap_or([n; 2]);
        for &dof in self.dof_adr.iter().chain(&fingers) {
            if dof < n {
                let b = d.qfrc_bias()[dof];
                d.qfrc_applied_mut()[dof] = b;
            }
        }
    }

    fn set_command(&mut self, q: Vector7<f64>) {
        let qd = (q - self.q_cmd) / self.dt;
        self.qdd_cmd = (qd - self.qd_cmd) / self.dt;
        self.qd_cmd = qd;
        self.q_cmd = q;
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
        let mut tracked = false;
        let mut finished_run = false;
        // Samples report the state the tick ran in (transitions show on the next sample).
        let tick_state = self.state;
        match self.state {
            ExecState::Idle | ExecState::Holding | ExecState::Terminated => {
                self.qd_cmd = Vector7::zeros();
                self.qdd_cmd = Vector7::zeros();
            }
            ExecState::Approaching | ExecState::Stopping | ExecState::EStopping => {
                match self.motion.update() {
                    Ok(s) => {
                        self.q_cmd = s.q;
                        self.qd_cmd = s.qd;
                        self.qdd_cmd = s.qdd;
                        if s.finished {
                            self.qd_cmd = Vector7::zeros();
                            self.qdd_cmd = Vector7::zeros();
                            match self.state {
                                ExecState::Approaching => {
                                    self.state = ExecState::Settling;
                                    self.settle_count = 0;
                                    self.settle_elapsed = 0;
                                }
                                st => {
                                    if !self.hold_after_stop_is_fault {
                                        out.emit(RtEvent::Stopped {
                                            run_id: self.run_id,
                                            estop: st == ExecState::EStopping,
                                        });
                                    }
                                    self.state = ExecState::Holding;
                                }
                            }
                        }
                    }
                    Err(_) => {
                        // Ruckig refused (should not happen with finite states): hold where we are.
                        self.qd_cmd = Vector7::zeros();
                        self.qdd_cmd = Vector7::zeros();
                        self.retire_current(out);
                        out.emit(RtEvent::Faulted {
                            run_id: self.run_id,
                            reason: FaultReason::Motion,
                        });
                        self.state = ExecState::Holding;
                    }
                }
            }
            ExecState::Settling => {
                let q_start = self.plan.as_ref().map(|p| p.q_start).unwrap_or(self.q_cmd);
                self.q_cmd = q_start;
                let mut err: f64 = 0.0;
                let mut vel: f64 = 0.0;
                for i in 0..7 {
                    err = err.max((d.qpos()[self.qpos_adr[i]] - q_start[i]).abs());
                    vel = vel.max(d.qvel()[self.dof_adr[i]].abs());
                }
                self.settle_elapsed += 1;
                if err <= self.cfg.settle_tol_rad && vel <= self.cfg.settle_vel_tol {
                    self.settle_count += 1;
                } else {
                    self.settle_count = 0;
                }
                if self.settle_count >= self.cfg.settle_ticks {
                    let reset_objects = self.plan.as_ref().is_some_and(|p| p.reset_objects);
                    self.start_correction = self.canonicalise(m, d, &q_start, reset_objects);
                    self.approach_s = (info.tick + 1 - self.approach_started_tick) as f64 * self.dt;
                    self.begin_tracked_motion(info);
                    if let Some(p) = self.plan.as_ref() {
                        self.run_ticks_total = ((p.duration_s / self.dt).round() as u64).max(1);
                    }
                    self.state = ExecState::Executing;
                    out.emit(RtEvent::Executing {
                        run_id: self.run_id,
                        start_correction_rad: self.start_correction,
                    });
                } else if self.settle_elapsed >= self.cfg.settle_timeout_ticks {
                    self.fault(FaultReason::SettleTimeout { error_rad: err }, out);
                }
            }
            ExecState::Executing | ExecState::Linear => {
                let k = self.run_tick + 1;
                let (pos, quat) = if self.state == ExecState::Executing {
                    match self.plan.as_mut() {
                        Some(p) => {
                            let z = (k as f64 / self.run_ticks_total as f64).min(1.0);
                            self.phase = z;
                            let t = p.target_at(z);
                            (t.pos, t.quat)
                        }
                        None => (self.target.0, self.target.1),
                    }
                } else {
                    match self.linear.as_ref() {
                        Some(l) => {
                            if self.run_ticks_total == 0 {
                                self.run_ticks_total =
                                    ((l.duration_s / self.dt).round() as u64).max(1);
                            }
                            let tau = (k as f64 / self.run_ticks_total as f64).min(1.0);
                            self.phase = tau;
                            let (s, _) = min_jerk(tau);
                            let p = self.linear_from.0 + (l.target_pos - self.linear_from.0) * s;
                            let q = self.linear_from.1.slerp(&l.target_quat, s);
                            (p, q)
                        }
                        None => (self.target.0, self.target.1),
                    }
                };
                self.target = (pos, quat);
                let sol = self.ik.update(m, scratch, &pos, &quat, &self.q_cmd);
                if sol.status == IkStatus::NonFinite {
                    self.fault(FaultReason::NonFinite, out);
                } else {
                    self.residual = (sol.residual_pos_m, sol.residual_rot_rad);
                    if sol.residual_pos_m > self.cfg.fault_residual_pos_m
                        || sol.residual_rot_rad > self.cfg.fault_residual_rot_rad
                    {
                        self.diverged += 1;
                    } else {
                        self.diverged = 0;
                    }
                    self.set_command(sol.q);
                    if self.diverged >= self.cfg.fault_ticks {
                        self.fault(
                            FaultReason::IkDiverged {
                                residual_pos_m: sol.residual_pos_m,
                                residual_rot_rad: sol.residual_rot_rad,
                            },
                            out,
                        );
                    } else {
                        tracked = true;
                        self.run_tick = k;
                        finished_run = k >= self.run_ticks_total;
                    }
                }
            }
        }

        if !tracked && !matches!(self.state, ExecState::Executing | ExecState::Linear) {
            // Outside tracked motions the target is the commanded pose (FK of q_cmd).
            let (p, q) = self.ik.fk(m, scratch, &self.q_cmd);
            self.target = (p, q);
            self.residual = (0.0, 0.0);
        }

        self.write_ctrl(d);
        self.write_gravity_compensation(d);
        let step_res = step(m, d);

        let q = Vector7::from_fn(|i, _| d.qpos()[self.qpos_adr[i]]);
        let qd = Vector7::from_fn(|i, _| d.qvel()[self.dof_adr[i]]);
        let (p_act, q_act) = self.ik.fk(m, scratch, &q);
        let gripper_width = self
            .finger_qpos
            .map(|f| d.qpos()[f[0]] + d.qpos()[f[1]])
            .unwrap_or(0.0);

        *sample = TelemetrySample {
            tick: info.tick,
            run_tick: if tracked { self.run_tick } else { 0 },
            sim_time: d.time(),
            run_id: self.run_id,
            phase: if tracked { self.phase } else { 0.0 },
            state: tick_state as u8,
            q: q.into(),
            qd: qd.into(),
            q_cmd: self.q_cmd.into(),
            tcp_target: pose7(&self.target.0, &self.target.1),
            tcp_actual: pose7(&p_act, &q_act),
            ik_residual_pos: self.residual.0,
            ik_residual_rot: self.residual.1,
            gripper_width,
            wakeup_lateness_ns: info.wakeup_lateness_ns,
            compute_ns: info.compute_ns,
            object_pos: self.object_qpos.map_or([0.0; 3], |a| {
                [d.qpos()[a], d.qpos()[a + 1], d.qpos()[a + 2]]
            }),
        };

        if let Err(e) = step_res {
            // MuJoCo may have reset the state: hold wherever the simulator now is.
            let _ = e;
            self.q_cmd = q;
            self.qd_cmd = Vector7::zeros();
            self.qdd_cmd = Vector7::zeros();
            self.retire_current(out);
            out.emit(RtEvent::Faulted {
                run_id: self.run_id,
                reason: FaultReason::Simulator,
            });
            self.state = ExecState::Holding;
            return;
        }
        if !q.iter().chain(qd.iter()).all(|v| v.is_finite()) {
            self.fault(FaultReason::NonFinite, out);
            return;
        }

        if tracked {
            let (ep, er) = residuals(&self.target.0, &self.target.1, &p_act, &q_act);
            self.tracking.add(ep, er, self.residual.0);
            hash_sample(&mut self.hasher, sample);
            if finished_run {
                let tr = &self.tracking;
                let n = tr.n.max(1) as f64;
                let mut hash = [0u8; 32];
                hash.copy_from_slice(self.hasher.finalize().as_bytes());
                let result = RunResult {
                    run_id: self.run_id,
                    skill: self.run_skill,
                    linear: self.state == ExecState::Linear,
                    ticks: tr.n,
                    duration_s: tr.n as f64 * self.dt,
                    approach_s: if self.state == ExecState::Linear {
                        0.0
                    } else {
                        self.approach_s
                    },
                    tracking_rms_m: (tr.sum_sq_pos / n).sqrt(),
                    tracking_max_m: tr.max_pos,
                    orientation_rms_rad: (tr.sum_sq_rot / n).sqrt(),
                    orientation_max_rad: tr.max_rot,
                    ik_residual_max_m: tr.max_ik_pos,
                    overruns: info.overruns - self.overruns_at_start,
                    start_correction_rad: if self.state == ExecState::Linear {
                        0.0
                    } else {
                        self.start_correction
                    },
                    final_tcp: sample.tcp_actual,
                    telemetry_hash: hash,
                };
                out.emit(RtEvent::Finished(result));
                self.retire_current(out);
                self.qd_cmd = Vector7::zeros();
                self.qdd_cmd = Vector7::zeros();
                self.state = ExecState::Holding;
            }
        }
    }

    /// Marks the executor as terminated (the loop is ending).
    pub fn terminate(&mut self, out: &mut Outbox<'_>) {
        self.retire_current(out);
        self.state = ExecState::Terminated;
    }
}

/// Feeds the deterministic fields of a sample into the run's hash: run-relative tick, phase,
/// q, q̇, q_cmd, target and actual TCP, IK residuals, the manipulated object's position — never
/// wall-clock timings or absolute time.
fn hash_sample(h: &mut blake3::Hasher, s: &TelemetrySample) {
    let mut buf = [0u8; 8 * (2 + 7 * 3 + 7 * 2 + 2 + 3)];
    let mut o = 0;
    let mut put = |v: u64| {
        buf[o..o + 8].copy_from_slice(&v.to_le_bytes());
        o += 8;
    };
    put(s.run_tick);
    put(s.phase.to_bits());
    for v in
        s.q.iter()
            .chain(&s.qd)
            .chain(&s.q_cmd)
            .chain(&s.tcp_target)
            .chain(&s.tcp_actual)
    {
        put(v.to_bits());
    }
    put(s.ik_residual_pos.to_bits());
    put(s.ik_residual_rot.to_bits());
    // The manipulated object too: a run is only repeated if the scene is.
    for v in &s.object_pos {
        put(v.to_bits());
    }
    h.update(&buf);
}
