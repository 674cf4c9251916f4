//! One fixed-size telemetry sample per tick, and the sink the real-time thread hands it to.

use mimic_shm_schema::ExecState;

/// One tick of the loop, as plain `Copy` data (no pointers, no heap).
///
/// Poses are `[x, y, z, qw, qx, qy, qz]` in the robot base frame ([`mimic_sim::pose`]).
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
    /// What the executor did this tick.
    pub state: ExecState,
    /// Changes (retargets, speed changes) applied to the executing run so far (0 otherwise).
    pub plan_revision: u32,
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
    /// Gripper opening (sum of both finger positions), m.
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
