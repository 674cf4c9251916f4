//! The client side of mimicd's iceoryx2 services, as a library: connect, push skills, run,
//! wait for results, query status, subscribe to telemetry, e-stop. Used by the `mimic` CLI, the
//! demo and the integration tests.
//!
//! A connection opens only the [`Ports`] it is asked for (every port takes one of the
//! daemon's limited slots, see [`mimic_shm_schema::qos::Limits`]); [`emergency_stop`] opens
//! none: it uses the e-stop line ([`mimic_shm_schema::estop`]). A daemon is found by its
//! [`Target`]: the instance name in the user's domain, or in a group's
//! ([`mimic_shm_schema::domain`]).
//!
//! ```no_run
//! # use std::time::Duration;
//! # use mimic_client::ipc::{DaemonClient, RunRequest};
//! let mut c = DaemonClient::connect("default", Duration::from_millis(500))?;
//! let skill = mimic_promp::skill::SkillFile::load("angle.json")?;
//! c.push(&skill)?;
//! let ack = c.run(&RunRequest::new("angle"))?;
//! let result = c.wait_finished(ack.run_id, Duration::from_secs(30))?;
//! println!("tracking rms {} m", result.tracking_rms_m);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::port::client::Client;
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use mimic_promp::skill::{SkillError, SkillFile};
use mimic_shm_schema::domain::{Access, Domain, DomainError};
use mimic_shm_schema::estop::{EStopError, EStopSegment};
use mimic_shm_schema::{
    daemon_node_name, qos, run_flags, service_name, wake_service_name, CommandKind, CommandRequest,
    CommandResponse, EventKind, EventMsg, ExecState, IkResultMsg, LoopStatsMsg, Name, RejectCode,
    RunResultMsg, SchemaError, Service as Svc, SkillAck, SkillMessage, StatusMsg, TelemetryMsg,
    ViaPointMsg, MAX_DIMS, MAX_VIA_POINTS,
};
use serde::Serialize;

/// iceoryx2 inter-process services.
pub type Ipc = ipc::Service;

/// What can go wrong talking to the daemon.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// No live daemon serves the instance.
    #[error(
        "no mimicd serves instance {instance:?}; start one with `mimicd --instance {instance}`"
    )]
    NoDaemon {
        /// The instance.
        instance: String,
    },
    /// The daemon's domain (or its e-stop line) belongs to someone who did not share it.
    #[error("{0}")]
    PermissionDenied(String),
    /// Every slot of one of the daemon's services is taken.
    #[error("all {limit} {what} of instance {instance:?} are in use; start mimicd with a higher --{flag} (or `{key} = N` in its config file), or end some of the other processes")]
    Limit {
        /// The instance.
        instance: String,
        /// What ran out, e.g. "command-client slots".
        what: &'static str,
        /// The daemon's limit (0 when the service did not say).
        limit: usize,
        /// The daemon's configuration key.
        key: &'static str,
        /// The daemon's flag (without `--`).
        flag: &'static str,
    },
    /// Members of a daemon's group cannot subscribe to its telemetry (see
    /// [`DaemonClient::connect_to`]).
    #[error("telemetry of instance {instance:?} is for its owner only: members of the daemon's group may run commands, push skills, wait for runs and e-stop, but not watch or record (iceoryx2 0.10 creates files owner-only, and the control loop, which publishes telemetry, must never wait for a member's files to be opened to the group)")]
    GroupTelemetry {
        /// The instance.
        instance: String,
    },
    /// No bridge answers for the instance at a remote endpoint ([`crate::remote`]).
    #[error("no mimic-bridge answers for instance {instance:?} at {endpoint}; start one on the robot's host with `mimic-bridge --instance {instance}`, and check the endpoint")]
    NoBridge {
        /// The endpoint (`tcp/HOST:PORT`).
        endpoint: String,
        /// The instance.
        instance: String,
    },
    /// A method needs a port this connection did not open ([`Ports`]).
    #[error("this connection has no {0} port; connect with it in Ports")]
    NotOpened(&'static str),
    /// The daemon did not answer in time.
    #[error("mimicd (instance {instance:?}) did not answer the {what} request within {timeout:?}; is it overloaded or stuck? check its log")]
    Timeout {
        /// The instance.
        instance: String,
        /// The request.
        what: &'static str,
        /// The timeout.
        timeout: Duration,
    },
    /// The daemon refused the request.
    #[error("rejected ({}): {detail}", code.as_str())]
    Rejected {
        /// Machine-readable code.
        code: RejectCode,
        /// The daemon's sentence.
        detail: String,
    },
    /// A local check failed before sending.
    #[error("invalid request: {0}")]
    Invalid(#[from] SchemaError),
    /// The skill file breaks one of its own rules (checked before sending; the daemon applies
    /// the same rules to what it receives).
    #[error("invalid skill: {0}")]
    InvalidSkill(#[from] SkillError),
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// The run ended without finishing (fault or stop).
    #[error("run {run_id} ended with {kind}: {detail}")]
    RunEnded {
        /// The run.
        run_id: u64,
        /// "fault" or "stopped".
        kind: &'static str,
        /// The daemon's sentence.
        detail: String,
    },
}

fn ipc<E: core::fmt::Debug>(what: &str) -> impl FnOnce(E) -> ClientError + '_ {
    move |e| ClientError::Ipc(format!("{what}: {e:?}"))
}

impl From<DomainError> for ClientError {
    fn from(e: DomainError) -> ClientError {
        match e {
            DomainError::PermissionDenied { .. } => ClientError::PermissionDenied(e.to_string()),
            other => ClientError::Ipc(other.to_string()),
        }
    }
}

/// Which daemon: an instance name in a domain.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Target {
    /// The instance name.
    pub instance: String,
    /// Where its services live.
    pub domain: Domain,
}

impl Target {
    /// `instance` in the calling user's domain.
    pub fn new(instance: &str) -> Target {
        Target {
            instance: instance.to_string(),
            domain: Domain::for_user(),
        }
    }

    /// `instance` in the domain of `group` (a name or gid), or the user's without one.
    pub fn in_group(instance: &str, group: Option<&str>) -> Result<Target, ClientError> {
        Ok(Target {
            instance: instance.to_string(),
            domain: Domain::select(group)?,
        })
    }

    fn no_daemon(&self) -> ClientError {
        ClientError::NoDaemon {
            instance: self.instance.clone(),
        }
    }

    /// The domain's iceoryx2 configuration, once the domain is known to be usable: `NoDaemon`
    /// when it does not exist, `PermissionDenied` when it is not ours to use.
    fn config(&self) -> Result<Config, ClientError> {
        if self.domain.check_access()? {
            Ok(self.domain.config())
        } else {
            Err(self.no_daemon())
        }
    }
}

/// Whether a live `mimicd` node serves `instance` in the user's domain (dead daemons' nodes do
/// not count).
pub fn daemon_alive(instance: &str) -> bool {
    daemon_alive_at(&Target::new(instance))
}

/// Whether a live `mimicd` node serves `target`.
pub fn daemon_alive_at(target: &Target) -> bool {
    quiet_iceoryx2();
    let Ok(config) = target.config() else {
        return false;
    };
    let wanted = daemon_node_name(&target.instance);
    let mut alive = false;
    let _ = Node::<Ipc>::list(&config, |state| {
        if let NodeState::Alive(view) = state {
            if view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == wanted)
            {
                alive = true;
                return CallbackProgression::Stop;
            }
        }
        CallbackProgression::Continue
    });
    alive
}

/// A via point or goal: TCP position at a phase with a standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Via {
    /// Phase in [0, 1] (ignored for goals: always 1).
    pub phase: f64,
    /// Desired position x, y, z (m).
    pub xyz: [f64; 3],
    /// Standard deviation (m).
    pub sigma_m: f64,
}

/// Default accuracy of a via point or goal given without σ: 0.1 mm.
pub const DEFAULT_VIA_SIGMA_M: f64 = 1e-4;

/// A run request in plain Rust terms.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunRequest {
    /// Stored skill name.
    pub skill: String,
    /// Execution time; `None` = the skill's own.
    pub duration_s: Option<f64>,
    /// Speed factor on the skill's duration.
    pub speed: Option<f64>,
    /// Via points.
    pub via: Vec<Via>,
    /// Goal (observation at phase 1).
    pub goal: Option<Via>,
    /// Shift of the whole trajectory (x, y, z).
    pub offset: Option<[f64; 3]>,
    /// `Some(seed)`: execute a seeded sample instead of the mean.
    pub sample_seed: Option<u64>,
    /// Simulator only: loose objects back at the scene's start when execution begins
    /// (`run_flags::RESET_OBJECTS`).
    pub reset_objects: bool,
}

impl RunRequest {
    /// The mean of skill `name` at its own duration.
    pub fn new(name: &str) -> Self {
        Self {
            skill: name.to_string(),
            ..Self::default()
        }
    }

    /// Encodes into the wire request.
    pub fn to_wire(&self, seq: u64) -> Result<CommandRequest, ClientError> {
        let mut r = CommandRequest::new(seq, CommandKind::Run);
        r.run.skill = Name::new(&self.skill).map_err(|err| SchemaError::BadName {
            field: "skill",
            err,
        })?;
        r.run.duration_s = self.duration_s.unwrap_or(0.0);
        r.run.speed = self.speed.unwrap_or(0.0);
        if self.via.len() > MAX_VIA_POINTS {
            return Err(SchemaError::Capacity {
                field: "via",
                value: self.via.len() as u64,
                max: MAX_VIA_POINTS as u64,
            }
            .into());
        }
        r.run.n_via = self.via.len() as u32;
        for (slot, v) in r.run.via.iter_mut().zip(&self.via) {
            *slot = ViaPointMsg::position(v.phase, v.xyz, v.sigma_m);
        }
        if let Some(g) = self.goal {
            r.run.has_goal = 1;
            r.run.goal = ViaPointMsg::position(1.0, g.xyz, g.sigma_m);
        }
        if let Some(o) = self.offset {
            r.run.offset[..3].copy_from_slice(&o);
        }
        if let Some(seed) = self.sample_seed {
            r.run.sample = 1;
            r.run.seed = seed;
        }
        if self.reset_objects {
            r.run.flags |= run_flags::RESET_OBJECTS;
        }
        r.validate()?;
        Ok(r)
    }
}

/// A change of the running skill (`mimic retarget`, `mimic speed`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ChangeRequest {
    /// The run to change; 0: the one running.
    pub run_id: u64,
    /// The run tick it applies at; `None`: the earliest the daemon's check can make.
    pub at_tick: Option<u64>,
    /// New via points (retarget).
    pub via: Vec<Via>,
    /// New goal (retarget).
    pub goal: Option<Via>,
    /// New phase rate (speed): a factor on the run's own.
    pub speed: Option<f64>,
}

impl ChangeRequest {
    /// Encodes into the wire request: a speed change when `speed` is set, else a retarget.
    pub fn to_wire(&self, seq: u64) -> Result<CommandRequest, ClientError> {
        let kind = if self.speed.is_some() {
            CommandKind::Speed
        } else {
            CommandKind::Retarget
        };
        // The via points and the goal travel as a run's do.
        let observations = RunRequest {
            via: self.via.clone(),
            goal: self.goal,
            ..RunRequest::new("retarget")
        }
        .to_wire(seq)?;
        let mut r = CommandRequest::new(seq, kind);
        r.run.n_via = observations.run.n_via;
        r.run.via = observations.run.via;
        r.run.has_goal = observations.run.has_goal;
        r.run.goal = observations.run.goal;
        r.adapt.run_id = self.run_id;
        r.adapt.at_tick = self.at_tick.unwrap_or(0);
        r.adapt.speed = self.speed.unwrap_or(0.0);
        r.validate()?;
        Ok(r)
    }
}

/// The daemon's acceptance of a change of the running skill.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChangeAck {
    /// The run changed.
    pub run_id: u64,
    /// The run tick the change applies at.
    pub at_tick: u64,
    /// The daemon's summary.
    pub detail: String,
}

/// The daemon's answer to [`DaemonClient::forget`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Forgotten {
    /// The daemon's summary.
    pub detail: String,
    /// The skills still stored, sorted.
    pub skills: Vec<String>,
}

/// The daemon's acceptance of a run or move.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunAck {
    /// Id to match events.
    pub run_id: u64,
    /// Duration of the accepted motion (s).
    pub duration_s: f64,
    /// The daemon's summary.
    pub detail: String,
}

impl RunAck {
    fn from_response(r: &CommandResponse) -> Self {
        RunAck {
            run_id: r.run_id,
            duration_s: r.duration_s,
            detail: r.detail.to_string_lossy(),
        }
    }
}

/// The outcome of a finished run (the `run --wait` output).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunResult {
    /// Skill name.
    pub skill: String,
    /// Run id.
    pub run_id: u64,
    /// Ticks of the executing phase.
    pub ticks: u64,
    /// Executed duration (s).
    pub duration_s: f64,
    /// RMS TCP tracking error (m).
    pub tracking_rms_m: f64,
    /// Maximum TCP tracking error (m).
    pub tracking_max_m: f64,
    /// RMS orientation error (rad).
    pub orientation_rms_rad: f64,
    /// Deadline misses during the run.
    pub overruns: u64,
    /// Final TCP pose x, y, z, qw, qx, qy, qz.
    pub final_tcp: [f64; 7],
    /// Hash of the deterministic telemetry of the executing phase (hex).
    pub telemetry_hash: String,
    /// Simulator-only start canonicalisation (rad).
    pub start_correction_rad: f64,
}

impl RunResult {
    fn from_wire(ev: &EventMsg) -> Self {
        let r: &RunResultMsg = &ev.result;
        RunResult {
            skill: ev.skill.to_string_lossy(),
            run_id: ev.run_id,
            ticks: r.ticks,
            duration_s: r.duration_s,
            tracking_rms_m: r.tracking_rms_m,
            tracking_max_m: r.tracking_max_m,
            orientation_rms_rad: r.orientation_rms_rad,
            overruns: r.overruns,
            final_tcp: r.final_tcp,
            telemetry_hash: r.hash_hex(),
            start_correction_rad: r.start_correction_rad,
        }
    }
}

/// p50/p99/p99.9/max in µs (JSON shape of `mimic jitter`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PercentilesUs {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Maximum.
    pub max: f64,
}

/// Loop statistics over a window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoopStats {
    /// Wake-up lateness (µs).
    pub wakeup_latency_us: PercentilesUs,
    /// Compute time per tick (µs).
    pub compute_us: PercentilesUs,
    /// Period between ticks (µs).
    pub period_us: PercentilesUs,
    /// Deadline misses.
    pub overruns: u64,
    /// Executed ticks.
    pub ticks: u64,
    /// Skipped ticks (overrun policy).
    pub skipped: u64,
    /// Elapsed periods.
    pub elapsed: u64,
    /// Telemetry samples dropped by the daemon.
    pub telemetry_dropped: u64,
    /// Window length (s).
    pub window_s: f64,
}

impl From<&LoopStatsMsg> for LoopStats {
    fn from(m: &LoopStatsMsg) -> Self {
        let p = |x: &mimic_shm_schema::Percentiles| PercentilesUs {
            p50: x.p50,
            p99: x.p99,
            p999: x.p999,
            max: x.max,
        };
        LoopStats {
            wakeup_latency_us: p(&m.wakeup_latency_us),
            compute_us: p(&m.compute_us),
            period_us: p(&m.period_us),
            overruns: m.overruns,
            ticks: m.executed,
            skipped: m.skipped,
            elapsed: m.elapsed,
            telemetry_dropped: m.telemetry_dropped,
            window_s: m.window_s,
        }
    }
}

/// The daemon's status.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    /// Executor state name.
    pub state: &'static str,
    /// "realtime" or "fast".
    pub clock: &'static str,
    /// Current or last run.
    pub run_id: u64,
    /// Ticks since start.
    pub ticks: u64,
    /// Simulated time (s).
    pub sim_time: f64,
    /// Joint angles.
    pub q: [f64; 7],
    /// TCP pose.
    pub tcp: [f64; 7],
    /// Gripper opening (m).
    pub gripper_width_m: f64,
    /// Stored skills.
    pub skills: Vec<String>,
    /// Loop statistics since start.
    pub loop_stats: LoopStats,
    /// Daemon pid.
    pub pid: u32,
    /// Daemon resident set size (bytes).
    pub rss_bytes: u64,
}

impl Status {
    fn from_wire(r: &CommandResponse) -> Self {
        let s: &StatusMsg = &r.status;
        Status {
            state: ExecState::name_of(s.state),
            clock: if s.realtime == 1 { "realtime" } else { "fast" },
            run_id: s.run_id,
            ticks: s.ticks,
            sim_time: s.sim_time,
            q: s.q,
            tcp: s.tcp,
            gripper_width_m: s.gripper_width_m,
            skills: r.skill_names(),
            loop_stats: LoopStats::from(&s.total),
            pid: s.pid,
            rss_bytes: s.rss_bytes,
        }
    }
}

/// Result of an IK query.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IkAnswer {
    /// Joint angles (rad).
    pub q: [f64; 7],
    /// Position residual (m).
    pub residual_pos_m: f64,
    /// Orientation residual (rad).
    pub residual_rot_rad: f64,
    /// Whether it converged.
    pub converged: bool,
    /// Iterations used.
    pub iterations: u32,
}

/// The checked IK query for `pose` (x,y,z,qw,qx,qy,qz) from `seed_q` (`None`: the arm's current
/// configuration), as [`DaemonClient::ik`] sends it.
pub fn ik_request(pose: [f64; 7], seed_q: Option<[f64; 7]>) -> Result<CommandRequest, ClientError> {
    let mut r = CommandRequest::new(0, CommandKind::Ik);
    r.ik.pose = pose;
    if let Some(q) = seed_q {
        r.ik.seed_q = q;
        r.ik.has_seed = 1;
    }
    r.validate()?;
    Ok(r)
}

impl From<IkResultMsg> for IkAnswer {
    fn from(ik: IkResultMsg) -> IkAnswer {
        IkAnswer {
            q: ik.q,
            residual_pos_m: ik.residual_pos_m,
            residual_rot_rad: ik.residual_rot_rad,
            converged: ik.converged == 1,
            iterations: ik.iterations,
        }
    }
}

/// How an e-stop went ([`emergency_stop`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EStopReport {
    /// Executor state the e-stop found: a motion (`linear`, `executing`, `approaching`, ...)
    /// it stopped, or `idle`/`holding` when the arm was at rest.
    pub state_before: &'static str,
    /// Executor state after the tick that acted (`estopping` while braking; a slow motion
    /// may already be at rest, `holding`).
    pub state: &'static str,
    /// Whether the arm was moving (a motion was abandoned).
    pub stopped_motion: bool,
    /// The run it abandoned, or the last one when the arm was at rest (0: none yet).
    pub run_id: u64,
    /// The loop tick that acted on it.
    pub tick: u64,
    /// From the request to the loop's acknowledgement (s).
    pub acknowledged_after_s: f64,
}

impl EStopReport {
    /// The report of the loop's acknowledgement `ack`, `elapsed` after the request.
    pub fn from_ack(ack: &mimic_shm_schema::estop::EStopAck, elapsed: Duration) -> EStopReport {
        let before = ExecState::from_u32(ack.state_before);
        EStopReport {
            state_before: ExecState::name_of(ack.state_before),
            stopped_motion: before.is_some_and(ExecState::is_busy),
            state: ExecState::name_of(ack.state),
            run_id: ack.run_id,
            tick: ack.tick,
            acknowledged_after_s: elapsed.as_secs_f64(),
        }
    }
}

/// How long an e-stop waits for the loop's acknowledgement (the loop acts within one 1 ms tick;
/// this covers a loaded machine, and tells a stopped or stuck daemon from a slow one).
pub const ESTOP_ACK_TIMEOUT: Duration = Duration::from_secs(1);

/// Emergency stop of `target` on its e-stop line: the daemon's loop brakes at full limits in its
/// next tick, ahead of anything queued, whatever the supervisor is doing and however many
/// clients hold its services. Waits up to `connect_timeout` for a starting daemon's line, then
/// up to [`ESTOP_ACK_TIMEOUT`] for the loop's acknowledgement.
pub fn emergency_stop(
    target: &Target,
    connect_timeout: Duration,
) -> Result<EStopReport, ClientError> {
    emergency_stop_ack(target, connect_timeout)
        .map(|(ack, after)| EStopReport::from_ack(&ack, after))
}

/// [`emergency_stop`], returning the loop's acknowledgement as it is on the line and the time
/// from the request to it (what a bridge forwards).
pub fn emergency_stop_ack(
    target: &Target,
    connect_timeout: Duration,
) -> Result<(mimic_shm_schema::estop::EStopAck, Duration), ClientError> {
    let deadline = Instant::now() + connect_timeout;
    let segment = loop {
        if !target.domain.check_access()? {
            return Err(target.no_daemon());
        }
        match EStopSegment::open(&target.domain, &target.instance) {
            Ok(s) => break s,
            Err(EStopError::Missing { .. }) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(EStopError::Missing { .. }) => return Err(target.no_daemon()),
            Err(EStopError::PermissionDenied) => {
                let path = std::path::Path::new("/dev/shm").join(
                    target
                        .domain
                        .estop_name(&target.instance)
                        .trim_start_matches('/'),
                );
                return Err(target.domain.denied(&path).into());
            }
            Err(e) => return Err(ClientError::Ipc(format!("e-stop line: {e}"))),
        }
    };
    let line = segment.line();
    let sent = Instant::now();
    let request = line.request();
    loop {
        if let Some(ack) = line.ack_of(request) {
            return Ok((ack, sent.elapsed()));
        }
        if sent.elapsed() >= ESTOP_ACK_TIMEOUT {
            return Err(if daemon_alive_at(target) {
                ClientError::Timeout {
                    instance: target.instance.clone(),
                    what: "e-stop",
                    timeout: ESTOP_ACK_TIMEOUT,
                }
            } else {
                target.no_daemon()
            });
        }
        poll_pause(sent);
    }
}

/// Which ports a connection opens. Each takes one of the daemon's slots for as long as the
/// connection lives, so a command opens only what it uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ports {
    /// A client of the commands service (status, run, move, stop, ik, ...).
    pub commands: bool,
    /// A client of the skills service (push).
    pub skills: bool,
    /// A subscriber of the events service (waiting for a run's end); events are buffered
    /// from the moment of the connection.
    pub events: bool,
    /// The telemetry service, to subscribe later ([`DaemonClient::subscribe_telemetry`]).
    pub telemetry: bool,
}

impl Ports {
    /// Every port (the library's default, e.g. for the demos).
    pub const ALL: Ports = Ports {
        commands: true,
        skills: true,
        events: true,
        telemetry: true,
    };
    /// No port.
    pub const NONE: Ports = Ports {
        commands: false,
        skills: false,
        events: false,
        telemetry: false,
    };
    /// Only the commands service.
    pub const COMMANDS: Ports = Ports {
        commands: true,
        ..Ports::NONE
    };
    /// Only the skills service.
    pub const SKILLS: Ports = Ports {
        skills: true,
        ..Ports::NONE
    };
    /// Only telemetry.
    pub const TELEMETRY: Ports = Ports {
        telemetry: true,
        ..Ports::NONE
    };

    /// These ports and the events subscriber.
    pub const fn with_events(self) -> Ports {
        Ports {
            events: true,
            ..self
        }
    }

    /// These ports and telemetry.
    pub const fn with_telemetry(self) -> Ports {
        Ports {
            telemetry: true,
            ..self
        }
    }
}

/// A telemetry stream (one sample per daemon tick, or per [`TelemetryStream::tick_step`] ticks
/// through a bridge; samples beyond the buffer are lost).
pub struct TelemetryStream {
    source: TelemetrySource,
    instance: String,
    tick_step: u64,
}

enum TelemetrySource {
    Local(Subscriber<Ipc, TelemetryMsg, ()>),
    Remote(crate::remote::RemoteTelemetry),
}

/// How long [`TelemetryStream::latest`] waits for a sample when none is buffered.
pub const LATEST_TIMEOUT: Duration = Duration::from_secs(1);

impl TelemetryStream {
    /// The newest sample: drains the buffer and keeps its last sample, or, when nothing is
    /// buffered, waits up to [`LATEST_TIMEOUT`] for the next one.
    pub fn latest(&self) -> Result<TelemetryMsg, ClientError> {
        let mut last = None;
        while let Some(t) = self.try_recv()? {
            last = Some(t);
        }
        match last {
            Some(t) => Ok(t),
            None => self
                .recv_timeout(LATEST_TIMEOUT)?
                .ok_or_else(|| ClientError::Timeout {
                    instance: self.instance.clone(),
                    what: "telemetry",
                    timeout: LATEST_TIMEOUT,
                }),
        }
    }

    /// The next buffered sample, if any (never blocks).
    pub fn try_recv(&self) -> Result<Option<TelemetryMsg>, ClientError> {
        match &self.source {
            TelemetrySource::Local(sub) => match sub.receive().map_err(ipc("telemetry receive"))? {
                Some(s) => Ok(Some(*s)),
                None => Ok(None),
            },
            TelemetrySource::Remote(r) => r.try_recv(),
        }
    }

    /// Ticks between consecutive samples: 1 locally, the bridge's downsampling remotely.
    pub fn tick_step(&self) -> u64 {
        self.tick_step
    }

    /// Waits up to `timeout` for the next sample.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<TelemetryMsg>, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_recv()? {
                return Ok(Some(s));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

/// A connection to one daemon instance.
pub struct DaemonClient {
    target: Target,
    // Ports before the node: they must drop first.
    skills: Option<Client<Ipc, SkillMessage, (), SkillAck, ()>>,
    commands: Option<Client<Ipc, CommandRequest, (), CommandResponse, ()>>,
    events: Option<Subscriber<Ipc, EventMsg, ()>>,
    // Wakes the daemon right after each request is sent (with a commands or skills client).
    wake: Option<Notifier<Ipc>>,
    telemetry_svc: Option<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, TelemetryMsg, ()>,
    >,
    // None for a remote connection.
    node: Option<Node<Ipc>>,
    // Some for a connection through a bridge ([`DaemonClient::connect_remote`]): every request
    // goes there instead of to the ports above (which stay closed).
    remote: Option<crate::remote::RemoteLink>,
    seq: u64,
    /// Timeout of each request/response exchange.
    pub request_timeout: Duration,
}

fn sname(instance: &str, s: Svc) -> Result<ServiceName, ClientError> {
    ServiceName::new(&service_name(instance, s)).map_err(ipc("service name"))
}

/// Copies a skill file into a wire message (capacities and symmetry are checked here, nothing
/// else: [`DaemonClient::push`] applies the skill's rules before sending).
pub fn skill_to_message(
    skill: &SkillFile,
    seq: u64,
    out: &mut SkillMessage,
) -> Result<(), SchemaError> {
    write_skill(skill, seq, out, true)
}

/// [`skill_to_message`]; with `zero_tail` false the unused tail of `sigma_w_packed` is left as
/// it is ([`SkillMessage::fill_used`]).
fn write_skill(
    skill: &SkillFile,
    seq: u64,
    out: &mut SkillMessage,
    zero_tail: bool,
) -> Result<(), SchemaError> {
    let dims: Vec<&str> = skill.dims.iter().map(String::as_str).collect();
    // Capacities first: they are the most useful reason for an oversized skill.
    if dims.is_empty() || dims.len() > MAX_DIMS {
        return Err(SchemaError::Capacity {
            field: "dims",
            value: dims.len() as u64,
            max: MAX_DIMS as u64,
        });
    }
    if skill.basis.n == 0 || skill.basis.n > mimic_shm_schema::MAX_BASIS {
        return Err(SchemaError::Capacity {
            field: "basis.n",
            value: skill.basis.n as u64,
            max: mimic_shm_schema::MAX_BASIS as u64,
        });
    }
    let k = skill.mu_w.len();
    let ok_rows = skill.sigma_w.len() == k && skill.sigma_w.iter().all(|r| r.len() == k);
    if !ok_rows {
        return Err(SchemaError::Inconsistent(format!(
            "sigma_w must be {k}x{k} (the length of mu_w)"
        )));
    }
    let dn = dims.len();
    if skill.sigma_y.len() != dn || skill.sigma_y.iter().any(|r| r.len() != dn) {
        return Err(SchemaError::Inconsistent(format!(
            "sigma_y must be {dn}x{dn} (one row per dim)"
        )));
    }
    out.fill_used(
        seq,
        &skill.name,
        &dims,
        skill.basis.n,
        skill.basis.width,
        skill.duration_s,
        skill.reference_orientation_wxyz,
        &skill.mu_w,
        |i, j| skill.sigma_w[i][j],
        |i, j| skill.sigma_y[i][j],
    )?;
    if zero_tail {
        let k = out.n_weights();
        out.sigma_w_packed[mimic_shm_schema::packed_len(k)..].fill(0.0);
    }
    out.format_version = skill.format_version;
    out.placement_mode = skill.placement.mode.code();
    out.start_point = skill.placement.start_point.unwrap_or([0.0; 3]);
    Ok(())
}

impl DaemonClient {
    /// Connects to `instance` in the user's domain with every port, waiting up to `timeout`
    /// for a daemon to appear.
    pub fn connect(instance: &str, timeout: Duration) -> Result<DaemonClient, ClientError> {
        Self::connect_to(&Target::new(instance), Ports::ALL, timeout)
    }

    /// Connects to `target` with `ports`, waiting up to `timeout` for a daemon to appear.
    ///
    /// In a group's domain ([`Domain::for_group`]) the connection's files are opened to the
    /// group right after they are created ([`Domain::share_own_files`]), so the daemon's user
    /// can read them; a member who is not the daemon's user cannot subscribe to telemetry
    /// ([`ClientError::GroupTelemetry`]).
    pub fn connect_to(
        target: &Target,
        ports: Ports,
        timeout: Duration,
    ) -> Result<DaemonClient, ClientError> {
        mimic_shm_schema::validate_instance(&target.instance)?;
        quiet_iceoryx2();
        let deadline = Instant::now() + timeout;
        loop {
            match Self::try_connect(target, ports) {
                Ok(c) => return Ok(c),
                Err(e @ ClientError::NoDaemon { .. }) => {
                    if Instant::now() >= deadline {
                        return Err(e);
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => return Err(e),
            }
        }
    }

    fn try_connect(target: &Target, ports: Ports) -> Result<DaemonClient, ClientError> {
        let instance = target.instance.as_str();
        let config = target.config()?;
        let member =
            matches!(target.domain.access(), Access::Group(_)) && !target.domain.is_owner();
        if member && ports.telemetry {
            return Err(ClientError::GroupTelemetry {
                instance: instance.to_string(),
            });
        }
        if !daemon_alive_at(target) {
            return Err(target.no_daemon());
        }
        let name = NodeName::new("mimic-client").map_err(ipc("node name"))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| match e {
                iceoryx2::node::NodeCreationFailure::InsufficientPermissions => {
                    target.domain.denied(target.domain.root()).into()
                }
                e => ipc("creating node")(e),
            })?;
        let limit = |what, limit, key, flag| ClientError::Limit {
            instance: instance.to_string(),
            what,
            limit,
            key,
            flag,
        };
        // Opening a service: missing right after the daemon's node appeared means it is still
        // starting; too many processes and permissions are said as such.
        let denied = || ClientError::from(target.domain.denied(target.domain.root()));
        let rr_open = |e: RequestResponseOpenError, (what, key, flag)| match e {
            RequestResponseOpenError::ExceedsMaxNumberOfNodes => limit(what, 0, key, flag),
            RequestResponseOpenError::InsufficientPermissions => denied(),
            _ => target.no_daemon(),
        };
        let ps_open = |e: PublishSubscribeOpenError, (what, key, flag)| match e {
            PublishSubscribeOpenError::ExceedsMaxNumberOfNodes => limit(what, 0, key, flag),
            PublishSubscribeOpenError::InsufficientPermissions => denied(),
            _ => target.no_daemon(),
        };
        const COMMANDS: (&str, &str, &str) = (
            "command-client slots",
            "max_command_clients",
            "max-command-clients",
        );
        const SKILLS: (&str, &str, &str) = (
            "skill-client slots",
            "max_skill_clients",
            "max-skill-clients",
        );
        const EVENTS: (&str, &str, &str) = (
            "event-subscriber slots",
            "max_event_subscribers",
            "max-event-subscribers",
        );
        const TELEMETRY: (&str, &str, &str) = (
            "telemetry-subscriber slots",
            "max_telemetry_subscribers",
            "max-telemetry-subscribers",
        );
        let skills = if ports.skills {
            let svc = node
                .service_builder(&sname(instance, Svc::Skills)?)
                .request_response::<SkillMessage, SkillAck>()
                .open()
                .map_err(|e| rr_open(e, SKILLS))?;
            let max = svc.static_config().max_clients();
            Some(svc.client_builder().create().map_err(|e| match e {
                ClientCreateError::ExceedsMaxSupportedClients => {
                    limit(SKILLS.0, max, SKILLS.1, SKILLS.2)
                }
                e => ipc("skills client")(e),
            })?)
        } else {
            None
        };
        let commands = if ports.commands {
            let svc = node
                .service_builder(&sname(instance, Svc::Commands)?)
                .request_response::<CommandRequest, CommandResponse>()
                .open()
                .map_err(|e| rr_open(e, COMMANDS))?;
            let max = svc.static_config().max_clients();
            Some(svc.client_builder().create().map_err(|e| match e {
                ClientCreateError::ExceedsMaxSupportedClients => {
                    limit(COMMANDS.0, max, COMMANDS.1, COMMANDS.2)
                }
                e => ipc("commands client")(e),
            })?)
        } else {
            None
        };
        let events = if ports.events {
            let svc = node
                .service_builder(&sname(instance, Svc::Events)?)
                .publish_subscribe::<EventMsg>()
                .open()
                .map_err(|e| ps_open(e, EVENTS))?;
            let max = svc.static_config().max_subscribers();
            let buffer = svc.static_config().subscriber_max_buffer_size();
            Some(
                svc.subscriber_builder()
                    .buffer_size(buffer.min(qos::EVENTS_BUFFER))
                    .create()
                    .map_err(|e| match e {
                        SubscriberCreateError::ExceedsMaxSupportedSubscribers => {
                            limit(EVENTS.0, max, EVENTS.1, EVENTS.2)
                        }
                        e => ipc("events subscriber")(e),
                    })?,
            )
        } else {
            None
        };
        let telemetry_svc = if ports.telemetry {
            Some(
                node.service_builder(&sname(instance, Svc::Telemetry)?)
                    .publish_subscribe::<TelemetryMsg>()
                    .open()
                    .map_err(|e| ps_open(e, TELEMETRY))?,
            )
        } else {
            None
        };
        let wake = if ports.commands || ports.skills {
            let svc = node
                .service_builder(
                    &ServiceName::new(&wake_service_name(instance)).map_err(ipc("service name"))?,
                )
                .event()
                .open()
                .map_err(|e| match e {
                    EventOpenError::ExceedsMaxNumberOfNodes => {
                        limit(COMMANDS.0, 0, COMMANDS.1, COMMANDS.2)
                    }
                    EventOpenError::InsufficientPermissions => denied(),
                    _ => target.no_daemon(),
                })?;
            let max = svc.static_config().max_notifiers();
            Some(svc.notifier_builder().create().map_err(|e| match e {
                NotifierCreateError::ExceedsMaxSupportedNotifiers => {
                    limit("wake-up notifier slots", max, COMMANDS.1, COMMANDS.2)
                }
                e => ipc("wake notifier")(e),
            })?)
        } else {
            None
        };
        if member {
            // The daemon's user reads these files; it waits (up to iceoryx2's creation timeout)
            // for them to become readable.
            target.domain.share_own_files();
        }
        Ok(DaemonClient {
            target: target.clone(),
            skills,
            commands,
            events,
            wake,
            telemetry_svc,
            node: Some(node),
            remote: None,
            seq: 0,
            request_timeout: Duration::from_secs(10),
        })
    }

    /// Connects to `instance` through the `mimic-bridge` at `endpoint` (`tcp/HOST:PORT`),
    /// waiting up to `timeout` for its answer. Every method works as on a local connection and
    /// returns the same values (the messages travel in their shm-schema layout and are validated
    /// on both sides); telemetry comes downsampled by the bridge
    /// ([`TelemetryStream::tick_step`]), and only `ports.events` matters (the other services
    /// are queried per request).
    pub fn connect_remote(
        endpoint: &str,
        instance: &str,
        ports: Ports,
        timeout: Duration,
    ) -> Result<DaemonClient, ClientError> {
        let link = crate::remote::RemoteLink::connect(endpoint, instance, ports.events, timeout)?;
        Ok(DaemonClient {
            target: Target::new(instance),
            skills: None,
            commands: None,
            events: None,
            wake: None,
            telemetry_svc: None,
            node: None,
            remote: Some(link),
            seq: 0,
            request_timeout: Duration::from_secs(10),
        })
    }

    /// The bridge link of a remote connection.
    pub fn remote(&self) -> Option<&crate::remote::RemoteLink> {
        self.remote.as_ref()
    }

    /// Whether the daemon still serves: its node is alive locally; remotely, its bridge
    /// answers for it.
    pub fn alive(&self) -> bool {
        match &self.remote {
            Some(r) => r.alive(),
            None => daemon_alive_at(&self.target),
        }
    }

    /// The instance this client talks to.
    pub fn instance(&self) -> &str {
        &self.target.instance
    }

    /// The daemon this client talks to.
    pub fn target(&self) -> &Target {
        &self.target
    }

    /// Tells the daemon a request is waiting. A lost notification only delays the answer until
    /// the daemon's next periodic pass (about 1 ms), so a failure is not an error.
    fn wake_daemon(&self) {
        if let Some(w) = &self.wake {
            let _ = w.notify();
        }
    }

    fn timeout(&self, what: &'static str) -> ClientError {
        if self.alive() {
            ClientError::Timeout {
                instance: self.target.instance.clone(),
                what,
                timeout: self.request_timeout,
            }
        } else {
            self.gone()
        }
    }

    /// The error for a daemon (or, remotely, its bridge) that stopped answering.
    fn gone(&self) -> ClientError {
        match &self.remote {
            Some(r) => ClientError::NoBridge {
                endpoint: r.endpoint().to_string(),
                instance: self.target.instance.clone(),
            },
            None => self.target.no_daemon(),
        }
    }

    /// Sends a skill message written in place by `fill` and returns the daemon's answer, accepted
    /// or not (for the bridge, which forwards messages it validated, and for tests that send
    /// deliberately broken messages).
    pub fn push_raw(
        &mut self,
        fill: impl FnOnce(&mut SkillMessage),
    ) -> Result<SkillAck, ClientError> {
        // SAFETY: SkillMessage is plain data; all-zero bytes are valid.
        self.send_skill(
            |slot| unsafe { mimic_shm_schema::zero_in_place(slot) },
            |m| {
                fill(m);
                Ok(())
            },
        )
    }

    /// Loans a request, lets `prepare` initialise it and `fill` write it (after the header),
    /// sends it and waits for the ack.
    ///
    /// When `fill` fails nothing is sent: the loaned sample is dropped (iceoryx2 returns it to
    /// the pool), the sequence number stays unused and `fill`'s error is returned.
    fn send_skill(
        &mut self,
        prepare: impl FnOnce(&mut core::mem::MaybeUninit<SkillMessage>) -> &mut SkillMessage,
        fill: impl FnOnce(&mut SkillMessage) -> Result<(), ClientError>,
    ) -> Result<SkillAck, ClientError> {
        let seq = self.seq + 1;
        if let Some(remote) = &self.remote {
            let mut boxed = Box::<SkillMessage>::new_zeroed();
            let msg = prepare(&mut boxed);
            msg.header = mimic_shm_schema::Header::new(seq);
            fill(msg)?;
            self.seq = seq;
            // SAFETY: zeroed, then initialised by `prepare` and `fill`.
            let msg = unsafe { boxed.assume_init() };
            return remote.push(&msg, self.request_timeout);
        }
        let mut req = self
            .skills
            .as_ref()
            .ok_or(ClientError::NotOpened("skills"))?
            .loan_uninit()
            .map_err(ipc("loaning a skill request"))?;
        let msg = prepare(req.payload_mut());
        msg.header = mimic_shm_schema::Header::new(seq);
        fill(msg)?;
        self.seq = seq;
        // SAFETY: initialised above.
        let req = unsafe { req.assume_init() };
        let pending = req.send().map_err(ipc("sending the skill"))?;
        let ack = self.await_response("push", || {
            Ok(pending
                .receive()
                .map_err(ipc("receiving the skill ack"))?
                .map(|resp| *resp))
        })?;
        ack.validate()?;
        Ok(ack)
    }

    /// Uploads a skill; a rejection becomes [`ClientError::Rejected`]. Returns the ack.
    ///
    /// Nothing is sent unless the skill passes the checks the daemon makes on receipt: the
    /// message's validation ([`SkillMessage::validate_with`]: capacities, finite numbers, Σ_ω
    /// PSD, the motion duration limits), reported as the rejection the daemon would give, and
    /// the skill file's own rules ([`SkillFile::validate`]: format version, name, ...), reported
    /// as [`ClientError::InvalidSkill`].
    pub fn push(&mut self, skill: &SkillFile) -> Result<SkillAck, ClientError> {
        // Only the used part of the ~800 KB message is written: everything but the covariance
        // is zeroed, the covariance up to K(K+1)/2 entries (the daemon reads no further).
        let ack = self.send_skill(
            // SAFETY: the slot is an iceoryx2 shared-memory sample: initialised memory that
            // only ever holds SkillMessage bytes, any of which is a valid SkillMessage.
            |slot| unsafe { SkillMessage::prepare_in_place(slot) },
            |m| {
                let seq = m.header.seq;
                let rejected = |e: SchemaError| ClientError::Rejected {
                    code: e.code(),
                    detail: e.to_string(),
                };
                write_skill(skill, seq, m, false).map_err(rejected)?;
                m.validate_with(&mut Vec::new()).map_err(rejected)?;
                skill.validate()?;
                Ok(())
            },
        )?;
        if ack.accepted == 1 {
            Ok(ack)
        } else {
            Err(ClientError::Rejected {
                code: ack.reject_code(),
                detail: ack.detail.to_string_lossy(),
            })
        }
    }

    /// Sends a command and returns the response, accepted or not.
    pub fn command_raw(&mut self, mut req: CommandRequest) -> Result<CommandResponse, ClientError> {
        if let Some(remote) = &self.remote {
            self.seq += 1;
            req.header.seq = self.seq;
            return remote.command(&req, self.request_timeout);
        }
        let commands = self
            .commands
            .as_ref()
            .ok_or(ClientError::NotOpened("commands"))?;
        self.seq += 1;
        req.header.seq = self.seq;
        let pending = commands
            .send_copy(req)
            .map_err(ipc("sending the command"))?;
        let r = self.await_response("command", || {
            Ok(pending
                .receive()
                .map_err(ipc("receiving the response"))?
                .map(|resp| *resp))
        })?;
        r.validate()?;
        Ok(r)
    }

    /// Wakes the daemon, then polls `receive` until it yields the response to the request just
    /// sent, or the request timeout passes.
    fn await_response<T>(
        &self,
        what: &'static str,
        mut receive: impl FnMut() -> Result<Option<T>, ClientError>,
    ) -> Result<T, ClientError> {
        self.wake_daemon();
        let sent = Instant::now();
        let deadline = sent + self.request_timeout;
        loop {
            if let Some(resp) = receive()? {
                return Ok(resp);
            }
            if Instant::now() >= deadline {
                return Err(self.timeout(what));
            }
            poll_pause(sent);
        }
    }

    /// Sends a command; a rejection becomes [`ClientError::Rejected`].
    pub fn command(&mut self, req: CommandRequest) -> Result<CommandResponse, ClientError> {
        let r = self.command_raw(req)?;
        if r.accepted == 1 {
            Ok(r)
        } else {
            Err(ClientError::Rejected {
                code: r.reject_code(),
                detail: r.detail.to_string_lossy(),
            })
        }
    }

    fn simple(&mut self, kind: CommandKind) -> Result<CommandResponse, ClientError> {
        self.command(CommandRequest::new(0, kind))
    }

    /// Starts a run (after the daemon's feasibility check).
    pub fn run(&mut self, req: &RunRequest) -> Result<RunAck, ClientError> {
        let wire = req.to_wire(0)?;
        self.command(wire).map(|r| RunAck::from_response(&r))
    }

    /// Changes the running skill (after the daemon's check of the rest of the run).
    pub fn change(&mut self, req: &ChangeRequest) -> Result<ChangeAck, ClientError> {
        let wire = req.to_wire(0)?;
        self.command(wire).map(|r| ChangeAck {
            run_id: r.run_id,
            at_tick: r.at_tick,
            detail: r.detail.to_string_lossy(),
        })
    }

    /// Starts a straight-line move to `pose` (x,y,z[,qw,qx,qy,qz]); `duration_s` 0 = automatic.
    pub fn move_to(&mut self, pose: &[f64], duration_s: f64) -> Result<RunAck, ClientError> {
        let mut r = CommandRequest::new(0, CommandKind::Move);
        match pose.len() {
            3 => r.motion.pose[..3].copy_from_slice(pose),
            7 => {
                r.motion.pose.copy_from_slice(pose);
                r.motion.has_orientation = 1;
            }
            n => {
                return Err(SchemaError::Inconsistent(format!(
                    "pose has {n} numbers; give x,y,z or x,y,z,qw,qx,qy,qz"
                ))
                .into())
            }
        }
        r.motion.duration_s = duration_s;
        r.validate()?;
        self.command(r).map(|resp| RunAck::from_response(&resp))
    }

    /// Sets the gripper opening (m).
    pub fn gripper(&mut self, width_m: f64) -> Result<RunAck, ClientError> {
        let mut r = CommandRequest::new(0, CommandKind::Gripper);
        r.gripper_width_m = width_m;
        r.validate()?;
        self.command(r).map(|resp| RunAck::from_response(&resp))
    }

    /// Smooth stop.
    pub fn stop(&mut self) -> Result<(), ClientError> {
        self.simple(CommandKind::Stop).map(|_| ())
    }

    /// Emergency stop, on the e-stop line ([`emergency_stop`]): needs no port.
    pub fn estop(&mut self) -> Result<EStopReport, ClientError> {
        match &self.remote {
            Some(r) => r.estop(self.request_timeout),
            None => emergency_stop(&self.target, Duration::ZERO),
        }
    }

    /// Daemon status.
    pub fn status(&mut self) -> Result<Status, ClientError> {
        self.simple(CommandKind::Status)
            .map(|r| Status::from_wire(&r))
    }

    /// Stored skill names.
    pub fn skills(&mut self) -> Result<Vec<String>, ClientError> {
        self.simple(CommandKind::Skills).map(|r| r.skill_names())
    }

    /// Removes a stored skill, freeing its slot; refused when it is unknown or a run uses it.
    pub fn forget(&mut self, name: &str) -> Result<Forgotten, ClientError> {
        let mut r = CommandRequest::new(0, CommandKind::Forget);
        r.forget_skill = Name::new(name).map_err(|err| SchemaError::BadName {
            field: "forget_skill",
            err,
        })?;
        r.validate()?;
        let resp = self.command(r)?;
        Ok(Forgotten {
            detail: resp.detail.to_string_lossy(),
            skills: resp.skill_names(),
        })
    }

    /// Liveness round trip (used by benchmarks).
    pub fn ping(&mut self) -> Result<(), ClientError> {
        self.simple(CommandKind::Ping).map(|_| ())
    }

    /// Solves IK for `pose` (x,y,z,qw,qx,qy,qz) from `seed_q` or the current configuration.
    pub fn ik(
        &mut self,
        pose: [f64; 7],
        seed_q: Option<[f64; 7]>,
    ) -> Result<IkAnswer, ClientError> {
        let resp = self.command_raw(ik_request(pose, seed_q)?)?;
        if resp.accepted == 0 && resp.reject_code() != RejectCode::IkFailed {
            return Err(ClientError::Rejected {
                code: resp.reject_code(),
                detail: resp.detail.to_string_lossy(),
            });
        }
        Ok(IkAnswer::from(resp.ik))
    }

    /// Starts a new statistics window.
    pub fn reset_window(&mut self) -> Result<(), ClientError> {
        self.simple(CommandKind::ResetWindow).map(|_| ())
    }

    /// Statistics of the current window.
    pub fn window(&mut self) -> Result<LoopStats, ClientError> {
        self.simple(CommandKind::Window)
            .map(|r| LoopStats::from(&r.status.window))
    }

    /// Subscribes to telemetry (`buffer` samples, at most the service's limit).
    pub fn subscribe_telemetry(&self, buffer: usize) -> Result<TelemetryStream, ClientError> {
        if let Some(remote) = &self.remote {
            return Ok(TelemetryStream {
                source: TelemetrySource::Remote(remote.subscribe_telemetry(buffer)?),
                instance: self.target.instance.clone(),
                tick_step: remote.info().telemetry_every.max(1),
            });
        }
        let svc = self
            .telemetry_svc
            .as_ref()
            .ok_or(ClientError::NotOpened("telemetry"))?;
        let config = svc.static_config();
        let sub = svc
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, config.subscriber_max_buffer_size()))
            .create()
            .map_err(|e| match e {
                SubscriberCreateError::ExceedsMaxSupportedSubscribers => ClientError::Limit {
                    instance: self.target.instance.clone(),
                    what: "telemetry-subscriber slots",
                    limit: config.max_subscribers(),
                    key: "max_telemetry_subscribers",
                    flag: "max-telemetry-subscribers",
                },
                e => ipc("telemetry subscriber")(e),
            })?;
        Ok(TelemetryStream {
            source: TelemetrySource::Local(sub),
            instance: self.target.instance.clone(),
            tick_step: 1,
        })
    }

    /// The next event, if any (never blocks). Events are buffered from the moment of `connect`.
    pub fn try_event(&self) -> Result<Option<EventMsg>, ClientError> {
        if let Some(remote) = &self.remote {
            return remote.try_event();
        }
        let events = self
            .events
            .as_ref()
            .ok_or(ClientError::NotOpened("events"))?;
        match events.receive().map_err(ipc("event receive"))? {
            Some(e) => Ok(Some(*e)),
            None => Ok(None),
        }
    }

    /// Waits until run `run_id` finishes; a fault or stop of that run is an error.
    pub fn wait_finished(
        &mut self,
        run_id: u64,
        timeout: Duration,
    ) -> Result<RunResult, ClientError> {
        let deadline = Instant::now() + timeout;
        let mut last_alive_check = Instant::now();
        loop {
            while let Some(ev) = self.try_event()? {
                if ev.run_id != run_id {
                    continue;
                }
                match ev.event_kind() {
                    Some(EventKind::Finished) => return Ok(RunResult::from_wire(&ev)),
                    Some(EventKind::Fault) => {
                        return Err(ClientError::RunEnded {
                            run_id,
                            kind: "fault",
                            detail: ev.detail.to_string_lossy(),
                        })
                    }
                    Some(EventKind::Stopped) => {
                        return Err(ClientError::RunEnded {
                            run_id,
                            kind: "stopped",
                            detail: ev.detail.to_string_lossy(),
                        })
                    }
                    Some(EventKind::Rejected) => {
                        return Err(ClientError::Rejected {
                            code: RejectCode::from_u32(ev.code),
                            detail: ev.detail.to_string_lossy(),
                        })
                    }
                    _ => {}
                }
            }
            if Instant::now() >= deadline {
                return Err(ClientError::Timeout {
                    instance: self.target.instance.clone(),
                    what: "run completion",
                    timeout,
                });
            }
            if last_alive_check.elapsed() > Duration::from_millis(500) {
                last_alive_check = Instant::now();
                if !self.alive() {
                    return Err(self.gone());
                }
            }
            match &self.node {
                Some(node) => {
                    let _ = node.wait(Duration::from_millis(1));
                }
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    }

    /// Waits until the executor is at rest (idle or holding) or `timeout` passes.
    pub fn wait_idle(&mut self, timeout: Duration) -> Result<Status, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            let s = self.status()?;
            if matches!(s.state, "idle" | "holding") {
                return Ok(s);
            }
            if Instant::now() >= deadline {
                return Err(ClientError::Timeout {
                    instance: self.target.instance.clone(),
                    what: "idle",
                    timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Number of dims a wire observation may carry.
pub const VIA_DIMS: usize = MAX_DIMS;

/// iceoryx2 logs a warning about its optional config file; clients keep only errors.
fn quiet_iceoryx2() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error)
    });
}

/// Pause between response polls: the daemon answers most requests within tens of µs of the
/// wake-up, so yield for the first 200 µs (a sleep would add the timer slack), then nap.
fn poll_pause(sent: Instant) {
    if sent.elapsed() < Duration::from_micros(200) {
        std::thread::yield_now();
    } else {
        std::thread::sleep(Duration::from_micros(20));
    }
}
