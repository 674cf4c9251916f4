//! The telemetry and events services (publish/subscribe).

use crate::{Header, Name, SchemaError, Text, N_JOINTS};
use iceoryx2::prelude::ZeroCopySend;

/// One control tick, published by the daemon's real-time thread.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::TelemetryMsg")]
pub struct TelemetryMsg {
    /// Protocol header; `seq` is the tick.
    pub header: Header,
    /// Tick number since the daemon started.
    pub tick: u64,
    /// Simulated time (s).
    pub sim_time: f64,
    /// Current run id (0 when none).
    pub run_id: u64,
    /// Phase of the executing skill in [0, 1] (0 otherwise).
    pub phase: f64,
    /// Executor state, [`crate::ExecState::code`].
    pub state: u32,
    /// Revision of the plan the executing run follows: 0 as started, one more for every
    /// `retarget` or `speed` change applied.
    pub plan_revision: u32,
    /// Joint angles (rad).
    pub q: [f64; N_JOINTS],
    /// Joint velocities (rad/s).
    pub qd: [f64; N_JOINTS],
    /// Commanded joint angles (rad).
    pub q_cmd: [f64; N_JOINTS],
    /// Target TCP pose x, y, z, qw, qx, qy, qz.
    pub tcp_target: [f64; 7],
    /// Actual TCP pose x, y, z, qw, qx, qy, qz.
    pub tcp_actual: [f64; 7],
    /// IK position residual (m).
    pub ik_residual_pos_m: f64,
    /// IK orientation residual (rad).
    pub ik_residual_rot_rad: f64,
    /// Gripper opening (m).
    pub gripper_width_m: f64,
    /// Wake-up lateness of this tick (ns).
    pub wakeup_lateness_ns: i64,
    /// Compute time of the previous tick (ns).
    pub compute_ns: u64,
    /// Samples dropped so far because no slot was free.
    pub dropped: u64,
    /// Position (x, y, z, m) of the scene's manipulated object (`cube0` in `scene_place`); zeros
    /// when the scene has none.
    pub object_pos: [f64; 3],
    /// CLOCK_MONOTONIC when the sample was sent (ns); for latency measurements on one host.
    pub stamp_ns: u64,
    /// Ticks since the run's executing phase began (1 on its first tick; 0 outside executing):
    /// the ticks `retarget --at-tick` and `speed --at-tick` name.
    pub run_tick: u64,
    /// Reserved for more robots / fields; zero.
    pub reserved: [u8; 24],
}

impl TelemetryMsg {
    /// Checks the header.
    pub fn validate(&self) -> Result<(), SchemaError> {
        self.header.validate()
    }
}

/// What an [`EventMsg`] reports (`kind` field).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EventKind {
    /// A run or move was accepted (after the feasibility check).
    Accepted = 1,
    /// Execution started (phase 0).
    Started = 2,
    /// Execution finished; `result` is filled.
    Finished = 3,
    /// A request was rejected; `code` and `detail` say why.
    Rejected = 4,
    /// The executor faulted; the arm stopped.
    Fault = 5,
    /// A stop / e-stop brought the arm to rest.
    Stopped = 6,
    /// A skill was stored or replaced.
    SkillStored = 7,
    /// The daemon is shutting down.
    Shutdown = 8,
    /// A `retarget` or `speed` change applied to the running skill; `tick` is the run tick it
    /// applied at, `code` the plan revision it made.
    Adapted = 9,
}

impl EventKind {
    /// Decodes a wire value.
    pub fn from_u32(v: u32) -> Option<Self> {
        use EventKind::*;
        Some(match v {
            1 => Accepted,
            2 => Started,
            3 => Finished,
            4 => Rejected,
            5 => Fault,
            6 => Stopped,
            7 => SkillStored,
            8 => Shutdown,
            9 => Adapted,
            _ => return None,
        })
    }

    /// Stable lowercase name.
    pub fn as_str(self) -> &'static str {
        use EventKind::*;
        match self {
            Accepted => "accepted",
            Started => "started",
            Finished => "finished",
            Rejected => "rejected",
            Fault => "fault",
            Stopped => "stopped",
            SkillStored => "skill_stored",
            Shutdown => "shutdown",
            Adapted => "adapted",
        }
    }
}

/// The outcome of one finished run.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::RunResultMsg")]
pub struct RunResultMsg {
    /// Ticks of the executing phase.
    pub ticks: u64,
    /// Executed duration (s, simulated).
    pub duration_s: f64,
    /// RMS distance between target and actual TCP position (m).
    pub tracking_rms_m: f64,
    /// Maximum distance between target and actual TCP position (m).
    pub tracking_max_m: f64,
    /// RMS orientation error (rad).
    pub orientation_rms_rad: f64,
    /// Ticks that missed their deadline during the run.
    pub overruns: u64,
    /// Final TCP pose x, y, z, qw, qx, qy, qz.
    pub final_tcp: [f64; 7],
    /// Hash of the deterministic telemetry fields of the executing phase (first 8 bytes
    /// little-endian when the daemon uses a 64-bit hash).
    pub telemetry_hash: [u8; 32],
    /// Number of meaningful bytes of `telemetry_hash`.
    pub hash_len: u32,
    /// Reserved; zero.
    pub reserved0: u32,
    /// Simulator-only canonicalisation applied at the start of execution (rad).
    pub start_correction_rad: f64,
    /// Reserved; zero.
    pub reserved: [u8; 32],
}

impl RunResultMsg {
    /// The telemetry hash as lowercase hex.
    pub fn hash_hex(&self) -> String {
        let n = (self.hash_len as usize).min(32);
        self.telemetry_hash[..n]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

/// A lifecycle event.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::EventMsg")]
pub struct EventMsg {
    /// Protocol header; `seq` increases per event.
    pub header: Header,
    /// [`EventKind`] as `u32`.
    pub kind: u32,
    /// [`crate::RejectCode`] as `u32` for rejections, else 0.
    pub code: u32,
    /// The run the event belongs to (0 for skill events).
    pub run_id: u64,
    /// Tick at which the event was observed.
    pub tick: u64,
    /// Skill name.
    pub skill: Name,
    /// Human sentence (fault reason, rejection reason, ...).
    pub detail: Text,
    /// Filled for [`EventKind::Finished`].
    pub result: RunResultMsg,
    /// Reserved; zero.
    pub reserved: [u8; 64],
}

impl EventMsg {
    /// A new event.
    pub fn new(seq: u64, kind: EventKind, run_id: u64, skill: Name, detail: &str) -> Self {
        Self {
            header: Header::new(seq),
            kind: kind as u32,
            code: 0,
            run_id,
            tick: 0,
            skill,
            detail: Text::truncated(detail),
            result: RunResultMsg::default(),
            reserved: [0; 64],
        }
    }

    /// The decoded kind.
    pub fn event_kind(&self) -> Option<EventKind> {
        EventKind::from_u32(self.kind)
    }

    /// Checks the header.
    pub fn validate(&self) -> Result<(), SchemaError> {
        self.header.validate()
    }
}
