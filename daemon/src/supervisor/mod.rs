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
//! Turning requests into plans is [`planning`]'s job, status answers [`status`]'s, the wire
//! messages [`wire`]'s, what reaches the log about clients [`log`]'s; the books of motions (run
//! ids, the active motion, the skill of each run, the requests waiting for the planner) are kept
//! in `motions`, the loop's events are passed on in `events`; this module serves.

mod changes;
pub mod condition;
mod events;
pub mod log;
mod motions;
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
    CommandKind, CommandRequest, CommandResponse, EventKind, EventMsg, Name, SkillAck,
    SkillMessage, TelemetryMsg, Text, MAX_LISTED_SKILLS, PACKED_COV_LEN,
};

use crate::feasibility::FeasibilityOptions;
use crate::protocol::{RtCommand, LINEAR_MOVE_NAME};
use crate::rt::{Clock, RtHandle};
use crate::supervisor::log::{untrusted, WarnLimiter};
use crate::supervisor::refusal::Refusal;
use crate::supervisor::services::{Instance, Ipc, Services, WakeListener};
use crate::supervisor::signals::Termination;
use crate::supervisor::status::{fill_status, StatusInputs, Window};
use crate::supervisor::store::{SkillStore, StoredSkill};
use crate::supervisor::worker::{Work, Worker};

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
    /// The run being planned: its id, skill and request (its course starts from them).
    planning_run: Option<(u64, Arc<StoredSkill>, Box<mimic_shm_schema::RunParams>)>,
    /// The running skill's course, for its changes.
    course: Option<changes::ActiveCourse>,
    /// The run whose change is being checked.
    change_planning: Option<u64>,
    /// Changes waiting for the planner, by ticket.
    change_waits: HashMap<u64, changes::ChangeWait>,
    /// The loop's tick rate and the planner's time for a change.
    pace: changes::Pace,
    /// The model's timestep, s.
    planner_dt: f64,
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
        let pace = changes::Pace::new(rt.stats.snapshot().ticks_executed);
        let planner_dt = planner.dt();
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
            planning_run: None,
            course: None,
            change_planning: None,
            change_waits: HashMap::new(),
            pace,
            planner_dt,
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
        if let Some(s) = &self.last_sample {
            self.pace.note(s.tick);
        }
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
            CommandKind::Retarget | CommandKind::Speed => {
                let (ticket, run_id) = self.start_change(kind, msg)?;
                return Ok(Some((ticket, Name::empty(), run_id)));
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

    /// Hands a command to the RT thread.
    fn send(&self, cmd: RtCommand) -> Result<(), Refusal> {
        self.rt.send(cmd).map_err(|_| Refusal::queue_full())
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
