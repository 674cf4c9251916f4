//! The supervisor: the daemon's non-real-time main loop, shaped like iceoryx2's server example.
//!
//! ```text
//! while waitset.wait(wake notification or CYCLE) is not a termination request:
//!     skills requests   → validate → store            → ack / reasoned rejection
//!     command requests  → validate → condition → plan → feasibility dry run → RT queue → ack
//!     RT events         → events service
//!     retired plans     → dropped here, never on the RT thread
//! ```
//! Nothing a client sends can crash it: every message is validated by the schema first, every
//! later failure becomes a rejection with a [`RejectCode`] and a sentence.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::Vector7;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSetBuilder};
use iceoryx2::waitset::WaitSetRunResult;
use mimic_promp::Evaluator;
use mimic_shm_schema::{
    run_flags, CommandKind, CommandRequest, CommandResponse, EventKind, EventMsg, LoopStatsMsg,
    Name, Percentiles, RejectCode, RunResultMsg, SkillAck, SkillMessage, StatusMsg, TelemetryMsg,
    Text, MAX_LISTED_SKILLS,
};
use mimic_sim::{Data, Model};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::condition;
use crate::feasibility::{self, FeasibilityOptions};
use crate::ik::{Ik, IkConfig, IkStatus};
use crate::plan::{LinearPlan, Plan};
use crate::rt::{Clock, RtCommand, RtEvent, RtHandle, RunResult};
use crate::services::{Ipc, Services, WakeListener};
use crate::stats::{StatsSnapshot, TimingStats};
use crate::store::{SkillStore, StoredSkill};
use crate::telemetry::ExecState;

/// Longest wait of the supervisor loop: a client's wake-up notification ends the wait at once,
/// so this only paces the periodic work (reclaiming plans, forwarding RT events) and bounds the
/// latency of a request whose notification was lost.
pub const CYCLE: Duration = Duration::from_millis(1);

/// The wire code of an executor state (the schema uses the executor's numbering).
pub fn wire_state(s: u8) -> u32 {
    u32::from(s)
}

/// Settings of the supervisor.
#[derive(Debug, Clone)]
pub struct SupervisorConfig {
    /// Instance name (for logs).
    pub instance: String,
    /// Clock of the RT thread (reported in status).
    pub clock: Clock,
    /// Feasibility dry-run options.
    pub feasibility: FeasibilityOptions,
}

struct Window {
    start: Instant,
    base: StatsSnapshot,
}

/// The supervisor's state.
pub struct Supervisor {
    cfg: SupervisorConfig,
    svc: Services,
    rt: RtHandle,
    m: Model,
    d: Data,
    ik: Ik,
    store: SkillStore,
    next_run_id: u64,
    run_skills: HashMap<u64, Name>,
    telemetry: Option<Subscriber<Ipc, TelemetryMsg, ()>>,
    last_sample: Option<TelemetryMsg>,
    telemetry_dropped: Arc<AtomicU64>,
    window: Window,
    last_cleanup: Instant,
    /// The motion handed to the RT thread and not yet reported finished/faulted/stopped. The
    /// shared stats lag by up to a stats period, so this is what decides "busy".
    active_run: Option<u64>,
    /// Scratch of the Σ_ω PSD check, sized for the largest skill once (no allocation per push).
    psd_scratch: Vec<f64>,
}

fn percentiles_us(p: &crate::stats::Percentiles) -> Percentiles {
    Percentiles {
        p50: p.p50_ns as f64 / 1e3,
        p99: p.p99_ns as f64 / 1e3,
        p999: p.p999_ns as f64 / 1e3,
        max: p.max_ns as f64 / 1e3,
    }
}

fn loop_stats(
    t: &TimingStats,
    executed: u64,
    skipped: u64,
    elapsed: u64,
    overruns: u64,
    dropped: u64,
    window_s: f64,
) -> LoopStatsMsg {
    LoopStatsMsg {
        wakeup_latency_us: percentiles_us(&t.wakeup_lateness),
        compute_us: percentiles_us(&t.compute),
        period_us: percentiles_us(&t.period),
        executed,
        skipped,
        elapsed,
        overruns,
        telemetry_dropped: dropped,
        window_s,
    }
}

/// Resident set size of this process in bytes (0 if unknown).
pub fn rss_bytes() -> u64 {
    let page = 4096;
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<u64>().ok())
        })
        .map_or(0, |pages| pages * page)
}

fn result_to_wire(r: &RunResult) -> RunResultMsg {
    RunResultMsg {
        ticks: r.ticks,
        duration_s: r.duration_s,
        tracking_rms_m: r.tracking_rms_m,
        tracking_max_m: r.tracking_max_m,
        orientation_rms_rad: r.orientation_rms_rad,
        overruns: r.overruns,
        final_tcp: r.final_tcp,
        telemetry_hash: r.telemetry_hash,
        hash_len: 32,
        reserved0: 0,
        start_correction_rad: r.start_correction_rad,
        reserved: [0; 32],
    }
}

type Refusal = (RejectCode, String);

impl Supervisor {
    /// Builds the supervisor around running services and RT thread. `scene` is the model the
    /// RT thread loaded; the supervisor loads its own copy for dry runs and IK queries.
    pub fn new(
        cfg: SupervisorConfig,
        svc: Services,
        rt: RtHandle,
        scene: &std::path::Path,
        telemetry_dropped: Arc<AtomicU64>,
    ) -> anyhow::Result<Supervisor> {
        use anyhow::Context;
        let m = Model::from_xml(scene)
            .with_context(|| format!("loading {} for the feasibility check", scene.display()))?;
        let d = Data::new(&m).context("allocating MuJoCo data for the feasibility check")?;
        let ik =
            Ik::new(&m, cfg.feasibility.ik).context("building the IK for the feasibility check")?;
        let telemetry = svc
            .telemetry_factory
            .subscriber_builder()
            .buffer_size(16)
            .create()
            .map_err(|e| tracing::warn!("no telemetry subscription for status: {e:?}"))
            .ok();
        let base = rt.stats.snapshot();
        Ok(Supervisor {
            cfg,
            svc,
            rt,
            m,
            d,
            ik,
            store: SkillStore::new(),
            next_run_id: 1,
            run_skills: HashMap::new(),
            telemetry,
            last_sample: None,
            telemetry_dropped,
            window: Window {
                start: Instant::now(),
                base,
            },
            last_cleanup: Instant::now(),
            active_run: None,
            psd_scratch: vec![0.0; mimic_shm_schema::PACKED_COV_LEN],
        })
    }

    /// Serves until SIGINT/SIGTERM, then stops the arm and returns.
    pub fn run(&mut self) -> anyhow::Result<()> {
        tracing::info!(instance = %self.cfg.instance, "serving");
        let wake = self
            .svc
            .wake
            .take()
            .ok_or_else(|| anyhow::anyhow!("the wake listener is already in use"))?;
        let served = self.serve(&wake);
        self.svc.wake = Some(wake);
        served?;
        tracing::info!("termination requested: stopping the arm");
        self.stop_arm(Duration::from_secs(10));
        let ev = EventMsg::new(
            0,
            EventKind::Shutdown,
            0,
            Name::empty(),
            "mimicd is shutting down; arm at rest",
        );
        self.svc.publish_event(ev);
        Ok(())
    }

    /// Waits for wake-up notifications (or [`CYCLE`]) and serves, until SIGINT/SIGTERM.
    fn serve(&mut self, wake: &WakeListener) -> anyhow::Result<()> {
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Ipc>()
            .map_err(|e| anyhow::anyhow!("iceoryx2: creating the wait set failed: {e:?}"))?;
        let _guard = waitset
            .attach_notification(wake)
            .map_err(|e| anyhow::anyhow!("iceoryx2: attaching the wake listener failed: {e:?}"))?;
        let mut pending = false;
        loop {
            // Requests left over by the bounded serving pass: look again without waiting.
            let timeout = if pending { Duration::ZERO } else { CYCLE };
            let r = waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
                .map_err(|e| anyhow::anyhow!("iceoryx2: waiting for requests failed: {e:?}"))?;
            if matches!(
                r,
                WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt
            ) {
                break;
            }
            // Consume the notifications first: a request sent before its notification is then
            // always seen by the serving pass below.
            let _ = wake.try_wait(|_| {});
            pending = self.tick();
            if !self.rt.is_running() {
                anyhow::bail!("the real-time thread ended unexpectedly");
            }
        }
        Ok(())
    }

    /// One pass: requests, events, housekeeping. Public for in-process tests. Returns whether
    /// requests may still be waiting (a serving bound was reached).
    pub fn tick(&mut self) -> bool {
        let more_skills = self.serve_skills();
        let more_commands = self.serve_commands();
        self.forward_events();
        self.rt.reclaim();
        self.drain_telemetry();
        if self.last_cleanup.elapsed() > Duration::from_secs(1) {
            // Clients that died (kill -9) leave ports behind; free their slots.
            let c = self.svc.node.try_cleanup_dead_nodes();
            if c.cleanups > 0 {
                tracing::info!(
                    cleaned = c.cleanups,
                    "removed stale resources of dead clients"
                );
            }
            self.last_cleanup = Instant::now();
        }
        more_skills || more_commands
    }

    fn drain_telemetry(&mut self) {
        if let Some(sub) = &self.telemetry {
            while let Ok(Some(s)) = sub.receive() {
                self.last_sample = Some(*s);
            }
        }
    }

    fn stop_arm(&mut self, timeout: Duration) {
        let _ = self.rt.send(RtCommand::Stop);
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            self.forward_events();
            self.rt.reclaim();
            let s = self.rt.stats.snapshot();
            if matches!(
                s.state,
                ExecState::Idle | ExecState::Holding | ExecState::Terminated
            ) {
                tracing::info!(state = s.state.name(), "arm at rest");
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        tracing::warn!("the arm did not come to rest within {timeout:?}");
    }

    fn serve_skills(&mut self) -> bool {
        // Bounded: a flood of requests cannot starve the command server.
        for _ in 0..4 {
            let req = match self.svc.skills.receive() {
                Ok(Some(r)) => r,
                Ok(None) => return false,
                Err(e) => {
                    tracing::warn!("skills receive failed: {e:?}");
                    return false;
                }
            };
            let msg: &SkillMessage = req.payload();
            let seq = msg.header.seq;
            let ack = self.handle_skill(msg, seq);
            if req.send_copy(ack).is_err() {
                tracing::warn!("could not answer a skill push (client gone)");
            }
        }
        true
    }

    fn handle_skill(&mut self, msg: &SkillMessage, seq: u64) -> SkillAck {
        let name = if msg.name.as_str().is_ok() {
            msg.name
        } else {
            Name::empty()
        };
        let n = self.store.len();
        let skill = match StoredSkill::from_message_with(msg, &mut self.psd_scratch) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(skill = %msg.name.to_string_lossy(), "skill rejected: {e}");
                self.publish_rejected(0, name, e.code(), &e.to_string());
                return SkillAck::reject(seq, name, e.code(), &e.to_string(), n);
            }
        };
        if skill.promp.dims != 3 && skill.promp.dims != 6 {
            let why = format!(
                "skill has {} dims ({}); the executor drives 3 (x,y,z) or 6 (x,y,z,rx,ry,rz)",
                skill.promp.dims,
                skill.dim_names.join(",")
            );
            return SkillAck::reject(seq, name, RejectCode::Unsupported, &why, n);
        }
        let summary = format!(
            "stored {} ({} dims x {} basis, {:.2} s)",
            skill.name, skill.promp.dims, skill.promp.basis.n, skill.duration_s
        );
        let sname = skill.name.clone();
        match self.store.insert(skill) {
            Ok(replaced) => {
                tracing::info!(skill = %sname, replaced, "skill stored");
                let ev = EventMsg::new(0, EventKind::SkillStored, 0, name, &summary);
                self.svc.publish_event(ev);
                SkillAck::accept(seq, name, replaced, self.store.len(), &summary)
            }
            Err((code, why)) => SkillAck::reject(seq, name, code, &why, n),
        }
    }

    fn serve_commands(&mut self) -> bool {
        for _ in 0..8 {
            let req = match self.svc.commands.receive() {
                Ok(Some(r)) => r,
                Ok(None) => return false,
                Err(e) => {
                    tracing::warn!("commands receive failed: {e:?}");
                    return false;
                }
            };
            let msg: CommandRequest = *req.payload();
            let resp = self.handle_command(&msg);
            if req.send_copy(resp).is_err() {
                tracing::warn!("could not answer a command (client gone)");
            }
        }
        true
    }

    /// Handles one command request (validated here; never panics on bad input).
    pub fn handle_command(&mut self, msg: &CommandRequest) -> CommandResponse {
        let seq = msg.header.seq;
        let resp = CommandResponse::for_request(seq, msg.kind);
        let kind = match msg.validate() {
            Ok(k) => k,
            Err(e) => {
                tracing::warn!("command rejected: {e}");
                return resp.reject(e.code(), &e.to_string());
            }
        };
        let mut resp = resp;
        resp.accepted = 1;
        match kind {
            CommandKind::Run => match self.start_run(msg) {
                Ok((run_id, duration_s, detail)) => {
                    resp.run_id = run_id;
                    resp.duration_s = duration_s;
                    resp.detail = Text::truncated(&detail);
                    resp
                }
                Err((code, why, phase)) => {
                    let name = msg.run.skill;
                    self.publish_rejected(0, name, code, &why);
                    let mut r = resp.reject(code, &why);
                    r.infeasible_phase = phase;
                    r
                }
            },
            CommandKind::Move => match self.start_move(msg) {
                Ok((run_id, duration_s)) => {
                    resp.run_id = run_id;
                    resp.duration_s = duration_s;
                    resp.detail = Text::truncated(&format!(
                        "moving in a straight line for {duration_s:.2} s"
                    ));
                    resp
                }
                Err((code, why)) => resp.reject(code, &why),
            },
            CommandKind::Gripper => match self.rt.send(RtCommand::Gripper {
                width_m: msg.gripper_width_m,
            }) {
                Ok(()) => {
                    resp.detail =
                        Text::truncated(&format!("gripper to {:.4} m", msg.gripper_width_m));
                    resp
                }
                Err(_) => resp.reject(
                    RejectCode::Busy,
                    "the real-time command queue is full; retry",
                ),
            },
            CommandKind::Stop | CommandKind::EStop => {
                let cmd = if kind == CommandKind::Stop {
                    RtCommand::Stop
                } else {
                    RtCommand::EStop
                };
                match self.rt.send(cmd) {
                    Ok(()) => {
                        resp.run_id = self.rt.stats.snapshot().run_id;
                        resp
                    }
                    Err(_) => resp.reject(
                        RejectCode::Busy,
                        "the real-time command queue is full; retry",
                    ),
                }
            }
            CommandKind::Status | CommandKind::Skills => {
                self.fill_status(&mut resp);
                resp
            }
            CommandKind::Window => {
                self.fill_status(&mut resp);
                resp
            }
            CommandKind::ResetWindow => match self.rt.send(RtCommand::ResetWindow) {
                Ok(()) => {
                    self.window = Window {
                        start: Instant::now(),
                        base: self.rt.stats.snapshot(),
                    };
                    resp
                }
                Err(_) => resp.reject(
                    RejectCode::Busy,
                    "the real-time command queue is full; retry",
                ),
            },
            CommandKind::Ik => {
                self.solve_ik(msg, &mut resp);
                resp
            }
            CommandKind::Ping => resp,
        }
    }

    fn fill_status(&mut self, resp: &mut CommandResponse) {
        let s = self.rt.stats.snapshot();
        let dropped = self.telemetry_dropped.load(Ordering::Relaxed);
        let b = &self.window.base;
        let mut st = StatusMsg {
            state: wire_state(s.state as u8),
            realtime: u32::from(self.cfg.clock == Clock::Realtime),
            run_id: s.run_id,
            ticks: s.ticks_executed,
            sim_time: s.sim_time,
            q: [0.0; 7],
            tcp: [0.0; 7],
            gripper_width_m: 0.0,
            total: loop_stats(
                &s.cumulative,
                s.ticks_executed,
                s.ticks_skipped,
                s.periods_elapsed,
                s.overruns,
                dropped,
                0.0,
            ),
            window: loop_stats(
                &s.window,
                s.ticks_executed - b.ticks_executed.min(s.ticks_executed),
                s.ticks_skipped - b.ticks_skipped.min(s.ticks_skipped),
                s.periods_elapsed - b.periods_elapsed.min(s.periods_elapsed),
                s.overruns - b.overruns.min(s.overruns),
                dropped,
                self.window.start.elapsed().as_secs_f64(),
            ),
            pid: std::process::id(),
            n_skills: self.store.len() as u32,
            rss_bytes: rss_bytes(),
            reserved: [0; 64],
        };
        if let Some(t) = &self.last_sample {
            st.q = t.q;
            st.tcp = t.tcp_actual;
            st.gripper_width_m = t.gripper_width_m;
        }
        resp.status = st;
        let mut n = 0;
        for (slot, name) in resp.skills.iter_mut().zip(self.store.names()) {
            *slot = Name::truncated(name);
            n += 1;
        }
        resp.n_skills = n.min(MAX_LISTED_SKILLS) as u32;
    }

    fn busy(&self) -> Option<String> {
        if let Some(run_id) = self.active_run {
            let s = self.rt.stats.snapshot();
            return Some(format!(
                "the arm is busy with run {run_id} ({}); wait for it to finish or `mimic stop`",
                s.state.name()
            ));
        }
        let s = self.rt.stats.snapshot();
        matches!(s.state, ExecState::Stopping | ExecState::EStopping)
            .then(|| format!("the arm is {}; wait until it is at rest", s.state.name()))
    }

    fn end_run(&mut self, run_id: u64) {
        if self.active_run == Some(run_id) {
            self.active_run = None;
        }
        self.run_skills.remove(&run_id);
    }

    fn start_run(
        &mut self,
        msg: &CommandRequest,
    ) -> Result<(u64, f64, String), (RejectCode, String, f64)> {
        let no_phase = |(c, s): Refusal| (c, s, -1.0);
        let name = msg
            .run
            .skill
            .as_str()
            .map_err(|e| (RejectCode::BadName, e.to_string(), -1.0))?;
        let skill = self.store.get(name).ok_or_else(|| {
            let known: Vec<&str> = self.store.names().collect();
            (
                RejectCode::UnknownSkill,
                format!(
                    "no skill named {name:?} is stored (known: {}); push it first with `mimic push`",
                    if known.is_empty() { "none".to_string() } else { known.join(", ") }
                ),
                -1.0,
            )
        })?;
        let prepared = condition::prepare(skill, &msg.run).map_err(no_phase)?;
        if let Some(why) = self.busy() {
            return Err((RejectCode::Busy, why, -1.0));
        }
        let mut evaluator = Evaluator::empty();
        evaluator
            .configure(
                &prepared.promp.basis,
                prepared.promp.dims,
                &prepared.weights,
            )
            .map_err(|e| {
                (
                    RejectCode::Conditioning,
                    format!("loading the weights failed: {e}"),
                    -1.0,
                )
            })?;
        let run_id = self.next_run_id;
        let mut plan = Box::new(Plan::new(
            run_id,
            name,
            evaluator,
            prepared.duration_s,
            skill.reference_orientation,
        ));
        plan.reset_objects = msg.run.flags & run_flags::RESET_OBJECTS != 0;
        let report = feasibility::check(&self.m, &mut self.d, &mut plan, &self.cfg.feasibility)
            .map_err(|inf| (RejectCode::Infeasible, inf.to_string(), inf.phase))?;
        let duration_s = plan.duration_s;
        let plan_resets_objects = plan.reset_objects;
        let skill_name = msg.run.skill;
        self.rt.send(RtCommand::Run(plan)).map_err(|_| {
            (
                RejectCode::Busy,
                "the real-time command queue is full; retry".to_string(),
                -1.0,
            )
        })?;
        self.next_run_id += 1;
        self.active_run = Some(run_id);
        self.run_skills.insert(run_id, skill_name);
        let mut what = if msg.run.sample == 1 {
            format!("sample seed {}", msg.run.seed)
        } else {
            "mean".to_string()
        };
        if plan_resets_objects {
            what.push_str(", objects reset");
        }
        let detail = format!(
            "run {run_id}: {name} for {duration_s:.2} s ({what}), peak joint speed {:.0}% of limit",
            report.peak_velocity_ratio * 100.0
        );
        tracing::info!(run_id, skill = name, duration_s, "run accepted");
        let ev = EventMsg::new(0, EventKind::Accepted, run_id, skill_name, &detail);
        self.svc.publish_event(ev);
        Ok((run_id, duration_s, detail))
    }

    fn start_move(&mut self, msg: &CommandRequest) -> Result<(u64, f64), Refusal> {
        if let Some(why) = self.busy() {
            return Err((RejectCode::Busy, why));
        }
        let p = &msg.motion.pose;
        let target_pos = Vector3::new(p[0], p[1], p[2]);
        let current = self
            .last_sample
            .map(|s| s.tcp_target)
            .filter(|t| t.iter().all(|v| v.is_finite()) && t[3..].iter().any(|v| *v != 0.0));
        let target_quat = if msg.motion.has_orientation == 1 {
            UnitQuaternion::from_quaternion(Quaternion::new(p[3], p[4], p[5], p[6]))
        } else if let Some(c) = current {
            UnitQuaternion::from_quaternion(Quaternion::new(c[3], c[4], c[5], c[6]))
        } else {
            return Err((
                RejectCode::Busy,
                "no telemetry yet to keep the current orientation; give qw,qx,qy,qz".into(),
            ));
        };
        // Reachability of the goal with the loop's IK (the line itself is followed by the loop).
        let seed = self
            .last_sample
            .map_or(Vector7::from(mimic_sim::panda::HOME_Q), |s| {
                Vector7::from(s.q)
            });
        let out = self
            .ik
            .solve(&self.m, &mut self.d, &target_pos, &target_quat, &seed, 300);
        if out.residual_pos_m > 1e-3
            || out.residual_rot_rad > 1e-2
            || out.status == IkStatus::NonFinite
        {
            return Err((
                RejectCode::Infeasible,
                format!(
                    "target pose out of reach (IK residual {:.1} mm, {:.3} rad)",
                    out.residual_pos_m * 1e3,
                    out.residual_rot_rad
                ),
            ));
        }
        let duration_s = if msg.motion.duration_s > 0.0 {
            msg.motion.duration_s
        } else {
            // 10 cm/s, at least half a second.
            let dist = current.map_or(0.3, |c| {
                (Vector3::new(c[0], c[1], c[2]) - target_pos).norm()
            });
            (dist / 0.1).max(0.5)
        };
        let run_id = self.next_run_id;
        let plan = Box::new(LinearPlan {
            run_id,
            target_pos,
            target_quat,
            duration_s,
        });
        plan.validate()
            .map_err(|e| (RejectCode::OutOfRange, e.to_string()))?;
        self.rt.send(RtCommand::Linear(plan)).map_err(|_| {
            (
                RejectCode::Busy,
                "the real-time command queue is full; retry".to_string(),
            )
        })?;
        self.next_run_id += 1;
        self.active_run = Some(run_id);
        let name = Name::truncated("linear");
        self.run_skills.insert(run_id, name);
        self.svc.publish_event(EventMsg::new(
            0,
            EventKind::Accepted,
            run_id,
            name,
            "linear move",
        ));
        Ok((run_id, duration_s))
    }

    fn solve_ik(&mut self, msg: &CommandRequest, resp: &mut CommandResponse) {
        let p = &msg.ik.pose;
        let pos = Vector3::new(p[0], p[1], p[2]);
        let quat = UnitQuaternion::from_quaternion(Quaternion::new(p[3], p[4], p[5], p[6]));
        let seed = if msg.ik.has_seed == 1 {
            Vector7::from(msg.ik.seed_q)
        } else {
            self.last_sample
                .map_or(Vector7::from(mimic_sim::panda::HOME_Q), |s| {
                    Vector7::from(s.q)
                })
        };
        let iters = if msg.ik.max_iters == 0 {
            500
        } else {
            msg.ik.max_iters.min(10_000)
        };
        let out = self
            .ik
            .solve(&self.m, &mut self.d, &pos, &quat, &seed, iters);
        resp.ik.q = out.q.into();
        resp.ik.residual_pos_m = out.residual_pos_m;
        resp.ik.residual_rot_rad = out.residual_rot_rad;
        resp.ik.iterations = out.iterations;
        let converged = out.residual_pos_m <= 1e-6 && out.residual_rot_rad <= 1e-5;
        resp.ik.converged = u32::from(converged);
        if !converged {
            resp.accepted = 0;
            resp.code = RejectCode::IkFailed as u32;
            resp.detail = Text::truncated(&format!(
                "IK did not converge ({:?}): residual {:.3} mm, {:.4} rad",
                out.status,
                out.residual_pos_m * 1e3,
                out.residual_rot_rad
            ));
        }
    }

    fn publish_rejected(&mut self, run_id: u64, name: Name, code: RejectCode, why: &str) {
        let mut ev = EventMsg::new(0, EventKind::Rejected, run_id, name, why);
        ev.code = code as u32;
        self.svc.publish_event(ev);
    }

    fn skill_of(&self, run_id: u64) -> Name {
        self.run_skills.get(&run_id).copied().unwrap_or_default()
    }

    fn forward_events(&mut self) {
        while let Some(ev) = self.rt.poll_event() {
            match ev {
                RtEvent::Started { run_id, tick } => {
                    let mut e = EventMsg::new(
                        0,
                        EventKind::Started,
                        run_id,
                        self.skill_of(run_id),
                        "motion started",
                    );
                    e.tick = tick;
                    self.svc.publish_event(e);
                }
                RtEvent::Executing {
                    run_id,
                    start_correction_rad,
                } => {
                    tracing::debug!(run_id, start_correction_rad, "executing");
                }
                RtEvent::Finished(r) => {
                    let name = Name::truncated(r.skill_name());
                    let mut e = EventMsg::new(
                        0,
                        EventKind::Finished,
                        r.run_id,
                        name,
                        &format!(
                            "tracking rms {:.3} mm, max {:.3} mm",
                            r.tracking_rms_m * 1e3,
                            r.tracking_max_m * 1e3
                        ),
                    );
                    e.result = result_to_wire(&r);
                    tracing::info!(run_id = r.run_id, rms_mm = r.tracking_rms_m * 1e3, max_mm = r.tracking_max_m * 1e3, hash = %r.hash_hex(), "run finished");
                    self.end_run(r.run_id);
                    self.svc.publish_event(e);
                }
                RtEvent::Faulted { run_id, reason } => {
                    tracing::warn!(run_id, "fault: {reason}");
                    let e = EventMsg::new(
                        0,
                        EventKind::Fault,
                        run_id,
                        self.skill_of(run_id),
                        &reason.to_string(),
                    );
                    // A fault ends whatever motion was running.
                    self.active_run = None;
                    self.end_run(run_id);
                    self.svc.publish_event(e);
                }
                RtEvent::Stopped { run_id, estop } => {
                    let what = if estop {
                        "emergency stop: arm at rest"
                    } else {
                        "stopped: arm at rest"
                    };
                    tracing::info!(run_id, estop, "stopped");
                    let e =
                        EventMsg::new(0, EventKind::Stopped, run_id, self.skill_of(run_id), what);
                    // A stop ends whatever motion was running.
                    self.active_run = None;
                    self.end_run(run_id);
                    self.svc.publish_event(e);
                }
                RtEvent::Rejected { run_id, reason } => {
                    let why = format!("the real-time loop refused the command: {reason:?}");
                    tracing::warn!(run_id, "{why}");
                    let mut e =
                        EventMsg::new(0, EventKind::Rejected, run_id, self.skill_of(run_id), &why);
                    e.code = RejectCode::Busy as u32;
                    self.end_run(run_id);
                    self.svc.publish_event(e);
                }
                RtEvent::GripperCommanded { width_m } => {
                    tracing::info!(width_m, "gripper commanded")
                }
                RtEvent::Overrun {
                    tick,
                    overruns,
                    skipped,
                    max_late_ns,
                } => {
                    tracing::warn!(
                        tick,
                        overruns,
                        skipped,
                        max_late_us = max_late_ns / 1000,
                        "control loop fell behind"
                    );
                }
            }
        }
    }

    /// Hands the RT handle back (for an orderly shutdown).
    pub fn into_parts(self) -> (Services, RtHandle) {
        (self.svc, self.rt)
    }
}

/// Feasibility options for a scene (the loop's IK tuning, optional sample count).
pub fn feasibility_options(ik: IkConfig, samples: Option<usize>) -> FeasibilityOptions {
    let mut o = FeasibilityOptions {
        ik,
        ..FeasibilityOptions::default()
    };
    if let Some(n) = samples {
        o.samples = n.max(2);
    }
    o
}
