//! The commands service: run, move, gripper, stop, e-stop, status, skills, ik, window statistics.

use crate::{
    check_finite, is_motion_duration, Header, Name, RejectCode, SchemaError, Text, MAX_DIMS,
    MAX_LISTED_SKILLS, MAX_VIA_POINTS, N_JOINTS,
};
use iceoryx2::prelude::ZeroCopySend;

/// What a [`CommandRequest`] asks for (`kind` field).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum CommandKind {
    /// Execute a stored skill ([`RunParams`]).
    Run = 1,
    /// Straight-line Cartesian move ([`MoveParams`]).
    Move = 2,
    /// Set the gripper width (`gripper_width_m`).
    Gripper = 3,
    /// Decelerate smoothly and hold.
    Stop = 4,
    /// Fastest jerk-limited stop, then hold.
    EStop = 5,
    /// Daemon state, stored skills, loop statistics.
    Status = 6,
    /// Names of the stored skills.
    Skills = 7,
    /// Solve inverse kinematics for a pose ([`IkParams`]), no motion.
    Ik = 8,
    /// Start a new statistics window (for `mimic jitter`).
    ResetWindow = 9,
    /// Read the statistics of the current window.
    Window = 10,
    /// Liveness check.
    Ping = 11,
    /// Remove a stored skill (`forget_skill`), freeing its slot in the store.
    Forget = 12,
    /// Change the goal or add via points of the running skill ([`AdaptParams`]; the via points
    /// and the goal in `run`, as for [`CommandKind::Run`]).
    Retarget = 13,
    /// Change the phase rate of the running skill ([`AdaptParams::speed`]).
    Speed = 14,
}

impl CommandKind {
    /// Decodes a wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        use CommandKind::*;
        Some(match v {
            1 => Run,
            2 => Move,
            3 => Gripper,
            4 => Stop,
            5 => EStop,
            6 => Status,
            7 => Skills,
            8 => Ik,
            9 => ResetWindow,
            10 => Window,
            11 => Ping,
            12 => Forget,
            13 => Retarget,
            14 => Speed,
            _ => return None,
        })
    }
}

/// A desired observation to condition the ProMP on (via point or goal), eqs. 10–12.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::ViaPointMsg")]
pub struct ViaPointMsg {
    /// Phase in [0, 1].
    pub phase: f64,
    /// Desired value per task dimension (only dims in `mask` are used).
    pub value: [f64; MAX_DIMS],
    /// Standard deviation of the observation (metres for positions), > 0; Σ* = σ² I.
    pub sigma: f64,
    /// Bit d set ⇔ dimension d is observed (e.g. 0b111 for x, y, z).
    pub mask: u32,
    /// Reserved; zero.
    pub reserved: u32,
}

impl ViaPointMsg {
    /// An unused slot.
    pub const EMPTY: Self = Self {
        phase: 0.0,
        value: [0.0; MAX_DIMS],
        sigma: 0.0,
        mask: 0,
        reserved: 0,
    };

    /// A position (x, y, z) observation.
    pub fn position(phase: f64, xyz: [f64; 3], sigma_m: f64) -> Self {
        let mut value = [0.0; MAX_DIMS];
        value[..3].copy_from_slice(&xyz);
        Self {
            phase,
            value,
            sigma: sigma_m,
            mask: 0b111,
            reserved: 0,
        }
    }

    fn validate(&self, field: &'static str) -> Result<(), SchemaError> {
        check_finite(field, &[self.phase, self.sigma])?;
        check_finite(field, &self.value)?;
        check_phase(field, self.phase)?;
        if self.sigma <= 0.0 {
            return Err(SchemaError::OutOfRange {
                field,
                value: self.sigma,
                expected: "sigma > 0",
            });
        }
        if self.mask == 0 || self.mask >= (1 << MAX_DIMS) {
            return Err(SchemaError::Inconsistent(format!(
                "{field}: dimension mask {:#b} must select 1..={MAX_DIMS} dimensions",
                self.mask
            )));
        }
        Ok(())
    }
}

/// The rule for a phase (of a via point or goal): within [0, 1], 0 the start of the skill and 1
/// its end.
pub fn check_phase(field: &'static str, phase: f64) -> Result<(), SchemaError> {
    if (0.0..=1.0).contains(&phase) {
        Ok(())
    } else {
        Err(SchemaError::OutOfRange {
            field,
            value: phase,
            expected: "a phase in [0, 1] (0 the start of the skill, 1 its end)",
        })
    }
}

/// Parameters of [`CommandKind::Run`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::RunParams")]
pub struct RunParams {
    /// Name of a stored skill.
    pub skill: Name,
    /// Execution time in seconds; 0 = the skill's own duration (divided by `speed`).
    pub duration_s: f64,
    /// Speed factor (> 0) applied to the skill's duration when `duration_s` is 0; 0 means 1.
    pub speed: f64,
    /// Constant offset added to the trajectory per dimension (pick-and-place shift).
    pub offset: [f64; MAX_DIMS],
    /// Seed of the weight sample when `sample` is 1.
    pub seed: u64,
    /// Number of used entries of `via`.
    pub n_via: u32,
    /// 1: execute a seeded sample of the (conditioned) distribution; 0: its mean.
    pub sample: u32,
    /// 1: `goal` is used (an observation at phase 1).
    pub has_goal: u32,
    /// Options, a set of [`run_flags`] bits (0: none; other bits are refused).
    pub flags: u32,
    /// Via points.
    pub via: [ViaPointMsg; MAX_VIA_POINTS],
    /// Goal observation (its phase is forced to 1 by the daemon).
    pub goal: ViaPointMsg,
}

/// The largest phase-rate factor a [`CommandKind::Speed`] may ask for.
pub const MAX_SPEED_FACTOR: f64 = 10.0;

impl RunParams {
    /// Checks the via points and the goal: their count, phases in [0, 1], finite values,
    /// σ > 0, dimension masks.
    fn validate_observations(&self) -> Result<(), SchemaError> {
        if self.n_via as usize > MAX_VIA_POINTS {
            return Err(SchemaError::Capacity {
                field: "run.n_via",
                value: u64::from(self.n_via),
                max: MAX_VIA_POINTS as u64,
            });
        }
        if self.has_goal > 1 {
            return Err(SchemaError::Inconsistent(
                "run.has_goal must be 0 or 1".into(),
            ));
        }
        for v in &self.via[..self.n_via as usize] {
            v.validate("run.via")?;
        }
        if self.has_goal == 1 {
            self.goal.validate("run.goal")?;
        }
        Ok(())
    }
}

/// Bits of [`RunParams::flags`].
pub mod run_flags {
    /// Simulator only: when the executing phase starts (where the arm is put into its canonical
    /// rest state), every loose object (free joint) goes back to the pose the scene started it
    /// in, at rest, so repeated runs of the same request are bit-identical even after something
    /// moved the objects.
    pub const RESET_OBJECTS: u32 = 1;
    /// Every defined bit.
    pub const ALL: u32 = RESET_OBJECTS;
}

/// Parameters of [`CommandKind::Move`] (straight line in Cartesian space).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::MoveParams")]
pub struct MoveParams {
    /// Target TCP pose x, y, z (m), qw, qx, qy, qz.
    pub pose: [f64; 7],
    /// 1: the orientation in `pose` is used; 0: keep the current orientation.
    pub has_orientation: u32,
    /// Reserved; zero.
    pub reserved0: u32,
    /// Duration in seconds; 0 = chosen by the daemon from the distance.
    pub duration_s: f64,
}

/// Parameters of [`CommandKind::Retarget`] and [`CommandKind::Speed`]: a change of the running
/// skill from one of its ticks on.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::AdaptParams")]
pub struct AdaptParams {
    /// The run to change (it must be the one executing; 0: whichever is).
    pub run_id: u64,
    /// Run tick (telemetry `run_tick`, 1 on the first tick of the executing phase) from which the
    /// change applies; 0: the daemon chooses the earliest tick its check can make. A change
    /// applies at its tick or not at all, so the same changes at the same ticks give the same
    /// telemetry.
    pub at_tick: u64,
    /// [`CommandKind::Speed`]: the new phase rate, a factor on the run's own (> 0; 2 = twice as
    /// fast).
    pub speed: f64,
    /// Reserved; zero.
    pub reserved: u64,
}

/// Parameters of [`CommandKind::Ik`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::IkParams")]
pub struct IkParams {
    /// Target TCP pose x, y, z (m), qw, qx, qy, qz.
    pub pose: [f64; 7],
    /// Initial joint angles (rad) when `has_seed` is 1, else the arm's current ones.
    pub seed_q: [f64; N_JOINTS],
    /// 1: `seed_q` is used.
    pub has_seed: u32,
    /// Iteration limit; 0 = default.
    pub max_iters: u32,
}

/// A request to the commands service. Only the parameter block matching `kind` is read.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::CommandRequest")]
pub struct CommandRequest {
    /// Protocol header.
    pub header: Header,
    /// [`CommandKind`] as `u32`.
    pub kind: u32,
    /// Reserved; zero.
    pub reserved0: u32,
    /// Run parameters.
    pub run: RunParams,
    /// Move parameters.
    pub motion: MoveParams,
    /// Gripper width in metres.
    pub gripper_width_m: f64,
    /// IK parameters.
    pub ik: IkParams,
    /// Name of the skill to remove ([`CommandKind::Forget`]).
    pub forget_skill: Name,
    /// Retarget and speed parameters.
    pub adapt: AdaptParams,
    /// Reserved for later fields; zero.
    pub reserved: [u8; 160],
}

fn check_quat(field: &'static str, q: &[f64]) -> Result<(), SchemaError> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (n - 1.0).abs() > 1e-3 {
        return Err(SchemaError::OutOfRange {
            field,
            value: n,
            expected: "a unit quaternion qw,qx,qy,qz (norm 1)",
        });
    }
    Ok(())
}

/// A requested duration: 0 (the daemon chooses) or a motion duration ([`is_motion_duration`]).
fn check_explicit_duration(
    field: &'static str,
    value: f64,
    default: &'static str,
) -> Result<(), SchemaError> {
    if value == 0.0 || is_motion_duration(value) {
        Ok(())
    } else {
        Err(SchemaError::Duration {
            field,
            value,
            default,
        })
    }
}

impl CommandRequest {
    /// A zeroed request of `kind`.
    pub fn new(seq: u64, kind: CommandKind) -> Self {
        // SAFETY: all-zero bytes are valid for this plain-data struct.
        let mut r: Self = unsafe { core::mem::zeroed() };
        r.header = Header::new(seq);
        r.kind = kind as u32;
        r
    }

    /// The decoded kind.
    pub fn command_kind(&self) -> Option<CommandKind> {
        CommandKind::from_u32(self.kind)
    }

    /// Checks header, kind and the parameter block of that kind (finite numbers, phases in
    /// [0,1], counts within capacity, unit quaternions, UTF-8 names).
    pub fn validate(&self) -> Result<CommandKind, SchemaError> {
        self.header.validate()?;
        let kind = self
            .command_kind()
            .ok_or(SchemaError::UnknownCommand(self.kind))?;
        match kind {
            CommandKind::Run => {
                let r = &self.run;
                r.skill
                    .validate_name()
                    .map_err(|err| SchemaError::BadName {
                        field: "run.skill",
                        err,
                    })?;
                check_finite("run.duration_s", &[r.duration_s])?;
                check_finite("run.speed", &[r.speed])?;
                check_finite("run.offset", &r.offset)?;
                check_explicit_duration(
                    "run.duration_s",
                    r.duration_s,
                    " (or 0 for the skill's own)",
                )?;
                if r.speed < 0.0 {
                    return Err(SchemaError::OutOfRange {
                        field: "run.speed",
                        value: r.speed,
                        expected: "> 0 (or 0 for 1)",
                    });
                }
                if r.flags & !run_flags::ALL != 0 {
                    return Err(SchemaError::Inconsistent(format!(
                        "run.flags has undefined bits {:#x}",
                        r.flags & !run_flags::ALL
                    )));
                }
                if r.sample > 1 {
                    return Err(SchemaError::Inconsistent(
                        "run.sample must be 0 or 1".into(),
                    ));
                }
                r.validate_observations()?;
            }
            CommandKind::Retarget => {
                self.run.validate_observations()?;
                if self.run.n_via == 0 && self.run.has_goal == 0 {
                    return Err(SchemaError::Inconsistent(
                        "a retarget needs a goal or at least one via point".into(),
                    ));
                }
            }
            CommandKind::Speed => {
                let s = self.adapt.speed;
                check_finite("adapt.speed", &[s])?;
                if !(s > 0.0 && s <= MAX_SPEED_FACTOR) {
                    return Err(SchemaError::OutOfRange {
                        field: "adapt.speed",
                        value: s,
                        expected: "a factor > 0 and at most 10 (2 = twice as fast)",
                    });
                }
            }
            CommandKind::Move => {
                check_finite("move.pose", &self.motion.pose)?;
                check_finite("move.duration_s", &[self.motion.duration_s])?;
                if self.motion.has_orientation == 1 {
                    check_quat("move.pose", &self.motion.pose[3..])?;
                }
                check_explicit_duration(
                    "move.duration_s",
                    self.motion.duration_s,
                    " (or 0 to choose it from the distance)",
                )?;
            }
            CommandKind::Gripper => {
                check_finite("gripper_width_m", &[self.gripper_width_m])?;
                if !(0.0..=0.2).contains(&self.gripper_width_m) {
                    return Err(SchemaError::OutOfRange {
                        field: "gripper_width_m",
                        value: self.gripper_width_m,
                        expected: "a width in metres, 0..=0.08 for the Panda hand",
                    });
                }
            }
            CommandKind::Ik => {
                check_finite("ik.pose", &self.ik.pose)?;
                check_finite("ik.seed_q", &self.ik.seed_q)?;
                check_quat("ik.pose", &self.ik.pose[3..])?;
            }
            CommandKind::Forget => {
                self.forget_skill
                    .validate_name()
                    .map_err(|err| SchemaError::BadName {
                        field: "forget_skill",
                        err,
                    })?;
            }
            _ => {}
        }
        Ok(kind)
    }
}

/// What the daemon's executor is doing: published in every telemetry sample and in status
/// (`state` fields, as [`ExecState::code`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ExecState {
    /// No motion commanded yet; holding the start configuration.
    #[default]
    Idle = 0,
    /// Jerk-limited joint move to a skill's start.
    Approaching = 1,
    /// Waiting for the arm to come to rest before executing.
    Settling = 2,
    /// Following a skill (phase 0 → 1).
    Executing = 3,
    /// Holding the end of a skill or move.
    Holding = 4,
    /// Straight-line Cartesian move with minimum-jerk timing.
    Linear = 5,
    /// Smooth deceleration after a stop.
    Stopping = 6,
    /// Fastest jerk-limited deceleration after an e-stop or fault.
    EStopping = 7,
    /// The control loop has ended.
    Terminated = 8,
}

impl ExecState {
    /// Every state, in wire order.
    pub const ALL: [ExecState; 9] = [
        ExecState::Idle,
        ExecState::Approaching,
        ExecState::Settling,
        ExecState::Executing,
        ExecState::Holding,
        ExecState::Linear,
        ExecState::Stopping,
        ExecState::EStopping,
        ExecState::Terminated,
    ];

    /// The wire value.
    pub const fn code(self) -> u32 {
        self as u32
    }

    /// Decodes a wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.get(v as usize).copied()
    }

    /// Lower-case name for logs and `--json` output.
    pub fn name(self) -> &'static str {
        match self {
            ExecState::Idle => "idle",
            ExecState::Approaching => "approaching",
            ExecState::Settling => "settling",
            ExecState::Executing => "executing",
            ExecState::Holding => "holding",
            ExecState::Linear => "linear",
            ExecState::Stopping => "stopping",
            ExecState::EStopping => "estopping",
            ExecState::Terminated => "terminated",
        }
    }

    /// The name of a wire value, `unknown` for a value no state has.
    pub fn name_of(code: u32) -> &'static str {
        Self::from_u32(code).map_or("unknown", Self::name)
    }

    /// The state called `name` (see [`ExecState::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Whether the arm is moving under a command (not idle/holding/terminated).
    pub fn is_busy(self) -> bool {
        !matches!(
            self,
            ExecState::Idle | ExecState::Holding | ExecState::Terminated
        )
    }
}

/// Percentiles of one timing distribution, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::Percentiles")]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Maximum.
    pub max: f64,
}

/// Loop statistics over a window (cumulative, or since the last reset).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::LoopStatsMsg")]
pub struct LoopStatsMsg {
    /// Wake-up lateness behind the absolute deadline (µs).
    pub wakeup_latency_us: Percentiles,
    /// Compute time of one tick (µs).
    pub compute_us: Percentiles,
    /// Period between tick starts (µs).
    pub period_us: Percentiles,
    /// Ticks executed.
    pub executed: u64,
    /// Ticks skipped by the overrun policy.
    pub skipped: u64,
    /// Elapsed periods (executed + skipped when every tick is accounted for).
    pub elapsed: u64,
    /// Ticks that missed their deadline.
    pub overruns: u64,
    /// Telemetry samples the daemon could not publish (no free slot).
    pub telemetry_dropped: u64,
    /// Wall-clock length of the window in seconds.
    pub window_s: f64,
}

/// Daemon state for [`CommandKind::Status`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::StatusMsg")]
pub struct StatusMsg {
    /// Executor state, [`ExecState::code`].
    pub state: u32,
    /// 1 realtime clock, 0 fast.
    pub realtime: u32,
    /// Run in progress or last run.
    pub run_id: u64,
    /// Ticks since start.
    pub ticks: u64,
    /// Simulated time (s).
    pub sim_time: f64,
    /// Joint angles (rad).
    pub q: [f64; N_JOINTS],
    /// TCP pose x, y, z, qw, qx, qy, qz.
    pub tcp: [f64; 7],
    /// Gripper opening (m).
    pub gripper_width_m: f64,
    /// Statistics since start.
    pub total: LoopStatsMsg,
    /// Statistics since the last window reset.
    pub window: LoopStatsMsg,
    /// Process id of the daemon.
    pub pid: u32,
    /// Number of stored skills.
    pub n_skills: u32,
    /// Resident set size of the daemon (bytes).
    pub rss_bytes: u64,
    /// Reserved; zero.
    pub reserved: [u8; 64],
}

/// Result of [`CommandKind::Ik`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::IkResultMsg")]
pub struct IkResultMsg {
    /// Joint angles (rad).
    pub q: [f64; N_JOINTS],
    /// Position residual (m).
    pub residual_pos_m: f64,
    /// Orientation residual (rad).
    pub residual_rot_rad: f64,
    /// 1 converged, 0 not.
    pub converged: u32,
    /// Iterations used.
    pub iterations: u32,
}

/// Response of the commands service.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::CommandResponse")]
pub struct CommandResponse {
    /// Protocol header; `seq` echoes the request.
    pub header: Header,
    /// The request's kind.
    pub kind: u32,
    /// 1 accepted, 0 rejected.
    pub accepted: u32,
    /// [`RejectCode`] as `u32`.
    pub code: u32,
    /// Number of valid entries of `skills`.
    pub n_skills: u32,
    /// Run id assigned to an accepted run or move.
    pub run_id: u64,
    /// Duration the accepted run will take (s).
    pub duration_s: f64,
    /// Why it was rejected (with phase and limit for infeasible runs), or a summary.
    pub detail: Text,
    /// For a rejected infeasible run: the first infeasible phase, else -1.
    pub infeasible_phase: f64,
    /// Status (filled for Status and Window).
    pub status: StatusMsg,
    /// IK result (filled for Ik).
    pub ik: IkResultMsg,
    /// Stored skill names (filled for Status, Skills and Forget: the names left).
    pub skills: [Name; MAX_LISTED_SKILLS],
    /// For an accepted retarget or speed change: the run tick it applies at.
    pub at_tick: u64,
    /// Reserved; zero.
    pub reserved: [u8; 120],
}

impl CommandResponse {
    /// A zeroed response echoing `req`.
    pub fn for_request(seq: u64, kind: u32) -> Self {
        // SAFETY: all-zero bytes are valid for this plain-data struct.
        let mut r: Self = unsafe { core::mem::zeroed() };
        r.header = Header::new(seq);
        r.kind = kind;
        r.infeasible_phase = -1.0;
        r
    }

    /// Marks it rejected with a code and reason.
    pub fn reject(mut self, code: RejectCode, detail: &str) -> Self {
        self.accepted = 0;
        self.code = code as u32;
        self.detail = Text::truncated(detail);
        self
    }

    /// The rejection code.
    pub fn reject_code(&self) -> RejectCode {
        RejectCode::from_u32(self.code)
    }

    /// The listed skill names.
    pub fn skill_names(&self) -> Vec<String> {
        self.skills[..(self.n_skills as usize).min(MAX_LISTED_SKILLS)]
            .iter()
            .map(Name::to_string_lossy)
            .collect()
    }

    /// Checks the header.
    pub fn validate(&self) -> Result<(), SchemaError> {
        self.header.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_request_validation() {
        let mut r = CommandRequest::new(1, CommandKind::Run);
        assert_eq!(r.validate().unwrap_err().code(), RejectCode::BadName);
        r.run.skill = Name::new("angle").unwrap();
        assert_eq!(r.validate().unwrap(), CommandKind::Run);
        r.run.n_via = 1;
        r.run.via[0] = ViaPointMsg::position(1.5, [0.5, 0.0, 0.1], 1e-4);
        let e = r.validate().unwrap_err();
        assert_eq!(e.code(), RejectCode::OutOfRange);
        assert!(e.to_string().contains("phase"), "{e}");
        r.run.via[0].phase = 0.5;
        r.validate().unwrap();
        r.run.via[0].value[1] = f64::NAN;
        assert_eq!(r.validate().unwrap_err().code(), RejectCode::NotFinite);
        r.run.via[0].value[1] = 0.0;
        r.run.flags = run_flags::RESET_OBJECTS;
        r.validate().unwrap();
        r.run.flags = run_flags::RESET_OBJECTS | 0x10;
        let e = r.validate().unwrap_err();
        assert_eq!(e.code(), RejectCode::Inconsistent);
        assert!(
            e.to_string().contains("run.flags has undefined bits 0x10"),
            "{e}"
        );
        r.run.flags = 0;
        r.run.n_via = 17;
        assert_eq!(r.validate().unwrap_err().code(), RejectCode::Capacity);
        r.kind = 77;
        assert_eq!(r.validate().unwrap_err().code(), RejectCode::UnknownCommand);
    }

    #[test]
    fn forget_names_a_skill() {
        let mut r = CommandRequest::new(1, CommandKind::Forget);
        let e = r.validate().unwrap_err();
        assert_eq!(e.code(), RejectCode::BadName);
        assert!(e.to_string().starts_with("forget_skill: "), "{e}");
        r.forget_skill = Name::new("angle").unwrap();
        assert_eq!(r.validate().unwrap(), CommandKind::Forget);
        assert_eq!(CommandKind::from_u32(12), Some(CommandKind::Forget));
    }

    #[test]
    fn phases_outside_the_unit_interval_are_refused_with_the_field() {
        for p in [0.0, 0.5, 1.0] {
            check_phase("run.via", p).unwrap();
        }
        for p in [-0.1, 1.0 + 1e-12, f64::NAN] {
            let e = check_phase("run.via", p).unwrap_err();
            assert_eq!(e.code(), RejectCode::OutOfRange);
            assert!(e.to_string().starts_with("run.via = "), "{e}");
        }
    }

    #[test]
    fn ik_and_move_validation() {
        let mut r = CommandRequest::new(2, CommandKind::Ik);
        r.ik.pose = [0.5, 0.0, 0.3, 0.0, 1.0, 0.0, 0.0];
        r.validate().unwrap();
        r.ik.pose[3] = 1.0;
        assert_eq!(r.validate().unwrap_err().code(), RejectCode::OutOfRange);
        let mut m = CommandRequest::new(3, CommandKind::Move);
        m.motion.pose = [0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0];
        m.validate().unwrap();
        m.motion.duration_s = f64::INFINITY;
        assert_eq!(m.validate().unwrap_err().code(), RejectCode::NotFinite);
    }

    #[test]
    fn explicit_durations_are_motion_durations() {
        let mut r = CommandRequest::new(4, CommandKind::Run);
        r.run.skill = Name::new("angle").unwrap();
        for (d, ok) in [
            (0.0, true),
            (crate::MIN_DURATION_S, true),
            (crate::MAX_DURATION_S, true),
            (0.01, false),
            (-1.0, false),
            (3601.0, false),
        ] {
            r.run.duration_s = d;
            assert_eq!(r.validate().is_ok(), ok, "run {d}");
            let mut m = CommandRequest::new(5, CommandKind::Move);
            m.motion.pose = [0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0];
            m.motion.duration_s = d;
            assert_eq!(m.validate().is_ok(), ok, "move {d}");
        }
        r.run.duration_s = 0.01;
        let e = r.validate().unwrap_err();
        assert_eq!(e.code(), RejectCode::OutOfRange);
        assert_eq!(
            e.to_string(),
            "run.duration_s = 0.01 s is out of range: a motion takes 0.05 s to 3600 s (or 0 for \
             the skill's own)"
        );
    }

    #[test]
    fn exec_states_round_trip_through_their_codes_and_names() {
        for (i, s) in ExecState::ALL.into_iter().enumerate() {
            assert_eq!(s.code(), i as u32);
            assert_eq!(ExecState::from_u32(s.code()), Some(s));
            assert_eq!(ExecState::from_name(s.name()), Some(s));
            assert_eq!(ExecState::name_of(s.code()), s.name());
        }
        assert_eq!(ExecState::from_u32(9), None);
        assert_eq!(ExecState::name_of(9), "unknown");
        assert!(ExecState::Settling.is_busy() && !ExecState::Holding.is_busy());
    }
}
