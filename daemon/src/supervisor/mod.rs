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
//! later failure becomes a [`Refusal`] (a [`mimic_shm_schema::RejectCode`] and a sentence).
//! Turning requests into plans is [`crate::supervisor::planning`]'s job, status answers [`crate::supervisor::status`]'s,
//! the wire messages [`crate::supervisor::wire`]'s; this module serves and keeps the books (run ids, the
//! active motion, the skill of each run).

pub mod condition;
pub mod planning;
pub mod refusal;
pub mod services;
pub mod status;
pub mod store;
pub mod wire;

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSetBuilder};
use iceoryx2::waitset::WaitSetRunResult;
use mimic_shm_schema::{
    CommandKind, CommandRequest, CommandResponse, EventKind, EventMsg, ExecState, Name, RejectCode,
    SkillAck, SkillMessage, TelemetryMsg, Text, PACKED_COV_LEN,
};

use crate::feasibility::FeasibilityOptions;
use crate::protocol::{RtCommand, RtEvent, LINEAR_MOVE_NAME};
use crate::rt::{Clock, RtHandle};
use crate::supervisor::planning::Planner;
use crate::supervisor::refusal::Refusal;
use crate::supervisor::services::{Ipc, Services, WakeListener};
use crate::supervisor::status::{fill_status, StatusInputs, Window};
use crate::supervisor::store::{SkillStore, StoredSkill};

/// Longest wait of the supervisor loop: a client's wake-up notification ends the wait at once,
/// so this only paces the periodic work (reclaiming plans, forwarding RT events) and bounds the
/// latency of a request whose notification was lost.
pub const CYCLE: Duration = Duration::from_millis(1);

/// Skill requests served per pass (a flood of pushes cannot starve the command server).
const SKILLS_PER_PASS: usize = 4;
/// Command requests served per pass.
const COMMANDS_PER_PASS: usize = 8;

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

/// The supervisor's state.
pub struct Supervisor {
    cfg: SupervisorConfig,
    svc: Services,
    rt: RtHandle,
    planner: Planner,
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
        let planner = Planner::new(scene, cfg.feasibility)?;
        let telemetry = svc
            .telemetry_factory
            .subscriber_builder()
            .buffer_size(16)
            .create()
            .map_err(|e| tracing::warn!("no telemetry subscription for status: {e:?}"))
            .ok();
        let window = Window::starting_at(rt.stats.snapshot());
        Ok(Supervisor {
            cfg,
            svc,
            rt,
            planner,
            store: SkillStore::new(),
            next_run_id: 1,
            run_skills: HashMap::new(),
            telemetry,
            last_sample: None,
            telemetry_dropped,
            window,
            last_cleanup: Instant::now(),
            active_run: None,
            psd_scratch: vec![0.0; PACKED_COV_LEN],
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

    /// Hands the RT handle back (for an orderly shutdown).
    pub fn into_parts(self) -> (Services, RtHandle) {
        (self.svc, self.rt)
    }

    fn serve_skills(&mut self) -> bool {
        for _ in 0..SKILLS_PER_PASS {
            let req = match self.svc.skills.receive() {
                Ok(Some(r)) => r,
                Ok(None) => return false,
                Err(e) => {
                    tracing::warn!("skills receive failed: {e:?}");
                    return false;
                }
            };
            let ack = self.handle_skill(req.payload());
            if req.send_copy(ack).is_err() {
                tracing::warn!("could not answer a skill push (client gone)");
            }
        }
        true
    }

    fn serve_commands(&mut self) -> bool {
        for _ in 0..COMMANDS_PER_PASS {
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

    /// Handles one skill push: validated, stored (a re-push replaces), acknowledged.
    fn handle_skill(&mut self, msg: &SkillMessage) -> SkillAck {
        let seq = msg.header.seq;
        let name = if msg.name.as_str().is_ok() {
            msg.name
        } else {
            Name::empty()
        };
        match self.store_skill(msg) {
            Ok((replaced, summary)) => {
                tracing::info!(skill = %msg.name.to_string_lossy(), replaced, "skill stored");
                let ev = EventMsg::new(0, EventKind::SkillStored, 0, name, &summary);
                self.svc.publish_event(ev);
                SkillAck::accept(seq, name, replaced, self.store.len(), &summary)
            }
            Err(refusal) => {
                tracing::warn!(skill = %msg.name.to_string_lossy(), "skill rejected: {refusal}");
                self.svc
                    .publish_event(wire::rejected_event(0, name, &refusal));
                SkillAck::reject(seq, name, refusal.code, &refusal.why, self.store.len())
            }
        }
    }

    /// Stores a pushed skill; returns whether it replaced one, and a summary.
    fn store_skill(&mut self, msg: &SkillMessage) -> Result<(bool, String), Refusal> {
        let skill = StoredSkill::from_message_with(msg, &mut self.psd_scratch)?;
        let summary = format!(
            "stored {} ({} dims x {} basis, {:.2} s)",
            skill.name, skill.promp.dims, skill.promp.basis.n, skill.duration_s
        );
        Ok((self.store.insert(skill)?, summary))
    }

    /// Handles one command request (validated here; never panics on bad input).
    pub fn handle_command(&mut self, msg: &CommandRequest) -> CommandResponse {
        let resp = CommandResponse::for_request(msg.header.seq, msg.kind);
        let kind = match msg.validate() {
            Ok(k) => k,
            Err(e) => {
                tracing::warn!("command rejected: {e}");
                return wire::reject(resp, &e.into());
            }
        };
        let mut resp = resp;
        resp.accepted = 1;
        match self.command(kind, msg, &mut resp) {
            Ok(()) => resp,
            Err(refusal) => wire::reject(resp, &refusal),
        }
    }

    /// Carries out a validated command, filling `resp`.
    fn command(
        &mut self,
        kind: CommandKind,
        msg: &CommandRequest,
        resp: &mut CommandResponse,
    ) -> Result<(), Refusal> {
        match kind {
            CommandKind::Run => {
                let (run_id, duration_s, detail) = self.start_run(msg).inspect_err(|r| {
                    self.svc
                        .publish_event(wire::rejected_event(0, msg.run.skill, r))
                })?;
                resp.run_id = run_id;
                resp.duration_s = duration_s;
                resp.detail = Text::truncated(&detail);
            }
            CommandKind::Move => {
                let (run_id, duration_s) = self.start_move(msg)?;
                resp.run_id = run_id;
                resp.duration_s = duration_s;
                resp.detail =
                    Text::truncated(&format!("moving in a straight line for {duration_s:.2} s"));
            }
            CommandKind::Gripper => {
                let width_m = msg.gripper_width_m;
                self.send(RtCommand::Gripper { width_m })?;
                resp.detail = Text::truncated(&format!("gripper to {width_m:.4} m"));
            }
            CommandKind::Stop | CommandKind::EStop => {
                self.send(if kind == CommandKind::Stop {
                    RtCommand::Stop
                } else {
                    RtCommand::EStop
                })?;
                resp.run_id = self.rt.stats.snapshot().run_id;
            }
            CommandKind::Status | CommandKind::Skills | CommandKind::Window => {
                let stats = self.rt.stats.snapshot();
                fill_status(
                    resp,
                    &StatusInputs {
                        stats: &stats,
                        window: &self.window,
                        clock: self.cfg.clock,
                        telemetry_dropped: self.telemetry_dropped.load(Ordering::Relaxed),
                        store: &self.store,
                        last_sample: self.last_sample.as_ref(),
                    },
                );
            }
            CommandKind::ResetWindow => {
                self.send(RtCommand::ResetWindow)?;
                self.window = Window::starting_at(self.rt.stats.snapshot());
            }
            CommandKind::Ik => {
                let (result, refusal) = self.planner.solve_ik(&msg.ik, self.last_sample.as_ref());
                resp.ik = result;
                if let Some(r) = refusal {
                    return Err(r);
                }
            }
            CommandKind::Ping => {}
        }
        Ok(())
    }

    /// Hands a command to the RT thread.
    fn send(&self, cmd: RtCommand) -> Result<(), Refusal> {
        self.rt.send(cmd).map_err(|_| Refusal::queue_full())
    }

    /// Refuses a motion while another one runs or the arm is braking.
    fn check_idle(&self) -> Result<(), Refusal> {
        let s = self.rt.stats.snapshot();
        let why = if let Some(run_id) = self.active_run {
            format!(
                "the arm is busy with run {run_id} ({}); wait for it to finish or `mimic stop`",
                s.state.name()
            )
        } else if matches!(s.state, ExecState::Stopping | ExecState::EStopping) {
            format!("the arm is {}; wait until it is at rest", s.state.name())
        } else {
            return Ok(());
        };
        Err(Refusal::new(RejectCode::Busy, why))
    }

    /// Sends a motion and books it as the active run of `skill`.
    fn dispatch(&mut self, cmd: RtCommand, run_id: u64, skill: Name) -> Result<(), Refusal> {
        self.send(cmd)?;
        self.next_run_id += 1;
        self.active_run = Some(run_id);
        self.run_skills.insert(run_id, skill);
        Ok(())
    }

    fn start_run(&mut self, msg: &CommandRequest) -> Result<(u64, f64, String), Refusal> {
        let skill_name = msg.run.skill;
        let name = skill_name
            .as_str()
            .map_err(|e| Refusal::new(RejectCode::BadName, e.to_string()))?;
        let skill = self.store.lookup(name)?;
        let prepared = condition::prepare(skill, &msg.run)?;
        self.check_idle()?;
        let run_id = self.next_run_id;
        let run = self
            .planner
            .plan_run(run_id, name, skill, &prepared, &msg.run)?;
        let (duration_s, detail) = (run.duration_s, run.detail);
        self.dispatch(RtCommand::Run(run.plan), run_id, skill_name)?;
        tracing::info!(run_id, skill = name, duration_s, "run accepted");
        let ev = EventMsg::new(0, EventKind::Accepted, run_id, skill_name, &detail);
        self.svc.publish_event(ev);
        Ok((run_id, duration_s, detail))
    }

    fn start_move(&mut self, msg: &CommandRequest) -> Result<(u64, f64), Refusal> {
        self.check_idle()?;
        let run_id = self.next_run_id;
        let plan = self
            .planner
            .plan_move(run_id, &msg.motion, self.last_sample.as_ref())?;
        let duration_s = plan.duration_s;
        let name = Name::truncated(LINEAR_MOVE_NAME);
        self.dispatch(RtCommand::Linear(plan), run_id, name)?;
        self.svc.publish_event(EventMsg::new(
            0,
            EventKind::Accepted,
            run_id,
            name,
            "linear move",
        ));
        Ok((run_id, duration_s))
    }

    fn end_run(&mut self, run_id: u64) {
        if self.active_run == Some(run_id) {
            self.active_run = None;
        }
        self.run_skills.remove(&run_id);
    }

    fn skill_of(&self, run_id: u64) -> Name {
        self.run_skills.get(&run_id).copied().unwrap_or_default()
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
            if !s.state.is_busy() {
                tracing::info!(state = s.state.name(), "arm at rest");
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        tracing::warn!("the arm did not come to rest within {timeout:?}");
    }

    /// Publishes the loop's events to clients and keeps the books of the runs they end.
    fn forward_events(&mut self) {
        while let Some(ev) = self.rt.poll_event() {
            log_event(&ev);
            let (run_id, ends_run) = match ev {
                RtEvent::Started { run_id, .. } => (run_id, false),
                RtEvent::Finished(r) => (r.run_id, true),
                RtEvent::Rejected { run_id, .. } => (run_id, true),
                RtEvent::Faulted { run_id, .. } | RtEvent::Stopped { run_id, .. } => {
                    // A fault or a stop ends whatever motion was running.
                    self.active_run = None;
                    (run_id, true)
                }
                RtEvent::Executing { .. }
                | RtEvent::GripperCommanded { .. }
                | RtEvent::Overrun { .. } => continue,
            };
            let msg = wire::event_msg(&ev, self.skill_of(run_id));
            if ends_run {
                self.end_run(run_id);
            }
            if let Some(msg) = msg {
                self.svc.publish_event(msg);
            }
        }
    }
}

/// The daemon's log line of a loop event.
fn log_event(ev: &RtEvent) {
    match *ev {
        RtEvent::Started { .. } => {}
        RtEvent::Executing {
            run_id,
            start_correction_rad,
        } => tracing::debug!(run_id, start_correction_rad, "executing"),
        RtEvent::Finished(r) => tracing::info!(
            run_id = r.run_id,
            rms_mm = r.tracking_rms_m * 1e3,
            max_mm = r.tracking_max_m * 1e3,
            hash = %r.hash_hex(),
            "run finished"
        ),
        RtEvent::Faulted { run_id, reason } => tracing::warn!(run_id, "fault: {reason}"),
        RtEvent::Stopped { run_id, estop } => tracing::info!(run_id, estop, "stopped"),
        RtEvent::Rejected { run_id, reason } => {
            tracing::warn!(run_id, "the real-time loop refused the command: {reason:?}")
        }
        RtEvent::GripperCommanded { width_m } => tracing::info!(width_m, "gripper commanded"),
        RtEvent::Overrun {
            tick,
            overruns,
            skipped,
            max_late_ns,
        } => tracing::warn!(
            tick,
            overruns,
            skipped,
            max_late_us = max_late_ns / 1000,
            "control loop fell behind"
        ),
    }
}
