//! Known-answer tests on small synthetic data.

use mimic_promp::task_space::{pose_from_task, task_from_pose};
use mimic_promp::{Basis, Demo, Evaluator, FitOptions, Observation, ProMp, MAX_DIMS};
use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A demo whose trajectory lies in the span of `basis` with weights `w` (stacked per dim).
fn demo_from_weights(basis: &Basis, dims: usize, w: &[f64], t: &[f64]) -> Demo {
    let t0 = t[0];
    let span = t[t.len() - 1] - t0;
    let z: Vec<f64> = t.iter().map(|&x| (x - t0) / span).collect();
    let phi = basis.matrix(&z);
    let wm = DMatrix::from_column_slice(basis.n, dims, w);
    Demo::new(t.to_vec(), phi * wm).unwrap()
}

fn opts(n: usize, lambda: f64) -> FitOptions {
    FitOptions {
        n_basis: n,
        width: 0.01,
        ridge_lambda: lambda,
        min_variance: 1e-10,
    }
}

/// Demos: a base weight vector plus correlated random perturbations (3 dims × 8 basis).
fn random_promp(seed: u64) -> (ProMp, Vec<Demo>) {
    random_promp_n(seed, 10)
}

/// As [`random_promp`] with `count` demos (30 make Σ_ω full rank).
fn random_promp_n(seed: u64, count: usize) -> (ProMp, Vec<Demo>) {
    let basis = Basis::new(8, 0.01).unwrap();
    let dims = 3;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let base: Vec<f64> = (0..dims * 8).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let t: Vec<f64> = (0..200).map(|i| i as f64 * 0.01).collect();
    let demos: Vec<Demo> = (0..count)
        .map(|_| {
            let a: f64 = rng.gen_range(-0.5..0.5);
            let w: Vec<f64> = base
                .iter()
                .enumerate()
                .map(|(i, b)| b + a * (i as f64 * 0.3).sin() + rng.gen_range(-0.2..0.2))
                .collect();
            demo_from_weights(&basis, dims, &w, &t)
        })
        .collect();
    (ProMp::fit(&demos, &opts(8, 1e-9)).unwrap(), demos)
}

#[test]
fn trajectory_in_span_is_reproduced() {
    let basis = Basis::new(12, 0.01).unwrap();
    let w: Vec<f64> = (0..24).map(|i| (i as f64 * 0.7).cos()).collect();
    // Non-uniform, non-unit time stamps: time normalisation must map them onto [0, 1].
    let t: Vec<f64> = (0..300)
        .map(|i| 2.0 + (i as f64 * 0.01).powf(1.3))
        .collect();
    let d = demo_from_weights(&basis, 2, &w, &t);
    let p = ProMp::fit(&[d.clone(), d.clone()], &opts(12, 0.0)).unwrap();
    for (k, wk) in w.iter().enumerate() {
        assert!(
            (p.mu_w[k] - wk).abs() < 1e-9,
            "weight {k}: {} vs {wk}",
            p.mu_w[k]
        );
    }
    let z = d.phases();
    let m = p.mean_trajectory(&z);
    let err = (&m - &d.y).abs().max();
    assert!(err <= 1e-9, "max reproduction error {err}");
    // Identical demos: Σ_ω is exactly the regulariser, the mean equals the demo.
    for r in 0..24 {
        for c in 0..24 {
            let expect = if r == c { 1e-10 } else { 0.0 };
            assert!((p.sigma_w[(r, c)] - expect).abs() < 1e-15);
        }
    }
    let m = mimic_promp::metrics::evaluate(&p, &[d.clone(), d], &opts(12, 0.0)).unwrap();
    assert!(m.fit_error_m < 1e-9 && m.reproduction_error_m < 1e-9);
    assert!(m.log_likelihood.is_finite() && m.n_samples == 600);
}

#[test]
fn mean_is_the_mean_of_the_demos() {
    let (p, demos) = random_promp(1);
    let z = demos[0].phases();
    let mut avg = DMatrix::zeros(z.len(), 3);
    for d in &demos {
        avg += &d.y;
    }
    avg /= demos.len() as f64;
    let err = (p.mean_trajectory(&z) - avg).abs().max();
    assert!(err < 1e-9, "{err}");
}

#[test]
fn conditioning_passes_through_via_point_and_shrinks_covariance() {
    let (p, _) = random_promp(2);
    let before = p.cov_at(0.63);
    let target = [0.4, -0.3, 0.9];
    let c = p
        .condition(&[Observation::all_dims(0.63, &target, 1e-12)])
        .unwrap();
    let m = c.mean_at(0.63);
    for d in 0..3 {
        assert!(
            (m[d] - target[d]).abs() <= 1e-9,
            "dim {d}: {} vs {}",
            m[d],
            target[d]
        );
    }
    let after = c.cov_at(0.63);
    for d in 0..3 {
        assert!(
            after[(d, d)] < 1e-3 * before[(d, d)],
            "dim {d}: {} -> {}",
            before[(d, d)],
            after[(d, d)]
        );
    }
    // Σ is symmetric by construction (one stored triangle); it must stay positive semi-definite.
    c.validate()
        .expect("conditioned ProMP must stay a valid ProMP");
    // self unchanged
    assert_eq!(p.cov_at(0.63), before);
    // Several via points at once, with a velocity (30 demos: enough variance for 7 constraints).
    let (p, _) = random_promp_n(2, 30);
    let obs = [
        Observation::all_dims(0.0, &[0.0, 0.1, 0.2], 1e-12),
        Observation::position_velocity(0.5, &[1], &[0.7], &[2.0], 1e-12, 1e-12),
        Observation::all_dims(1.0, &[1.0, 1.1, 1.2], 1e-12),
    ];
    let c = p.condition(&obs).unwrap();
    let m0 = c.mean_at(0.0);
    let m1 = c.mean_at(1.0);
    for d in 0..3 {
        assert!(
            (m0[d] - [0.0, 0.1, 0.2][d]).abs() <= 1e-9,
            "start {d}: {}",
            m0[d]
        );
        assert!(
            (m1[d] - [1.0, 1.1, 1.2][d]).abs() <= 1e-9,
            "end {d}: {}",
            m1[d]
        );
    }
    assert!((c.mean_at(0.5)[1] - 0.7).abs() <= 1e-9);
    assert!((c.mean_velocity_at(0.5)[1] - 2.0).abs() <= 1e-7);
}

#[test]
fn stacked_equals_sequential() {
    let (p, _) = random_promp(3);
    let a = Observation::all_dims(0.2, &[0.1, 0.2, 0.3], 1e-3);
    let b = Observation::position(0.8, &[0, 2], &[-0.1, 0.5], 1e-3);
    let both = p.condition(&[a.clone(), b.clone()]).unwrap();
    let seq = p.condition(&[a]).unwrap().condition(&[b]).unwrap();
    assert!((&both.mu_w - &seq.mu_w).abs().max() < 1e-9);
    assert!(
        (both.sigma_w.to_dense() - seq.sigma_w.to_dense())
            .abs()
            .max()
            < 1e-9
    );
}

#[test]
fn conditioning_a_dimension_leaves_uncorrelated_dimensions_alone() {
    let basis = Basis::new(6, 0.01).unwrap();
    let n = 6;
    let mu = DVector::from_fn(2 * n, |i, _| i as f64 * 0.1);
    let mut sigma = DMatrix::zeros(2 * n, 2 * n);
    for i in 0..n {
        for j in 0..n {
            let v = (-((i as f64 - j as f64).powi(2)) / 4.0).exp();
            sigma[(i, j)] = v; // dim 0 block
            sigma[(n + i, n + j)] = 0.5 * v; // dim 1 block, no cross terms
        }
    }
    let p = ProMp::new(basis, 2, mu, sigma.clone(), DMatrix::identity(2, 2) * 1e-6).unwrap();
    let c = p
        .condition(&[Observation::position(0.4, &[0], &[3.0], 1e-12)])
        .unwrap();
    assert!((c.mean_at(0.4)[0] - 3.0).abs() <= 1e-9);
    for i in n..2 * n {
        assert_eq!(c.mu_w[i], p.mu_w[i]);
        for j in n..2 * n {
            assert_eq!(c.sigma_w[(i, j)], p.sigma_w[(i, j)]);
        }
    }
    // With cross-covariance the other dimension must move (the test above can fail).
    for i in 0..n {
        for j in 0..n {
            let v = 0.3 * (-((i as f64 - j as f64).powi(2)) / 4.0).exp();
            sigma[(i, n + j)] = v;
            sigma[(n + j, i)] = v;
        }
    }
    let p2 = ProMp::new(
        basis,
        2,
        p.mu_w.clone(),
        sigma,
        DMatrix::identity(2, 2) * 1e-6,
    )
    .unwrap();
    let c2 = p2
        .condition(&[Observation::position(0.4, &[0], &[3.0], 1e-12)])
        .unwrap();
    assert!((c2.mean_at(0.4)[1] - p2.mean_at(0.4)[1]).abs() > 1e-3);
}

#[test]
fn samples_match_mean_and_covariance() {
    let basis = Basis::new(3, 0.05).unwrap();
    let mu = DVector::from_vec(vec![1.0, -2.0, 0.5, 3.0, 0.0, -1.0]);
    let a = DMatrix::from_fn(6, 6, |r, c| ((r * 7 + c * 3) % 5) as f64 * 0.2 - 0.3);
    let sigma = &a * a.transpose() + DMatrix::identity(6, 6) * 0.05;
    let p = ProMp::new(basis, 2, mu.clone(), sigma.clone(), DMatrix::identity(2, 2)).unwrap();
    let s = p.sampler();
    let n = 20_000;
    let samples: Vec<DVector<f64>> = (0..n).map(|k| s.sample(k as u64)).collect();
    let mean = samples.iter().fold(DVector::zeros(6), |a, x| a + x) / n as f64;
    let mut cov = DMatrix::zeros(6, 6);
    for x in &samples {
        let e = x - &mean;
        cov += &e * e.transpose();
    }
    cov /= (n - 1) as f64;
    for i in 0..6 {
        let tol = 5.0 * (sigma[(i, i)] / n as f64).sqrt();
        assert!(
            (mean[i] - mu[i]).abs() < tol,
            "mean {i}: {} vs {}",
            mean[i],
            mu[i]
        );
        for j in 0..6 {
            let tol =
                6.0 * ((sigma[(i, i)] * sigma[(j, j)] + sigma[(i, j)].powi(2)) / n as f64).sqrt();
            assert!(
                (cov[(i, j)] - sigma[(i, j)]).abs() < tol,
                "cov ({i},{j}): {} vs {}",
                cov[(i, j)],
                sigma[(i, j)]
            );
        }
    }
}

#[test]
fn same_seed_same_bits_and_rank_deficient_sampling_works() {
    let (p, _) = random_promp(4); // 24 weights from 10 demos: Σ_ω is rank-deficient + regulariser
    let a = p.sample_weights(7);
    let b = p.sample_weights(7);
    let c = p.sample_weights(8);
    let bits = |v: &DVector<f64>| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
    assert!(a.iter().all(|x| x.is_finite()));
    // A conditioned, nearly singular Σ_ω still samples, close to the via point.
    let cp = p
        .condition(&[Observation::all_dims(0.5, &[0.0, 0.0, 0.0], 1e-12)])
        .unwrap();
    let tr = cp.sample_trajectory(3, &[0.5]);
    for d in 0..3 {
        assert!(tr[(0, d)].abs() < 1e-3, "{}", tr[(0, d)]);
    }
}

#[test]
fn evaluator_equals_mean_at_bitwise() {
    let (p, _) = random_promp(5);
    let mut e = Evaluator::empty();
    assert_eq!(e.update(0.5).0, nalgebra::SVector::<f64, MAX_DIMS>::zeros());
    e.configure_mean(&p).unwrap();
    for k in 0..=1000 {
        let z = k as f64 / 1000.0;
        let (y, dy) = e.update(z);
        let m = p.mean_at(z);
        let v = p.mean_velocity_at(z);
        for d in 0..3 {
            assert_eq!(y[d].to_bits(), m[d].to_bits(), "z={z} d={d}");
            assert_eq!(dy[d].to_bits(), v[d].to_bits(), "z={z} d={d}");
        }
        for d in 3..MAX_DIMS {
            assert_eq!(y[d], 0.0);
        }
    }
    assert_eq!(e.update(f64::NAN).0, e.update(0.0).0);
    assert_eq!(e.update(-3.0).0, e.update(0.0).0);
    assert_eq!(e.update(7.0).0, e.update(1.0).0);
    assert_eq!(e.update(f64::INFINITY).0, e.update(1.0).0);
    // Velocity d/dz matches a finite difference of the mean.
    let h = 1e-6;
    let fd = (p.mean_at(0.3 + h) - p.mean_at(0.3 - h)) / (2.0 * h);
    assert!((fd - p.mean_velocity_at(0.3)).abs().max() < 1e-5);
    // Bad configuration leaves it unchanged.
    let before = e.update(0.4);
    assert!(e.configure(&p.basis, 3, &[1.0; 5]).is_err());
    assert!(e.configure(&p.basis, 8, &[1.0; 64]).is_err());
    assert_eq!(e.update(0.4), before);
}

#[test]
fn shifted_adds_a_constant_exactly() {
    let (p, _) = random_promp(6);
    let s = p.shifted(&[0.25, -1.0]).unwrap();
    for k in 0..=20 {
        let z = k as f64 / 20.0;
        let (a, b) = (p.mean_at(z), s.mean_at(z));
        assert!((b[0] - a[0] - 0.25).abs() < 1e-12);
        assert!((b[1] - a[1] + 1.0).abs() < 1e-12);
        assert_eq!(b[2], a[2]);
    }
    assert_eq!(s.sigma_w, p.sigma_w);
    assert!(p.shifted(&[0.0; 4]).is_err());
    assert!(p.shifted(&[f64::NAN]).is_err());
}

/// A 6-D ProMP of three demonstrations turning about world z by up to 0.3 rad from a tilted
/// start `q_ref` while moving along x.
fn turning_promp(q_ref: &UnitQuaternion<f64>) -> ProMp {
    let demos: Vec<Demo> = (0..3)
        .map(|k| {
            let y = DMatrix::from_fn(50, 6, |r, c| {
                let s = r as f64 / 49.0;
                let rot =
                    UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3 * s + 0.01 * k as f64) * q_ref;
                task_from_pose(&Vector3::new(s, 0.01 * k as f64, 0.0), &rot, q_ref)[c]
            });
            Demo::uniform(y).unwrap()
        })
        .collect();
    ProMp::fit(&demos, &opts(8, 1e-6)).unwrap()
}

#[test]
fn tool_rotation_turns_every_orientation_and_keeps_the_relative_rotation() {
    let q_ref = UnitQuaternion::from_euler_angles(0.4, -0.3, 1.0);
    let p = turning_promp(&q_ref);
    let pose =
        |p: &ProMp, q: &UnitQuaternion<f64>, z: f64| pose_from_task(p.mean_at(z).as_slice(), q);
    // Turn the tool so the mean starts pointing straight down.
    let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
    let d = pose(&p, &q_ref, 0.0).1.inverse() * down;
    let r = p.with_tool_rotation(&d).unwrap();
    let q_new = q_ref * d;
    assert!(pose(&r, &q_new, 0.0).1.angle_to(&down) < 1e-9);
    let m = d.inverse().to_rotation_matrix().into_inner();
    for z in [0.0, 0.3, 0.7, 1.0] {
        // Every orientation is right-multiplied by d: R'(z) = R(z)·d …
        let (before, after) = (pose(&p, &q_ref, z), pose(&r, &q_new, z));
        assert!((before.1 * d).angle_to(&after.1) < 1e-9, "phase {z}");
        // … so the rotation relative to the start (in the world frame) is kept,
        let rel_before = before.1 * pose(&p, &q_ref, 0.0).1.inverse();
        let rel_after = after.1 * pose(&r, &q_new, 0.0).1.inverse();
        assert!(rel_before.angle_to(&rel_after) < 1e-9, "phase {z}");
        // positions are untouched,
        assert!((before.0 - after.0).norm() < 1e-12);
        // and the rotation-vector spread turns with the vectors: Σ' = M Σ Mᵀ, M = d⁻¹.
        let (c, c2) = (p.cov_at(z), r.cov_at(z));
        let rot = m * c.view((3, 3), (3, 3)) * m.transpose();
        assert!(
            (c2.view((3, 3), (3, 3)) - rot).abs().max() < 1e-12,
            "phase {z}"
        );
        assert!(
            (c2.view((0, 3), (3, 3)) - c.view((0, 3), (3, 3)) * m.transpose())
                .abs()
                .max()
                < 1e-12
        );
        assert_eq!(c2.view((0, 0), (3, 3)), c.view((0, 0), (3, 3)));
    }
    let three_d = random_promp(1).0;
    assert!(three_d.with_tool_rotation(&d).is_err());
}

#[test]
fn without_cross_covariance_keeps_the_rotation_when_the_position_is_conditioned() {
    let q_ref = UnitQuaternion::from_euler_angles(0.4, -0.3, 1.0);
    let p = turning_promp(&q_ref);
    let goal = Observation::position(1.0, &[0, 1, 2], &[1.05, 0.03, 0.01], 1e-8);
    // With the demonstrated coupling the goal turns the tool; without it, it does not.
    let coupled = p.condition(std::slice::from_ref(&goal)).unwrap();
    let d = p.without_cross_covariance(3).unwrap();
    let decoupled = d.condition(std::slice::from_ref(&goal)).unwrap();
    let rotation = |p: &ProMp, z: f64| p.mean_at(z).rows(3, 3).into_owned();
    let turned = (0..=10)
        .map(|k| (rotation(&coupled, k as f64 / 10.0) - rotation(&p, k as f64 / 10.0)).norm())
        .fold(0.0, f64::max);
    assert!(
        turned > 1e-6,
        "the demonstrations couple position and rotation ({turned})"
    );
    for k in 0..=10 {
        let z = k as f64 / 10.0;
        assert!(
            (rotation(&decoupled, z) - rotation(&p, z)).norm() < 1e-12,
            "phase {z}"
        );
        let (c, c2) = (p.cov_at(z), d.cov_at(z));
        assert_eq!(c2.view((0, 3), (3, 3)).abs().max(), 0.0);
        assert!(
            (c2.view((0, 0), (3, 3)) - c.view((0, 0), (3, 3)))
                .abs()
                .max()
                < 1e-15
        );
        assert!(
            (c2.view((3, 3), (3, 3)) - c.view((3, 3), (3, 3)))
                .abs()
                .max()
                < 1e-15
        );
    }
    assert_eq!(d.mu_w, p.mu_w);
    assert!(p.without_cross_covariance(7).is_err());
}

#[test]
fn covariance_spreads_like_the_demos() {
    let (p, demos) = random_promp(7);
    let z = demos[0].phases();
    let sd = p.std_trajectory(&z);
    for r in (0..z.len()).step_by(20) {
        for d in 0..3 {
            let vals: Vec<f64> = demos.iter().map(|x| x.y[(r, d)]).collect();
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            let var = vals.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (vals.len() - 1) as f64;
            assert!(
                (sd[(r, d)] - var.sqrt()).abs() < 1e-6 * (1.0 + var.sqrt()),
                "r={r} d={d}"
            );
        }
    }
}
