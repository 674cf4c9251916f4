//! One fixed-size telemetry sample per tick, and the sink the real-time thread hands it to.

/// What the executor is doing; published in every sample and in [`crate::stats::SharedStats`].
#[repr(u8)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum ExecState {
    /// No motion was ever commanded; the arm holds its start configuration.
    #[default]
    Idle = 0,
    /// Jerk-limited joint-space move (Ruckig) to the plan's start configuration.
    Approaching = 1,
    /// Approach finished; waiting for the arm to come to rest before executing.
    Settling = 2,
    /// Following the ProMP, phase 0 → 1.
    Executing = 3,
    /// Holding the last commanded configuration after a motion.
    Holding = 4,
    /// Straight Cartesian line with minimum-jerk timing.
    Linear = 5,
    /// Smooth Ruckig deceleration to rest (a `Stop` command).
    Stopping = 6,
    /// Fastest jerk-limited deceleration to rest (an `EStop` command or a fault).
    EStopping = 7,
    /// The loop has ended (shutdown).
    Terminated = 8,
}

impl ExecState {
    /// Decode the `u8` stored in telemetry and shared stats; unknown values map to `Terminated`.
    pub fn from_u8(v: u8) -> ExecState {
        match v {
            0 => ExecState::Idle,
            1 => ExecState::Approaching,
            2 => ExecState::Settling,
            3 => ExecState::Executing,
            4 => ExecState::Holding,
            5 => ExecState::Linear,
            6 => ExecState::Stopping,
            7 => ExecState::EStopping,
            _ => ExecState::Terminated,
        }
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
}

/// One tick of the loop, as plain `Copy` data (no pointers, no heap).
///
/// Poses are `[x, y, z, qw, qx, qy, qz]` in the robot base frame (metres, unit quaternion).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TelemetrySample {
    /// Executed ticks since the loop started (0-based).
    pub tick: u64,
    /// Ticks since the current run's executing phase began (0 outside executing).
    pub run_tick: u64,
    /// Simulated time after this tick's `mj_step`, seconds.
    pub sim_time: f64,
    /// Run id of the current (or last) motion; 0 before any motion.
    pub run_id: u64,
    /// ProMP phase in [0, 1] while executing (linear moves: their own progress), else 0.
    pub phase: f64,
    /// [`ExecState`] as `u8`.
    pub state: u8,
    /// Measured joint positions after the step, rad.
    pub q: [f64; 7],
    /// Measured joint velocities after the step, rad/s.
    pub qd: [f64; 7],
    /// Commanded joint positions (actuator targets) for this tick, rad.
    pub q_cmd: [f64; 7],
    /// Target TCP pose for the state after this tick.
    pub tcp_target: [f64; 7],
    /// Measured TCP pose after the step.
    pub tcp_actual: [f64; 7],
    /// IK position residual for this tick's target, m.
    pub ik_residual_pos: f64,
    /// IK orientation residual for this tick's target, rad.
    pub ik_residual_rot: f64,
    /// Gripper opening (sum of both finger positions), m; 0 when the model has no gripper.
    pub gripper_width: f64,
    /// How late the thread woke up for this tick's deadline, ns (0 in the fast clock).
    pub wakeup_lateness_ns: i64,
    /// Time spent computing the previous tick (commands → telemetry), ns.
    pub compute_ns: u64,
    /// Position of the scene's manipulated object (first of `mimic_sim::scene::CUBE_NAMES`), m;
    /// zeros when the scene has none.
    pub object_pos: [f64; 3],
}

/// Receives one [`TelemetrySample`] per tick from the real-time thread.
///
/// `publish` runs inside the 1 kHz loop: it must not block, lock or allocate. Drop samples
/// (and count them) rather than wait.
pub trait TelemetrySink {
    /// Hand over one sample; called exactly once per executed tick.
    fn publish(&mut self, sample: &TelemetrySample);
}

/// A sink that discards every sample (benchmarks, tests that only need events).
#[derive(Debug, Default, Clone, Copy)]
pub struct NullSink;

impl TelemetrySink for NullSink {
    fn publish(&mut self, _sample: &TelemetrySample) {}
}

/// Converts a position and quaternion into the `[x, y, z, qw, qx, qy, qz]` telemetry layout.
pub fn pose7(p: &nalgebra::Vector3<f64>, q: &nalgebra::UnitQuaternion<f64>) -> [f64; 7] {
    [p.x, p.y, p.z, q.w, q.i, q.j, q.k]
}
