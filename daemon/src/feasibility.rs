//! Feasibility check: the same IK as the loop, over ~200 phases of a plan, before any motion.
//!
//! For each sampled phase the target pose is solved to convergence, warm-started from the
//! previous phase (like the loop). The first phase that fails names its limit: unreachable
//! (residual above tolerance), a joint position limit (with the IK's margin), or a joint
//! velocity limit at the requested duration (with the duration that would work).
//!
//! A plan that passes becomes a [`CheckedPlan`], which only [`check`] can make: it carries the
//! start configuration the check found, so no unchecked plan can reach the executor.

use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::{Data, Model};

use crate::ik::{Ik, IkConfig};
use crate::plan::{Plan, PlanError, TargetPose};

/// Options of [`check`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeasibilityOptions {
    /// Phases sampled uniformly over [0, 1] (at least 2).
    pub samples: usize,
    /// IK iterations per sampled phase (the first phase gets 10×, it starts far away).
    pub max_iters: u32,
    /// Largest acceptable IK position residual, m.
    pub tol_pos_m: f64,
    /// Largest acceptable IK orientation residual, rad.
    pub tol_rot_rad: f64,
    /// Fraction of Franka's joint velocity limits a plan may use.
    pub velocity_scale: f64,
    /// IK seed for phase 0; `None` uses `home`.
    pub q_seed: Option<[f64; 7]>,
    /// IK tuning (the loop's, so both agree).
    pub ik: IkConfig,
}

impl FeasibilityOptions {
    /// The options for the loop's IK tuning `ik` (so the dry run and the loop agree), with
    /// `samples` phases (at least 2) instead of the default when given.
    pub fn with_ik(ik: IkConfig, samples: Option<usize>) -> FeasibilityOptions {
        let mut o = FeasibilityOptions {
            ik,
            ..FeasibilityOptions::default()
        };
        if let Some(n) = samples {
            o.samples = n.max(2);
        }
        o
    }
}

impl Default for FeasibilityOptions {
    fn default() -> Self {
        FeasibilityOptions {
            samples: 200,
            max_iters: 100,
            tol_pos_m: 1e-4,
            tol_rot_rad: 1e-3,
            velocity_scale: 0.9,
            q_seed: None,
            ik: IkConfig::default(),
        }
    }
}

/// What a feasible plan needs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeasibilityReport {
    /// Phases checked.
    pub samples: usize,
    /// Joint configuration at phase 0 (the [`CheckedPlan::q_start`]).
    pub q_start: [f64; 7],
    /// Joint configuration at phase 1.
    pub q_end: [f64; 7],
    /// Largest IK position residual over all phases, m.
    pub max_residual_pos_m: f64,
    /// Largest IK orientation residual, rad.
    pub max_residual_rot_rad: f64,
    /// Peak joint speed as a fraction of its limit, over all joints and phases.
    pub peak_velocity_ratio: f64,
    /// Joint (0-based) with that peak.
    pub peak_velocity_joint: usize,
    /// Shortest duration that keeps every joint within `velocity_scale` of its limit, s.
    pub min_duration_s: f64,
    /// Smallest distance of any joint to its position limit, rad.
    pub min_limit_distance_rad: f64,
}

/// Which limit a plan violates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InfeasibleKind {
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
    /// A joint would move faster than its velocity limit at the requested duration.
    Velocity {
        /// Joint index, 0-based.
        joint: usize,
        /// Speed it would need, rad/s.
        required: f64,
        /// Its limit (× `velocity_scale`), rad/s.
        limit: f64,
        /// Shortest duration that works, s.
        min_duration_s: f64,
    },
    /// The plan failed its structural checks.
    Invalid(PlanError),
}

/// A plan that cannot run, with the first phase that fails.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Infeasible {
    /// Phase in [0, 1] of the first failure.
    pub phase: f64,
    /// The requested duration, s.
    pub duration_s: f64,
    /// Which limit.
    pub kind: InfeasibleKind,
}

fn joint_name(j: usize) -> &'static str {
    panda::JOINT_NAMES.get(j).copied().unwrap_or("joint?")
}

impl std::fmt::Display for Infeasible {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let z = self.phase;
        match self.kind {
            InfeasibleKind::Unreachable { residual_m, residual_rad } => write!(
                f,
                "phase {z:.2}: pose out of reach (IK residual {:.1} mm, {:.3} rad) — move or scale the skill \
                 toward the workspace centre",
                residual_m * 1e3,
                residual_rad
            ),
            InfeasibleKind::JointLimit { joint, value, limit } => write!(
                f,
                "phase {z:.2}: {} would need {value:.3} rad (limit {limit:.3}) — move the skill or change its \
                 orientation",
                joint_name(joint)
            ),
            InfeasibleKind::Velocity { joint, required, limit, min_duration_s } => write!(
                f,
                "phase {z:.2}: {} would need {required:.2} rad/s (limit {limit:.3}) at duration {:.2} s — slow \
                 down (--duration ≥ {:.1} s)",
                joint_name(joint),
                self.duration_s,
                (min_duration_s * 10.0).ceil() / 10.0
            ),
            InfeasibleKind::Invalid(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for Infeasible {}

/// A plan that passed [`check`], with the joint configuration its phase 0 needs. Only [`check`]
/// makes one, so the executor never receives a plan whose start nobody checked.
#[derive(Clone, Debug)]
pub struct CheckedPlan {
    plan: Plan,
    q_start: Vector7,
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

/// What [`check`] gives a feasible plan.
#[derive(Clone, Debug)]
pub struct Feasible {
    /// The plan with its checked start, ready for the loop.
    pub plan: CheckedPlan,
    /// What the plan needs.
    pub report: FeasibilityReport,
}

/// Checks `plan` over `opts.samples` phases with the loop's IK, for `arm` in model `m`; `d` is
/// scratch data of `m`. A feasible plan comes back as a [`CheckedPlan`] with what it needs.
pub fn check(
    m: &Model,
    d: &mut Data,
    arm: &Arm,
    mut plan: Plan,
    opts: &FeasibilityOptions,
) -> Result<Feasible, Infeasible> {
    if let Err(e) = plan.validate() {
        return Err(Infeasible {
            phase: 0.0,
            duration_s: plan.duration_s,
            kind: InfeasibleKind::Invalid(e),
        });
    }
    let mut ik = Ik::new(m, arm, opts.ik);
    let limits = *ik.limits();
    let margin = opts.ik.limit_margin_rad;
    let samples = opts.samples.max(2);
    let mut q = Vector7::from(opts.q_seed.unwrap_or(panda::HOME_Q));
    let mut prev: Option<(f64, Vector7)> = None;
    let mut rep = FeasibilityReport {
        samples,
        q_start: [0.0; 7],
        q_end: [0.0; 7],
        max_residual_pos_m: 0.0,
        max_residual_rot_rad: 0.0,
        peak_velocity_ratio: 0.0,
        peak_velocity_joint: 0,
        min_duration_s: 0.0,
        min_limit_distance_rad: f64::INFINITY,
    };
    let mut first_velocity_violation: Option<(f64, usize, f64, f64)> = None;
    for i in 0..samples {
        let z = i as f64 / (samples - 1) as f64;
        let t = plan.target_at(z);
        let iters = if i == 0 {
            opts.max_iters * 10
        } else {
            opts.max_iters
        };
        let sol = ik.solve(m, d, &t.pos, &t.quat, &q, iters);
        if !(sol.residual_pos_m <= opts.tol_pos_m && sol.residual_rot_rad <= opts.tol_rot_rad) {
            // Distinguish "beyond the joint ranges" from "beyond reach".
            let free = ik.solve_unlimited(m, d, &t.pos, &t.quat, &q, iters);
            if free.residual_pos_m <= opts.tol_pos_m && free.residual_rot_rad <= opts.tol_rot_rad {
                if let Some((joint, value, limit)) =
                    limits.first_position_violation(&free.q, margin)
                {
                    return Err(Infeasible {
                        phase: z,
                        duration_s: plan.duration_s,
                        kind: InfeasibleKind::JointLimit {
                            joint,
                            value,
                            limit,
                        },
                    });
                }
            }
            return Err(Infeasible {
                phase: z,
                duration_s: plan.duration_s,
                kind: InfeasibleKind::Unreachable {
                    residual_m: sol.residual_pos_m,
                    residual_rad: sol.residual_rot_rad,
                },
            });
        }
        rep.max_residual_pos_m = rep.max_residual_pos_m.max(sol.residual_pos_m);
        rep.max_residual_rot_rad = rep.max_residual_rot_rad.max(sol.residual_rot_rad);
        for j in 0..7 {
            let dist = (sol.q[j] - limits.q_min[j]).min(limits.q_max[j] - sol.q[j]);
            rep.min_limit_distance_rad = rep.min_limit_distance_rad.min(dist);
        }
        if let Some((z0, q0)) = prev {
            let dt = (z - z0) * plan.duration_s;
            for j in 0..7 {
                let required = (sol.q[j] - q0[j]).abs() / dt;
                let limit = limits.qd_max[j] * opts.velocity_scale;
                let ratio = required / limit;
                if ratio > rep.peak_velocity_ratio {
                    rep.peak_velocity_ratio = ratio;
                    rep.peak_velocity_joint = j;
                }
                if ratio > 1.0 && first_velocity_violation.is_none() {
                    first_velocity_violation = Some((z, j, required, limit));
                }
            }
        } else {
            rep.q_start = sol.q.into();
        }
        prev = Some((z, sol.q));
        q = sol.q;
    }
    rep.q_end = q.into();
    rep.min_duration_s = plan.duration_s * rep.peak_velocity_ratio;
    if let Some((z, joint, required, limit)) = first_velocity_violation {
        return Err(Infeasible {
            phase: z,
            duration_s: plan.duration_s,
            kind: InfeasibleKind::Velocity {
                joint,
                required,
                limit,
                min_duration_s: rep.min_duration_s,
            },
        });
    }
    Ok(Feasible {
        plan: CheckedPlan {
            plan,
            q_start: Vector7::from(rep.q_start),
        },
        report: rep,
    })
}
