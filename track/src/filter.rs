//! The One-Euro filter (Casiez, Roussel, Vogel, CHI 2012) over 3-D keypoints: a first-order
//! low-pass whose cutoff rises with the (low-passed) speed, so a resting hand is smoothed hard
//! and a moving one lags little.

use glam::DVec3;

/// One-Euro parameters (defaults: [`OneEuroConfig::default`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OneEuroConfig {
    /// Cutoff frequency at rest (Hz): lower removes more jitter from a still hand.
    pub min_cutoff_hz: f64,
    /// How fast the cutoff rises with speed (Hz per m/s): higher lags less when moving.
    pub beta: f64,
    /// Cutoff of the speed estimate's own low-pass (Hz).
    pub d_cutoff_hz: f64,
}

impl Default for OneEuroConfig {
    fn default() -> Self {
        // At rest a 1 Hz cutoff removes frame-to-frame jitter; at a drawing hand's 5–10 cm/s the
        // cutoff reaches 3.5–6 Hz, where a 30 fps first-order filter lags by a few millimetres.
        OneEuroConfig {
            min_cutoff_hz: 1.0,
            beta: 50.0,
            d_cutoff_hz: 1.0,
        }
    }
}

impl OneEuroConfig {
    /// Checks the parameters, naming the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v, positive) in [
            ("min_cutoff_hz", self.min_cutoff_hz, true),
            ("beta", self.beta, false),
            ("d_cutoff_hz", self.d_cutoff_hz, true),
        ] {
            if !v.is_finite() || v < 0.0 || (positive && v == 0.0) {
                return Err(format!(
                    "{name} = {v}: must be a finite number {}",
                    if positive { "above 0" } else { "at least 0" }
                ));
            }
        }
        Ok(())
    }
}

/// Smoothing factor of a first-order low-pass with cutoff `hz` sampled every `dt` seconds.
fn alpha(hz: f64, dt: f64) -> f64 {
    let tau = 1.0 / (2.0 * std::f64::consts::PI * hz);
    1.0 / (1.0 + tau / dt)
}

/// The filter state of one 3-D point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OneEuro {
    config: OneEuroConfig,
    /// Last output and the low-passed velocity, `None` before the first sample.
    state: Option<(DVec3, DVec3)>,
}

impl OneEuro {
    /// A filter with no sample yet.
    pub fn new(config: OneEuroConfig) -> Self {
        OneEuro {
            config,
            state: None,
        }
    }

    /// Forgets the past: the next sample passes unchanged (after a gap).
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// Filters sample `x`, taken `dt` seconds after the previous one (a non-positive `dt`
    /// restarts the filter at `x`).
    pub fn update(&mut self, x: DVec3, dt: f64) -> DVec3 {
        let c = self.config;
        let next = match self.state {
            Some((prev, velocity)) if dt > 0.0 => {
                let raw = (x - prev) / dt;
                let velocity = velocity.lerp(raw, alpha(c.d_cutoff_hz, dt));
                let cutoff = c.min_cutoff_hz + c.beta * velocity.length();
                (prev.lerp(x, alpha(cutoff, dt)), velocity)
            }
            _ => (x, DVec3::ZERO),
        };
        self.state = Some(next);
        next.0
    }
}

/// One-Euro filters for a hand's keypoints, reset across frames without a hand.
#[derive(Debug, Clone, PartialEq)]
pub struct KeypointFilter<const N: usize> {
    filters: [OneEuro; N],
    last_t: Option<f64>,
}

impl<const N: usize> KeypointFilter<N> {
    /// Filters with no sample yet.
    pub fn new(config: OneEuroConfig) -> Self {
        KeypointFilter {
            filters: [OneEuro::new(config); N],
            last_t: None,
        }
    }

    /// The filtered keypoints at time `t` (seconds).
    pub fn update(&mut self, t: f64, points: &[DVec3; N]) -> [DVec3; N] {
        let dt = self.last_t.map_or(0.0, |last| t - last);
        self.last_t = Some(t);
        let mut out = *points;
        for (o, f) in out.iter_mut().zip(&mut self.filters) {
            *o = f.update(*o, dt);
        }
        out
    }

    /// A frame without a hand: the next hand starts afresh.
    pub fn gap(&mut self) {
        self.last_t = None;
        self.filters.iter_mut().for_each(OneEuro::reset);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Lcg(u64);
    impl Lcg {
        fn symmetric(&mut self, a: f64) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            a * (2.0 * ((self.0 >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
        }
    }

    const FPS: f64 = 30.0;

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
    }

    #[test]
    fn removes_jitter_from_a_still_point() {
        let mut rng = Lcg(3);
        let truth = DVec3::new(0.02, -0.01, 0.55);
        let mut f = OneEuro::new(OneEuroConfig::default());
        let (mut raw, mut out) = (Vec::new(), Vec::new());
        for i in 0..300 {
            let x = truth
                + DVec3::new(
                    rng.symmetric(3e-3),
                    rng.symmetric(3e-3),
                    rng.symmetric(3e-3),
                );
            let y = f.update(x, 1.0 / FPS);
            if i >= 30 {
                raw.push((x - truth).length());
                out.push((y - truth).length());
            }
        }
        assert!(
            rms(&out) < 0.5 * rms(&raw),
            "{} vs {}",
            rms(&out),
            rms(&raw)
        );
    }

    #[test]
    fn lags_less_than_a_plain_low_pass_on_a_fast_ramp() {
        // 20 cm/s along x; the plain low-pass is the same filter without the speed term.
        let speed = 0.2;
        let config = OneEuroConfig::default();
        let plain = OneEuroConfig {
            beta: 0.0,
            ..config
        };
        let (mut euro, mut low) = (OneEuro::new(config), OneEuro::new(plain));
        let (mut lag_euro, mut lag_low) = (0.0, 0.0);
        for i in 0..60 {
            let x = DVec3::X * speed * i as f64 / FPS;
            lag_euro = (x - euro.update(x, 1.0 / FPS)).length();
            lag_low = (x - low.update(x, 1.0 / FPS)).length();
        }
        // A first-order low-pass at 1 Hz settles to speed·τ ≈ 3 cm behind; One-Euro's higher cutoff
        // keeps it within a few millimetres.
        assert!(lag_low > 0.025, "{lag_low}");
        assert!(lag_euro < 0.2 * lag_low, "{lag_euro} vs {lag_low}");
    }

    #[test]
    fn a_gap_restarts_the_filter_and_time_steps_come_from_the_clock() {
        let mut f = KeypointFilter::<1>::new(OneEuroConfig::default());
        f.update(0.0, &[DVec3::ZERO]);
        let smoothed = f.update(1.0 / FPS, &[DVec3::X * 0.1])[0];
        assert!(smoothed.x > 0.0 && smoothed.x < 0.1);
        f.gap();
        assert_eq!(f.update(2.0, &[DVec3::Y])[0], DVec3::Y);
        // The same step over a longer interval moves further towards the sample.
        let mut slow = KeypointFilter::<1>::new(OneEuroConfig::default());
        slow.update(0.0, &[DVec3::ZERO]);
        assert!(slow.update(4.0 / FPS, &[DVec3::X * 0.1])[0].x > smoothed.x);
        assert!(OneEuroConfig::default().validate().is_ok());
        let bad = OneEuroConfig {
            min_cutoff_hz: 0.0,
            ..OneEuroConfig::default()
        };
        assert!(bad.validate().unwrap_err().contains("min_cutoff_hz"));
    }
}
