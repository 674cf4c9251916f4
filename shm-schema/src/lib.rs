//! Message types for the mimic services.
//!
//! Every type here is `#[repr(C)]`, `Copy`-able plain data and [`ZeroCopySend`], so it can live in
//! iceoryx2 shared memory unchanged. Capacities are fixed ([`MAX_DIMS`], [`MAX_BASIS`],
//! [`MAX_VIA_POINTS`], [`NAME_CAP`]); every message starts with a [`Header`] carrying
//! [`PROTOCOL_VERSION`], and every message has a pure `validate()` that checks what a peer could
//! have got wrong. Enums travel as `u32` codes (an invalid discriminant in shared memory would be
//! undefined behaviour), decoded with `from_u32`.
//!
//! Four services per daemon instance, named by [`service_name`]:
//!
//! | service | pattern | request → response / payload |
//! |---|---|---|
//! | `mimic/<instance>/skills` | request/response | [`SkillMessage`] → [`SkillAck`] |
//! | `mimic/<instance>/commands` | request/response | [`CommandRequest`] → [`CommandResponse`] |
//! | `mimic/<instance>/telemetry` | publish/subscribe | [`TelemetryMsg`], one per tick |
//! | `mimic/<instance>/events` | publish/subscribe | [`EventMsg`] |
//!
//! plus an event service, [`wake_service_name`] (`mimic/<instance>/wake`), that clients notify
//! after each request so the daemon answers without waiting for its next periodic pass, and
//! the [`estop`] line, a shared-memory word outside iceoryx2 that the real-time loop reads every
//! tick. All of it lives in the user's (or group's) [`domain`].

use iceoryx2::prelude::ZeroCopySend;

pub mod bytes;
mod cholesky;
mod command;
pub mod domain;
pub mod estop;
mod event;
mod skill;
mod text;

pub use cholesky::{packed_index, packed_len, PsdError};
pub use command::*;
pub use event::*;
pub use skill::*;
pub use text::{Name, Text, TextError};

/// Version of the wire format; a peer with another version is rejected with
/// [`RejectCode::VersionMismatch`], so old peers must not mix in. Version 3: e-stops travel on
/// the [`estop`] line, and the services live in a per-user (or per-group) [`domain`] sized by the
/// daemon's [`qos::Limits`]. Version 4: the weights of a skill refer to basis centres from end to
/// end, `i/(n−1)` (before: the interval midpoints `(i + ½)/n`). Version 5: a skill message
/// carries its file's `format_version`, and `forget` removes a stored skill. Version 6: `retarget`
/// and `speed` change a running skill ([`AdaptParams`]), an `adapted` event reports the tick a
/// change applied at, and telemetry carries the revision of the plan it follows.
pub const PROTOCOL_VERSION: u32 = 6;
/// Magic number at the start of every message header ("MIMC").
pub const MAGIC: u32 = 0x4D49_4D43;
/// Maximum number of task-space dimensions of a skill.
pub const MAX_DIMS: usize = 7;
/// Maximum number of basis functions per dimension.
pub const MAX_BASIS: usize = 64;
/// Maximum length of the weight vector (`MAX_DIMS * MAX_BASIS`).
pub const MAX_WEIGHTS: usize = MAX_DIMS * MAX_BASIS;
/// Length of the packed upper triangle of the full weight covariance at capacity (100 576).
pub const PACKED_COV_LEN: usize = MAX_WEIGHTS * (MAX_WEIGHTS + 1) / 2;
/// Maximum number of via points (observations) in one run request.
pub const MAX_VIA_POINTS: usize = 16;
/// Bytes of a name field including the terminating NUL (names are ≤ 63 bytes of UTF-8).
pub const NAME_CAP: usize = 64;
/// Bytes of a human-readable sentence field including the terminating NUL.
pub const TEXT_CAP: usize = 256;
/// Maximum number of skill names in one [`CommandResponse`].
pub const MAX_LISTED_SKILLS: usize = 64;
/// Number of joints of the arm (Franka Emika Panda).
pub const N_JOINTS: usize = 7;
/// Shortest motion (run or move) the daemon executes, s.
pub const MIN_DURATION_S: f64 = 0.05;
/// Longest motion (run or move) the daemon executes, s (one hour).
pub const MAX_DURATION_S: f64 = 3600.0;

/// Whether `seconds` is a duration the daemon executes: finite, within
/// [[`MIN_DURATION_S`], [`MAX_DURATION_S`]].
pub fn is_motion_duration(seconds: f64) -> bool {
    seconds.is_finite() && (MIN_DURATION_S..=MAX_DURATION_S).contains(&seconds)
}

/// The four services of one daemon instance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Service {
    /// Skill upload (request/response).
    Skills,
    /// Commands: run, move, stop, status, ... (request/response).
    Commands,
    /// One telemetry sample per control tick (publish/subscribe).
    Telemetry,
    /// Lifecycle events: accepted, started, finished, rejected, fault, stopped (publish/subscribe).
    Events,
}

impl Service {
    /// The last component of the service name.
    pub fn suffix(self) -> &'static str {
        match self {
            Service::Skills => "skills",
            Service::Commands => "commands",
            Service::Telemetry => "telemetry",
            Service::Events => "events",
        }
    }
}

/// The iceoryx2 service name of `service` for daemon `instance`: `mimic/<instance>/<service>`.
pub fn service_name(instance: &str, service: Service) -> String {
    format!("mimic/{instance}/{}", service.suffix())
}

/// The iceoryx2 event service of daemon `instance` that clients notify right after sending a
/// request, so the daemon wakes at once instead of at its next periodic pass:
/// `mimic/<instance>/wake`.
pub fn wake_service_name(instance: &str) -> String {
    format!("mimic/{instance}/wake")
}

/// The iceoryx2 node name of the daemon serving `instance` (used to detect a live daemon).
pub fn daemon_node_name(instance: &str) -> String {
    format!("mimicd/{instance}")
}

/// The characters of instance and skill names, `[A-Za-z0-9_.-]`: names become parts of file
/// and service names.
pub fn is_name_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')
}

/// The longest instance or skill name in bytes (it fits a [`text::Name`] with its NUL).
pub const MAX_NAME_LEN: usize = NAME_CAP - 1;

/// Checks an instance name: 1–63 bytes of [`is_name_char`] (it becomes part of file names).
pub fn validate_instance(instance: &str) -> Result<(), SchemaError> {
    let ok = !instance.is_empty()
        && instance.len() <= MAX_NAME_LEN
        && instance.chars().all(is_name_char);
    if ok {
        Ok(())
    } else {
        Err(SchemaError::BadInstance(instance.to_string()))
    }
}

/// Service settings. The daemon creates every service with them; clients open the services
/// without asking for anything and read the sizes the daemon chose from them (iceoryx2 refuses
/// to open a service with larger settings than its creator's).
pub mod qos {
    /// How many processes may use each service of one daemon instance at the same time: the
    /// daemon's configuration (`mimicd --max-command-clients` etc., or its config file) over
    /// [`Limits::DEFAULT`]. Each CLI process holds only the ports its command needs (see
    /// `mimic_client::ipc::Ports`); `mimic estop` holds none (it uses the e-stop line).
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub struct Limits {
        /// Clients of the commands service (status, run, move, ik, jitter, ...).
        pub command_clients: usize,
        /// Clients of the skills service (concurrent `mimic push`).
        pub skill_clients: usize,
        /// Subscribers of the events service (`run --wait`, `move --wait`).
        pub event_subscribers: usize,
        /// Subscribers of the telemetry service (`watch`, `record`, `gripper --wait`),
        /// including the daemon's own one. Each costs `TELEMETRY_BUFFER` samples of shared
        /// memory (about 1 MB).
        pub telemetry_subscribers: usize,
    }

    impl Limits {
        /// The limits a daemon starts with unless configured otherwise.
        pub const DEFAULT: Limits = Limits {
            command_clients: 64,
            skill_clients: 16,
            event_subscribers: 64,
            telemetry_subscribers: 16,
        };

        /// The largest value the daemon accepts for each limit.
        pub const MAX: Limits = Limits {
            command_clients: 1024,
            skill_clients: 256,
            event_subscribers: 1024,
            telemetry_subscribers: 256,
        };

        /// The limits as (configuration key, value, largest accepted value).
        pub fn entries(&self) -> [(&'static str, usize, usize); 4] {
            let m = Self::MAX;
            [
                (
                    "max_command_clients",
                    self.command_clients,
                    m.command_clients,
                ),
                ("max_skill_clients", self.skill_clients, m.skill_clients),
                (
                    "max_event_subscribers",
                    self.event_subscribers,
                    m.event_subscribers,
                ),
                (
                    "max_telemetry_subscribers",
                    self.telemetry_subscribers,
                    m.telemetry_subscribers,
                ),
            ]
        }

        /// Nodes (processes, plus the daemon's own nodes) that may open a service with `ports`
        /// ports of the kind it is limited by.
        pub fn nodes_for(ports: usize) -> usize {
            ports + DAEMON_NODES
        }

        /// Notifiers of the wake-up service: each command or skill client's process has one,
        /// and so does the daemon's planner.
        pub fn wake_notifiers(&self) -> usize {
            self.command_clients + self.skill_clients + 1
        }
    }

    impl Default for Limits {
        fn default() -> Self {
            Self::DEFAULT
        }
    }

    /// Nodes of the daemon itself: supervisor, real-time thread, planner.
    pub const DAEMON_NODES: usize = 3;
    /// Outstanding requests per client.
    pub const MAX_ACTIVE_REQUESTS_PER_CLIENT: usize = 2;
    /// Responses buffered per request.
    pub const MAX_RESPONSE_BUFFER: usize = 2;
    /// Servers per request/response service: exactly one daemon.
    pub const MAX_SERVERS: usize = 1;
    /// Samples a telemetry subscriber may buffer (about 2 s at 1 kHz).
    pub const TELEMETRY_BUFFER: usize = 2048;
    /// Events a subscriber may buffer.
    pub const EVENTS_BUFFER: usize = 64;
    /// Publishers per publish/subscribe service: the daemon only.
    pub const MAX_PUBLISHERS: usize = 1;
}

/// The first field of every message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("mimic::Header")]
pub struct Header {
    /// Always [`MAGIC`].
    pub magic: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// Sender-chosen sequence number, echoed in responses.
    pub seq: u64,
    /// Reserved for future use; zero.
    pub reserved: [u32; 4],
}

impl Header {
    /// A header of the current protocol version.
    pub const fn new(seq: u64) -> Self {
        Self {
            magic: MAGIC,
            version: PROTOCOL_VERSION,
            seq,
            reserved: [0; 4],
        }
    }

    /// Checks magic and version.
    pub fn validate(&self) -> Result<(), SchemaError> {
        if self.magic != MAGIC {
            return Err(SchemaError::BadMagic(self.magic));
        }
        if self.version != PROTOCOL_VERSION {
            return Err(SchemaError::VersionMismatch {
                got: self.version,
                expected: PROTOCOL_VERSION,
            });
        }
        Ok(())
    }
}

/// Why a request was refused; travels as a `u32` in responses and events.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RejectCode {
    /// Not rejected.
    None = 0,
    /// Magic number or protocol version differs.
    VersionMismatch = 1,
    /// A number is NaN or infinite.
    NotFinite = 2,
    /// A count or dimension exceeds a fixed capacity or is zero.
    Capacity = 3,
    /// Counts are inconsistent with each other.
    Inconsistent = 4,
    /// A value is out of its allowed range (width ≤ 0, duration ≤ 0, phase outside [0,1], ...).
    OutOfRange = 5,
    /// The covariance is not positive semi-definite.
    NotPsd = 6,
    /// A name is empty, not UTF-8 or not NUL-terminated.
    BadName = 7,
    /// No skill with that name is stored.
    UnknownSkill = 8,
    /// The motion would violate a limit or is unreachable (feasibility check).
    Infeasible = 9,
    /// The daemon cannot do this now (e.g. faulted, shutting down, queue full).
    Busy = 10,
    /// Unknown command kind.
    UnknownCommand = 11,
    /// The skill store is full.
    StoreFull = 12,
    /// The request is valid but not supported (e.g. task space the executor cannot drive).
    Unsupported = 13,
    /// Conditioning or sampling the ProMP failed.
    Conditioning = 14,
    /// IK did not converge.
    IkFailed = 15,
    /// Anything else.
    Internal = 99,
}

impl RejectCode {
    /// Decodes a wire value; unknown values map to [`RejectCode::Internal`].
    pub fn from_u32(v: u32) -> Self {
        use RejectCode::*;
        match v {
            0 => None,
            1 => VersionMismatch,
            2 => NotFinite,
            3 => Capacity,
            4 => Inconsistent,
            5 => OutOfRange,
            6 => NotPsd,
            7 => BadName,
            8 => UnknownSkill,
            9 => Infeasible,
            10 => Busy,
            11 => UnknownCommand,
            12 => StoreFull,
            13 => Unsupported,
            14 => Conditioning,
            15 => IkFailed,
            _ => Internal,
        }
    }

    /// A stable machine-readable name (`snake_case`), used in JSON output.
    pub fn as_str(self) -> &'static str {
        use RejectCode::*;
        match self {
            None => "none",
            VersionMismatch => "version_mismatch",
            NotFinite => "not_finite",
            Capacity => "capacity",
            Inconsistent => "inconsistent",
            OutOfRange => "out_of_range",
            NotPsd => "not_psd",
            BadName => "bad_name",
            UnknownSkill => "unknown_skill",
            Infeasible => "infeasible",
            Busy => "busy",
            UnknownCommand => "unknown_command",
            StoreFull => "store_full",
            Unsupported => "unsupported",
            Conditioning => "conditioning",
            IkFailed => "ik_failed",
            Internal => "internal",
        }
    }
}

/// A validation failure: what is wrong and where; [`SchemaError::code`] gives the wire code.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SchemaError {
    /// Header magic differs.
    #[error("not a mimic message (magic {0:#010x}, expected {MAGIC:#010x})")]
    BadMagic(u32),
    /// Protocol version differs.
    #[error("protocol version {got}, this peer speaks {expected}; use a client and daemon from the same release")]
    VersionMismatch {
        /// Version in the message.
        got: u32,
        /// Version of this build.
        expected: u32,
    },
    /// A number is not finite.
    #[error("{field}[{index}] is not finite ({value})")]
    NotFinite {
        /// Field name.
        field: &'static str,
        /// Index inside the field (0 for scalars).
        index: usize,
        /// The value.
        value: f64,
    },
    /// A count is outside its capacity.
    #[error("{field} = {value} is outside 1..={max}")]
    Capacity {
        /// Field name.
        field: &'static str,
        /// The value.
        value: u64,
        /// The capacity.
        max: u64,
    },
    /// Counts disagree.
    #[error("{0}")]
    Inconsistent(String),
    /// A value out of range.
    #[error("{field} = {value} is out of range: {expected}")]
    OutOfRange {
        /// Field name.
        field: &'static str,
        /// The value.
        value: f64,
        /// What is allowed.
        expected: &'static str,
    },
    /// A motion duration outside [`MIN_DURATION_S`] ..= [`MAX_DURATION_S`].
    #[error("{field} = {value} s is out of range: a motion takes {MIN_DURATION_S} s to {MAX_DURATION_S} s{default}")]
    Duration {
        /// Field name.
        field: &'static str,
        /// The value.
        value: f64,
        /// What 0 means for this field, if anything (e.g. " (or 0 for the skill's own)").
        default: &'static str,
    },
    /// Covariance not PSD.
    #[error("sigma_w is not positive semi-definite: {0}")]
    NotPsd(PsdError),
    /// A name field is invalid.
    #[error("{field}: {err}")]
    BadName {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        err: TextError,
    },
    /// Unknown command kind.
    #[error("unknown command kind {0}")]
    UnknownCommand(u32),
    /// Bad instance name.
    #[error("instance name {0:?} must be 1-63 characters of letters, digits, '_', '-', '.'")]
    BadInstance(String),
}

impl SchemaError {
    /// The machine-readable code sent to the peer.
    pub fn code(&self) -> RejectCode {
        match self {
            SchemaError::BadMagic(_) | SchemaError::VersionMismatch { .. } => {
                RejectCode::VersionMismatch
            }
            SchemaError::NotFinite { .. } => RejectCode::NotFinite,
            SchemaError::Capacity { .. } => RejectCode::Capacity,
            SchemaError::Inconsistent(_) => RejectCode::Inconsistent,
            SchemaError::OutOfRange { .. } | SchemaError::Duration { .. } => RejectCode::OutOfRange,
            SchemaError::NotPsd(_) => RejectCode::NotPsd,
            SchemaError::BadName { .. } | SchemaError::BadInstance(_) => RejectCode::BadName,
            SchemaError::UnknownCommand(_) => RejectCode::UnknownCommand,
        }
    }
}

/// Checks that every value of `values` is finite.
pub(crate) fn check_finite(field: &'static str, values: &[f64]) -> Result<(), SchemaError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(SchemaError::NotFinite {
            field,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// Checks `1 <= value <= max`.
pub(crate) fn check_count(field: &'static str, value: u32, max: usize) -> Result<(), SchemaError> {
    if value == 0 || value as usize > max {
        Err(SchemaError::Capacity {
            field,
            value: u64::from(value),
            max: max as u64,
        })
    } else {
        Ok(())
    }
}

/// Allocates a zeroed `T` on the heap without building it on the stack first (a
/// [`SkillMessage`] is ~800 KB).
///
/// # Safety
/// All-zero bytes must be a valid `T` (true for every message type here: integers, floats and
/// arrays of them).
pub unsafe fn boxed_zeroed<T>() -> Box<T> {
    let layout = std::alloc::Layout::new::<T>();
    // SAFETY: layout is non-zero-sized for every message type; the caller guarantees zero is valid.
    unsafe {
        let ptr = std::alloc::alloc_zeroed(layout) as *mut T;
        if ptr.is_null() {
            std::alloc::handle_alloc_error(layout);
        }
        Box::from_raw(ptr)
    }
}

/// Zeroes a `MaybeUninit<T>` in place (e.g. a loaned iceoryx2 payload) and returns it initialised.
///
/// # Safety
/// All-zero bytes must be a valid `T` (true for every message type here).
pub unsafe fn zero_in_place<T>(slot: &mut core::mem::MaybeUninit<T>) -> &mut T {
    // SAFETY: writing zero bytes over the whole slot, then the caller guarantees validity.
    unsafe {
        core::ptr::write_bytes(slot.as_mut_ptr(), 0, 1);
        slot.assume_init_mut()
    }
}
