//! The client side of mimicd's iceoryx2 services, as a library: connect, push skills, run,
//! wait for results, query status, subscribe to telemetry. Used by the `mimic` CLI, the demo and
//! the integration tests.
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
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use mimic_promp::skill::SkillFile;
use mimic_shm_schema::{
    daemon_node_name, qos, run_flags, service_name, wake_service_name, CommandKind, CommandRequest,
    CommandResponse, EventKind, EventMsg, ExecState, LoopStatsMsg, Name, RejectCode, RunResultMsg,
    SchemaError, Service as Svc, SkillAck, SkillMessage, StatusMsg, TelemetryMsg, ViaPointMsg,
    MAX_DIMS, MAX_VIA_POINTS,
};
use nalgebra::{Quaternion, UnitQuaternion};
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

/// Whether a live `mimicd` node serves `instance` (dead daemons' nodes do not count).
pub fn daemon_alive(instance: &str) -> bool {
    quiet_iceoryx2();
    let wanted = daemon_node_name(instance);
    let mut alive = false;
    let _ = Node::<Ipc>::list(Config::global_config(), |state| {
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

/// A TCP pose in the wire layout `[x, y, z, qw, qx, qy, qz]` (m; unit quaternion) of
/// [`RunResult::final_tcp`], [`Status::tcp`], the telemetry's poses and the `move` and `ik`
/// requests.
pub fn pose_to_wire(position: [f64; 3], rotation: &UnitQuaternion<f64>) -> [f64; 7] {
    let [x, y, z] = position;
    [x, y, z, rotation.w, rotation.i, rotation.j, rotation.k]
}

/// Position and orientation of a pose in the wire layout (see [`pose_to_wire`]); the
/// quaternion is normalised.
pub fn pose_from_wire(pose: &[f64; 7]) -> ([f64; 3], UnitQuaternion<f64>) {
    let [x, y, z, w, i, j, k] = *pose;
    (
        [x, y, z],
        UnitQuaternion::from_quaternion(Quaternion::new(w, i, j, k)),
    )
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

/// A telemetry stream (one sample per daemon tick; samples beyond the buffer are lost).
pub struct TelemetryStream {
    sub: Subscriber<Ipc, TelemetryMsg, ()>,
    instance: String,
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
        match self.sub.receive().map_err(ipc("telemetry receive"))? {
            Some(s) => Ok(Some(*s)),
            None => Ok(None),
        }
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
    instance: String,
    // Ports before the node: they must drop first.
    skills: Client<Ipc, SkillMessage, (), SkillAck, ()>,
    commands: Client<Ipc, CommandRequest, (), CommandResponse, ()>,
    events: Subscriber<Ipc, EventMsg, ()>,
    // Wakes the daemon right after each request is sent.
    wake: Notifier<Ipc>,
    telemetry_svc:
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, TelemetryMsg, ()>,
    node: Node<Ipc>,
    seq: u64,
    /// Timeout of each request/response exchange.
    pub request_timeout: Duration,
}

fn sname(instance: &str, s: Svc) -> Result<ServiceName, ClientError> {
    ServiceName::new(&service_name(instance, s)).map_err(ipc("service name"))
}

/// Copies a skill file into a wire message (capacities and symmetry are checked here).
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
    out.placement_mode = skill.placement.mode.code();
    out.start_point = skill.placement.start_point.unwrap_or([0.0; 3]);
    Ok(())
}

impl DaemonClient {
    /// Connects to `instance`, waiting up to `timeout` for a daemon to appear.
    pub fn connect(instance: &str, timeout: Duration) -> Result<DaemonClient, ClientError> {
        mimic_shm_schema::validate_instance(instance)?;
        quiet_iceoryx2();
        let deadline = Instant::now() + timeout;
        loop {
            match Self::try_connect(instance) {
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

    fn try_connect(instance: &str) -> Result<DaemonClient, ClientError> {
        let no_daemon = || ClientError::NoDaemon {
            instance: instance.to_string(),
        };
        if !daemon_alive(instance) {
            return Err(no_daemon());
        }
        let name = NodeName::new("mimic-client").map_err(ipc("node name"))?;
        let node = NodeBuilder::new()
            .name(&name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(ipc("creating node"))?;
        // A missing service right after the daemon's node appeared means it is still starting.
        let skills_svc = node
            .service_builder(&sname(instance, Svc::Skills)?)
            .request_response::<SkillMessage, SkillAck>()
            .open()
            .map_err(|_| no_daemon())?;
        let commands_svc = node
            .service_builder(&sname(instance, Svc::Commands)?)
            .request_response::<CommandRequest, CommandResponse>()
            .open()
            .map_err(|_| no_daemon())?;
        let events_svc = node
            .service_builder(&sname(instance, Svc::Events)?)
            .publish_subscribe::<EventMsg>()
            .open()
            .map_err(|_| no_daemon())?;
        let telemetry_svc = node
            .service_builder(&sname(instance, Svc::Telemetry)?)
            .publish_subscribe::<TelemetryMsg>()
            .open()
            .map_err(|_| no_daemon())?;
        let wake_svc = node
            .service_builder(
                &ServiceName::new(&wake_service_name(instance)).map_err(ipc("service name"))?,
            )
            .event()
            .open()
            .map_err(|_| no_daemon())?;
        let skills = skills_svc
            .client_builder()
            .create()
            .map_err(ipc("skills client"))?;
        let commands = commands_svc
            .client_builder()
            .create()
            .map_err(ipc("commands client"))?;
        let events = events_svc
            .subscriber_builder()
            .buffer_size(qos::EVENTS_BUFFER)
            .create()
            .map_err(ipc("events subscriber"))?;
        let wake = wake_svc
            .notifier_builder()
            .create()
            .map_err(ipc("wake notifier"))?;
        Ok(DaemonClient {
            instance: instance.to_string(),
            skills,
            commands,
            events,
            wake,
            telemetry_svc,
            node,
            seq: 0,
            request_timeout: Duration::from_secs(10),
        })
    }

    /// The instance this client talks to.
    pub fn instance(&self) -> &str {
        &self.instance
    }

    fn next_seq(&mut self) -> u64 {
        self.seq += 1;
        self.seq
    }

    /// Tells the daemon a request is waiting. A lost notification only delays the answer until
    /// the daemon's next periodic pass (about 1 ms), so a failure is not an error.
    fn wake_daemon(&self) {
        let _ = self.wake.notify();
    }

    fn timeout(&self, what: &'static str) -> ClientError {
        if daemon_alive(&self.instance) {
            ClientError::Timeout {
                instance: self.instance.clone(),
                what,
                timeout: self.request_timeout,
            }
        } else {
            ClientError::NoDaemon {
                instance: self.instance.clone(),
            }
        }
    }

    /// Sends a skill message written in place by `fill` and returns the daemon's answer, accepted
    /// or not (for tests that send deliberately broken messages).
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
        let mut req = self
            .skills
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
    pub fn push(&mut self, skill: &SkillFile) -> Result<SkillAck, ClientError> {
        // Only the used part of the ~800 KB message is written: everything but the covariance
        // is zeroed, the covariance up to K(K+1)/2 entries (the daemon reads no further).
        let ack = self.send_skill(
            // SAFETY: the slot is an iceoryx2 shared-memory sample: initialised memory that
            // only ever holds SkillMessage bytes, any of which is a valid SkillMessage.
            |slot| unsafe { SkillMessage::prepare_in_place(slot) },
            |m| {
                let seq = m.header.seq;
                // A skill that does not fit the wire format is not sent: the local reason is
                // reported as the rejection the daemon would give.
                write_skill(skill, seq, m, false).map_err(|e| ClientError::Rejected {
                    code: e.code(),
                    detail: e.to_string(),
                })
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
        let seq = self.next_seq();
        req.header.seq = seq;
        let pending = self
            .commands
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

    /// Emergency stop.
    pub fn estop(&mut self) -> Result<(), ClientError> {
        self.simple(CommandKind::EStop).map(|_| ())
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
        let mut r = CommandRequest::new(0, CommandKind::Ik);
        r.ik.pose = pose;
        if let Some(q) = seed_q {
            r.ik.seed_q = q;
            r.ik.has_seed = 1;
        }
        r.validate()?;
        let resp = self.command_raw(r)?;
        if resp.accepted == 0 && resp.reject_code() != RejectCode::IkFailed {
            return Err(ClientError::Rejected {
                code: resp.reject_code(),
                detail: resp.detail.to_string_lossy(),
            });
        }
        let ik = resp.ik;
        Ok(IkAnswer {
            q: ik.q,
            residual_pos_m: ik.residual_pos_m,
            residual_rot_rad: ik.residual_rot_rad,
            converged: ik.converged == 1,
            iterations: ik.iterations,
        })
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
        let sub = self
            .telemetry_svc
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, qos::TELEMETRY_BUFFER))
            .create()
            .map_err(ipc("telemetry subscriber"))?;
        Ok(TelemetryStream {
            sub,
            instance: self.instance.clone(),
        })
    }

    /// The next event, if any (never blocks). Events are buffered from the moment of `connect`.
    pub fn try_event(&self) -> Result<Option<EventMsg>, ClientError> {
        match self.events.receive().map_err(ipc("event receive"))? {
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
                    instance: self.instance.clone(),
                    what: "run completion",
                    timeout,
                });
            }
            if last_alive_check.elapsed() > Duration::from_millis(500) {
                last_alive_check = Instant::now();
                if !daemon_alive(&self.instance) {
                    return Err(ClientError::NoDaemon {
                        instance: self.instance.clone(),
                    });
                }
            }
            let _ = self.node.wait(Duration::from_millis(1));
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
                    instance: self.instance.clone(),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wire_pose_layout_round_trips() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let w = pose_to_wire([0.5, -0.1, 0.2], &q);
        assert_eq!(w, [0.5, -0.1, 0.2, q.w, q.i, q.j, q.k]);
        let (p, q2) = pose_from_wire(&w);
        assert_eq!(p, [0.5, -0.1, 0.2]);
        assert!(q2.angle_to(&q) < 1e-15);
        // The quaternion is normalised.
        let (_, q3) = pose_from_wire(&[0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0]);
        assert_eq!(q3, UnitQuaternion::identity());
    }
}
