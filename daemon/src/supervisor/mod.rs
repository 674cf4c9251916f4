//! The supervisor: the daemon's non-real-time main loop, shaped like iceoryx2's server example.
//!
//! ```text
//! until SIGINT/SIGTERM (signals::Termination; an interrupted wait is not one):
//!     wait for a wake notification or CYCLE
//!     skills requests   → validate → store                      → ack / reasoned rejection
//!     command requests  → validate → quick ones answered here (status, stop, e-stop, gripper,
//!                                    forget)
//!                                  → run/move/ik → planner thread (condition, dry run, IK)
//!     planner results   → RT queue → ack
//!     RT events         → events service
//!     retired plans     → dropped here, never on the RT thread
//! ```
//! Nothing a client sends can crash it: every message is validated by the schema first, every
//! later failure becomes a [`Refusal`] (a [`mimic_shm_schema::RejectCode`] and a sentence).
//! Nothing a client sends can hold it up either: long work runs on the [`worker`] thread
//! behind a bounded queue (full: a "busy" refusal), and an e-stop does not pass through here at
//! all: it goes to the RT loop on the e-stop line ([`mimic_shm_schema::estop`]), so it is acted
//! on within a tick even while this thread is busy.
//! Turning requests into plans is [`crate::supervisor::planning`]'s job, status answers [`crate::supervisor::status`]'s,
//! the wire messages [`crate::supervisor::wire`]'s, what reaches the log about clients
//! [`crate::supervisor::log`]'s; this module serves and keeps the books (run ids, the active
//! motion, the skill of each run, the requests waiting for the planner).

pub mod condition;
pub mod log;
pub mod planning;
pub mod refusal;
pub mod services;
pub mod signals;
pub mod status;
pub mod store;
pub mod wire;
pub mod worker;

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{CallbackProgression, SignalHandlingMode, WaitSetBuilder};
use mimic_shm_schema::{
    CommandKind, CommandRequest, CommandResponse, EventKind, EventMsg, ExecState, Name, RejectCode,
    SkillAck, SkillMessage, TelemetryMsg, Text, MAX_LISTED_SKILLS, PACKED_COV_LEN,
};

use crate::feasibility::FeasibilityOptions;
use crate::protocol::{RtCommand, RtEvent, LINEAR_MOVE_NAME};
use crate::rt::{Clock, RtHandle};
use crate::supervisor::log::{untrusted, WarnLimiter};
use crate::supervisor::planning::PlannedRun;
use crate::supervisor::refusal::Refusal;
use crate::supervisor::services::{Instance, Ipc, Services, WakeListener};
use crate::supervisor::signals::Termination;
use crate::supervisor::status::{fill_status, StatusInputs, Window};
use crate::supervisor::store::{SkillStore, StoredSkill};
use crate::supervisor::worker::{Done, Job, Outcome, Work, Worker, QUEUE_CAPACITY};

/// Longest wait of the supervisor loop: a client's wake-up notification ends the wait at once,
/// so this only paces the periodic work (reclaiming plans, forwarding RT events) and bounds the
/// latency of a request whose notification was lost.
pub const CYCLE: Duration = Duration::from_millis(1);

/// Skill requests served per pass (a flood of pushes cannot starve the command server).
const SKILLS_PER_PASS: usize = 4;
/// Command requests served per pass.
const COMMANDS_PER_PASS: usize = 8;

/// How often dead clients' leftovers are looked for.
const CLEANUP_PERIOD: Duration = Duration::from_secs(1);

/// Settings of the supervisor.
#[derive(Debug, Clone)]
pub struct SupervisorConfig {
    /// The instance: its name (for logs), domain and limits.
    pub instance: Instance,
    /// Clock of the RT thread (reported in status).
    pub clock: Clock,
    /// Feasibility dry-run options.
    pub feasibility: FeasibilityOptions,
}

/// A command request waiting for the planner, and what to do with the planner's answer.
struct Waiting {
    request: ActiveRequest<Ipc, CommandRequest, (), CommandResponse, ()>,
    /// The answer so far (accepted, kind, seq).
    resp: CommandResponse,
    /// The run's skill (runs only).
    skill: Name,
    /// The motion's id (runs and moves).
    run_id: u64,
    /// Stops and e-stops when the request arrived: one since then cancels the motion.
    stops: (u64, u64),
}

/// The supervisor's state.
pub struct Supervisor {
    cfg: SupervisorConfig,
    svc: Services,
    rt: RtHandle,
    planner: Worker,
    /// Requests the planner works on, by ticket.
    waiting: HashMap<u64, Waiting>,
    next_ticket: u64,
    /// Smooth stops served so far (e-stops are counted on the e-stop line).
    stops: u64,
    /// A run or move being planned: the arm counts as busy for other motions.
    motion_planning: Option<u64>,
    termination: Termination,
    warnings: WarnLimiter,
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
    /// RT thread loaded; the planner thread loads its own copy for dry runs and IK queries (it
    /// starts here, with this thread's scheduling: call this before raising it).
    /// `termination` ends [`Supervisor::run`].
    pub fn new(
        cfg: SupervisorConfig,
        svc: Services,
        rt: RtHandle,
        scene: &std::path::Path,
        telemetry_dropped: Arc<AtomicU64>,
        termination: Termination,
    ) -> anyhow::Result<Supervisor> {
        let planner = Worker::spawn(scene, cfg.feasibility, Some(cfg.instance.clone()))?;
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
            waiting: HashMap::new(),
            next_ticket: 1,
            stops: 0,
            motion_planning: None,
            termination,
            warnings: WarnLimiter::new(),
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
        tracing::info!(instance = %self.cfg.instance.name, "serving");
        let wake = self
            .svc
            .wake
            .take()
            .ok_or_else(|| anyhow::anyhow!("the wake listener is already in use"))?;
        let served = self.serve(&wake);
        self.svc.wake = Some(wake);
        let signal = served?;
        tracing::info!(
            "termination requested ({}): stopping the arm",
            Termination::name(signal)
        );
        self.refuse_waiting("mimicd is shutting down");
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

    /// Waits for wake-up notifications (or [`CYCLE`]) and serves, until SIGINT/SIGTERM;
    /// returns the signal.
    fn serve(&mut self, wake: &WakeListener) -> anyhow::Result<i32> {
        // Termination is the daemon's own flag: the wait set's `Interrupt` means only that a
        // wait was interrupted (SIGCONT after SIGSTOP does that), so it is no reason to stop.
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| anyhow::anyhow!("iceoryx2: creating the wait set failed: {e:?}"))?;
        let _guard = waitset
            .attach_notification(wake)
            .map_err(|e| anyhow::anyhow!("iceoryx2: attaching the wake listener failed: {e:?}"))?;
        let mut pending = false;
        loop {
            if let Some(signal) = self.termination.requested() {
                return Ok(signal);
            }
            // Requests left over by the bounded serving pass: look again without waiting.
            let timeout = if pending { Duration::ZERO } else { CYCLE };
            waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
                .map_err(|e| anyhow::anyhow!("iceoryx2: waiting for requests failed: {e:?}"))?;
            // Consume the notifications first: a request sent before its notification is then
            // always seen by the serving pass below.
            let _ = wake.try_wait(|_| {});
            pending = self.tick();
            if !self.rt.is_running() {
                anyhow::bail!("the real-time thread ended unexpectedly");
            }
        }
    }

    /// One pass: requests, planner results, events, housekeeping. Public for in-process tests.
    /// Returns whether requests may still be waiting (a serving bound was reached).
    pub fn tick(&mut self) -> bool {
        let more_skills = self.serve_skills();
        let more_commands = self.serve_commands();
        self.finish_planned();
        self.forward_events();
        self.rt.reclaim();
        self.drain_telemetry();
        self.warnings.flush();
        if self.last_cleanup.elapsed() > CLEANUP_PERIOD {
            // Clients that died (kill -9) leave ports behind; free their slots.
            match services::scan_nodes(
                &self.cfg.instance.domain,
                &self.cfg.instance.name,
                Duration::ZERO,
            ) {
                Ok(c) if c.cleaned > 0 => tracing::info!(
                    cleaned = c.cleaned,
                    "removed stale resources of dead clients"
                ),
                Ok(_) => {}
                Err(e) => {
                    if self.warnings.allow() {
                        tracing::warn!("looking for dead clients failed: {e}");
                    }
                }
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
                    if self.warnings.allow() {
                        tracing::warn!("skills receive failed: {e:?}");
                    }
                    return false;
                }
            };
            let ack = self.handle_skill(req.payload());
            if req.send_copy(ack).is_err() && self.warnings.allow() {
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
                    if self.warnings.allow() {
                        tracing::warn!("commands receive failed: {e:?}");
                    }
                    return false;
                }
            };
            let msg: CommandRequest = *req.payload();
            match self.handle_command(&msg) {
                Answer::Now(resp) => self.answer(&req, resp),
                Answer::Later(ticket, later) => {
                    self.waiting.insert(
                        ticket,
                        Waiting {
                            request: req,
                            resp: later.resp,
                            skill: later.skill,
                            run_id: later.run_id,
                            stops: later.stops,
                        },
                    );
                }
            }
        }
        true
    }

    fn answer(
        &mut self,
        req: &ActiveRequest<Ipc, CommandRequest, (), CommandResponse, ()>,
        resp: CommandResponse,
    ) {
        if req.send_copy(resp).is_err() && self.warnings.allow() {
            tracing::warn!("could not answer a command (client gone)");
        }
    }

    /// Stops and e-stops so far (one after a motion's request cancels the motion).
    fn stop_count(&self) -> (u64, u64) {
        (self.stops, self.rt.estop.line().requested())
    }

    /// Hands `work` to the planner; refuses when its queue is full.
    fn submit(&mut self, work: Work) -> Result<u64, Refusal> {
        let ticket = self.next_ticket;
        match self.planner.submit(Job { ticket, work }) {
            Ok(()) => {
                self.next_ticket += 1;
                Ok(ticket)
            }
            Err(_) => Err(Refusal::new(
                RejectCode::Busy,
                format!(
                    "the planner is busy ({QUEUE_CAPACITY} IK queries and feasibility checks are waiting); retry in a moment"
                ),
            )),
        }
    }

    /// Answers the requests whose planning finished.
    fn finish_planned(&mut self) {
        while let Some(Done { ticket, outcome }) = self.planner.try_done() {
            let Some(w) = self.waiting.remove(&ticket) else {
                continue;
            };
            let mut resp = w.resp;
            let result = match outcome {
                Outcome::Run(planned) => self.finish_run(&w, planned, &mut resp),
                Outcome::Move(planned) => self.finish_move(&w, planned, &mut resp),
                Outcome::Ik(result, refusal) => {
                    resp.ik = result;
                    refusal.map_or(Ok(()), Err)
                }
            };
            if self.motion_planning == Some(w.run_id) {
                self.motion_planning = None;
            }
            let resp = match result {
                Ok(()) => resp,
                Err(refusal) => self.refused(resp, &refusal),
            };
            self.answer(&w.request, resp);
        }
    }

    /// Refuses every request still waiting for the planner (at shutdown).
    fn refuse_waiting(&mut self, why: &str) {
        for (_, w) in std::mem::take(&mut self.waiting) {
            let resp = wire::reject(w.resp, &Refusal::new(RejectCode::Busy, why));
            self.answer(&w.request, resp);
        }
    }

    /// Why a motion planned while a stop came in is not started.
    fn cancelled_by_stop(&self, w: &Waiting) -> Option<Refusal> {
        (self.stop_count() != w.stops).then(|| {
            Refusal::new(
                RejectCode::Busy,
                "a stop or e-stop arrived while the motion was being checked; it was not started",
            )
        })
    }

    /// A refusal's log line (rate-limited) and its wire answer.
    fn refused(&mut self, resp: CommandResponse, refusal: &Refusal) -> CommandResponse {
        if self.warnings.allow() {
            tracing::warn!(
                kind = resp.kind,
                "command refused: {}",
                untrusted(&refusal.why)
            );
        }
        wire::reject(resp, refusal)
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
                tracing::info!(skill = %untrusted(&msg.name.to_string_lossy()), replaced, "skill stored");
                let ev = EventMsg::new(0, EventKind::SkillStored, 0, name, &summary);
                self.svc.publish_event(ev);
                SkillAck::accept(seq, name, replaced, self.store.len(), &summary)
            }
            Err(refusal) => {
                if self.warnings.allow() {
                    tracing::warn!(
                        skill = %untrusted(&msg.name.to_string_lossy()),
                        "skill rejected: {}",
                        untrusted(&refusal.why)
                    );
                }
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

    /// Handles one command request (validated here; never panics on bad input): answered now,
    /// or handed to the planner and answered when it is done.
    fn handle_command(&mut self, msg: &CommandRequest) -> Answer {
        let resp = CommandResponse::for_request(msg.header.seq, msg.kind);
        let kind = match msg.validate() {
            Ok(k) => k,
            Err(e) => {
                return Answer::Now(self.refused(resp, &e.into()));
            }
        };
        let mut resp = resp;
        resp.accepted = 1;
        match self.command(kind, msg, &mut resp) {
            Ok(None) => Answer::Now(resp),
            Ok(Some((ticket, skill, run_id))) => Answer::Later(
                ticket,
                Later {
                    resp,
                    skill,
                    run_id,
                    stops: self.stop_count(),
                },
            ),
            Err(refusal) => Answer::Now(self.refused(resp, &refusal)),
        }
    }

    /// Carries out a validated command, filling `resp`; for work handed to the planner, the
    /// ticket, the skill and the motion's id.
    fn command(
        &mut self,
        kind: CommandKind,
        msg: &CommandRequest,
        resp: &mut CommandResponse,
    ) -> Result<Option<(u64, Name, u64)>, Refusal> {
        match kind {
            CommandKind::Run => {
                let (ticket, run_id) = self.start_run(msg).inspect_err(|r| {
                    self.svc
                        .publish_event(wire::rejected_event(0, msg.run.skill, r))
                })?;
                return Ok(Some((ticket, msg.run.skill, run_id)));
            }
            CommandKind::Move => {
                let (ticket, run_id) = self.start_move(msg)?;
                return Ok(Some((ticket, Name::truncated(LINEAR_MOVE_NAME), run_id)));
            }
            CommandKind::Gripper => {
                let width_m = msg.gripper_width_m;
                self.planner.check_gripper(width_m)?;
                self.send(RtCommand::Gripper { width_m })?;
                resp.detail = Text::truncated(&format!("gripper to {width_m:.4} m"));
            }
            CommandKind::Stop => {
                self.send(RtCommand::Stop)?;
                self.stops += 1;
                resp.run_id = self.rt.stats.snapshot().run_id;
            }
            CommandKind::EStop => {
                // Straight to the loop on the e-stop line, ahead of anything queued.
                self.rt.request_estop();
                resp.run_id = self.rt.stats.snapshot().run_id;
            }
            CommandKind::Status | CommandKind::Skills | CommandKind::Window => {
                self.fill_status(resp);
            }
            CommandKind::Forget => {
                // validate() checked that the name is UTF-8.
                let name = msg.forget_skill.to_string_lossy();
                self.check_unused(&name)?;
                self.store.remove(&name)?;
                tracing::info!(skill = %untrusted(&name), "skill forgotten");
                self.fill_status(resp);
                resp.detail = Text::truncated(&format!(
                    "forgot {name} ({} of {MAX_LISTED_SKILLS} skill slots in use)",
                    self.store.len()
                ));
            }
            CommandKind::ResetWindow => {
                self.send(RtCommand::ResetWindow)?;
                self.window = Window::starting_at(self.rt.stats.snapshot());
            }
            CommandKind::Ik => {
                let ticket = self.submit(Work::Ik {
                    params: msg.ik,
                    last: self.last_sample,
                })?;
                return Ok(Some((ticket, Name::empty(), 0)));
            }
            CommandKind::Ping => {}
        }
        Ok(None)
    }

    /// Fills the status and the list of stored skills of `resp`.
    fn fill_status(&self, resp: &mut CommandResponse) {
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

    /// Refuses to remove a skill a run uses: one executing it, or one being planned from it.
    fn check_unused(&self, name: &str) -> Result<(), Refusal> {
        let is_it = |skill: &Name| skill.as_str() == Ok(name);
        let planned = self
            .waiting
            .values()
            .find(|w| w.resp.kind == CommandKind::Run as u32 && is_it(&w.skill));
        let running = self.run_skills.iter().find(|(_, skill)| is_it(skill));
        let why = if let Some((run_id, _)) = running {
            format!("skill {name:?} is running (run {run_id}); wait for it to finish or `mimic stop`, then forget it")
        } else if let Some(w) = planned {
            format!(
                "skill {name:?} is being planned for run {}; wait for the run to finish or `mimic stop`, then forget it",
                w.run_id
            )
        } else {
            return Ok(());
        };
        Err(Refusal::new(RejectCode::Busy, why))
    }

    /// Hands a command to the RT thread.
    fn send(&self, cmd: RtCommand) -> Result<(), Refusal> {
        self.rt.send(cmd).map_err(|_| Refusal::queue_full())
    }

    /// Refuses a motion while another one runs, is being planned, or the arm is braking.
    fn check_idle(&self) -> Result<(), Refusal> {
        let s = self.rt.stats.snapshot();
        let why = if let Some(run_id) = self.motion_planning {
            format!(
                "the arm is busy: motion {run_id} is being checked; wait for it or `mimic stop`"
            )
        } else if let Some(run_id) = self.active_run {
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
        self.active_run = Some(run_id);
        self.run_skills.insert(run_id, skill);
        Ok(())
    }

    /// A new motion's id; the motion counts as being planned from now on.
    fn reserve_motion(&mut self) -> u64 {
        let run_id = self.next_run_id;
        self.next_run_id += 1;
        self.motion_planning = Some(run_id);
        run_id
    }

    /// Checks a run request and hands its planning (conditioning, the dry run) to the planner;
    /// returns the ticket and the run's id. [`Supervisor::finish_run`] starts it.
    fn start_run(&mut self, msg: &CommandRequest) -> Result<(u64, u64), Refusal> {
        let skill_name = msg.run.skill;
        let name = skill_name
            .as_str()
            .map_err(|e| Refusal::new(RejectCode::BadName, e.to_string()))?;
        let skill = self.store.lookup(name)?.clone();
        self.check_idle()?;
        let run_id = self.next_run_id;
        let ticket = self.submit(Work::Run {
            run_id,
            skill,
            params: Box::new(msg.run),
            last: self.last_sample,
        })?;
        self.reserve_motion();
        Ok((ticket, run_id))
    }

    /// Starts a planned run, unless a stop came in or another motion started meanwhile.
    fn finish_run(
        &mut self,
        w: &Waiting,
        planned: Result<PlannedRun, Refusal>,
        resp: &mut CommandResponse,
    ) -> Result<(), Refusal> {
        let run_id = w.run_id;
        let started = planned.and_then(|run| {
            if let Some(r) = self.cancelled_by_stop(w) {
                return Err(r);
            }
            self.motion_planning = None;
            self.check_idle()?;
            let (duration_s, detail) = (run.duration_s, run.detail);
            self.dispatch(RtCommand::Run(run.plan), run_id, w.skill)?;
            Ok((duration_s, detail))
        });
        let (duration_s, detail) =
            started.inspect_err(|r| self.svc.publish_event(wire::rejected_event(0, w.skill, r)))?;
        tracing::info!(run_id, skill = %untrusted(&w.skill.to_string_lossy()), duration_s, "run accepted");
        let ev = EventMsg::new(0, EventKind::Accepted, run_id, w.skill, &detail);
        self.svc.publish_event(ev);
        resp.run_id = run_id;
        resp.duration_s = duration_s;
        resp.detail = Text::truncated(&detail);
        Ok(())
    }

    /// Checks a move request and hands its planning to the planner; returns the ticket and the
    /// move's id. [`Supervisor::finish_move`] starts it.
    fn start_move(&mut self, msg: &CommandRequest) -> Result<(u64, u64), Refusal> {
        self.check_idle()?;
        let run_id = self.next_run_id;
        let ticket = self.submit(Work::Move {
            run_id,
            params: msg.motion,
            last: self.last_sample,
        })?;
        self.reserve_motion();
        Ok((ticket, run_id))
    }

    /// Starts a planned move, unless a stop came in or another motion started meanwhile.
    fn finish_move(
        &mut self,
        w: &Waiting,
        planned: Result<Box<crate::plan::LinearPlan>, Refusal>,
        resp: &mut CommandResponse,
    ) -> Result<(), Refusal> {
        let plan = planned?;
        if let Some(r) = self.cancelled_by_stop(w) {
            return Err(r);
        }
        self.motion_planning = None;
        self.check_idle()?;
        let run_id = w.run_id;
        let duration_s = plan.duration_s;
        self.dispatch(RtCommand::Linear(plan), run_id, w.skill)?;
        self.svc.publish_event(EventMsg::new(
            0,
            EventKind::Accepted,
            run_id,
            w.skill,
            "linear move",
        ));
        resp.run_id = run_id;
        resp.duration_s = duration_s;
        resp.detail = Text::truncated(&format!("moving in a straight line for {duration_s:.2} s"));
        Ok(())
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

/// How a command request is answered.
enum Answer {
    /// Now, with this.
    Now(CommandResponse),
    /// When the planner's job with this ticket is done.
    Later(u64, Later),
}

/// What a request handed to the planner keeps for its answer.
struct Later {
    resp: CommandResponse,
    skill: Name,
    run_id: u64,
    stops: (u64, u64),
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
