//! The supervisor's books of motions: a run or move request is checked against the arm's state
//! (one motion at a time), handed to the planner thread, and started when its plan comes back,
//! unless a stop arrived meanwhile; every run keeps the name of its skill until it ends.

use mimic_shm_schema::{
    CommandKind, CommandRequest, CommandResponse, EventKind, EventMsg, ExecState, Name, RejectCode,
    Text,
};

use crate::feasibility::Course;
use crate::plan::LinearPlan;
use crate::protocol::RtCommand;
use crate::supervisor::changes::ActiveCourse;
use crate::supervisor::log::untrusted;
use crate::supervisor::planning::PlannedRun;
use crate::supervisor::refusal::Refusal;
use crate::supervisor::worker::{Done, Job, Outcome, Work, QUEUE_CAPACITY};
use crate::supervisor::{wire, Supervisor, Waiting};

impl Supervisor {
    /// Stops and e-stops so far (one after a motion's request cancels the motion).
    pub(super) fn stop_count(&self) -> (u64, u64) {
        (self.stops, self.rt.estop.line().requested())
    }
    /// Hands `work` to the planner; refuses when its queue is full.
    pub(super) fn submit(&mut self, work: Work) -> Result<u64, Refusal> {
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
    pub(super) fn finish_planned(&mut self) {
        while let Some(Done { ticket, outcome }) = self.planner.try_done() {
            let Some(w) = self.waiting.remove(&ticket) else {
                continue;
            };
            let mut resp = w.resp;
            let result = match outcome {
                Outcome::Run(planned) => self.finish_run(&w, planned, &mut resp),
                Outcome::Move(planned) => self.finish_move(&w, planned, &mut resp),
                Outcome::Change(planned) => self.finish_change(ticket, &w, planned, &mut resp),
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
    pub(super) fn refuse_waiting(&mut self, why: &str) {
        for (_, w) in std::mem::take(&mut self.waiting) {
            let resp = wire::reject(w.resp, &Refusal::new(RejectCode::Busy, why));
            self.answer(&w.request, resp);
        }
    }
    /// Why a motion planned while a stop came in is not started.
    pub(super) fn cancelled_by_stop(&self, w: &Waiting) -> Option<Refusal> {
        (self.stop_count() != w.stops).then(|| {
            Refusal::new(
                RejectCode::Busy,
                "a stop or e-stop arrived while the motion was being checked; it was not started",
            )
        })
    }
    /// Refuses to remove a skill a run uses: one executing it, or one being planned from it.
    pub(super) fn check_unused(&self, name: &str) -> Result<(), Refusal> {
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
    /// Refuses a motion while another one runs, is being planned, or the arm is braking.
    pub(super) fn check_idle(&self) -> Result<(), Refusal> {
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
    pub(super) fn dispatch(
        &mut self,
        cmd: RtCommand,
        run_id: u64,
        skill: Name,
    ) -> Result<(), Refusal> {
        self.send(cmd)?;
        self.active_run = Some(run_id);
        self.run_skills.insert(run_id, skill);
        Ok(())
    }
    /// A new motion's id; the motion counts as being planned from now on.
    pub(super) fn reserve_motion(&mut self) -> u64 {
        let run_id = self.next_run_id;
        self.next_run_id += 1;
        self.motion_planning = Some(run_id);
        run_id
    }
    /// Checks a run request and hands its planning (conditioning, the dry run) to the planner;
    /// returns the ticket and the run's id. [`Supervisor::finish_run`] starts it.
    pub(super) fn start_run(&mut self, msg: &CommandRequest) -> Result<(u64, u64), Refusal> {
        let skill_name = msg.run.skill;
        let name = skill_name
            .as_str()
            .map_err(|e| Refusal::new(RejectCode::BadName, e.to_string()))?;
        let skill = self.store.lookup(name)?.clone();
        self.check_idle()?;
        let run_id = self.next_run_id;
        let ticket = self.submit(Work::Run {
            run_id,
            skill: skill.clone(),
            params: Box::new(msg.run),
            last: self.last_sample,
        })?;
        self.planning_run = Some((run_id, skill, Box::new(msg.run)));
        self.reserve_motion();
        Ok((ticket, run_id))
    }
    /// Starts a planned run, unless a stop came in or another motion started meanwhile.
    pub(super) fn finish_run(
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
            let course = Course::new((*run.plan).clone());
            self.dispatch(RtCommand::Run(run.plan), run_id, w.skill)?;
            if let Some((id, skill, book)) = self.planning_run.take() {
                if id == run_id {
                    self.course = Some(ActiveCourse {
                        course,
                        skill,
                        book,
                        books_before: Vec::new(),
                    });
                }
            }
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
    pub(super) fn start_move(&mut self, msg: &CommandRequest) -> Result<(u64, u64), Refusal> {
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
    pub(super) fn finish_move(
        &mut self,
        w: &Waiting,
        planned: Result<Box<LinearPlan>, Refusal>,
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
    pub(super) fn end_run(&mut self, run_id: u64) {
        if self.active_run == Some(run_id) {
            self.active_run = None;
        }
        if self
            .course
            .as_ref()
            .is_some_and(|a| a.course.run_id() == run_id)
        {
            self.course = None;
        }
        self.run_skills.remove(&run_id);
    }
    pub(super) fn skill_of(&self, run_id: u64) -> Name {
        self.run_skills.get(&run_id).copied().unwrap_or_default()
    }
}
