//! Damped-least-squares inverse kinematics for the TCP site, fixed-size and allocation-free.
//!
//! Task error: e = [p* − p ; log(R* Rᵀ)] (world frame, metres and radians). Step:
//! `dq = J#·e + N·k·(q_posture − q)` with `J# = Jᵀ(JJᵀ + λ²I)⁻¹` and `N = I − J#J`.
//! The damping grows near singularities (Nakamura & Hanafusa): λ² = λ²_max (1 − w/w₀)² when the
//! manipulability w = √det(JJᵀ) drops below w₀, else 0 — so away from singularities the solve is
//! exact and converges to machine precision. Joint position limits (with a margin) are enforced
//! by clamping each iterate.
//!
//! The posture task chooses a configuration ([`Ik::solve`], the start of every motion); per
//! tick ([`Ik::update`]) the step is the task's alone (minimum norm), so the commanded joint
//! motion is as smooth as the target's: a posture pull that acts only on the ticks that need an
//! iteration would put steps into the joint velocity. [`Ik::update`] does not limit the step
//! either: the loop checks it against Franka's limits ([`crate::limits`]) and stops with a fault
//! rather than slow the motion down behind the target.

use mimic_sim::panda::{self, Arm, JacobianScratch, Matrix6x7, Vector7};
use mimic_sim::{Data, Model};
use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};

use crate::limits::JointLimits;

/// 7×7 joint-space matrix (the null-space projector).
type Matrix7 = nalgebra::SMatrix<f64, 7, 7>;

/// Tuning of the IK; see the module docs for the meaning of each term.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IkConfig {
    /// Most DLS iterations per control tick ([`Ik::update`]; it stops early below the tick tolerance).
    pub iterations_per_tick: u32,
    /// Damping λ at a singularity (w = 0).
    pub damping_max: f64,
    /// Manipulability below which damping switches on.
    pub manipulability_threshold: f64,
    /// Task error (6-D norm) above which the full damping applies; smaller errors get
    /// proportionally less, so the last iterations converge like Gauss–Newton.
    pub damping_error_ref: f64,
    /// Gain of the null-space pull toward the posture, per iteration of [`Ik::solve`] (0
    /// disables it).
    pub nullspace_gain: f64,
    /// Distance kept from each joint position limit, rad.
    pub limit_margin_rad: f64,
    /// Largest joint change of one iteration, rad (keeps far targets from overshooting).
    pub max_step_rad: f64,
    /// Convergence tolerance of [`Ik::solve`] on the position error, m.
    pub tol_pos_m: f64,
    /// Convergence tolerance of [`Ik::solve`] on the orientation error, rad.
    pub tol_rot_rad: f64,
    /// Early-exit tolerance of [`Ik::update`] (per tick) on the position error, m: far below
    /// the servo's tracking error, and it saves iterations while the target moves slowly.
    pub tick_tol_pos_m: f64,
    /// Early-exit tolerance of [`Ik::update`] on the orientation error, rad.
    pub tick_tol_rot_rad: f64,
    /// Null-space posture; `None` uses `mimic_sim::panda::HOME_Q`.
    pub posture: Option<[f64; 7]>,
}

impl Default for IkConfig {
    fn default() -> Self {
        IkConfig {
            iterations_per_tick: 2,
            damping_max: 0.05,
            manipulability_threshold: 0.01,
            damping_error_ref: 1e-3,
            nullspace_gain: 0.05,
            limit_margin_rad: 0.02,
            max_step_rad: 0.2,
            tol_pos_m: 1e-9,
            tol_rot_rad: 1e-9,
            tick_tol_pos_m: 1e-8,
            tick_tol_rot_rad: 1e-7,
            posture: None,
        }
    }
}

/// How an IK call ended.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum IkStatus {
    /// Residual within tolerance.
    Converged = 0,
    /// Iteration budget used up; residual still above tolerance (normal per tick while a
    /// target moves; check the residual).
    MaxIterations = 1,
    /// A joint sits on its position limit (with margin) and the residual is above tolerance.
    JointLimited = 3,
    /// NaN/Inf in the target or the solution; the warm start was returned unchanged.
    NonFinite = 4,
}

/// Result of an IK call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkOutput {
    /// Joint position solution (actuator targets), rad.
    pub q: Vector7,
    /// ‖p* − p(q)‖, m.
    pub residual_pos_m: f64,
    /// Angle of R* R(q)ᵀ, rad.
    pub residual_rot_rad: f64,
    /// DLS iterations performed.
    pub iterations: u32,
    /// Manipulability √det(JJᵀ) at the last iterate.
    pub manipulability: f64,
    /// How the call ended.
    pub status: IkStatus,
    /// The first joint a position limit stopped during the call: (joint, where its step was
    /// going, the bound it was held at), rad. `None` when no limit shaped the answer.
    pub blocked: Option<(usize, f64, f64)>,
}

/// The IK solver: configuration, the arm binding and its limits, and the Jacobian's scratch.
#[derive(Debug)]
pub struct Ik {
    cfg: IkConfig,
    arm: Arm,
    limits: JointLimits,
    jacobian: JacobianScratch,
    posture: Vector7,
}

impl Ik {
    /// Builds the solver for `arm` in model `m` (allocates the Jacobian's scratch once).
    pub fn new(m: &Model, arm: &Arm, cfg: IkConfig) -> Ik {
        Ik {
            cfg,
            arm: *arm,
            limits: JointLimits::of(arm),
            jacobian: JacobianScratch::new(m),
            posture: Vector7::from(cfg.posture.unwrap_or(panda::HOME_Q)),
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &IkConfig {
        &self.cfg
    }

    /// The joint limits in use.
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// The arm it solves for.
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// One control tick: up to `iterations_per_tick` DLS iterations of the task alone from
    /// `q_warm` (see the module docs). `d` is scratch data (its qpos is overwritten).
    pub fn update(
        &mut self,
        m: &Model,
        d: &mut Data,
        target_pos: &Vector3<f64>,
        target_quat: &UnitQuaternion<f64>,
        q_warm: &Vector7,
    ) -> IkOutput {
        let n = self.cfg.iterations_per_tick;
        let tol = (self.cfg.tick_tol_pos_m, self.cfg.tick_tol_rot_rad);
        self.iterate(m, d, target_pos, target_quat, q_warm, n, 0, true, tol)
    }

    /// Iterates to convergence (or `max_iters`) from `q_warm`, respecting position limits.
    /// Used for the start of a motion and by `mimic ik`. The posture task runs
    /// for the first half of the iterations only: near singularities the damped null-space
    /// projector leaks into the task, and the second half polishes the residual to zero.
    pub fn solve(
        &mut self,
        m: &Model,
        d: &mut Data,
        target_pos: &Vector3<f64>,
        target_quat: &UnitQuaternion<f64>,
        q_warm: &Vector7,
        max_iters: u32,
    ) -> IkOutput {
        self.solve_with(m, d, target_pos, target_quat, q_warm, max_iters, true)
    }

    /// Like [`Ik::solve`] but without position limits: tells whether a pose is out of reach
    /// or only out of the joint ranges.
    pub fn solve_unlimited(
        &mut self,
        m: &Model,
        d: &mut Data,
        target_pos: &Vector3<f64>,
        target_quat: &UnitQuaternion<f64>,
        q_warm: &Vector7,
        max_iters: u32,
    ) -> IkOutput {
        self.solve_with(m, d, target_pos, target_quat, q_warm, max_iters, false)
    }

    /// [`Ik::solve`] with or without the position limits.
    #[allow(clippy::too_many_arguments)]
    fn solve_with(
        &mut self,
        m: &Model,
        d: &mut Data,
        target_pos: &Vector3<f64>,
        target_quat: &UnitQuaternion<f64>,
        q_warm: &Vector7,
        max_iters: u32,
        enforce_limits: bool,
    ) -> IkOutput {
        let tol = (self.cfg.tol_pos_m, self.cfg.tol_rot_rad);
        let mut run = |ik: &mut Self, posture_iters: u32| {
            ik.iterate(
                m,
                d,
                target_pos,
                target_quat,
                q_warm,
                max_iters,
                posture_iters,
                enforce_limits,
                tol,
            )
        };
        let a = run(self, max_iters / 2);
        if a.status == IkStatus::Converged {
            return a;
        }
        // The posture pull can drift along the self-motion into a badly conditioned region;
        // retry from the warm start without it and keep the better answer.
        let b = run(self, 0);
        better(a, b)
    }

    #[allow(clippy::too_many_arguments)]
    fn iterate(
        &mut self,
        m: &Model,
        d: &mut Data,
        target_pos: &Vector3<f64>,
        target_quat: &UnitQuaternion<f64>,
        q_warm: &Vector7,
        max_iters: u32,
        posture_iters: u32,
        enforce_limits: bool,
        tol: (f64, f64),
    ) -> IkOutput {
        let finite = target_pos.iter().all(|v| v.is_finite())
            && target_quat.coords.iter().all(|v| v.is_finite())
            && q_warm.iter().all(|v| v.is_finite());
        if !finite {
            return IkOutput {
                q: *q_warm,
                residual_pos_m: f64::INFINITY,
                residual_rot_rad: f64::INFINITY,
                iterations: 0,
                manipulability: 0.0,
                status: IkStatus::NonFinite,
                blocked: None,
            };
        }
        let margin = self.cfg.limit_margin_rad;
        let mut q = *q_warm;
        if enforce_limits {
            self.limits.clamp_position(&mut q, margin);
        }
        let mut iters = 0;
        let mut w = 0.0;
        let mut blocked = None;
        loop {
            let (p, r) = self.arm.tcp_pose_at(m, d, &q);
            let e = pose_error(target_pos, target_quat, &p, &r);
            let (rp, rr) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
            let converged = rp <= tol.0 && rr <= tol.1;
            if converged || iters >= max_iters {
                let at_limit = enforce_limits
                    && self
                        .limits
                        .first_position_violation(&q, margin + 1e-12)
                        .is_some();
                let status = if converged {
                    IkStatus::Converged
                } else if at_limit {
                    IkStatus::JointLimited
                } else {
                    IkStatus::MaxIterations
                };
                return IkOutput {
                    q,
                    residual_pos_m: rp,
                    residual_rot_rad: rr,
                    iterations: iters,
                    manipulability: w,
                    status,
                    blocked,
                };
            }
            // The site was just placed by `tcp_pose_at`'s kinematics; the Jacobian needs that.
            let mut j = Matrix6x7::zeros();
            if self
                .arm
                .tcp_jacobian(m, d, &mut self.jacobian, &mut j)
                .is_err()
            {
                return IkOutput {
                    q: *q_warm,
                    residual_pos_m: rp,
                    residual_rot_rad: rr,
                    iterations: iters,
                    manipulability: 0.0,
                    status: IkStatus::NonFinite,
                    blocked: None,
                };
            }
            // Active set for the position limits: a joint whose step would cross its bound is
            // moved onto the bound and removed from the task, and the step is recomputed with
            // the remaining joints (at most 7 passes; each one locks at least one joint).
            let mut active = [true; 7];
            let mut dq = Vector7::zeros();
            for _pass in 0..7 {
                let (step, wm) = self.dls_step(&j, &e, &q, &active, iters < posture_iters);
                w = wm;
                dq = step;
                let amax = dq.amax();
                if amax > self.cfg.max_step_rad {
                    dq *= self.cfg.max_step_rad / amax;
                }
                if !enforce_limits {
                    break;
                }
                let mut locked_any = false;
                for i in 0..7 {
                    if !active[i] {
                        continue;
                    }
                    let lo = self.limits.q_min[i] + margin;
                    let hi = self.limits.q_max[i] - margin;
                    let next = q[i] + dq[i];
                    if next < lo || next > hi {
                        active[i] = false;
                        locked_any = true;
                        q[i] = next.clamp(lo, hi);
                        blocked = blocked.or(Some((i, next, q[i])));
                    }
                }
                if !locked_any {
                    break;
                }
            }
            for i in 0..7 {
                if active[i] {
                    q[i] += dq[i];
                }
            }
            if enforce_limits {
                self.limits.clamp_position(&mut q, margin);
            }
            if !q.iter().all(|v| v.is_finite()) {
                return IkOutput {
                    q: *q_warm,
                    residual_pos_m: f64::INFINITY,
                    residual_rot_rad: f64::INFINITY,
                    iterations: iters,
                    manipulability: w,
                    status: IkStatus::NonFinite,
                    blocked,
                };
            }
            iters += 1;
        }
    }

    /// One damped-least-squares step with the null-space posture term over the `active`
    /// joints (inactive columns are zeroed); returns (dq, w).
    fn dls_step(
        &self,
        j_full: &Matrix6x7,
        e: &Vector6<f64>,
        q: &Vector7,
        active: &[bool; 7],
        posture: bool,
    ) -> (Vector7, f64) {
        let mut j = *j_full;
        for (c, on) in active.iter().enumerate() {
            if !on {
                j.column_mut(c).fill(0.0);
            }
        }
        let jjt: Matrix6<f64> = j * j.transpose();
        // w = √det(JJᵀ) = product of the Cholesky factor's diagonal; 0 when not positive definite.
        let w = match jjt.cholesky() {
            Some(c) => c.l_dirty().diagonal().iter().product::<f64>().abs(),
            None => 0.0,
        };
        let w0 = self.cfg.manipulability_threshold;
        // Manipulability-based damping, scaled down with the task error (Levenberg–Marquardt
        // style) so that near-singular but reachable poses still converge to machine precision.
        let lambda2 = if w < w0 {
            let k = 1.0 - w / w0;
            let err_scale = (e.norm() / self.cfg.damping_error_ref).min(1.0);
            self.cfg.damping_max * self.cfg.damping_max * k * k * err_scale
        } else {
            0.0
        };
        let a = jjt + Matrix6::identity() * lambda2.max(1e-12);
        let Some(chol) = a.cholesky() else {
            return (Vector7::zeros(), w);
        };
        let y = chol.solve(e);
        let dq_task = j.transpose() * y;
        if self.cfg.nullspace_gain == 0.0 || !posture {
            return (dq_task, w);
        }
        // N = I − J#J restricted to the active joints.
        let inv_j = chol.solve(&j);
        let jpj: Matrix7 = j.transpose() * inv_j;
        let mut n = Matrix7::identity() - jpj;
        for (c, on) in active.iter().enumerate() {
            if !on {
                n.row_mut(c).fill(0.0);
                n.column_mut(c).fill(0.0);
            }
        }
        // Fade the posture task out toward singularities: there the damped projector leaks into
        // the task, and drifting along the self-motion must not push the arm deeper in.
        let fade = (w / w0).min(1.0);
        let dq_null = n * ((self.posture - q) * (self.cfg.nullspace_gain * fade * fade));
        (dq_task + dq_null, w)
    }
}

/// The output with the smaller combined residual (metres + radians, both tiny when converged).
fn better(a: IkOutput, b: IkOutput) -> IkOutput {
    if b.residual_pos_m + b.residual_rot_rad < a.residual_pos_m + a.residual_rot_rad {
        b
    } else {
        a
    }
}

/// The 6-D error that takes the actual pose (`p`, `r`) to the target: position difference, then
/// the rotation vector of `target · r⁻¹` (world frame). The quantity every IK here drives to zero.
pub fn pose_error(
    target_pos: &Vector3<f64>,
    target_quat: &UnitQuaternion<f64>,
    p: &Vector3<f64>,
    r: &UnitQuaternion<f64>,
) -> Vector6<f64> {
    let ep = target_pos - p;
    let er = (target_quat * r.inverse()).scaled_axis();
    Vector6::new(ep.x, ep.y, ep.z, er.x, er.y, er.z)
}

/// Position and orientation residuals between a target and an actual pose.
pub fn residuals(
    target_pos: &Vector3<f64>,
    target_quat: &UnitQuaternion<f64>,
    p: &Vector3<f64>,
    r: &UnitQuaternion<f64>,
) -> (f64, f64) {
    ((target_pos - p).norm(), target_quat.angle_to(r))
}
