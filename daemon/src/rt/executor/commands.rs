//! How commands change the executor's state: runs and lines start (or are refused), the
//! gripper moves, stops and faults brake.

use mimic_shm_schema::Name;

use super::states::{Motion, Progress};
use super::Executor;
use crate::feasibility::{CheckedChange, CheckedPlan};
use crate::plan::LinearPlan;
use crate::protocol::{
    FaultReason, Outbox, RejectReason, Retired, RtEvent, TickInfo, LINEAR_MOVE_NAME,
};

impl Executor {
    pub(super) fn busy(&self) -> bool {
        !matches!(self.motion, Motion::Idle | Motion::Holding)
    }

    /// Why a new motion is refused, if it is: one is in progress, or it is not `valid`.
    fn refusal(&self, valid: impl FnOnce(&Self) -> bool) -> Option<RejectReason> {
        if self.busy() {
            Some(RejectReason::Busy)
        } else if !valid(self) {
            Some(RejectReason::InvalidPlan)
        } else {
            None
        }
    }

    /// The loop's last line of defence behind the feasibility check: a structurally valid plan
    /// whose start is finite and inside the joint limits.
    fn executable(&self, plan: &CheckedPlan) -> bool {
        let q = plan.q_start();
        plan.plan().validate().is_ok()
            && q.iter().all(|v| v.is_finite())
            && self.limits.first_position_violation(q, 0.0).is_none()
    }

    pub(super) fn start_run(
        &mut self,
        plan: Box<CheckedPlan>,
        info: &TickInfo,
        out: &mut Outbox<'_>,
    ) {
        if let Some(reason) = self.refusal(|e| e.executable(&plan)) {
            out.emit(RtEvent::Rejected {
                run_id: plan.run_id(),
                reason,
            });
            out.retire(Retired::Plan(plan));
            return;
        }
        self.run_id = plan.run_id();
        // The approach starts where the command is (`target` is its FK outside tracked motions).
        let from = self.target.0;
        self.start_in_workspace(&from);
        self.ruckig.start_move(
            &self.cmd.q,
            &self.cmd.qd,
            &self.cmd.qdd,
            &plan.approach().waypoints()[0],
            &self.limits,
            self.cfg.approach_scale,
        );
        self.enter(
            Motion::Approaching {
                plan,
                started_tick: info.tick,
                leg: 0,
            },
            out,
        );
        out.emit(RtEvent::Started {
            run_id: self.run_id,
            tick: info.tick,
        });
    }

    pub(super) fn start_linear(
        &mut self,
        plan: Box<LinearPlan>,
        info: &TickInfo,
        out: &mut Outbox<'_>,
    ) {
        if let Some(reason) = self.refusal(|_| plan.validate().is_ok()) {
            out.emit(RtEvent::Rejected {
                run_id: plan.run_id,
                reason,
            });
            out.retire(Retired::Linear(plan));
            return;
        }
        self.run_id = plan.run_id;
        self.recorder.begin(
            Name::truncated(LINEAR_MOVE_NAME),
            true,
            0.0,
            0.0,
            info.overruns,
        );
        let progress = Progress::new(plan.duration_s, self.dt);
        // Outside tracked motions `target` is the FK of the command: the line starts there.
        let from = self.target;
        self.start_in_workspace(&from.0);
        self.enter(
            Motion::Linear {
                plan,
                from,
                progress,
            },
            out,
        );
        out.emit(RtEvent::Started {
            run_id: self.run_id,
            tick: info.tick,
        });
    }

    /// A change of the running skill: kept until its tick when it names the run approaching or
    /// executing and follows the last change accepted; refused otherwise.
    pub(super) fn accept_change(&mut self, change: Box<CheckedChange>, out: &mut Outbox<'_>) {
        let revision_now = match &self.motion {
            Motion::Executing { reference, .. } => reference.revision(),
            _ => 0,
        };
        let refused = if !self.runs_skill() || change.run_id() != self.run_id {
            Err((change, RejectReason::ChangeNotRunning))
        } else {
            let expected = revision_now + self.changes.len() as u32 + 1;
            self.changes.accept(change, expected)
        };
        if let Err((change, reason)) = refused {
            out.emit(RtEvent::Rejected {
                run_id: change.run_id(),
                reason,
            });
            out.retire(Retired::Change(change));
        }
    }

    pub(super) fn command_gripper(&mut self, width_m: f64, out: &mut Outbox<'_>) {
        let (lo, hi) = self.arm.gripper_width_range();
        if width_m.is_finite() && (lo..=hi).contains(&width_m) {
            self.cmd.gripper_width = width_m;
            out.emit(RtEvent::GripperCommanded { width_m });
        } else {
            out.emit(RtEvent::Rejected {
                run_id: 0,
                reason: RejectReason::InvalidGripperWidth,
            });
        }
    }

    /// A `Stop` (smooth) or `EStop` (fastest): brake to rest, abandoning the motion.
    pub(super) fn stop(&mut self, estop: bool, out: &mut Outbox<'_>) {
        match self.motion {
            Motion::Idle | Motion::Holding | Motion::Terminated => out.emit(RtEvent::Stopped {
                run_id: self.run_id,
                estop,
            }),
            // Already braking at least as hard.
            Motion::Stopping | Motion::EStopping { .. } if !estop => {}
            _ => {
                let after_fault = matches!(self.motion, Motion::EStopping { after_fault: true });
                if estop {
                    self.begin_stop(self.cfg.estop_scale);
                    self.enter(Motion::EStopping { after_fault }, out);
                } else {
                    self.begin_stop(self.cfg.stop_scale);
                    self.enter(Motion::Stopping, out);
                }
            }
        }
    }

    fn begin_stop(&mut self, scale: f64) {
        self.ruckig.start_stop(
            &self.cmd.q,
            &self.cmd.qd,
            &self.cmd.qdd,
            &self.limits,
            scale,
        );
    }

    /// Reports `reason` and brakes as hard as allowed.
    pub(super) fn fault(&mut self, reason: FaultReason, out: &mut Outbox<'_>) {
        out.emit(RtEvent::Faulted {
            run_id: self.run_id,
            reason,
        });
        self.begin_stop(self.cfg.estop_scale);
        self.enter(Motion::EStopping { after_fault: true }, out);
    }

    /// Reports `reason` and holds the command where it is (no motion can be computed).
    pub(super) fn hold_after_fault(&mut self, reason: FaultReason, out: &mut Outbox<'_>) {
        self.cmd.rest();
        self.enter(Motion::Holding, out);
        out.emit(RtEvent::Faulted {
            run_id: self.run_id,
            reason,
        });
    }
}
