//! Similarity transforms (rotation, translation, scale) between point sets: the closed-form
//! least-squares fit of Umeyama (1991) and a robust version that enumerates minimal sets
//! (RANSAC without random draws: every triple, so the result is deterministic and bounded).

use glam::{DMat3, DVec3};
use nalgebra::Matrix3;

/// `p ↦ scale · rotation · p + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Uniform scale (> 0).
    pub scale: f64,
    /// Proper rotation (det = +1).
    pub rotation: DMat3,
    /// Translation (metres).
    pub translation: DVec3,
}

impl Similarity {
    /// The transformed point.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.scale * (self.rotation * p) + self.translation
    }
}

/// Source spreads below this (m², mean squared distance from the centroid) are degenerate.
const MIN_SPREAD_M2: f64 = 1e-12;

/// The least-squares similarity mapping `src[i]` onto `dst[i]` (Umeyama 1991, eqs 40–42);
/// `None` for fewer than three pairs or a degenerate (coincident or collinear) source.
pub fn umeyama(src: &[DVec3], dst: &[DVec3]) -> Option<Similarity> {
    weighted_umeyama(src, dst, &vec![1.0; src.len()])
}

/// [`umeyama`] with a non-negative weight per pair (the weighted means and covariance);
/// `None` also when fewer than three pairs have weight.
pub fn weighted_umeyama(src: &[DVec3], dst: &[DVec3], weights: &[f64]) -> Option<Similarity> {
    let n = src.len();
    if n < 3 || dst.len() != n || weights.len() != n {
        return None;
    }
    if weights.iter().filter(|&&w| w > 0.0).count() < 3 {
        return None;
    }
    let total: f64 = weights.iter().sum();
    let inv = 1.0 / total;
    let mean = |v: &[DVec3]| v.iter().zip(weights).map(|(p, w)| *p * *w).sum::<DVec3>() * inv;
    let (mu_s, mu_d) = (mean(src), mean(dst));
    let mut sigma = Matrix3::<f64>::zeros();
    let mut spread = 0.0;
    for ((s, d), w) in src.iter().zip(dst).zip(weights) {
        let (s, d) = (*s - mu_s, *d - mu_d);
        spread += w * s.length_squared();
        for r in 0..3 {
            for c in 0..3 {
                sigma[(r, c)] += w * d[r] * s[c];
            }
        }
    }
    spread *= inv;
    sigma *= inv;
    if spread < MIN_SPREAD_M2 {
        return None;
    }
    let svd = sigma.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut diag = [1.0, 1.0, 1.0];
    if u.determinant() * v_t.determinant() < 0.0 {
        diag[2] = -1.0;
    }
    // Singular values come sorted, largest first; a rank below 2 leaves the rotation undefined.
    let sv = svd.singular_values;
    if sv[1] <= 1e-9 * sv[0].max(f64::MIN_POSITIVE) {
        return None;
    }
    let s = Matrix3::from_diagonal(&nalgebra::Vector3::from(diag));
    let r = u * s * v_t;
    let scale = (sv[0] * diag[0] + sv[1] * diag[1] + sv[2] * diag[2]) / spread;
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let rotation = DMat3::from_cols_array(&[
        r[(0, 0)],
        r[(1, 0)],
        r[(2, 0)],
        r[(0, 1)],
        r[(1, 1)],
        r[(2, 1)],
        r[(0, 2)],
        r[(1, 2)],
        r[(2, 2)],
    ]);
    let translation = mu_d - scale * (rotation * mu_s);
    Some(Similarity {
        scale,
        rotation,
        translation,
    })
}

/// Settings of [`robust_similarity`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustOptions {
    /// A pair whose residual is at most this (metres) is an inlier.
    pub inlier_m: f64,
    /// Scales a hypothesis may have (a minimal set giving another is not a hand).
    pub scale_range: (f64, f64),
    /// Fewest inliers a fit must have.
    pub min_inliers: usize,
    /// Rounds of refitting on the inliers after the best hypothesis.
    pub refine_rounds: usize,
}

/// A robust fit: the similarity and how much each pair counts in it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFit {
    /// The weighted least-squares similarity.
    pub similarity: Similarity,
    /// `inliers[i]`: pair `i` lies within `inlier_m` of the fit.
    pub inliers: Vec<bool>,
    /// Tukey biweight of each pair's residual (1 on the fit, falling smoothly to 0 at
    /// `inlier_m`): a pair near the threshold counts a little rather than all or nothing, so
    /// the fit does not jump when it crosses.
    pub weights: Vec<f64>,
}

/// Tukey's biweight of residual `r` with cutoff `c`.
fn tukey(r: f64, c: f64) -> f64 {
    let u = r / c;
    if u < 1.0 {
        (1.0 - u * u).powi(2)
    } else {
        0.0
    }
}

fn weights_of(sim: &Similarity, src: &[DVec3], dst: &[DVec3], c: f64) -> Vec<f64> {
    src.iter()
        .zip(dst)
        .map(|(s, d)| tukey((sim.apply(*s) - *d).length(), c))
        .collect()
}

/// Truncated squared residual (MSAC): inliers count by how well they fit, outliers a constant.
fn msac_cost(sim: &Similarity, src: &[DVec3], dst: &[DVec3], t2: f64) -> f64 {
    src.iter()
        .zip(dst)
        .map(|(s, d)| (sim.apply(*s) - *d).length_squared().min(t2))
        .sum()
}

fn inliers_of(sim: &Similarity, src: &[DVec3], dst: &[DVec3], t: f64) -> Vec<bool> {
    src.iter()
        .zip(dst)
        .map(|(s, d)| (sim.apply(*s) - *d).length() <= t)
        .collect()
}

/// The similarity that maps most of `src` onto `dst` within `inlier_m`: every triple is a
/// hypothesis (at most C(n, 3); 1330 for a hand's 21 points), scored by the truncated squared
/// residual; the best is refined by `refine_rounds` rounds of iteratively reweighted least
/// squares with Tukey's biweight (cutoff `inlier_m`). `None` when the fit keeps fewer than
/// `min_inliers` inliers.
pub fn robust_similarity(src: &[DVec3], dst: &[DVec3], opts: &RobustOptions) -> Option<RobustFit> {
    let n = src.len();
    if n < 3 || dst.len() != n || n < opts.min_inliers {
        return None;
    }
    let t2 = opts.inlier_m * opts.inlier_m;
    let (lo, hi) = opts.scale_range;
    let mut best: Option<(f64, Similarity)> = None;
    for a in 0..n {
        for b in a + 1..n {
            for c in b + 1..n {
                let Some(sim) = umeyama(&[src[a], src[b], src[c]], &[dst[a], dst[b], dst[c]])
                else {
                    continue;
                };
                if !(lo..=hi).contains(&sim.scale) {
                    continue;
                }
                let cost = msac_cost(&sim, src, dst, t2);
                if best.is_none_or(|(b, _)| cost < b) {
                    best = Some((cost, sim));
                }
            }
        }
    }
    let (_, mut sim) = best?;
    let mut weights = weights_of(&sim, src, dst, opts.inlier_m);
    for _ in 0..opts.refine_rounds {
        let Some(refit) = weighted_umeyama(src, dst, &weights) else {
            break;
        };
        sim = refit;
        weights = weights_of(&sim, src, dst, opts.inlier_m);
    }
    let inliers = inliers_of(&sim, src, dst, opts.inlier_m);
    (inliers.iter().filter(|&&k| k).count() >= opts.min_inliers.max(3)).then_some(RobustFit {
        similarity: sim,
        inliers,
        weights,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    /// A small deterministic generator (tests only need reproducible noise).
    struct Lcg(u64);
    impl Lcg {
        fn uniform(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn symmetric(&mut self, a: f64) -> f64 {
            a * (2.0 * self.uniform() - 1.0)
        }
    }

    fn truth() -> Similarity {
        Similarity {
            scale: 1.17,
            rotation: DMat3::from_quat(DQuat::from_axis_angle(
                DVec3::new(0.3, -0.8, 0.5).normalize(),
                1.1,
            )),
            translation: DVec3::new(0.04, -0.02, 0.55),
        }
    }

    fn rotation_error(a: &DMat3, b: &DMat3) -> f64 {
        DQuat::from_mat3(a).angle_between(DQuat::from_mat3(b))
    }

    #[test]
    fn umeyama_recovers_an_exact_similarity() {
        let mut rng = Lcg(7);
        let src: Vec<DVec3> = (0..10)
            .map(|_| DVec3::new(rng.symmetric(0.1), rng.symmetric(0.1), rng.symmetric(0.1)))
            .collect();
        let t = truth();
        let dst: Vec<DVec3> = src.iter().map(|p| t.apply(*p)).collect();
        let fit = umeyama(&src, &dst).unwrap();
        assert!((fit.scale - t.scale).abs() < 1e-12);
        assert!(rotation_error(&fit.rotation, &t.rotation) < 1e-9);
        assert!((fit.translation - t.translation).length() < 1e-12);
        assert!((fit.rotation.determinant() - 1.0).abs() < 1e-12);
        // A mirrored target still gives a proper rotation (the reflection case of eq. 43).
        let mirrored: Vec<DVec3> = dst.iter().map(|p| DVec3::new(-p.x, p.y, p.z)).collect();
        assert!(umeyama(&src, &mirrored).unwrap().rotation.determinant() > 0.999);
        // Collinear points leave the rotation about their line undefined.
        let line: Vec<DVec3> = (0..5).map(|i| DVec3::X * i as f64 * 0.01).collect();
        assert_eq!(umeyama(&line, &line), None);
    }

    #[test]
    fn robust_fit_recovers_a_similarity_from_noisy_points_with_30_percent_outliers() {
        let mut rng = Lcg(42);
        let t = truth();
        let n = 21;
        let src: Vec<DVec3> = (0..n)
            .map(|_| {
                DVec3::new(
                    rng.symmetric(0.08),
                    rng.symmetric(0.08),
                    rng.symmetric(0.03),
                )
            })
            .collect();
        let outlier = |i: usize| i % 10 < 3; // 7 of 21 (33%)
        let dst: Vec<DVec3> = src
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let noise = DVec3::new(
                    rng.symmetric(2e-3),
                    rng.symmetric(2e-3),
                    rng.symmetric(2e-3),
                );
                let gross = if outlier(i) {
                    DVec3::new(
                        rng.symmetric(0.1),
                        rng.symmetric(0.1),
                        0.05 + rng.uniform() * 0.3,
                    )
                } else {
                    DVec3::ZERO
                };
                t.apply(*p) + noise + gross
            })
            .collect();
        let opts = RobustOptions {
            inlier_m: 0.01,
            scale_range: (0.5, 2.0),
            min_inliers: 6,
            refine_rounds: 5,
        };
        let fit = robust_similarity(&src, &dst, &opts).unwrap();
        let sim = fit.similarity;
        assert!((sim.scale - t.scale).abs() < 0.02, "scale {}", sim.scale);
        assert!(rotation_error(&sim.rotation, &t.rotation) < 0.03);
        for p in &src {
            assert!((sim.apply(*p) - t.apply(*p)).length() < 3e-3);
        }
        for (i, &k) in fit.inliers.iter().enumerate() {
            assert_eq!(k, !outlier(i), "pair {i}");
        }
        // The plain least-squares fit over every pair is pulled away by the outliers.
        let plain = umeyama(&src, &dst).unwrap();
        assert!(src
            .iter()
            .any(|p| (plain.apply(*p) - t.apply(*p)).length() > 0.01));
    }
}
