//! The executor's states, each with the data it needs, and the per-tick function of each:
//! Ruckig motions (approach, stops), settling into the canonical start, tracking a ProMP or a
//! line.

use mimic_shm_schema::ExecState;
use mimic_sim::panda::{Vector7, NJ};
use mimic_sim::{forward, Data, Model};
use nalgebra::{UnitQuaternion, Vector3};

use super::Executor;
use crate::feasibility::CheckedPlan;
use crate::ik::IkStatus;
use crate::limits::step_derivatives;
use crate::plan::{self, LinearPlan, Reference};
use crate::protocol::{FaultReason, Outbox, Retired, RtEvent, TickInfo};

/// A TCP pose: position and orientation (world frame).
pub(super) type Pose = (Vector3<f64>, UnitQuaternion<f64>);

/// Progress through a tracked motion (a ProMP's executing phase or a line).
#[derive(Clone, Copy, Debug)]
pub(super) struct Progress {
    /// Ticks tracked so far.
    pub(super) tick: u64,
    /// Ticks the motion takes.
    pub(super) ticks_total: u64,
    /// Consecutive ticks with the IK residual above the fault threshold.
    pub(super) diverged: u32,
}

impl Progress {
    pub(super) fn new(duration_s: f64, dt: f64) -> Progress {
        Progress {
            tick: 0,
            ticks_total: plan::tick_count(duration_s, dt),
            diverged: 0,
        }
    }

    /// Fraction (0, 1] of the motion's time done after the next tick.
    pub(super) fn next_tau(&self) -> f64 {
        plan::progress(self.tick, self.ticks_total)
    }
}

/// How far a finger may stand beyond its commanded opening (m) before the start of a run takes
/// it for blocked by a held object (see `Executor::canonicalise`).
const FINGER_BLOCKED_M: f64 = 5e-4;

/// The state of the executor, with the data that state needs.
#[derive(Debug)]
pub(super) enum Motion {
    /// No motion commanded yet.
    Idle,
    /// Ruckig moves through the plan's approach to its start.
    Approaching {
        plan: Box<CheckedPlan>,
        /// Loop tick the run was accepted at.
        started_tick: u64,
        /// The approach waypoint being moved to.
        leg: usize,
    },
    /// Waiting for the arm to rest at the plan's start.
    Settling {
        plan: Box<CheckedPlan>,
        started_tick: u64,
        /// Consecutive ticks at rest.
        settled_ticks: u32,
        /// Ticks spent settling.
        elapsed_ticks: u32,
    },
    /// Following the ProMP (and the changes applied to it since).
    Executing {
        reference: Reference<Box<CheckedPlan>>,
        progress: Progress,
    },
    /// Following a straight line from `from`.
    Linear {
        plan: Box<LinearPlan>,
        from: Pose,
        progress: Progress,
    },
    /// Ruckig stop after a `Stop`.
    Stopping,
    /// Fastest Ruckig stop after an `EStop` or a fault (a fault already reported the end of the
    /// motion, so no `Stopped` follows).
    EStopping { after_fault: bool },
    /// At rest after a motion.
    Holding,
    /// The loop has ended.
    Terminated,
}

impl Motion {
    pub(super) fn state(&self) -> ExecState {
        match self {
            Motion::Idle => ExecState::Idle,
            Motion::Approaching { .. } => ExecState::Approaching,
            Motion::Settling { .. } => ExecState::Settling,
            Motion::Executing { .. } => ExecState::Executing,
            Motion::Linear { .. } => ExecState::Linear,
            Motion::Stopping => ExecState::Stopping,
            Motion::EStopping { .. } => ExecState::EStopping,
            Motion::Holding => ExecState::Holding,
            Motion::Terminated => ExecState::Terminated,
        }
    }

    /// Ends this motion: the box it follows (if any) goes back to the supervisor.
    pub(super) fn retire(self, out: &mut Outbox<'_>) {
        match self {
            Motion::Approaching { plan, .. } | Motion::Settling { plan, .. } => {
                out.retire(Retired::Plan(plan))
            }
            Motion::Executing { reference, .. } => {
                let (plan, blended_from) = reference.into_plans();
                out.retire(Retired::Plan(plan));
                if let Some(p) = blended_from {
                    out.retire(Retired::Plan(p));
                }
            }
            Motion::Linear { plan, .. } => out.retire(Retired::Linear(plan)),
            _ => {}
        }
    }
}

/// What the executor commands: joint positions with their velocity and acceleration, and the
/// gripper opening.
#[derive(Clone, Copy, Debug)]
pub(super) struct Command {
    pub(super) q: Vector7,
    pub(super) qd: Vector7,
    pub(super) qdd: Vector7,
    /// Opening between the fingers, m.
    pub(super) gripper_width: f64,
}

impl Command {
    /// Zero velocity and acceleration: the command holds `q`.
    pub(super) fn rest(&mut self) {
        self.qd = Vector7::zeros();
        self.qdd = Vector7::zeros();
    }

    /// Moves the command to `q` with the velocity `qd` and acceleration `qdd` that step implies
    /// ([`step_derivatives`]).
    pub(super) fn step_to(&mut self, q: Vector7, qd: Vector7, qdd: Vector7) {
        self.q = q;
        self.qd = qd;
        self.qdd = qdd;
    }
}

/// What a tick of a tracked motion produced.
#[derive(Clone, Copy, Debug)]
pub(super) enum Tracked {
    /// The tick was not tracked (not a tracked motion, or it faulted).
    No,
    /// Tracked tick `tick` at `phase`; `finished` on the motion's last tick.
    Yes {
        tick: u64,
        phase: f64,
        finished: bool,
    },
}

impl Executor {
    /// Approaching, Stopping, EStopping: one Ruckig step.
    pub(super) fn follow_ruckig(&mut self, out: &mut Outbox<'_>) {
        let s = match self.ruckig.update() {
            Ok(s) => s,
            // Ruckig refused (should not happen with finite states): hold where we are.
            Err(_) => return self.hold_after_fault(FaultReason::Motion, out),
        };
        self.cmd.q = s.q;
        self.cmd.qd = s.qd;
        self.cmd.qdd = s.qdd;
        if !s.finished {
            return;
        }
        self.cmd.rest();
        self.motion = match std::mem::replace(&mut self.motion, Motion::Idle) {
            Motion::Approaching {
                plan,
                started_tick,
                leg,
            } if leg + 1 < plan.approach().waypoints().len() => {
                // On to the next waypoint, from rest at this one.
                let next = plan.approach().waypoints()[leg + 1];
                self.ruckig.start_move(
                    &self.cmd.q,
                    &self.cmd.qd,
                    &self.cmd.qdd,
                    &next,
                    &self.limits,
                    self.cfg.approach_scale,
                );
                Motion::Approaching {
                    plan,
                    started_tick,
                    leg: leg + 1,
                }
            }
            Motion::Approaching {
                plan, started_tick, ..
            } => Motion::Settling {
                plan,
                started_tick,
                settled_ticks: 0,
                elapsed_ticks: 0,
            },
            braking => {
                if !matches!(braking, Motion::EStopping { after_fault: true }) {
                    out.emit(RtEvent::Stopped {
                        run_id: self.run_id,
                        estop: matches!(braking, Motion::EStopping { .. }),
                    });
                }
                braking.retire(out);
                Motion::Holding
            }
        };
    }

    /// Settling: hold the plan's start until the arm rests there, then start executing.
    pub(super) fn settle(
        &mut self,
        m: &Model,
        d: &mut Data,
        info: &TickInfo,
        out: &mut Outbox<'_>,
    ) {
        let Motion::Settling {
            plan,
            settled_ticks,
            elapsed_ticks,
            ..
        } = &mut self.motion
        else {
            return;
        };
        let q_start = *plan.q_start();
        self.cmd.q = q_start;
        let (q, qd) = (self.arm.q(d), self.arm.qd(d));
        let mut err: f64 = 0.0;
        let mut vel: f64 = 0.0;
        for i in 0..NJ {
            err = err.max((q[i] - q_start[i]).abs());
            vel = vel.max(qd[i].abs());
        }
        *elapsed_ticks += 1;
        if err <= self.cfg.settle_tol_rad && vel <= self.cfg.settle_vel_tol {
            *settled_ticks += 1;
        } else {
            *settled_ticks = 0;
        }
        let (settled, elapsed) = (*settled_ticks, *elapsed_ticks);
        if settled >= self.cfg.settle_ticks {
            self.begin_executing(m, d, info, out);
        } else if elapsed >= self.cfg.settle_timeout_ticks {
            self.fault(FaultReason::SettleTimeout { error_rad: err }, out);
        }
    }

    /// Settled: the canonical start state, then the ProMP's executing phase.
    fn begin_executing(&mut self, m: &Model, d: &mut Data, info: &TickInfo, out: &mut Outbox<'_>) {
        let Motion::Settling {
            plan, started_tick, ..
        } = std::mem::replace(&mut self.motion, Motion::Idle)
        else {
            return;
        };
        let correction = self.canonicalise(m, d, plan.q_start(), plan.plan().reset_objects);
        let approach_s = (info.tick + 1 - started_tick) as f64 * self.dt;
        self.recorder.begin(
            plan.plan().skill,
            false,
            approach_s,
            correction,
            info.overruns,
        );
        let duration_s = plan.plan().duration_s;
        let progress = Progress::new(duration_s, self.dt);
        // The drawing starts where the check put it: inside the workspace.
        self.workspace_start = 0.0;
        self.motion = Motion::Executing {
            reference: Reference::new(plan, duration_s, self.dt),
            progress,
        };
        out.emit(RtEvent::Executing {
            run_id: self.run_id,
            start_correction_rad: correction,
        });
    }

    /// Simulator-only canonical rest state at `q_start` (see the module docs), with the loose
    /// objects back at the scene's start when `reset_objects`. Returns the largest joint
    /// correction applied, rad.
    fn canonicalise(
        &mut self,
        m: &Model,
        d: &mut Data,
        q_start: &Vector7,
        reset_objects: bool,
    ) -> f64 {
        let mut correction: f64 = 0.0;
        {
            let qpos = d.qpos_mut();
            if reset_objects {
                self.objects.reset(qpos);
            }
            for (i, &a) in self.arm.qpos_adr.iter().enumerate() {
                correction = correction.max((qpos[a] - q_start[i]).abs());
                qpos[a] = q_start[i];
            }
            let (lo, hi) = self.arm.finger_range;
            let half = (self.cmd.gripper_width * 0.5).clamp(lo, hi);
            // Fingers closed on an object stay where it stops them: moved to the commanded
            // opening (a grasp commands less than the object's width, to squeeze) they would
            // sink into it and be thrown back. Where the object stops them depends only on it.
            let holding = !reset_objects
                && self
                    .arm
                    .finger_qpos_adr
                    .iter()
                    .any(|&a| qpos[a] > half + FINGER_BLOCKED_M);
            if !holding {
                for a in self.arm.finger_qpos_adr {
                    qpos[a] = half;
                }
            }
        }
        d.qvel_mut().fill(0.0);
        // The gravity compensation of the last tick belongs to the state before: the forward
        // pass below must not see it (the next tick writes it afresh from this state).
        d.qfrc_applied_mut().fill(0.0);
        d.clear_warmstart();
        self.cmd.q = *q_start;
        self.cmd.rest();
        self.actuate(d);
        // Recompute every derived quantity (qfrc_bias, contacts) from the canonical state.
        let _ = forward(m, d);
        correction
    }

    /// Executing, Linear: the next target, the IK, the fault checks (workspace, IK, the joint
    /// step's velocity and acceleration), then the command.
    pub(super) fn track(&mut self, m: &Model, scratch: &mut Data, out: &mut Outbox<'_>) -> Tracked {
        let (target, mut progress, phase) = match &mut self.motion {
            Motion::Executing {
                reference,
                progress,
            } => {
                let run_tick = progress.tick + 1;
                self.changes
                    .apply_due(run_tick, reference, self.windows, &mut self.recorder, out);
                let (z, t) = reference.next(run_tick);
                ((t.pos, t.quat), *progress, z)
            }
            Motion::Linear {
                plan,
                from,
                progress,
            } => {
                let tau = progress.next_tau();
                let t = plan.target_at(from, tau);
                ((t.pos, t.quat), *progress, tau)
            }
            _ => return Tracked::No,
        };
        self.target = target;
        self.target_of = Vector7::from_element(f64::NAN);
        if let Some(reason) = self.outside_workspace(&target.0) {
            self.fault(reason, out);
            return Tracked::No;
        }
        let sol = self
            .ik
            .update(m, scratch, &target.0, &target.1, &self.cmd.q);
        if sol.status == IkStatus::NonFinite {
            self.fault(FaultReason::NonFinite, out);
            return Tracked::No;
        }
        self.residual = (sol.residual_pos_m, sol.residual_rot_rad);
        if sol.residual_pos_m > self.cfg.fault_residual_pos_m
            || sol.residual_rot_rad > self.cfg.fault_residual_rot_rad
        {
            progress.diverged += 1;
        } else {
            progress.diverged = 0;
        }
        let (qd, qdd) = step_derivatives(&self.cmd.q, &self.cmd.qd, &sol.q, self.dt);
        if let Some(exceeded) = self.limits.check_step(&qd, &qdd, self.cfg.guard_scale) {
            // Never command it: brake from the last command instead.
            self.fault(FaultReason::JointMotion(exceeded), out);
            return Tracked::No;
        }
        self.cmd.step_to(sol.q, qd, qdd);
        if progress.diverged >= self.cfg.fault_ticks {
            self.fault(
                FaultReason::IkDiverged {
                    residual_pos_m: sol.residual_pos_m,
                    residual_rot_rad: sol.residual_rot_rad,
                },
                out,
            );
            return Tracked::No;
        }
        progress.tick += 1;
        let finished = match &mut self.motion {
            Motion::Executing {
                reference,
                progress: p,
            } => {
                *p = progress;
                if let Some(blended_out) = reference.take_blended_out(progress.tick) {
                    out.retire(Retired::Plan(blended_out));
                }
                reference.finished()
            }
            Motion::Linear { progress: p, .. } => {
                *p = progress;
                progress.tick >= progress.ticks_total
            }
            _ => true,
        };
        Tracked::Yes {
            tick: progress.tick,
            phase,
            finished,
        }
    }
}
