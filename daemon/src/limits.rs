//! Joint limits of the arm: position (from the model), velocity, acceleration and jerk
//! (Franka's published limits), and the per-tick guard on commanded steps: the loop never slows
//! a motion down silently; a step beyond a limit stops it with a fault that names the joint, and
//! the feasibility dry run refuses such a motion before it starts.

use mimic_sim::panda::{self, Arm, Vector7};

/// Kinematic limits of the seven arm joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower position limits from the model, rad.
    pub q_min: Vector7,
    /// Upper position limits from the model, rad.
    pub q_max: Vector7,
    /// Velocity limits, rad/s.
    pub qd_max: Vector7,
    /// Acceleration limits, rad/s².
    pub qdd_max: Vector7,
    /// Jerk limits, rad/s³.
    pub qddd_max: Vector7,
}

impl JointLimits {
    /// Franka's published limits (position limits as in `mimic_sim::panda`).
    pub fn panda() -> JointLimits {
        JointLimits {
            q_min: Vector7::from(panda::Q_MIN),
            q_max: Vector7::from(panda::Q_MAX),
            qd_max: Vector7::from(panda::QD_MAX),
            qdd_max: Vector7::from(panda::QDD_MAX),
            qddd_max: Vector7::from(panda::QDDD_MAX),
        }
    }

    /// The arm's position limits as the model has them (read once by [`Arm::new`]), with
    /// Franka's velocity, acceleration and jerk limits.
    pub fn of(arm: &Arm) -> JointLimits {
        JointLimits {
            q_min: Vector7::from(arm.q_min),
            q_max: Vector7::from(arm.q_max),
            ..JointLimits::panda()
        }
    }

    /// Clamps `q` into `[q_min + margin, q_max − margin]` in place; returns how many joints moved.
    pub fn clamp_position(&self, q: &mut Vector7, margin: f64) -> u32 {
        let mut n = 0;
        for i in 0..7 {
            let lo = self.q_min[i] + margin;
            let hi = self.q_max[i] - margin;
            let c = q[i].clamp(lo, hi);
            if c != q[i] {
                n += 1;
                q[i] = c;
            }
        }
        n
    }

    /// First joint outside `[q_min + margin, q_max − margin]`: (joint index, value, violated limit).
    pub fn first_position_violation(&self, q: &Vector7, margin: f64) -> Option<(usize, f64, f64)> {
        (0..7).find_map(|i| {
            if q[i] < self.q_min[i] + margin {
                Some((i, q[i], self.q_min[i] + margin))
            } else if q[i] > self.q_max[i] - margin {
                Some((i, q[i], self.q_max[i] - margin))
            } else {
                None
            }
        })
    }

    /// The limit of `quantity` for joint `j` (0-based), rad/s, rad/s² or rad/s³.
    pub fn limit(&self, quantity: MotionQuantity, j: usize) -> f64 {
        match quantity {
            MotionQuantity::Velocity => self.qd_max[j],
            MotionQuantity::Acceleration => self.qdd_max[j],
            MotionQuantity::Jerk => self.qddd_max[j],
        }
    }

    /// The first joint whose `value` of `quantity` exceeds `scale` × its limit, and by how much:
    /// the per-tick guard of the loop (no allocation).
    pub fn first_exceeded(
        &self,
        quantity: MotionQuantity,
        value: &Vector7,
        scale: f64,
    ) -> Option<MotionLimitExceeded> {
        (0..7).find_map(|joint| {
            let limit = scale * self.limit(quantity, joint);
            // A NaN exceeds every limit.
            let v = value[joint].abs();
            (v.is_nan() || v > limit).then_some(MotionLimitExceeded {
                joint,
                quantity,
                value: v,
                limit,
            })
        })
    }

    /// The loop's per-tick guard on a commanded step: the first joint whose velocity or
    /// acceleration ([`step_derivatives`]) exceeds `scale` × its limit.
    pub fn check_step(
        &self,
        qd: &Vector7,
        qdd: &Vector7,
        scale: f64,
    ) -> Option<MotionLimitExceeded> {
        self.first_exceeded(MotionQuantity::Velocity, qd, scale)
            .or_else(|| self.first_exceeded(MotionQuantity::Acceleration, qdd, scale))
    }
}

/// The joint velocity and acceleration that commanding `q` one tick `dt` after a command at
/// `q_prev` moving with `qd_prev` implies (backward differences): the one rule the loop
/// commands by and the feasibility dry run predicts with.
pub fn step_derivatives(
    q_prev: &Vector7,
    qd_prev: &Vector7,
    q: &Vector7,
    dt: f64,
) -> (Vector7, Vector7) {
    let qd = (q - q_prev) / dt;
    let qdd = (qd - qd_prev) / dt;
    (qd, qdd)
}

/// A derivative of the joint motion that has a limit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum MotionQuantity {
    /// Joint speed.
    Velocity,
    /// Joint acceleration.
    Acceleration,
    /// Joint jerk.
    Jerk,
}

impl MotionQuantity {
    /// Its unit.
    pub fn unit(self) -> &'static str {
        match self {
            MotionQuantity::Velocity => "rad/s",
            MotionQuantity::Acceleration => "rad/s²",
            MotionQuantity::Jerk => "rad/s³",
        }
    }

    /// How fast a quantity of a motion grows when the motion is sped up: velocity with the
    /// speed, acceleration with its square, jerk with its cube.
    pub fn order(self) -> i32 {
        match self {
            MotionQuantity::Velocity => 1,
            MotionQuantity::Acceleration => 2,
            MotionQuantity::Jerk => 3,
        }
    }

    /// Its name with an indefinite article ("a speed", "an acceleration").
    pub fn with_article(self) -> &'static str {
        match self {
            MotionQuantity::Velocity => "a speed",
            MotionQuantity::Acceleration => "an acceleration",
            MotionQuantity::Jerk => "a jerk",
        }
    }

    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            MotionQuantity::Velocity => "speed",
            MotionQuantity::Acceleration => "acceleration",
            MotionQuantity::Jerk => "jerk",
        }
    }
}

/// A joint beyond a motion limit: which joint, which quantity, how much, and the limit.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MotionLimitExceeded {
    /// Joint index, 0-based (`joint1` = 0).
    pub joint: usize,
    /// Velocity, acceleration or jerk.
    pub quantity: MotionQuantity,
    /// Its magnitude (rad/s, rad/s², rad/s³).
    pub value: f64,
    /// The limit it exceeds (scaled as checked).
    pub limit: f64,
}

impl std::fmt::Display for MotionLimitExceeded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let unit = self.quantity.unit();
        write!(
            f,
            "{} {} {:.2} {unit} (limit {:.3} {unit})",
            joint_name(self.joint),
            self.quantity.name(),
            self.value,
            self.limit
        )
    }
}

/// The name of joint `j` (0-based) as the model has it.
pub fn joint_name(j: usize) -> &'static str {
    panda::JOINT_NAMES.get(j).copied().unwrap_or("joint?")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_step_guard_names_the_first_joint_beyond_its_limit() {
        let l = JointLimits::panda();
        let prev = Vector7::zeros();
        // joint4 steps 2.3 mrad in one 1 ms tick: 2.3 rad/s against 2.175 rad/s.
        let mut q = Vector7::zeros();
        q[3] = 2.3e-3;
        let (qd, qdd) = step_derivatives(&prev, &prev, &q, 1e-3);
        let e = l.check_step(&qd, &qdd, 1.0).expect("too fast");
        assert_eq!((e.joint, e.quantity), (3, MotionQuantity::Velocity));
        assert!((e.value - 2.3).abs() < 1e-9 && e.limit == 2.175);
        assert_eq!(e.to_string(), "joint4 speed 2.30 rad/s (limit 2.175 rad/s)");
        // Within the speed limit, but from rest in one tick: 1 rad/s² · 1000 = too much.
        q[3] = 1e-3;
        let (qd, qdd) = step_derivatives(&prev, &prev, &q, 1e-3);
        let e = l.check_step(&qd, &qdd, 1.0).expect("too abrupt");
        assert_eq!((e.joint, e.quantity), (3, MotionQuantity::Acceleration));
        assert!((e.value - 1000.0).abs() < 1e-6 && e.limit == 12.5);
        // The same step while already moving at 1 rad/s is fine.
        let moving = Vector7::from([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let (qd, qdd) = step_derivatives(&prev, &moving, &q, 1e-3);
        assert!(l.check_step(&qd, &qdd, 1.0).is_none());
        let nan = Vector7::from_element(f64::NAN);
        assert!(l.check_step(&nan, &qdd, 1.0).is_some());
    }

    #[test]
    fn clamp_and_violation() {
        let l = JointLimits::panda();
        let mut q = Vector7::from(panda::HOME_Q);
        q[3] = 0.5;
        assert_eq!(l.first_position_violation(&q, 0.01).map(|v| v.0), Some(3));
        assert_eq!(l.clamp_position(&mut q, 0.01), 1);
        assert!((q[3] - (panda::Q_MAX[3] - 0.01)).abs() < 1e-12);
        assert!(l.first_position_violation(&q, 0.01).is_none());
    }
}
