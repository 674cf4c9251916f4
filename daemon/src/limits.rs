//! Joint limits of the arm: position (from the model), velocity, acceleration and jerk
//! (Franka's published limits), and the per-tick limiter.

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

    /// Limits the step from `q_prev` to `q` so no joint exceeds `scale · qd_max` over `dt`,
    /// scaling the whole step uniformly (keeps the Cartesian direction). Returns the scale used.
    pub fn limit_velocity(&self, q_prev: &Vector7, q: &mut Vector7, dt: f64, scale: f64) -> f64 {
        let mut s: f64 = 1.0;
        for i in 0..7 {
            let step = (q[i] - q_prev[i]).abs();
            let allowed = scale * self.qd_max[i] * dt;
            if step > allowed {
                s = s.min(allowed / step);
            }
        }
        if s < 1.0 {
            *q = q_prev + (*q - q_prev) * s;
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn velocity_limit_scales_uniformly() {
        let l = JointLimits::panda();
        let prev = Vector7::zeros();
        let mut q = Vector7::from([0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.001]);
        let s = l.limit_velocity(&prev, &mut q, 0.001, 1.0);
        assert!((s - 2.175e-3 / 0.01).abs() < 1e-12);
        assert!((q[0] - 2.175e-3).abs() < 1e-12);
        assert!((q[6] - 0.001 * s).abs() < 1e-15);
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
