//! Feasibility check: a dry run of the loop over every tick of a motion, before it starts.
//!
//! The start (phase 0) is solved to convergence from the seed, as the approach will reach it:
//! by the loop's IK with its posture task ([`Ik::solve`]) and, where that stops short (a local
//! minimum: a joint pinned at a limit, the elbow on the wrong side), by the global solver
//! ([`crate::global_ik`]), whose answer the posture task then draws toward the posture along the
//! arm's self-motion. Both depend on the request and the seed alone, so the same request starts
//! from the same configuration wherever the arm is.
//! From there the check does what the executor will do, tick by tick and with the same code:
//! the phase law of the plan ([`crate::plan::progress`], [`crate::plan::promp_phase`]), the
//! target pose, the loop's own IK step ([`Ik::update`]) warm-started from the previous command,
//! and the commanded joint velocity and acceleration by the loop's finite differences
//! ([`crate::limits::step_derivatives`]), plus the jerk. So the motion it checks is the motion
//! the loop will command, bit for bit. Per tick it checks, in task space, that the target stays
//! inside the workspace box (above the floor), and in joint space that the IK reaches the target,
//! every joint stays inside its position limits, and speed, acceleration and jerk stay within
//! the given fractions of Franka's limits; leaving rest at the start and coming back to rest at
//! the end count too.
//!
//! The first tick that fails names its phase and the limit: out of the workspace (the height
//! and the floor), unreachable (IK residual), or a joint position limit. A motion too fast for
//! the joints is refused at the tick where it is worst: the joint, the value, the limit, and the
//! shortest duration that works (speed falls with the slow-down, acceleration with its square,
//! jerk with its cube; an estimate where a jump of the target is resolved within one tick).
//!
//! A ProMP plan that passes becomes a [`CheckedPlan`], which only [`check`] can make: it carries
//! the start configuration the check found, so no unchecked plan can reach the executor. Lines
//! ([`check_linear`]) start wherever the arm holds; the loop takes them as they are.
//!
//! Cost: one IK step per tick (two DLS iterations at most), as in the loop: ~10 µs per tick of
//! motion on the development VM, so ~30 ms for a 3 s skill (`cargo bench -p mimic-daemon
//! --bench feasibility`).

use mimic_shm_schema::MAX_DURATION_S;
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::scene::{outside_workspace_phrase, OutsideWorkspace, Workspace, TABLE_WORKSPACE};
use mimic_sim::{Data, Model};
use nalgebra::Vector3;

use crate::global_ik::{GlobalIk, GlobalIkConfig, Tolerance};
use crate::ik::{Ik, IkConfig, IkStatus};
use crate::limits::{
    joint_name, step_derivatives, JointLimits, MotionLimitExceeded, MotionQuantity,
};
use crate::motion::{JointMotion, APPROACH_SCALE};
use crate::plan::{self, LinearPlan, Plan, PlanError, Reference, TargetPose, Targets};

/// Options of [`check`] and [`check_linear`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeasibilityOptions {
    /// IK iterations for the start of a ProMP run ×10, and for telling an unreachable pose from
    /// a joint limit.
    pub max_iters: u32,
    /// Largest acceptable IK position residual on any tick, m.
    pub tol_pos_m: f64,
    /// Largest acceptable IK orientation residual on any tick, rad.
    pub tol_rot_rad: f64,
    /// Fraction of Franka's joint velocity limits a motion may use.
    pub velocity_scale: f64,
    /// Fraction of Franka's joint acceleration limits a motion may use.
    pub acceleration_scale: f64,
    /// Fraction of Franka's joint jerk limits a motion may use.
    pub jerk_scale: f64,
    /// IK seed for phase 0 of a ProMP run; `None` uses `home`.
    pub q_seed: Option<[f64; 7]>,
    /// IK tuning (the loop's, so both agree).
    pub ik: IkConfig,
    /// The global solver's tuning, for a start the loop's IK misses from the seed.
    pub global_ik: GlobalIkConfig,
    /// The box the TCP target must stay in (the loop's, so both agree).
    pub workspace: Workspace,
    /// Fraction of the joint limits the loop's approach moves use (the executor's, so both
    /// agree).
    pub approach_scale: f64,
}

impl FeasibilityOptions {
    /// The options for the loop's IK tuning `ik` and `workspace` (so the dry run and the loop
    /// agree), with the default margins.
    pub fn with_loop(ik: IkConfig, workspace: Workspace) -> FeasibilityOptions {
        FeasibilityOptions {
            ik,
            workspace,
            ..FeasibilityOptions::default()
        }
    }

    fn scale(&self, quantity: MotionQuantity) -> f64 {
        match quantity {
            MotionQuantity::Velocity => self.velocity_scale,
            MotionQuantity::Acceleration => self.acceleration_scale,
            MotionQuantity::Jerk => self.jerk_scale,
        }
    }
}

impl Default for FeasibilityOptions {
    fn default() -> Self {
        FeasibilityOptions {
            max_iters: 100,
            tol_pos_m: 1e-4,
            tol_rot_rad: 1e-3,
            velocity_scale: 0.9,
            acceleration_scale: 0.9,
            jerk_scale: 0.9,
            q_seed: None,
            ik: IkConfig::default(),
            global_ik: GlobalIkConfig::default(),
            workspace: TABLE_WORKSPACE,
            approach_scale: APPROACH_SCALE,
        }
    }
}

/// What a feasible motion needs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeasibilityReport {
    /// Ticks checked (the motion's ticks).
    pub ticks: u64,
    /// Joint configuration at the start (for a ProMP run, the [`CheckedPlan::q_start`]).
    pub q_start: [f64; 7],
    /// Joint configuration commanded on the last tick.
    pub q_end: [f64; 7],
    /// Largest IK position residual over all ticks, m.
    pub max_residual_pos_m: f64,
    /// Largest IK orientation residual, rad.
    pub max_residual_rot_rad: f64,
    /// Peak joint speed as a fraction of the allowed speed (`velocity_scale` × Franka's).
    pub peak_velocity_ratio: f64,
    /// Joint (0-based) with that peak.
    pub peak_velocity_joint: usize,
    /// Peak joint acceleration as a fraction of the allowed acceleration.
    pub peak_acceleration_ratio: f64,
    /// Peak joint jerk as a fraction of the allowed jerk.
    pub peak_jerk_ratio: f64,
    /// Shortest duration that keeps speed, acceleration and jerk within what is allowed, s.
    pub min_duration_s: f64,
    /// Smallest distance of any joint to its position limit, rad.
    pub min_limit_distance_rad: f64,
    /// Lowest TCP target over the motion, m (the workspace floor is the limit).
    pub lowest_tcp_z_m: f64,
}

/// Which limit a motion violates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InfeasibleKind {
    /// The TCP target leaves the workspace box (below the floor, or beyond a side).
    OutsideWorkspace {
        /// Axis, 0 = x, 1 = y, 2 = z.
        axis: usize,
        /// The target's coordinate, m.
        value_m: f64,
        /// The bound it crosses, m.
        bound_m: f64,
        /// Whether it is the lower bound.
        below: bool,
    },
    /// The pose cannot be reached: IK residual above tolerance.
    Unreachable {
        /// Position residual, m.
        residual_m: f64,
        /// Orientation residual, rad.
        residual_rad: f64,
    },
    /// Reaching the pose needs a joint beyond its position limit (with margin).
    JointLimit {
        /// Joint index, 0-based (`joint1` = 0).
        joint: usize,
        /// Position it would need, rad.
        value: f64,
        /// Limit it would cross (margin included), rad.
        limit: f64,
    },
    /// A joint would move faster (speed, acceleration or jerk) than allowed at the requested
    /// duration.
    TooFast {
        /// The joint, the quantity, the value and the allowed limit.
        exceeded: MotionLimitExceeded,
        /// Shortest duration that works, s (may exceed the longest a motion may take).
        min_duration_s: f64,
    },
    /// The joint-space approach from where the arm rests to phase 0 would take the TCP out of
    /// the workspace, even lifted by [`APPROACH_LIFT_M`] at both ends.
    ApproachOutsideWorkspace {
        /// Axis, 0 = x, 1 = y, 2 = z.
        axis: usize,
        /// The TCP's coordinate at the worst tick, m.
        value_m: f64,
        /// The bound it crosses, m.
        bound_m: f64,
        /// Whether it is the lower bound.
        below: bool,
    },
    /// The plan failed its structural checks.
    Invalid(PlanError),
}

/// A motion that cannot run, with the first phase that fails.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Infeasible {
    /// Phase in [0, 1] of the first failure (a line's: the fraction of its time).
    pub phase: f64,
    /// The requested duration, s.
    pub duration_s: f64,
    /// Which limit.
    pub kind: InfeasibleKind,
}

impl std::fmt::Display for Infeasible {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let z = self.phase;
        match self.kind {
            InfeasibleKind::OutsideWorkspace {
                axis,
                value_m,
                bound_m,
                below,
            } => write!(
                f,
                "phase {z:.2}: the TCP would be at {} = {:.1} mm, {} — {}",
                mimic_sim::scene::AXES.get(axis).copied().unwrap_or("?"),
                value_m * 1e3,
                outside_workspace_phrase(axis, bound_m, below),
                if axis == 2 && below {
                    "keep the TCP above it (an offset, goal or pose higher up)"
                } else {
                    "keep the TCP inside it"
                }
            ),
            InfeasibleKind::Unreachable { residual_m, residual_rad } => write!(
                f,
                "phase {z:.2}: pose out of reach (IK residual {:.1} mm, {:.3} rad) — move or scale the skill \
                 toward the workspace centre",
                residual_m * 1e3,
                residual_rad
            ),
            InfeasibleKind::JointLimit { joint, value, limit } if (value - limit).abs() < 5e-4 => write!(
                f,
                "phase {z:.2}: {} reaches its limit ({limit:.3} rad) — move the skill or change its orientation",
                joint_name(joint)
            ),
            InfeasibleKind::JointLimit { joint, value, limit } => write!(
                f,
                "phase {z:.2}: {} would need {value:.3} rad (limit {limit:.3}) — move the skill or change its \
                 orientation",
                joint_name(joint)
            ),
            InfeasibleKind::TooFast { exceeded: e, min_duration_s } => {
                let unit = e.quantity.unit();
                write!(
                    f,
                    "phase {z:.2}: {} would need {} of {:.2} {unit} (limit {:.3} {unit}) at duration {:.2} s",
                    joint_name(e.joint),
                    e.quantity.with_article(),
                    e.value,
                    e.limit,
                    self.duration_s
                )?;
                let suggested = suggested_duration(min_duration_s);
                if suggested <= MAX_DURATION_S {
                    write!(f, " — slow down (--duration ≥ {suggested:.1} s)")
                } else {
                    write!(
                        f,
                        " — no duration up to {MAX_DURATION_S:.0} s is slow enough (it would need {suggested:.0} s): \
                         the motion itself is too abrupt"
                    )
                }
            }
            InfeasibleKind::ApproachOutsideWorkspace {
                axis,
                value_m,
                bound_m,
                below,
            } => write!(
                f,
                "the approach from the arm's pose to the start would take the TCP to {} = {:.1} mm, {}, \
                 even lifted by {:.0} mm — move the arm nearer the start first (mimic move)",
                mimic_sim::scene::AXES.get(axis).copied().unwrap_or("?"),
                value_m * 1e3,
                outside_workspace_phrase(axis, bound_m, below),
                APPROACH_LIFT_M * 1e3
            ),
            InfeasibleKind::Invalid(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for Infeasible {}

/// Margin on the shortest duration the scaling laws give: they are exact for a motion resolved
/// by the control rate, and slightly optimistic for one that is not (a run of a few dozen ticks).
const DURATION_MARGIN: f64 = 1.05;

/// The duration to suggest for a motion that needs at least `min_duration_s`: 5 % more,
/// rounded up to 0.1 s.
pub fn suggested_duration(min_duration_s: f64) -> f64 {
    (min_duration_s * DURATION_MARGIN * 10.0).ceil() / 10.0
}

impl Infeasible {
    /// The duration to try instead, s, when the motion is too fast ([`suggested_duration`]).
    pub fn suggested_duration_s(&self) -> Option<f64> {
        match self.kind {
            InfeasibleKind::TooFast { min_duration_s, .. } => {
                Some(suggested_duration(min_duration_s))
            }
            _ => None,
        }
    }
}

/// A plan that passed [`check`], with the joint configuration its phase 0 needs. Only [`check`]
/// makes one, so the executor never receives a plan whose start nobody checked.
#[derive(Clone, Debug)]
pub struct CheckedPlan {
    plan: Plan,
    q_start: Vector7,
    approach: Approach,
}

/// How far an approach that would leave the workspace (a joint-space move between two poses
/// near the table sags below them) is lifted: it rises this much above where the arm rests,
/// crosses, and descends this much onto phase 0, m.
pub const APPROACH_LIFT_M: f64 = 0.03;

/// The loop's joint-space approach to a run's phase 0: jerk-limited moves from rest to rest
/// through its waypoints, the last being phase 0. Fixed size, so the loop holds it without
/// allocating.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Approach {
    waypoints: [Vector7; 3],
    len: usize,
}

impl Approach {
    /// Straight to `q_start` in joint space.
    pub fn direct(q_start: Vector7) -> Approach {
        Approach {
            waypoints: [q_start; 3],
            len: 1,
        }
    }

    /// Up by [`APPROACH_LIFT_M`] (`q_above_from`), across to above phase 0 (`q_above_start`),
    /// down to `q_start`.
    pub fn lifted(q_above_from: Vector7, q_above_start: Vector7, q_start: Vector7) -> Approach {
        Approach {
            waypoints: [q_above_from, q_above_start, q_start],
            len: 3,
        }
    }

    /// The waypoints in order; the last is phase 0.
    pub fn waypoints(&self) -> &[Vector7] {
        &self.waypoints[..self.len]
    }

    /// Whether the approach goes over a lift.
    pub fn is_lifted(&self) -> bool {
        self.len > 1
    }
}

impl CheckedPlan {
    /// The plan.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Joint configuration at phase 0, as the check solved it.
    pub fn q_start(&self) -> &Vector7 {
        &self.q_start
    }

    /// The approach the check found safe from where the arm rested.
    pub fn approach(&self) -> &Approach {
        &self.approach
    }

    /// The run id.
    pub fn run_id(&self) -> u64 {
        self.plan.run_id
    }

    /// Gives the same checked motion another run id (a repeat of it).
    pub fn set_run_id(&mut self, run_id: u64) {
        self.plan.run_id = run_id;
    }

    /// Target TCP pose at phase `z` ([`Plan::target_at`]; allocation-free).
    pub fn target_at(&mut self, z: f64) -> TargetPose {
        self.plan.target_at(z)
    }
}

impl Targets for CheckedPlan {
    fn target_at(&mut self, z: f64) -> TargetPose {
        self.plan.target_at(z)
    }
}

/// What [`check`] gives a feasible plan.
#[derive(Clone, Debug)]
pub struct Feasible {
    /// The plan with its checked start, ready for the loop.
    pub plan: CheckedPlan,
    /// What the plan needs.
    pub report: FeasibilityReport,
}

/// Checks `plan` over every tick with the loop's IK, for `arm` in model `m`; `d` is scratch data
/// of `m`, with the arm resting at `home` before the run. A feasible plan comes back as a
/// [`CheckedPlan`] with what it needs.
pub fn check(
    m: &Model,
    d: &mut Data,
    arm: &Arm,
    plan: Plan,
    opts: &FeasibilityOptions,
) -> Result<Feasible, Infeasible> {
    check_from(m, d, arm, plan, &Vector7::from(panda::HOME_Q), opts)
}

/// [`check`] for an arm resting at `q_from` (the command it holds): also the approach from there
/// to phase 0, which goes over a lift of [`APPROACH_LIFT_M`] when the direct one would leave the
/// workspace. Phase 0 is solved from `opts.q_seed` (or `home`) whatever `q_from` is, so the same
/// request executes the same motion wherever the arm was.
pub fn check_from(
    m: &Model,
    d: &mut Data,
    arm: &Arm,
    plan: Plan,
    q_from: &Vector7,
    opts: &FeasibilityOptions,
) -> Result<Feasible, Infeasible> {
    check_from_traced(m, d, arm, plan, q_from, opts, None)
}

/// [`check_from`], also recording into `trace` the joint command of every tick of the executing
/// phase, in order (phase 0's configuration first is [`CheckedPlan::q_start`]): the motion the
/// loop executes, for a replay of it without a daemon (`mimic render SKILL.json`).
pub fn check_from_traced(
    m: &Model,
    d: &mut Data,
    arm: &Arm,
    mut plan: Plan,
    q_from: &Vector7,
    opts: &FeasibilityOptions,
    trace: Option<&mut Vec<[f64; 7]>>,
) -> Result<Feasible, Infeasible> {
    let duration_s = plan.duration_s;
    if let Err(e) = plan.validate() {
        return Err(Infeasible {
            phase: 0.0,
            duration_s,
            kind: InfeasibleKind::Invalid(e),
        });
    }
    let mut run = DryRun::new(m, arm, opts, duration_s);
    // The approach takes the arm to phase 0: the whole run must be inside.
    run.inside_workspace(0.0, |tau| {
        let z = plan::promp_phase(tau);
        (z, plan.target_at(z))
    })?;
    let start = plan.target_at(0.0);
    let seed = Vector7::from(opts.q_seed.unwrap_or(panda::HOME_Q));
    let q_start = match run.solve_start(m, d, arm, &start, &seed) {
        Ok(sol) => sol,
        Err((pos_m, rot_rad)) => {
            let mut why = run.diagnose(m, d, 0.0, &start, &seed);
            if let InfeasibleKind::Unreachable {
                residual_m,
                residual_rad,
            } = &mut why.kind
            {
                // The smallest residual any configuration inside the limits gets.
                if pos_m.hypot(rot_rad) < residual_m.hypot(*residual_rad) {
                    (*residual_m, *residual_rad) = (pos_m, rot_rad);
                }
            }
            return Err(why);
        }
    };
    let approach = run.approach(m, d, arm, q_from, &q_start)?;
    run.trace = trace;
    let report = run.follow(m, d, q_start, |tau| {
        let z = plan::promp_phase(tau);
        (z, plan.target_at(z))
    })?;
    Ok(Feasible {
        plan: CheckedPlan {
            plan,
            q_start,
            approach,
        },
        report,
    })
}

/// Checks the line `plan` over every tick with the loop's IK, starting at rest at `q_from` (the
/// command the arm holds; the line starts at its TCP pose, as in the loop).
pub fn check_linear(
    m: &Model,
    d: &mut Data,
    arm: &Arm,
    plan: &LinearPlan,
    q_from: &Vector7,
    opts: &FeasibilityOptions,
) -> Result<FeasibilityReport, Infeasible> {
    if let Err(e) = plan.validate() {
        return Err(Infeasible {
            phase: 0.0,
            duration_s: plan.duration_s,
            kind: InfeasibleKind::Invalid(e),
        });
    }
    let mut run = DryRun::new(m, arm, opts, plan.duration_s);
    let from = arm.tcp_pose_at(m, d, q_from);
    let start_outside_m = opts
        .workspace
        .distance_outside([from.0.x, from.0.y, from.0.z]);
    run.inside_workspace(start_outside_m, |tau| (tau, plan.target_at(&from, tau)))?;
    run.follow(m, d, *q_from, |tau| (tau, plan.target_at(&from, tau)))
}

/// A change of a running ProMP run, before its check.
#[derive(Clone, Debug)]
pub enum Change {
    /// Blend into this plan (the skill conditioned on a new goal or via points).
    Retarget(Box<Plan>),
    /// Ramp the phase rate to this factor of the run's own.
    Speed(f64),
}

/// What a course applies at one of its run ticks.
#[derive(Clone, Debug)]
enum Step {
    Plan(Box<CheckedPlan>),
    Rate(f64),
}

/// The course of a running ProMP run as the supervisor keeps it: the plan it started with and
/// every change sent to the loop since, at the run tick it applies at. The dry run of a new
/// change replays it with the loop's own [`Reference`], so the check follows the motion the loop
/// will command.
#[derive(Clone, Debug)]
pub struct Course {
    original: CheckedPlan,
    steps: Vec<(u64, Step)>,
}

/// Where a course is at a run tick, before a change there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CourseState {
    /// The phase of that tick.
    pub phase: f64,
    /// The task-space values (first `dims`) of the plan followed, at that phase.
    pub values: [f64; mimic_shm_schema::MAX_DIMS],
}

/// Why a change cannot apply at the tick asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CourseError {
    /// The run has ended by then.
    #[error("the run ends at tick {last_tick}, before tick {tick}")]
    Ended {
        /// The tick asked for.
        tick: u64,
        /// The run's last tick.
        last_tick: u64,
    },
    /// An earlier change still blends or ramps at that tick.
    #[error("an earlier change still acts until tick {busy_until}; ask for tick {} or later", busy_until + 1)]
    Overlaps {
        /// The last tick it acts on.
        busy_until: u64,
    },
}

/// A course being followed tick by tick (no kinematics): the reference and the steps still to
/// apply.
struct Replay {
    reference: Reference<Box<CheckedPlan>>,
    steps: Vec<(u64, Step)>,
    next_step: usize,
    blend_ticks: u64,
    ramp_ticks: u64,
}

impl Replay {
    /// Run tick `k + 1`, as the loop does it: the changes of that tick, then the reference;
    /// `None` once the run's time is done.
    fn tick(&mut self, k: u64) -> Option<(f64, TargetPose)> {
        if k > 0 && self.reference.finished() {
            return None;
        }
        let run_tick = k + 1;
        while let Some((at, step)) = self.steps.get(self.next_step) {
            if *at != run_tick {
                break;
            }
            match step {
                Step::Plan(p) => {
                    self.reference.switch(p.clone(), run_tick, self.blend_ticks);
                }
                Step::Rate(r) => self.reference.change_rate(*r, run_tick, self.ramp_ticks),
            }
            self.next_step += 1;
        }
        let out = self.reference.next(run_tick);
        let _ = self.reference.take_blended_out(run_tick);
        Some(out)
    }
}

impl Course {
    /// The course of a run that started with `original`.
    pub fn new(original: CheckedPlan) -> Course {
        Course {
            original,
            steps: Vec::new(),
        }
    }

    /// The run's id.
    pub fn run_id(&self) -> u64 {
        self.original.run_id()
    }

    /// The plan the run started with.
    pub fn original(&self) -> &CheckedPlan {
        &self.original
    }

    /// Changes recorded so far: the revision the next one makes is this + 1.
    pub fn revision(&self) -> u32 {
        self.steps.len() as u32
    }

    /// Records a change sent to the loop.
    pub fn record(&mut self, change: &CheckedChange) {
        let step = match (&change.plan, change.rate) {
            (Some(p), _) => Step::Plan(p.clone()),
            (None, Some(r)) => Step::Rate(r),
            (None, None) => return,
        };
        self.steps.push((change.at_tick, step));
    }

    /// Forgets the changes from revision `revision` on (the loop refused that one).
    pub fn truncate(&mut self, revision: u32) {
        self.steps.truncate(revision.saturating_sub(1) as usize);
    }

    /// The run tick from which a new change may apply: after every earlier change has blended
    /// or ramped in.
    pub fn first_free_tick(&self, dt: f64) -> u64 {
        let mut last = 0;
        for (at, step) in &self.steps {
            let len = match step {
                Step::Plan(_) => plan::window_ticks(plan::BLEND_S, dt),
                Step::Rate(_) => plan::window_ticks(plan::SPEED_RAMP_S, dt),
            };
            last = last.max(at + len - 1);
        }
        last + 1
    }

    fn replay(&self, dt: f64, extra: Option<(u64, Step)>) -> Replay {
        let duration_s = self.original.plan().duration_s;
        let mut steps = self.steps.clone();
        steps.extend(extra);
        Replay {
            reference: Reference::new(Box::new(self.original.clone()), duration_s, dt),
            steps,
            next_step: 0,
            blend_ticks: plan::window_ticks(plan::BLEND_S, dt),
            ramp_ticks: plan::window_ticks(plan::SPEED_RAMP_S, dt),
        }
    }

    /// Where the course is at run tick `tick` (≥ 1) ticking every `dt` s: the phase and the
    /// values of the plan followed there; refused when the run ends before or an earlier change
    /// still acts then.
    pub fn state_at(&self, tick: u64, dt: f64) -> Result<CourseState, CourseError> {
        let busy_until = self.first_free_tick(dt) - 1;
        if tick <= busy_until {
            return Err(CourseError::Overlaps { busy_until });
        }
        let mut replay = self.replay(dt, None);
        let mut phase = 0.0;
        for k in 0..tick {
            match replay.tick(k) {
                Some((z, _)) => phase = z,
                None => return Err(CourseError::Ended { tick, last_tick: k }),
            }
        }
        let mut evaluator = replay.reference.plan().plan().evaluator;
        let (y, _) = evaluator.update(phase);
        Ok(CourseState {
            phase,
            values: y.into(),
        })
    }
}

/// A change of a running run that passed [`check_change`]: only it makes one, so the loop never
/// switches to a motion nobody checked. Applies at its run tick or not at all.
#[derive(Debug)]
pub struct CheckedChange {
    run_id: u64,
    revision: u32,
    at_tick: u64,
    plan: Option<Box<CheckedPlan>>,
    rate: Option<f64>,
    digest: [u8; 32],
}

impl CheckedChange {
    /// The run it changes.
    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// The plan revision it makes (the course's revision + 1).
    pub fn revision(&self) -> u32 {
        self.revision
    }

    /// The run tick it applies at.
    pub fn at_tick(&self) -> u64 {
        self.at_tick
    }

    /// The new phase rate, for a speed change.
    pub fn rate(&self) -> Option<f64> {
        self.rate
    }

    /// The request it answers, as the run's hash records it.
    pub fn digest(&self) -> &[u8; 32] {
        &self.digest
    }

    /// Takes the plan to blend into, for a retarget (once).
    pub fn take_plan(&mut self) -> Option<Box<CheckedPlan>> {
        self.plan.take()
    }
}

/// Checks `change` of the run following `course`, applied at run tick `at_tick`, over the whole
/// run with the loop's IK (the course is replayed from the run's checked start, then the change
/// and the rest): the same limits as [`check`]. `digest` names the request in the run's hash.
#[allow(clippy::too_many_arguments)]
pub fn check_change(
    m: &Model,
    d: &mut Data,
    arm: &Arm,
    course: &Course,
    change: Change,
    at_tick: u64,
    digest: [u8; 32],
    opts: &FeasibilityOptions,
) -> Result<(CheckedChange, FeasibilityReport), Infeasible> {
    let original = course.original();
    let duration_s = original.plan().duration_s;
    let (step, plan, rate) = match change {
        Change::Retarget(plan) => {
            if let Err(e) = plan.validate() {
                return Err(Infeasible {
                    phase: 0.0,
                    duration_s,
                    kind: InfeasibleKind::Invalid(e),
                });
            }
            let checked = Box::new(CheckedPlan {
                plan: *plan,
                q_start: original.q_start,
                approach: original.approach,
            });
            (Step::Plan(checked.clone()), Some(checked), None)
        }
        Change::Speed(r) => (Step::Rate(r), None, Some(r)),
    };
    let dt = m.timestep();
    let mut run = DryRun::new(m, arm, opts, duration_s);
    let first = (0.0, original.clone().target_at(0.0));
    let mut replay = course.replay(dt, Some((at_tick, step.clone())));
    run.inside_workspace_ticks(0.0, first, |k| replay.tick(k))?;
    let mut replay = course.replay(dt, Some((at_tick, step)));
    let report = run.follow_ticks(m, d, original.q_start, |k| replay.tick(k))?;
    Ok((
        CheckedChange {
            run_id: course.run_id(),
            revision: course.revision() + 1,
            at_tick,
            plan,
            rate,
            digest,
        },
        report,
    ))
}

/// The state of one dry run: the loop's IK and limits, and what the motion needed so far.
struct DryRun<'a> {
    opts: &'a FeasibilityOptions,
    ik: Ik,
    limits: JointLimits,
    dt: f64,
    duration_s: f64,
    report: FeasibilityReport,
    /// The tick furthest beyond a speed, acceleration or jerk limit (the one that needs the
    /// longest duration): (phase, what, that duration).
    worst_too_fast: Option<(f64, MotionLimitExceeded, f64)>,
    /// Where [`DryRun::follow_ticks`] records each tick's joint command, when asked.
    trace: Option<&'a mut Vec<[f64; 7]>>,
}

impl<'a> DryRun<'a> {
    fn new(m: &Model, arm: &Arm, opts: &'a FeasibilityOptions, duration_s: f64) -> DryRun<'a> {
        let ik = Ik::new(m, arm, opts.ik);
        DryRun {
            opts,
            limits: *ik.limits(),
            ik,
            dt: m.timestep(),
            duration_s,
            report: FeasibilityReport {
                ticks: 0,
                q_start: [0.0; 7],
                q_end: [0.0; 7],
                max_residual_pos_m: 0.0,
                max_residual_rot_rad: 0.0,
                peak_velocity_ratio: 0.0,
                peak_velocity_joint: 0,
                peak_acceleration_ratio: 0.0,
                peak_jerk_ratio: 0.0,
                min_duration_s: 0.0,
                min_limit_distance_rad: f64::INFINITY,
                lowest_tcp_z_m: f64::INFINITY,
            },
            worst_too_fast: None,
            trace: None,
        }
    }

    fn within_tolerance(&self, residual_pos_m: f64, residual_rot_rad: f64) -> bool {
        residual_pos_m <= self.opts.tol_pos_m && residual_rot_rad <= self.opts.tol_rot_rad
    }

    /// Phase 0's configuration from `seed`: the loop's posture-aware solve, else the global
    /// solver's answer drawn toward the posture by it (see the module docs); else the global
    /// solver's smallest residual (m, rad).
    fn solve_start(
        &mut self,
        m: &Model,
        d: &mut Data,
        arm: &Arm,
        start: &TargetPose,
        seed: &Vector7,
    ) -> Result<Vector7, (f64, f64)> {
        let iters = self.opts.max_iters * 10;
        let local = self.ik.solve(m, d, &start.pos, &start.quat, seed, iters);
        if self.within_tolerance(local.residual_pos_m, local.residual_rot_rad) {
            return Ok(local.q);
        }
        let tol = Tolerance {
            pos_m: self.opts.tol_pos_m,
            rot_rad: self.opts.tol_rot_rad,
        };
        let mut global = GlobalIk::new(m, arm, self.opts.global_ik, self.opts.ik.posture);
        let found = global.solve(m, d, &start.pos, &start.quat, seed, tol);
        if !found.reached {
            return Err((found.residual_pos_m, found.residual_rot_rad));
        }
        let drawn = self
            .ik
            .solve(m, d, &start.pos, &start.quat, &found.q, iters);
        if self.within_tolerance(drawn.residual_pos_m, drawn.residual_rot_rad) {
            return Ok(drawn.q);
        }
        Ok(found.q)
    }

    /// The loop's approach from rest at `q_from` to rest at `q_start`: direct when every tick of
    /// it stays inside the workspace (or no further outside than where it starts), else over a
    /// lift at both ends, else refused at its worst tick.
    fn approach(
        &mut self,
        m: &Model,
        d: &mut Data,
        arm: &Arm,
        q_from: &Vector7,
        q_start: &Vector7,
    ) -> Result<Approach, Infeasible> {
        let from = arm.tcp_pose_at(m, d, q_from);
        let ws = self.opts.workspace;
        let start_outside_m = ws.distance_outside([from.0.x, from.0.y, from.0.z]);
        let direct = Approach::direct(*q_start);
        let Some(p) = self.approach_leaves(m, d, arm, q_from, &direct, start_outside_m) else {
            return Ok(direct);
        };
        let lift = Vector3::new(0.0, 0.0, APPROACH_LIFT_M);
        let end = arm.tcp_pose_at(m, d, q_start);
        let above_from =
            self.ik
                .solve(m, d, &(from.0 + lift), &from.1, q_from, self.opts.max_iters);
        let above_start =
            self.ik
                .solve(m, d, &(end.0 + lift), &end.1, q_start, self.opts.max_iters);
        let mut worst = p;
        if self.within_tolerance(above_from.residual_pos_m, above_from.residual_rot_rad)
            && self.within_tolerance(above_start.residual_pos_m, above_start.residual_rot_rad)
        {
            let lifted = Approach::lifted(above_from.q, above_start.q, *q_start);
            match self.approach_leaves(m, d, arm, q_from, &lifted, start_outside_m) {
                None => return Ok(lifted),
                Some(p) => worst = p,
            }
        }
        let o = ws.outside(worst).unwrap_or(OutsideWorkspace {
            axis: 2,
            value: worst[2],
            bound: ws.floor_z(),
            below: true,
        });
        Err(self.fail(
            0.0,
            InfeasibleKind::ApproachOutsideWorkspace {
                axis: o.axis,
                value_m: o.value,
                bound_m: o.bound,
                below: o.below,
            },
        ))
    }

    /// Plays `approach` from rest at `q_from` with the loop's jerk-limited moves, tick by tick:
    /// the TCP point furthest outside the workspace, if any tick leaves it.
    fn approach_leaves(
        &mut self,
        m: &Model,
        d: &mut Data,
        arm: &Arm,
        q_from: &Vector7,
        approach: &Approach,
        start_outside_m: f64,
    ) -> Option<[f64; 3]> {
        let ws = self.opts.workspace;
        let mut motion = JointMotion::new(self.dt);
        let mut q = *q_from;
        let mut worst: Option<([f64; 3], f64)> = None;
        let rest = Vector7::zeros();
        // A move between two configurations inside the limits lasts seconds; the bound only
        // keeps a broken profile from looping.
        let max_ticks = (2.0 * MAX_DURATION_S / self.dt) as u64;
        for target in approach.waypoints() {
            motion.start_move(
                &q,
                &rest,
                &rest,
                target,
                &self.limits,
                self.opts.approach_scale,
            );
            for _ in 0..max_ticks {
                let Ok(step) = motion.update() else { break };
                let (pos, _) = arm.tcp_pose_at(m, d, &step.q);
                let p = [pos.x, pos.y, pos.z];
                let out = ws.distance_outside(p);
                if plan::leaves_workspace(&ws, p, start_outside_m)
                    && worst.is_none_or(|(_, w)| out > w)
                {
                    worst = Some((p, out));
                }
                if step.finished {
                    break;
                }
            }
            q = *target;
        }
        worst.map(|(p, _)| p)
    }

    fn fail(&self, phase: f64, kind: InfeasibleKind) -> Infeasible {
        Infeasible {
            phase,
            duration_s: self.duration_s,
            kind,
        }
    }

    /// Task space first: the target of every tick inside the workspace box, or no further
    /// outside than `start_outside_m` (a line may bring the arm back in from where it is).
    /// Refuses at the tick furthest outside (for z: the lowest point below the floor).
    fn inside_workspace(
        &mut self,
        start_outside_m: f64,
        mut target: impl FnMut(f64) -> (f64, TargetPose),
    ) -> Result<(), Infeasible> {
        let ticks = plan::tick_count(self.duration_s, self.dt);
        let first = target(0.0);
        self.inside_workspace_ticks(start_outside_m, first, |k| {
            (k < ticks).then(|| target(plan::progress(k, ticks)))
        })
    }

    /// [`DryRun::inside_workspace`] for phase 0's target `first` and then `next(k)` on tick `k`
    /// (0-based) until it gives `None`.
    fn inside_workspace_ticks(
        &mut self,
        start_outside_m: f64,
        first: (f64, TargetPose),
        mut next: impl FnMut(u64) -> Option<(f64, TargetPose)>,
    ) -> Result<(), Infeasible> {
        let ws = self.opts.workspace;
        let mut worst: Option<(f64, [f64; 3], f64)> = None;
        let max_ticks = self.max_ticks();
        let mut point = Some(first);
        let mut k = 0;
        // Phase 0 (where the approach ends), then every tick.
        while let Some((z, t)) = point {
            let p = [t.pos.x, t.pos.y, t.pos.z];
            self.report.lowest_tcp_z_m = self.report.lowest_tcp_z_m.min(p[2]);
            let out = ws.distance_outside(p);
            if plan::leaves_workspace(&ws, p, start_outside_m)
                && worst.is_none_or(|(_, _, w)| out > w)
            {
                worst = Some((z, p, out));
            }
            point = if k < max_ticks { next(k) } else { None };
            k += 1;
        }
        let Some((phase, p, _)) = worst else {
            return Ok(());
        };
        let o = ws.outside(p).unwrap_or(OutsideWorkspace {
            axis: 2,
            value: p[2],
            bound: ws.floor_z(),
            below: true,
        });
        Err(self.fail(
            phase,
            InfeasibleKind::OutsideWorkspace {
                axis: o.axis,
                value_m: o.value,
                bound_m: o.bound,
                below: o.below,
            },
        ))
    }

    /// The most ticks a dry run follows: a motion's longest duration at the slowest rate a change
    /// may set keeps far below it; the bound only keeps a broken course from looping.
    fn max_ticks(&self) -> u64 {
        (4.0 * MAX_DURATION_S / self.dt) as u64
    }

    /// Why the IK misses the target `t` at `phase` from `q_from`: a joint limit in the way,
    /// out of reach, or a step too large for the loop's iterations on one tick.
    fn diagnose(
        &mut self,
        m: &Model,
        d: &mut Data,
        phase: f64,
        t: &TargetPose,
        q_from: &Vector7,
    ) -> Infeasible {
        let iters = self.opts.max_iters * 10;
        let limited = self.ik.solve(m, d, &t.pos, &t.quat, q_from, iters);
        if self.within_tolerance(limited.residual_pos_m, limited.residual_rot_rad) {
            // Reachable, but not in one tick from where the loop is: the target jumps.
            let speed = (limited.q - q_from) / self.dt;
            let exceeded = self
                .limits
                .first_exceeded(MotionQuantity::Velocity, &speed, self.opts.velocity_scale)
                .unwrap_or(MotionLimitExceeded {
                    joint: speed.iamax(),
                    quantity: MotionQuantity::Velocity,
                    value: speed.amax(),
                    limit: self.opts.velocity_scale * self.limits.qd_max[speed.iamax()],
                });
            let min_duration_s = self.duration_s * exceeded.value / exceeded.limit;
            return self.fail(
                phase,
                InfeasibleKind::TooFast {
                    exceeded,
                    min_duration_s: min_duration_s.max(self.report.min_duration_s),
                },
            );
        }
        let free = self
            .ik
            .solve_unlimited(m, d, &t.pos, &t.quat, q_from, iters);
        if self.within_tolerance(free.residual_pos_m, free.residual_rot_rad) {
            let margin = self.opts.ik.limit_margin_rad;
            if let Some((joint, value, limit)) =
                self.limits.first_position_violation(&free.q, margin)
            {
                return self.fail(
                    phase,
                    InfeasibleKind::JointLimit {
                        joint,
                        value,
                        limit,
                    },
                );
            }
        }
        self.fail(
            phase,
            InfeasibleKind::Unreachable {
                residual_m: limited.residual_pos_m,
                residual_rad: limited.residual_rot_rad,
            },
        )
    }

    /// Notes the commanded velocity, acceleration and jerk of one tick at `phase`.
    fn note_motion(&mut self, phase: f64, qd: &Vector7, qdd: &Vector7, jerk: &Vector7) {
        for (quantity, value) in [
            (MotionQuantity::Velocity, qd),
            (MotionQuantity::Acceleration, qdd),
            (MotionQuantity::Jerk, jerk),
        ] {
            let scale = self.opts.scale(quantity);
            let mut peak: f64 = 0.0;
            let mut peak_joint = 0;
            for j in 0..7 {
                let ratio = value[j].abs() / (scale * self.limits.limit(quantity, j));
                // A NaN counts as beyond every limit.
                let ratio = if ratio.is_nan() { f64::INFINITY } else { ratio };
                if ratio > peak {
                    peak = ratio;
                    peak_joint = j;
                }
            }
            let r = &mut self.report;
            match quantity {
                MotionQuantity::Velocity => {
                    if peak > r.peak_velocity_ratio {
                        r.peak_velocity_ratio = peak;
                        r.peak_velocity_joint = peak_joint;
                    }
                }
                MotionQuantity::Acceleration => {
                    r.peak_acceleration_ratio = r.peak_acceleration_ratio.max(peak)
                }
                MotionQuantity::Jerk => r.peak_jerk_ratio = r.peak_jerk_ratio.max(peak),
            }
            // Slowing the motion down by k scales this quantity by 1/k^order.
            let needed = self.duration_s * peak.powf(1.0 / f64::from(quantity.order()));
            r.min_duration_s = r.min_duration_s.max(needed);
            let worse = self
                .worst_too_fast
                .is_none_or(|(_, _, worst)| needed > worst);
            if peak > 1.0 && worse {
                let exceeded = MotionLimitExceeded {
                    joint: peak_joint,
                    quantity,
                    value: value[peak_joint].abs(),
                    limit: scale * self.limits.limit(quantity, peak_joint),
                };
                self.worst_too_fast = Some((phase, exceeded, needed));
            }
        }
    }

    /// The executor's tracking, tick by tick from rest at `q_start`: `target(tau)` gives the
    /// phase and the target pose at time fraction `tau` (as the executor computes them).
    fn follow(
        self,
        m: &Model,
        d: &mut Data,
        q_start: Vector7,
        mut target: impl FnMut(f64) -> (f64, TargetPose),
    ) -> Result<FeasibilityReport, Infeasible> {
        let ticks = plan::tick_count(self.duration_s, self.dt);
        self.follow_ticks(m, d, q_start, |k| {
            (k < ticks).then(|| target(plan::progress(k, ticks)))
        })
    }

    /// [`DryRun::follow`] of `next(k)`, the phase and target of tick `k` (0-based), until it
    /// gives `None`.
    fn follow_ticks(
        mut self,
        m: &Model,
        d: &mut Data,
        q_start: Vector7,
        mut next: impl FnMut(u64) -> Option<(f64, TargetPose)>,
    ) -> Result<FeasibilityReport, Infeasible> {
        self.report.q_start = q_start.into();
        let (mut q, mut qd, mut qdd) = (q_start, Vector7::zeros(), Vector7::zeros());
        let mut phase = 0.0;
        let mut ticks = 0;
        for tick in 0..self.max_ticks() {
            let Some((z, t)) = next(tick) else { break };
            ticks = tick + 1;
            phase = z;
            let sol = self.ik.update(m, d, &t.pos, &t.quat, &q);
            if sol.status == IkStatus::NonFinite
                || !self.within_tolerance(sol.residual_pos_m, sol.residual_rot_rad)
            {
                if let Some((z0, exceeded, _)) = self.worst_too_fast {
                    // Already too fast before it lost the target: that is the reason.
                    return Err(self.too_fast(z0, exceeded));
                }
                return Err(self.diagnose(m, d, z, &t, &q));
            }
            if let Some((joint, value, limit)) = sol.blocked {
                // The step leans on a position limit: the loop's IK would swing the other joints
                // to make up for the one held back, abruptly.
                return Err(self.fail(
                    z,
                    InfeasibleKind::JointLimit {
                        joint,
                        value,
                        limit,
                    },
                ));
            }
            let r = &mut self.report;
            r.max_residual_pos_m = r.max_residual_pos_m.max(sol.residual_pos_m);
            r.max_residual_rot_rad = r.max_residual_rot_rad.max(sol.residual_rot_rad);
            for j in 0..7 {
                let dist = (sol.q[j] - self.limits.q_min[j]).min(self.limits.q_max[j] - sol.q[j]);
                r.min_limit_distance_rad = r.min_limit_distance_rad.min(dist);
            }
            if let Some(trace) = self.trace.as_mut() {
                trace.push(sol.q.into());
            }
            let (qd_next, qdd_next) = step_derivatives(&q, &qd, &sol.q, self.dt);
            let jerk = (qdd_next - qdd) / self.dt;
            self.note_motion(z, &qd_next, &qdd_next, &jerk);
            (q, qd, qdd) = (sol.q, qd_next, qdd_next);
        }
        // The executor holds the last command at rest on the next tick.
        let qdd_rest = -qd / self.dt;
        let jerk_rest = (qdd_rest - qdd) / self.dt;
        self.note_motion(phase, &Vector7::zeros(), &qdd_rest, &jerk_rest);
        self.report.q_end = q.into();
        self.report.ticks = ticks;
        if let Some((z, exceeded, _)) = self.worst_too_fast {
            return Err(self.too_fast(z, exceeded));
        }
        Ok(self.report)
    }

    fn too_fast(&self, phase: f64, exceeded: MotionLimitExceeded) -> Infeasible {
        self.fail(
            phase,
            InfeasibleKind::TooFast {
                exceeded,
                min_duration_s: self.report.min_duration_s,
            },
        )
    }
}
