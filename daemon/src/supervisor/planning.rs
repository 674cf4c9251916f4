//! Turns requests into what the real-time loop executes, on the supervisor's own copy of the
//! model: a stored skill conditioned for a run ([`crate::supervisor::condition`]) → a
//! feasibility-checked plan; a move request → a straight line, dry-run the same way from the pose
//! the arm holds; a gripper width → checked against the model's range; an IK query → its answer.

use std::path::Path;

use anyhow::Context;
use mimic_promp::Evaluator;
use mimic_shm_schema::{run_flags, IkParams, IkResultMsg, MoveParams, RejectCode, TelemetryMsg};
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::{Data, Model};

use crate::feasibility::{
    self, Change, CheckedChange, CheckedPlan, Course, FeasibilityOptions, FeasibilityReport,
    InfeasibleKind,
};
use crate::global_ik::{GlobalIk, Tolerance};
use crate::plan::{LinearPlan, Plan};
use crate::supervisor::condition::{self, Prepared};
use crate::supervisor::refusal::Refusal;
use crate::supervisor::store::StoredSkill;
use mimic_sim::pose::from_pose7;

/// Largest IK residual at which a move's goal counts as reachable.
const MOVE_REACH_TOL: Tolerance = Tolerance {
    pos_m: 1e-3,
    rot_rad: 1e-2,
};
/// TCP speed of a move given no duration, m/s; it takes at least [`MOVE_MIN_DURATION_S`].
const MOVE_SPEED_M_S: f64 = 0.1;
/// Shortest move given no duration, s.
const MOVE_MIN_DURATION_S: f64 = 0.5;
/// Distance assumed for a move's default duration when no telemetry shows the TCP yet, m.
const MOVE_UNKNOWN_DISTANCE_M: f64 = 0.3;
/// The most iterations an IK query may name (one that names none gets the global solver's
/// whole budget, [`GlobalIk::budget`]).
const IK_QUERY_MAX_ITERS: u32 = 10_000;
/// Residual at which an IK query counts as converged.
pub const IK_QUERY_TOL: Tolerance = Tolerance {
    pos_m: 1e-6,
    rot_rad: 1e-5,
};

/// A run ready for the loop.
#[derive(Debug)]
pub struct PlannedRun {
    /// The checked plan.
    pub plan: Box<CheckedPlan>,
    /// Its duration, s.
    pub duration_s: f64,
    /// What the client is told about it.
    pub detail: String,
}

/// What a change of a running skill asks for.
#[derive(Clone, Debug)]
pub enum ChangeRequest {
    /// New via points and/or goal (`via`, `n_via`, `goal`, `has_goal` of these parameters).
    Retarget(Box<mimic_shm_schema::RunParams>),
    /// A new phase rate.
    Speed(f64),
}

/// A change ready for the loop.
#[derive(Debug)]
pub struct PlannedChange {
    /// The checked change.
    pub change: Box<CheckedChange>,
    /// The run's via points and goal from the change on (a retarget's; a speed change keeps
    /// them).
    pub book: Box<mimic_shm_schema::RunParams>,
    /// The phase of the tick it applies at.
    pub phase: f64,
    /// What the client is told about it.
    pub detail: String,
}

/// The request of a change as the run's hash records it: its kind, tick and parameters.
pub fn change_digest(request: &ChangeRequest, at_tick: u64) -> [u8; 32] {
    let mut h = blake3::Hasher::new();
    h.update(&at_tick.to_le_bytes());
    match request {
        ChangeRequest::Speed(f) => {
            h.update(b"speed");
            h.update(&f.to_le_bytes());
        }
        ChangeRequest::Retarget(r) => {
            h.update(b"retarget");
            let goal = (r.has_goal == 1).then_some(&r.goal);
            for v in r.via[..(r.n_via as usize).min(r.via.len())]
                .iter()
                .chain(goal)
            {
                h.update(&v.phase.to_le_bytes());
                for x in v.value {
                    h.update(&x.to_le_bytes());
                }
                h.update(&v.sigma.to_le_bytes());
                h.update(&v.mask.to_le_bytes());
            }
        }
    }
    *h.finalize().as_bytes()
}

/// The supervisor's model, arm binding and IK for planning and queries.
pub struct Planner {
    m: Model,
    d: Data,
    arm: Arm,
    ik: GlobalIk,
    opts: FeasibilityOptions,
}

impl Planner {
    /// Loads `scene` (the model the RT thread runs) for dry runs and IK queries.
    pub fn new(scene: &Path, opts: FeasibilityOptions) -> anyhow::Result<Planner> {
        let m = Model::from_xml(scene)
            .with_context(|| format!("loading {} for the feasibility check", scene.display()))?;
        let d = Data::new(&m).context("allocating MuJoCo data for the feasibility check")?;
        let arm = Arm::new(&m).context("binding the Panda for the feasibility check")?;
        let ik = GlobalIk::new(&m, &arm, opts.global_ik, opts.ik.posture);
        Ok(Planner {
            m,
            d,
            arm,
            ik,
            opts,
        })
    }

    /// Run `run_id` of the skill `name` with the distribution `prepared` for this request
    /// (`flags` and `sample`/`seed` as in the request's `RunParams`), checked over its whole
    /// motion and over the approach from the command of the last telemetry sample `last`.
    pub fn plan_run(
        &mut self,
        run_id: u64,
        name: &str,
        skill: &StoredSkill,
        prepared: &Prepared,
        run: &mimic_shm_schema::RunParams,
        last: Option<&TelemetryMsg>,
    ) -> Result<PlannedRun, Refusal> {
        self.plan_run_traced(run_id, name, skill, prepared, run, last, None)
    }

    /// [`Planner::plan_run`], also recording the joint command of every tick of the executing
    /// phase into `trace` ([`feasibility::check_from_traced`]).
    #[allow(clippy::too_many_arguments)]
    pub fn plan_run_traced(
        &mut self,
        run_id: u64,
        name: &str,
        skill: &StoredSkill,
        prepared: &Prepared,
        run: &mimic_shm_schema::RunParams,
        last: Option<&TelemetryMsg>,
        trace: Option<&mut Vec<[f64; 7]>>,
    ) -> Result<PlannedRun, Refusal> {
        let mut evaluator = Evaluator::empty();
        evaluator
            .configure(
                &prepared.promp.basis,
                prepared.promp.dims,
                &prepared.weights,
            )
            .map_err(|e| {
                Refusal::new(
                    RejectCode::Conditioning,
                    format!("loading the weights failed: {e}"),
                )
            })?;
        let mut plan = Plan::new(
            run_id,
            name,
            evaluator,
            prepared.duration_s,
            skill.reference_orientation,
        );
        plan.reset_objects = run.flags & run_flags::RESET_OBJECTS != 0;
        let q_from = held_q(last);
        let feasible = feasibility::check_from_traced(
            &self.m,
            &mut self.d,
            &self.arm,
            plan,
            &q_from,
            &self.opts,
            trace,
        )?;
        let duration_s = feasible.plan.plan().duration_s;
        let mut what = if run.sample == 1 {
            format!("sample seed {}", run.seed)
        } else {
            "mean".to_string()
        };
        if feasible.plan.plan().reset_objects {
            what.push_str(", objects reset");
        }
        if feasible.plan.approach().is_lifted() {
            what.push_str(", approach over a lift");
        }
        let detail = format!(
            "run {run_id}: {name} for {duration_s:.2} s ({what}), {}",
            peaks(&feasible.report)
        );
        Ok(PlannedRun {
            plan: Box::new(feasible.plan),
            duration_s,
            detail,
        })
    }

    /// A change of the run following `course` at run tick `at_tick`: for a retarget, the skill
    /// conditioned on where the run is then and on the via points and goal of `book` merged with
    /// the request's ([`condition::merge_observations`]); checked over the whole run with the
    /// change ([`feasibility::check_change`]).
    pub fn plan_change(
        &mut self,
        course: &Course,
        skill: &StoredSkill,
        book: &mimic_shm_schema::RunParams,
        request: &ChangeRequest,
        at_tick: u64,
    ) -> Result<PlannedChange, Refusal> {
        let dt = self.m.timestep();
        let state = course
            .state_at(at_tick, dt)
            .map_err(|e| Refusal::new(RejectCode::OutOfRange, e.to_string()))?;
        let run_id = course.run_id();
        let original = course.original().plan();
        let (change, book, what) = match request {
            ChangeRequest::Retarget(r) => {
                let merged = condition::merge_observations(book, r, &state)?;
                let weights = condition::prepare_remainder(skill, &merged, &state)?;
                let mut evaluator = Evaluator::empty();
                evaluator
                    .configure(&skill.promp.basis, skill.promp.dims, &weights)
                    .map_err(|e| {
                        Refusal::new(
                            RejectCode::Conditioning,
                            format!("loading the weights failed: {e}"),
                        )
                    })?;
                let plan = Plan::new(
                    run_id,
                    &skill.name,
                    evaluator,
                    original.duration_s,
                    original.reference_orientation,
                );
                let what = if merged.has_goal == 1 {
                    let g = merged.goal.value;
                    format!(
                        "retargeted to goal {:.4},{:.4},{:.4} with {} via point(s) ahead",
                        g[0], g[1], g[2], merged.n_via
                    )
                } else {
                    format!("retargeted with {} via point(s) ahead", merged.n_via)
                };
                (Change::Retarget(Box::new(plan)), merged, what)
            }
            ChangeRequest::Speed(f) => (
                Change::Speed(*f),
                *book,
                format!("phase rate to {f:.3}× the run's own"),
            ),
        };
        let digest = change_digest(request, at_tick);
        let (change, report) = feasibility::check_change(
            &self.m,
            &mut self.d,
            &self.arm,
            course,
            change,
            at_tick,
            digest,
            &self.opts,
        )
        .map_err(|e| {
            let mut refusal = Refusal::from(e);
            if let InfeasibleKind::TooFast { min_duration_s, .. } = e.kind {
                // The duration hint is for a new run; a change needs a gentler request.
                let text = e.to_string();
                let what = text.split(" — ").next().unwrap_or_default();
                refusal.why = match request {
                    ChangeRequest::Speed(f) => {
                        let most = f * e.duration_s / min_duration_s.max(e.duration_s);
                        format!(
                            "speed {f:.3} from tick {at_tick}: {what} — ask for a factor of at most about {most:.2}"
                        )
                    }
                    ChangeRequest::Retarget(_) => format!(
                        "retarget from tick {at_tick}: {what} — choose a goal nearer the run's, or an earlier tick"
                    ),
                };
            }
            refusal
        })?;
        let detail = format!(
            "run {run_id}: {what} from tick {at_tick} (phase {:.3}), {}",
            state.phase,
            peaks(&report)
        );
        Ok(PlannedChange {
            change: Box::new(change),
            book: Box::new(book),
            phase: state.phase,
            detail,
        })
    }

    /// The model's timestep, s (one tick of the loop).
    pub fn dt(&self) -> f64 {
        self.m.timestep()
    }

    /// Move `run_id`: a straight line to `motion`'s goal, from the commanded pose of the last
    /// telemetry sample `last` (which also gives the orientation when the request has none).
    pub fn plan_move(
        &mut self,
        run_id: u64,
        motion: &MoveParams,
        last: Option<&TelemetryMsg>,
    ) -> Result<Box<LinearPlan>, Refusal> {
        let (target_pos, given_quat) = from_pose7(&motion.pose);
        let current = last
            .map(|s| s.tcp_target)
            .filter(|t| t.iter().all(|v| v.is_finite()) && t[3..].iter().any(|v| *v != 0.0))
            .map(|t| from_pose7(&t));
        let target_quat = if motion.has_orientation == 1 {
            given_quat
        } else if let Some((_, quat)) = current {
            quat
        } else {
            return Err(Refusal::new(
                RejectCode::Busy,
                "no telemetry yet to keep the current orientation; give qw,qx,qy,qz",
            ));
        };
        // Reachability of the goal (in any of the arm's configurations), then the dry run of
        // the whole line with the loop's IK.
        let out = self.ik.solve(
            &self.m,
            &mut self.d,
            &target_pos,
            &target_quat,
            &current_q(last),
            MOVE_REACH_TOL,
        );
        if !out.reached {
            return Err(Refusal::new(
                RejectCode::Infeasible,
                format!(
                    "target pose out of reach (IK residual {:.1} mm, {:.3} rad)",
                    out.residual_pos_m * 1e3,
                    out.residual_rot_rad
                ),
            ));
        }
        let duration_s = if motion.duration_s > 0.0 {
            motion.duration_s
        } else {
            let dist = current.map_or(MOVE_UNKNOWN_DISTANCE_M, |(pos, _)| {
                (pos - target_pos).norm()
            });
            (dist / MOVE_SPEED_M_S).max(MOVE_MIN_DURATION_S)
        };
        let plan = Box::new(LinearPlan {
            run_id,
            target_pos,
            target_quat,
            duration_s,
        });
        plan.validate()
            .map_err(|e| Refusal::new(RejectCode::OutOfRange, e.to_string()))?;
        // The loop starts the line at rest at the command it holds.
        let q_from = held_q(last);
        feasibility::check_linear(&self.m, &mut self.d, &self.arm, &plan, &q_from, &self.opts)?;
        Ok(plan)
    }

    /// What the model's gripper can open to, m.
    pub fn gripper_width_range(&self) -> (f64, f64) {
        self.arm.gripper_width_range()
    }

    /// Solves an IK query (seeded by the request or by the last telemetry sample `last`): the
    /// answer ([`answer_ik`]), and why it is refused when no configuration reaches the pose.
    pub fn solve_ik(
        &mut self,
        req: &IkParams,
        last: Option<&TelemetryMsg>,
    ) -> (IkResultMsg, Option<Refusal>) {
        let seed = if req.has_seed == 1 {
            Vector7::from(req.seed_q)
        } else {
            current_q(last)
        };
        let result = answer_ik(
            &mut self.ik,
            &self.m,
            &mut self.d,
            &req.pose,
            &seed,
            req.max_iters,
        );
        let refusal = (result.converged == 0).then(|| {
            Refusal::new(
                RejectCode::IkFailed,
                format!(
                    "pose unreachable inside the joint limits: smallest residual {:.3} mm, {:.4} rad \
                     after {} iterations",
                    result.residual_pos_m * 1e3,
                    result.residual_rot_rad,
                    result.iterations
                ),
            )
        });
        (result, refusal)
    }
}

/// The answer to an IK query for `pose` (x, y, z, qw, qx, qy, qz) from `seed` with `ik` on model
/// `m` (`d`: its scratch data): the global solve within [`IK_QUERY_TOL`], with at most
/// `max_iters` iterations (0: the solver's whole budget). What the daemon answers and what
/// `mimic ik --offline` prints.
pub fn answer_ik(
    ik: &mut GlobalIk,
    m: &Model,
    d: &mut Data,
    pose: &[f64; 7],
    seed: &Vector7,
    max_iters: u32,
) -> IkResultMsg {
    let (pos, quat) = from_pose7(pose);
    let budget = if max_iters == 0 {
        ik.budget()
    } else {
        max_iters.min(IK_QUERY_MAX_ITERS)
    };
    let out = ik.solve_within(m, d, &pos, &quat, seed, IK_QUERY_TOL, budget);
    IkResultMsg {
        q: out.q.into(),
        residual_pos_m: out.residual_pos_m,
        residual_rot_rad: out.residual_rot_rad,
        converged: u32::from(out.reached),
        iterations: out.iterations,
    }
}

/// Refuses a gripper width outside `range` (what the model's fingers can open to).
pub fn check_gripper(range: (f64, f64), width_m: f64) -> Result<(), Refusal> {
    let (lo, hi) = range;
    if width_m.is_finite() && (lo..=hi).contains(&width_m) {
        return Ok(());
    }
    Err(Refusal::new(
        RejectCode::OutOfRange,
        format!("gripper width {width_m:.4} m is outside the gripper's range {lo:.3} … {hi:.3} m"),
    ))
}

/// "peak joint speed 45 %, acceleration 30 %, jerk 2 % of the allowed": what a checked motion
/// uses of the limits.
fn peaks(r: &FeasibilityReport) -> String {
    format!(
        "peak joint speed {:.0}%, acceleration {:.0}%, jerk {:.0}% of the allowed",
        r.peak_velocity_ratio * 100.0,
        r.peak_acceleration_ratio * 100.0,
        r.peak_jerk_ratio * 100.0
    )
}

/// The command the arm holds in the last telemetry sample, or `home` before the first.
fn held_q(last: Option<&TelemetryMsg>) -> Vector7 {
    last.map_or(Vector7::from(panda::HOME_Q), |s| Vector7::from(s.q_cmd))
}

/// The arm's joints in the last telemetry sample, or `home` before the first.
fn current_q(last: Option<&TelemetryMsg>) -> Vector7 {
    last.map_or(Vector7::from(panda::HOME_Q), |s| Vector7::from(s.q))
}
