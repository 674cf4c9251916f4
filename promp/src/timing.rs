//! Time-scaling laws: how a motion advances along its path over normalised time τ ∈ [0, 1].

/// Minimum-jerk time scaling s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on τ ∈ [0, 1] (clamped outside), with
/// ds/dτ. Zero velocity and acceleration at both ends: the profile of a human point-to-point
/// reach (Flash & Hogan), used by the synthetic demonstrator and the executor's linear moves.
pub fn min_jerk(tau: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let t2 = t * t;
    let t3 = t2 * t;
    let s = t3 * (10.0 - 15.0 * t + 6.0 * t2);
    let ds = 30.0 * t2 * (1.0 - 2.0 * t + t2);
    (s, ds)
}

/// Phase with soft ends: s(τ) on τ ∈ [0, 1] (clamped outside) with ds/dτ, for executing a
/// trajectory whose velocity at its ends is not zero (a ProMP's mean usually is not).
///
/// The phase rate ds/dτ rises from 0 to a constant over the first `ramp` of τ along the
/// minimum-jerk profile, stays constant, and falls back to 0 over the last `ramp`; the constant
/// is `1/(1 − ramp)`, so s still runs from 0 to 1 in the same time. Its second and third
/// derivatives are continuous and zero at both ends, so a motion that follows s starts from
/// rest and comes to rest without a jump in velocity, acceleration or jerk. `ramp` is clamped to
/// [0, ½]; `ramp = 0` is the identity.
pub fn ramped_phase(tau: f64, ramp: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let r = if ramp.is_nan() {
        0.0
    } else {
        ramp.clamp(0.0, 0.5)
    };
    if r == 0.0 {
        return (t, 1.0);
    }
    let c = 1.0 / (1.0 - r);
    // ∫₀ᵘ min_jerk = 2.5u⁴ − 3u⁵ + u⁶; the rising end, and the falling one by symmetry.
    let rise = |t: f64| {
        let u = t / r;
        let u4 = u * u * u * u;
        (c * r * u4 * (2.5 - 3.0 * u + u * u), c * min_jerk(u).0)
    };
    if t < r {
        rise(t)
    } else if t > 1.0 - r {
        let (s, ds) = rise(1.0 - t);
        (1.0 - s, ds)
    } else {
        (c * (0.5 * r + (t - r)), c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramped_phase_starts_and_ends_at_rest_and_keeps_its_duration() {
        for ramp in [0.05, 0.1, 0.5] {
            assert_eq!(ramped_phase(0.0, ramp), (0.0, 0.0));
            assert_eq!(ramped_phase(1.0, ramp), (1.0, 0.0));
            assert!((ramped_phase(0.5, ramp).0 - 0.5).abs() < 1e-15);
            // Continuous at the ends of the ramps, and ds/dτ is the derivative of s.
            let h = 1e-7;
            for t in [0.3 * ramp, ramp, 0.5, 1.0 - ramp, 1.0 - 0.2 * ramp] {
                let fd = (ramped_phase(t + h, ramp).0 - ramped_phase(t - h, ramp).0) / (2.0 * h);
                assert!(
                    (fd - ramped_phase(t, ramp).1).abs() < 1e-6,
                    "ramp {ramp} t {t}"
                );
            }
            // Strictly increasing over 1000 ticks, also right at the ends.
            let s: Vec<f64> = (0..=1000)
                .map(|k| ramped_phase(k as f64 / 1000.0, ramp).0)
                .collect();
            assert!(s.windows(2).all(|w| w[1] > w[0]), "ramp {ramp}");
        }
        assert_eq!(ramped_phase(0.3, 0.0), (0.3, 1.0));
    }

    #[test]
    fn min_jerk_endpoints_and_midpoint() {
        assert_eq!(min_jerk(0.0), (0.0, 0.0));
        let (s, ds) = min_jerk(1.0);
        assert!((s - 1.0).abs() < 1e-15 && ds.abs() < 1e-12);
        assert!((min_jerk(0.5).0 - 0.5).abs() < 1e-15);
        // ds/dτ against a central difference.
        let h = 1e-6;
        let fd = (min_jerk(0.3 + h).0 - min_jerk(0.3 - h).0) / (2.0 * h);
        assert!((fd - min_jerk(0.3).1).abs() < 1e-8);
        assert_eq!(min_jerk(-1.0), (0.0, 0.0));
        assert_eq!(min_jerk(2.0).0, 1.0);
    }
}
