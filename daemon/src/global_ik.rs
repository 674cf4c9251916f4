//! Global inverse kinematics for poses nobody tracks yet: the start of a motion, the goal of a
//! move, an IK query. Off the real-time thread; the loop keeps its warm-started [`crate::ik::Ik`].
//!
//! A local solver started far from the answer stops in local minima (a joint pinned at its
//! limit, the elbow on the wrong side). So this one restarts: first from the seed, then from the
//! posture and the seed turned toward the target, then from seeded pseudo-random configurations
//! inside the limits — the same sequence on every call, so the same request gives the same
//! answer wherever the arm is. Each attempt is a box-constrained Levenberg–Marquardt on the 6-D
//! pose error e = [p* − p ; log(R* Rᵀ)]: joints on a bound whose descent direction points out
//! are held (active set), the step is solved over the others and projected onto the limits (with
//! the loop's margin), and an attempt that stops making progress gives way to the next one.
//!
//! An attempt from the seed that converges is the answer (its descent is continuous with the
//! seed). Otherwise, once a restart has converged, a few more are tried and the solution closest
//! to the seed wins. A pose no attempt reaches is reported unreachable with the smallest residual
//! found, after a bounded number of iterations.

use mimic_sim::panda::{self, Arm, JacobianScratch, Matrix6x7, Vector7};
use mimic_sim::{Data, Model};
use nalgebra::{UnitQuaternion, Vector3, Vector6};

use crate::ik::pose_error;
use crate::limits::JointLimits;

/// 7×7 joint-space matrix (the Gauss–Newton Hessian).
type Matrix7 = nalgebra::SMatrix<f64, 7, 7>;

/// Largest residual at which a pose counts as reached: m, rad.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Tolerance {
    /// Position residual, m.
    pub pos_m: f64,
    /// Orientation residual, rad.
    pub rot_rad: f64,
}

impl Tolerance {
    /// Whether residuals `(pos_m, rot_rad)` are within this tolerance.
    pub fn accepts(&self, pos_m: f64, rot_rad: f64) -> bool {
        pos_m <= self.pos_m && rot_rad <= self.rot_rad
    }
}

/// Tuning of the global solver; see the module docs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GlobalIkConfig {
    /// Most attempts (the seed, the heuristic starts and the random restarts together).
    pub max_attempts: u32,
    /// Most Levenberg–Marquardt iterations of one attempt.
    pub iterations_per_attempt: u32,
    /// Attempts tried after the first restart that converged, to find a solution nearer the seed.
    pub extra_attempts: u32,
    /// Seed of the restarts' pseudo-random configurations.
    pub restart_seed: u64,
    /// Residual an attempt polishes to before it stops: m, rad (far below any acceptance
    /// tolerance; Levenberg–Marquardt gets there in a step or two once close).
    pub polish: Tolerance,
    /// An attempt whose error norm did not fall below this fraction of its value
    /// [`GlobalIkConfig::stall_window`] iterations earlier is stuck.
    pub stall_ratio: f64,
    /// Iterations over which progress is judged.
    pub stall_window: u32,
    /// Largest joint change of one step, rad (keeps the linearisation honest far away).
    pub max_step_rad: f64,
    /// Distance kept from each joint position limit, rad (the loop's, so the start it finds
    /// is one the loop's IK does not clamp).
    pub limit_margin_rad: f64,
}

impl Default for GlobalIkConfig {
    fn default() -> Self {
        GlobalIkConfig {
            max_attempts: 64,
            iterations_per_attempt: 60,
            extra_attempts: 2,
            restart_seed: 0x6d69_6d69_635f_696b,
            polish: Tolerance {
                pos_m: 1e-10,
                rot_rad: 1e-9,
            },
            stall_ratio: 0.7,
            stall_window: 8,
            max_step_rad: 0.5,
            limit_margin_rad: crate::ik::IkConfig::default().limit_margin_rad,
        }
    }
}

/// What a global solve found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GlobalIkOutput {
    /// The solution (or, unreachable, the configuration with the smallest residual), inside the
    /// limits less the margin, rad.
    pub q: Vector7,
    /// ‖p* − p(q)‖, m.
    pub residual_pos_m: f64,
    /// Angle of R* R(q)ᵀ, rad.
    pub residual_rot_rad: f64,
    /// Whether the residual is within the requested tolerance.
    pub reached: bool,
    /// Levenberg–Marquardt iterations over all attempts.
    pub iterations: u32,
    /// Attempts made (1 = the seed's own).
    pub attempts: u32,
}

/// One attempt's end: configuration, residuals, combined error norm.
#[derive(Clone, Copy, Debug)]
struct Attempt {
    q: Vector7,
    pos_m: f64,
    rot_rad: f64,
    iterations: u32,
}

impl Attempt {
    fn error(&self) -> f64 {
        self.pos_m.hypot(self.rot_rad)
    }
}

/// The global solver: the arm binding, its limits and the Jacobian's scratch.
#[derive(Debug)]
pub struct GlobalIk {
    cfg: GlobalIkConfig,
    arm: Arm,
    limits: JointLimits,
    jacobian: JacobianScratch,
    posture: Vector7,
}

impl GlobalIk {
    /// Builds the solver for `arm` in model `m`, with `posture` as the first heuristic restart
    /// (`None`: `mimic_sim::panda::HOME_Q`).
    pub fn new(m: &Model, arm: &Arm, cfg: GlobalIkConfig, posture: Option<[f64; 7]>) -> GlobalIk {
        GlobalIk {
            cfg,
            arm: *arm,
            limits: JointLimits::of(arm),
            jacobian: JacobianScratch::new(m),
            posture: Vector7::from(posture.unwrap_or(panda::HOME_Q)),
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &GlobalIkConfig {
        &self.cfg
    }

    /// The joint limits in use.
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// Solves for the TCP pose (`target_pos`, `target_quat`) within `tol`, preferring solutions
    /// near `seed` (see the module docs), with the whole budget of
    /// [`GlobalIkConfig::max_attempts`] × [`GlobalIkConfig::iterations_per_attempt`]
    /// iterations. `d` is scratch data of `m` (its qpos is overwritten). Non-finite input is
    /// answered unreachable with infinite residuals and `seed` unchanged.
    pub fn solve(
        &mut self,
        m: &Model,
        d: &mut Data,
        target_pos: &Vector3<f64>,
        target_quat: &UnitQuaternion<f64>,
        seed: &Vector7,
        tol: Tolerance,
    ) -> GlobalIkOutput {
        let budget = self.budget();
        self.solve_within(m, d, target_pos, target_quat, seed, tol, budget)
    }

    /// The most iterations a [`GlobalIk::solve`] takes.
    pub fn budget(&self) -> u32 {
        self.cfg
            .max_attempts
            .saturating_mul(self.cfg.iterations_per_attempt)
    }

    /// [`GlobalIk::solve`] with at most `max_iterations` iterations over all attempts.
    #[allow(clippy::too_many_arguments)]
    pub fn solve_within(
        &mut self,
        m: &Model,
        d: &mut Data,
        target_pos: &Vector3<f64>,
        target_quat: &UnitQuaternion<f64>,
        seed: &Vector7,
        tol: Tolerance,
        max_iterations: u32,
    ) -> GlobalIkOutput {
        let finite = target_pos.iter().all(|v| v.is_finite())
            && target_quat.coords.iter().all(|v| v.is_finite())
            && seed.iter().all(|v| v.is_finite());
        if !finite {
            return GlobalIkOutput {
                q: *seed,
                residual_pos_m: f64::INFINITY,
                residual_rot_rad: f64::INFINITY,
                reached: false,
                iterations: 0,
                attempts: 0,
            };
        }
        let mut rng = SplitMix64(self.cfg.restart_seed);
        let mut iterations = 0;
        let mut best: Option<Attempt> = None;
        let mut nearest: Option<(Attempt, f64)> = None;
        let mut extra_left = self.cfg.extra_attempts;
        let mut attempts = 0;
        while attempts < self.cfg.max_attempts && iterations < max_iterations {
            let start = self.start(m, d, attempts, seed, target_pos, &mut rng);
            let cap = self
                .cfg
                .iterations_per_attempt
                .min(max_iterations - iterations);
            let a = self.attempt(m, d, target_pos, target_quat, &start, tol, cap);
            attempts += 1;
            iterations += a.iterations;
            if best.is_none_or(|b| a.error() < b.error()) {
                best = Some(a);
            }
            if tol.accepts(a.pos_m, a.rot_rad) {
                if attempts == 1 {
                    // The seed's own descent: continuous with the seed, the natural answer.
                    nearest = Some((a, 0.0));
                    break;
                }
                let dist = (a.q - seed).norm();
                if nearest.is_none_or(|(_, nd)| dist < nd) {
                    nearest = Some((a, dist));
                }
            }
            if nearest.is_some() {
                if extra_left == 0 {
                    break;
                }
                extra_left -= 1;
            }
        }
        let (a, reached) = match (nearest, best) {
            (Some((a, _)), _) => (a, true),
            (None, Some(b)) => (b, false),
            // No budget: nothing tried; the seed's own residual.
            (None, None) => {
                let mut q = *seed;
                self.limits
                    .clamp_position(&mut q, self.cfg.limit_margin_rad);
                let (e, _) = self.error_at(m, d, target_pos, target_quat, &q);
                let a = Attempt {
                    q,
                    pos_m: e.fixed_rows::<3>(0).norm(),
                    rot_rad: e.fixed_rows::<3>(3).norm(),
                    iterations: 0,
                };
                (a, tol.accepts(a.pos_m, a.rot_rad))
            }
        };
        GlobalIkOutput {
            q: a.q,
            residual_pos_m: a.pos_m,
            residual_rot_rad: a.rot_rad,
            reached,
            iterations,
            attempts,
        }
    }

    /// The start of attempt `k`: the seed, the posture, the seed turned about joint 1 toward the
    /// target, then pseudo-random configurations inside the limits.
    fn start(
        &self,
        m: &Model,
        d: &mut Data,
        k: u32,
        seed: &Vector7,
        target_pos: &Vector3<f64>,
        rng: &mut SplitMix64,
    ) -> Vector7 {
        let (lo, hi) = self.bounds();
        match k {
            0 => *seed,
            1 => self.posture,
            2 => {
                let (p, _) = self.arm.tcp_pose_at(m, d, seed);
                let turn = target_pos.y.atan2(target_pos.x) - p.y.atan2(p.x);
                let mut q = *seed;
                q[0] = wrap_into(q[0] + turn, lo[0], hi[0]);
                q
            }
            _ => Vector7::from_fn(|i, _| lo[i] + (hi[i] - lo[i]) * rng.unit()),
        }
    }

    /// The box the solutions stay in: the limits less the margin.
    fn bounds(&self) -> (Vector7, Vector7) {
        let m = self.cfg.limit_margin_rad;
        (
            self.limits.q_min.add_scalar(m),
            self.limits.q_max.add_scalar(-m),
        )
    }

    /// The pose error at `q`, and its squared norm; leaves `d`'s kinematics at `q`.
    fn error_at(
        &self,
        m: &Model,
        d: &mut Data,
        target_pos: &Vector3<f64>,
        target_quat: &UnitQuaternion<f64>,
        q: &Vector7,
    ) -> (Vector6<f64>, f64) {
        let (p, r) = self.arm.tcp_pose_at(m, d, q);
        let e = pose_error(target_pos, target_quat, &p, &r);
        (e, e.norm_squared())
    }

    /// One box-constrained Levenberg–Marquardt descent from `start`, at most `max_iterations`
    /// long. Slow progress ends it only while it is outside `tol`: inside, it polishes as long
    /// as steps help.
    #[allow(clippy::too_many_arguments)]
    fn attempt(
        &mut self,
        m: &Model,
        d: &mut Data,
        target_pos: &Vector3<f64>,
        target_quat: &UnitQuaternion<f64>,
        start: &Vector7,
        tol: Tolerance,
        max_iterations: u32,
    ) -> Attempt {
        const LAMBDA_START: f64 = 1e-3;
        const LAMBDA_MIN: f64 = 1e-12;
        const LAMBDA_MAX: f64 = 1e8;
        let (lo, hi) = self.bounds();
        let mut q = start.zip_zip_map(&lo, &hi, |v, l, h| v.clamp(l, h));
        let (mut e, mut err2) = self.error_at(m, d, target_pos, target_quat, &q);
        let mut lambda = LAMBDA_START;
        let mut iterations = 0;
        // Error norm at each of the last `stall_window` iterations, as a ring.
        let window = self.cfg.stall_window.clamp(1, 32) as usize;
        let mut history = [f64::INFINITY; 32];
        let polish = self.cfg.polish;
        let mut kinematics_at_q = true;
        while iterations < max_iterations {
            let (pos_m, rot_rad) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
            if polish.accepts(pos_m, rot_rad) {
                break;
            }
            let slot = iterations as usize % window;
            let stuck = err2.sqrt() > self.cfg.stall_ratio * history[slot];
            if stuck && !tol.accepts(pos_m, rot_rad) {
                break;
            }
            history[slot] = err2.sqrt();
            if !kinematics_at_q {
                self.arm.tcp_pose_at(m, d, &q);
            }
            let mut j = Matrix6x7::zeros();
            if self
                .arm
                .tcp_jacobian(m, d, &mut self.jacobian, &mut j)
                .is_err()
            {
                break;
            }
            iterations += 1;
            // Damp until a step lowers the error (or the damping says there is none).
            let mut accepted = false;
            while lambda <= LAMBDA_MAX {
                let Some(dq) = bounded_step(&j, &e, &q, (&lo, &hi), lambda, self.cfg.max_step_rad)
                else {
                    lambda *= 10.0;
                    continue;
                };
                let q_try = (q + dq).zip_zip_map(&lo, &hi, |v, l, h| v.clamp(l, h));
                let (e_try, err2_try) = self.error_at(m, d, target_pos, target_quat, &q_try);
                if err2_try < err2 && q_try.iter().all(|v| v.is_finite()) {
                    (q, e, err2) = (q_try, e_try, err2_try);
                    lambda = (lambda * 0.3).max(LAMBDA_MIN);
                    kinematics_at_q = true;
                    accepted = true;
                    break;
                }
                kinematics_at_q = false;
                lambda *= 10.0;
            }
            if !accepted {
                break;
            }
        }
        Attempt {
            q,
            pos_m: e.fixed_rows::<3>(0).norm(),
            rot_rad: e.fixed_rows::<3>(3).norm(),
            iterations,
        }
    }
}

/// One damped Gauss–Newton step from `q` for the error `e` with Jacobian `j`, inside the box
/// `bounds`: a joint whose step would cross its bound is moved onto it and held there, and the
/// other joints are solved again for what remains of the error (at most 7 passes, each holds at
/// least one more joint). The free joints' step is at most `max_step` rad. `None` when the
/// damped system is not positive definite.
fn bounded_step(
    j: &Matrix6x7,
    e: &Vector6<f64>,
    q: &Vector7,
    bounds: (&Vector7, &Vector7),
    lambda: f64,
    max_step: f64,
) -> Option<Vector7> {
    let (lo, hi) = bounds;
    let mut held = [false; 7];
    // The held joints' moves onto their bounds.
    let mut to_bound = Vector7::zeros();
    let mut dq = Vector7::zeros();
    for _pass in 0..7 {
        let mut jf = *j;
        for (i, h) in held.iter().enumerate() {
            if *h {
                jf.column_mut(i).fill(0.0);
            }
        }
        let remaining = e - j * to_bound;
        let a: Matrix7 = jf.transpose() * jf + Matrix7::identity() * lambda;
        let mut free = a.cholesky()?.solve(&(jf.transpose() * remaining));
        let amax = free.amax();
        if amax > max_step {
            free *= max_step / amax;
        }
        dq = free + to_bound;
        let mut crossed = false;
        for i in 0..7 {
            if held[i] {
                continue;
            }
            let next = q[i] + dq[i];
            if next < lo[i] || next > hi[i] {
                held[i] = true;
                to_bound[i] = next.clamp(lo[i], hi[i]) - q[i];
                crossed = true;
            }
        }
        if !crossed {
            break;
        }
    }
    Some(dq)
}

/// `v` moved by a whole turn into [lo, hi] when one fits, else clamped.
fn wrap_into(v: f64, lo: f64, hi: f64) -> f64 {
    let w = lo + (v - lo).rem_euclid(std::f64::consts::TAU);
    if w <= hi {
        w
    } else {
        v.clamp(lo, hi)
    }
}

/// SplitMix64: the restarts' deterministic pseudo-random sequence (also what the IK tests and
/// benchmarks draw their configurations from), seeded by its state.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next number, uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The next number, uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}
