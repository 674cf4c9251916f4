//! The books of a running skill's changes (`retarget`, `speed`): the course the run follows (the
//! plan it started with and every change sent since), the run's via points and goal, the one
//! change being checked, and which run tick a change is to apply at.
//!
//! # At which tick a change applies
//! A change applies at a run tick N (telemetry `run_tick`) or not at all. The request names N
//! (`--at-tick`), or the daemon chooses the earliest tick its check can make: where the run is now
//! plus what the loop will run while the planner works (twice the last check's time at the
//! loop's measured tick rate). The planner conditions the skill on where the run's reference is at
//! N (replayed from the course, not measured), so the new plan depends only on the course, the
//! request and N; the loop switches at N and the run's hash records (N, the request). The same
//! requests at the same ticks therefore give the same telemetry, with either clock. A change whose
//! tick the run has passed when its check is done is refused ("late"), and one that reaches the
//! loop too late is refused there (an event) and forgotten from the course and the book of via
//! points and goal.

use std::sync::Arc;
use std::time::{Duration, Instant};

use mimic_shm_schema::{
    CommandKind, CommandRequest, CommandResponse, EventKind, EventMsg, ExecState, RejectCode,
    RunParams, Text,
};

use crate::feasibility::Course;
use crate::protocol::RtCommand;
use crate::supervisor::planning::{ChangeRequest, PlannedChange};
use crate::supervisor::refusal::Refusal;
use crate::supervisor::store::StoredSkill;
use crate::supervisor::worker::Work;
use crate::supervisor::{Supervisor, Waiting};

/// Ticks a chosen tick keeps ahead of where the run is seen when the check is done: the
/// telemetry the supervisor sees lags the loop by a few ticks, and the command needs one.
const DISPATCH_MARGIN_TICKS: u64 = 20;

/// The planner's time for a change assumed before one was measured.
const FIRST_CHECK_ESTIMATE: Duration = Duration::from_millis(50);

/// How often the loop's tick rate is measured.
const RATE_PERIOD: Duration = Duration::from_millis(100);

/// The running skill as the books keep it.
#[derive(Debug)]
pub(super) struct ActiveCourse {
    /// The course so far.
    pub(super) course: Course,
    /// The run's skill.
    pub(super) skill: Arc<StoredSkill>,
    /// The run's via points, goal and offset as changed so far.
    pub(super) book: Box<RunParams>,
    /// The book before each change of the course (index = revision − 1), so a change the loop
    /// refuses takes its via points and goal back out of the book too.
    pub(super) books_before: Vec<RunParams>,
}

/// The loop's tick rate, measured over [`RATE_PERIOD`]s, and an estimate of the planner's time
/// for a change.
#[derive(Debug)]
pub(super) struct Pace {
    at: Instant,
    ticks: u64,
    ticks_per_s: f64,
    check: Duration,
}

impl Pace {
    pub(super) fn new(ticks: u64) -> Pace {
        Pace {
            at: Instant::now(),
            ticks,
            ticks_per_s: 1000.0,
            check: FIRST_CHECK_ESTIMATE,
        }
    }

    /// Notes the loop's tick count now.
    pub(super) fn note(&mut self, ticks: u64) {
        let dt = self.at.elapsed();
        if dt >= RATE_PERIOD {
            self.ticks_per_s = (ticks.saturating_sub(self.ticks)) as f64 / dt.as_secs_f64();
            self.ticks_per_s = self.ticks_per_s.max(1000.0);
            self.at = Instant::now();
            self.ticks = ticks;
        }
    }

    /// Notes how long the planner took for a change: the estimate follows a longer check at
    /// once and a shorter one slowly (checks vary with the load of the machine).
    fn note_check(&mut self, took: Duration) {
        self.check = took.max(self.check.mul_f64(0.8));
    }

    /// Ticks the loop runs while the planner checks a change (twice the check time estimate).
    fn lead_ticks(&self) -> u64 {
        (2.0 * self.check.as_secs_f64() * self.ticks_per_s).ceil() as u64 + DISPATCH_MARGIN_TICKS
    }
}

/// What a change's request keeps for its answer.
#[derive(Debug)]
pub(super) struct ChangeWait {
    /// Whether the request named its tick.
    explicit_tick: bool,
    /// When the planner got it.
    submitted: Instant,
}

impl Supervisor {
    /// The run tick the running skill is at now (0 before its executing phase), as the latest
    /// telemetry shows it, moved on by the ticks the loop executed since.
    fn run_tick_now(&self, run_id: u64) -> u64 {
        let Some(s) = &self.last_sample else { return 0 };
        if s.run_id != run_id || s.state != ExecState::Executing.code() {
            return 0;
        }
        let ticks = self.rt.stats.snapshot().ticks_executed;
        s.run_tick + ticks.saturating_sub(s.tick + 1)
    }

    /// Checks a retarget or speed request against the books and hands its planning to the
    /// planner; returns the ticket and the run's id.
    pub(super) fn start_change(
        &mut self,
        kind: CommandKind,
        msg: &CommandRequest,
    ) -> Result<(u64, u64), Refusal> {
        let Some(active) = &self.course else {
            return Err(Refusal::new(
                RejectCode::Busy,
                "no skill is running: retarget and speed change a run while it moves (mimic run first)",
            ));
        };
        let run_id = active.course.run_id();
        if msg.adapt.run_id != 0 && msg.adapt.run_id != run_id {
            return Err(Refusal::new(
                RejectCode::Busy,
                format!(
                    "run {} is not running (run {run_id} is); name it or give 0 for the running one",
                    msg.adapt.run_id
                ),
            ));
        }
        if let Some(busy) = self.change_planning {
            return Err(Refusal::new(
                RejectCode::Busy,
                format!(
                    "a change of run {busy} is being checked; send the next when it is answered"
                ),
            ));
        }
        let request = match kind {
            CommandKind::Speed => ChangeRequest::Speed(msg.adapt.speed),
            _ => ChangeRequest::Retarget(Box::new(msg.run)),
        };
        let dt = self.planner_dt;
        let explicit_tick = msg.adapt.at_tick != 0;
        let at_tick = if explicit_tick {
            msg.adapt.at_tick
        } else {
            (self.run_tick_now(run_id) + self.pace.lead_ticks())
                .max(active.course.first_free_tick(dt))
        };
        let work = Work::Change {
            course: Box::new(active.course.clone()),
            skill: active.skill.clone(),
            book: active.book.clone(),
            request: Box::new(request),
            at_tick,
        };
        let ticket = self.submit(work)?;
        self.change_planning = Some(run_id);
        self.change_waits.insert(
            ticket,
            ChangeWait {
                explicit_tick,
                submitted: Instant::now(),
            },
        );
        Ok((ticket, run_id))
    }

    /// Sends a checked change to the loop, unless the run ended or passed its tick meanwhile.
    pub(super) fn finish_change(
        &mut self,
        ticket: u64,
        w: &Waiting,
        planned: Result<PlannedChange, Refusal>,
        resp: &mut CommandResponse,
    ) -> Result<(), Refusal> {
        self.change_planning = None;
        let wait = self.change_waits.remove(&ticket);
        if let Some(wait) = &wait {
            self.pace.note_check(wait.submitted.elapsed());
        }
        let planned = planned?;
        let at_tick = planned.change.at_tick();
        let Some(active) = self
            .course
            .as_mut()
            .filter(|a| a.course.run_id() == w.run_id)
        else {
            return Err(Refusal::new(
                RejectCode::Busy,
                format!("run {} ended while the change was being checked", w.run_id),
            ));
        };
        if active.course.revision() + 1 != planned.change.revision() {
            return Err(Refusal::new(
                RejectCode::Busy,
                "another change of the run was sent meanwhile; retry",
            ));
        }
        let now = self.run_tick_now(w.run_id);
        if now + DISPATCH_MARGIN_TICKS >= at_tick {
            let hint = if wait.is_some_and(|w| w.explicit_tick) {
                format!("ask for a tick after {}", now + DISPATCH_MARGIN_TICKS)
            } else {
                "retry".to_string()
            };
            return Err(Refusal::new(
                RejectCode::Busy,
                format!(
                    "late: the run was at tick {now} when the change for tick {at_tick} was checked; {hint}"
                ),
            ));
        }
        let Some(active) = self.course.as_mut() else {
            return Err(Refusal::queue_full());
        };
        active.course.record(&planned.change);
        let kept = std::mem::replace(&mut active.book, planned.book);
        if let Err(cmd) = self.rt.send(RtCommand::Change(planned.change)) {
            if let Some(active) = self.course.as_mut() {
                active.course.truncate(active.course.revision());
                active.book = kept;
            }
            drop(cmd);
            return Err(Refusal::queue_full());
        }
        if let Some(active) = self.course.as_mut() {
            active.books_before.push(*kept);
        }
        tracing::info!(run_id = w.run_id, at_tick, "{}", planned.detail);
        self.svc.publish_event(EventMsg::new(
            0,
            EventKind::Accepted,
            w.run_id,
            w.skill,
            &planned.detail,
        ));
        resp.run_id = w.run_id;
        resp.at_tick = at_tick;
        resp.detail = Text::truncated(&planned.detail);
        Ok(())
    }

    /// The loop refused change `revision` of run `run_id` (late, or out of order): the course
    /// forgets it and every change after it.
    pub(super) fn change_refused(&mut self, run_id: u64) {
        if let Some(active) = self.course.as_mut().filter(|a| a.course.run_id() == run_id) {
            // The loop refuses a change with all after it: none of those sent is followed.
            let applied = self.last_sample.map_or(0, |s| s.plan_revision);
            active.course.truncate(applied + 1);
            if let Some(book) = active.books_before.get(applied as usize) {
                *active.book = *book;
                active.books_before.truncate(applied as usize);
            }
        }
    }
}
