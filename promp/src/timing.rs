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

#[cfg(test)]
mod tests {
    use super::*;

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
