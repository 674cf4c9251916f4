//! Benchmarks of the ProMP engine: criterion measurements, then a ratio table against textbook
//! baselines measured in the same run (direct exponentials, dense eqs. 10–12, dense block-diagonal
//! least squares).
//!
//! Data: 10 synthetic demonstrations × 1000 samples × 6 dimensions, 18 basis functions.

use std::time::Instant;

use criterion::{black_box, Criterion};
use mimic_promp::{Basis, Demo, Evaluator, FitOptions, Observation, ProMp};
use nalgebra::{DMatrix, DVector};

fn demos() -> Vec<Demo> {
    (0..10)
        .map(|k| {
            let a = 1.0 + 0.05 * k as f64;
            let t: Vec<f64> = (0..1000).map(|i| i as f64 * 0.001 * a).collect();
            let y = DMatrix::from_fn(1000, 6, |r, c| {
                let z = r as f64 / 999.0;
                (z * (3.0 + c as f64) + 0.1 * k as f64).sin() * 0.1 * a + 0.02 * c as f64
            });
            Demo::new(t, y).expect("synthetic demo is valid")
        })
        .collect()
}

/// Baseline: the basis from `n` direct exponentials, then the weighted sums.
fn direct_eval(b: &Basis, w: &[f64], dims: usize, z: f64) -> [f64; 7] {
    let n = b.n;
    let mut g = [0.0; 64];
    let mut s = 0.0;
    for (i, gi) in g.iter_mut().enumerate().take(n) {
        let c = i as f64 / (n - 1) as f64;
        *gi = libm::exp(-(z - c) * (z - c) / (2.0 * b.width));
        s += *gi;
    }
    let mut y = [0.0; 7];
    for d in 0..dims {
        y[d] = (0..n).map(|i| g[i] / s * w[d * n + i]).sum();
    }
    y
}

/// Baseline: eqs. 10–12 with dense matrices, `K = Σ Hᵀ (Σ* + H Σ Hᵀ)⁻¹` (`sigma_w`: the dense
/// Σ_ω of `p`, converted outside the timed code).
fn dense_condition(
    p: &ProMp,
    sigma_w: &DMatrix<f64>,
    obs: &[Observation],
) -> (DVector<f64>, DMatrix<f64>) {
    let n = p.basis.n;
    let m: usize = obs.iter().map(|o| o.dims.len()).sum();
    let mut h = DMatrix::zeros(m, p.dims * n);
    let mut y = DVector::zeros(m);
    let mut s_star = DMatrix::zeros(m, m);
    let mut r = 0;
    for o in obs {
        let mut phi = vec![0.0; n];
        p.basis.values(o.phase, &mut phi);
        for (j, &d) in o.dims.iter().enumerate() {
            for i in 0..n {
                h[(r + j, d * n + i)] = phi[i];
            }
            y[r + j] = o.value[j];
        }
        s_star
            .view_mut((r, r), (o.dims.len(), o.dims.len()))
            .copy_from(&o.sigma);
        r += o.dims.len();
    }
    let sh = sigma_w * h.transpose();
    let s = s_star + &h * &sh;
    let k = sh * s.try_inverse().expect("invertible");
    let mu = &p.mu_w + &k * (y - &h * &p.mu_w);
    let sigma = sigma_w - &k * (&h * sigma_w);
    (mu, sigma)
}

/// Baseline: per demo the dense block-diagonal Ψ (T·dims × dims·n), normal equations, Cholesky.
fn dense_fit(demos: &[Demo], o: &FitOptions) -> (DVector<f64>, DMatrix<f64>) {
    let b = Basis::new(o.n_basis, o.width).expect("basis");
    let n = b.n;
    let dims = demos[0].dims();
    let ws: Vec<DVector<f64>> = demos
        .iter()
        .map(|d| {
            let phi = b.matrix(&d.phases());
            let t = d.len();
            let mut psi = DMatrix::zeros(t * dims, dims * n);
            for k in 0..dims {
                psi.view_mut((k * t, k * n), (t, n)).copy_from(&phi);
            }
            let tau = DVector::from_column_slice(d.y.as_slice());
            let a = psi.transpose() * &psi + DMatrix::identity(dims * n, dims * n) * o.ridge_lambda;
            a.cholesky().expect("pd").solve(&(psi.transpose() * tau))
        })
        .collect();
    let mu = ws.iter().fold(DVector::zeros(dims * n), |a, w| a + w) / ws.len() as f64;
    let mut cov = DMatrix::zeros(dims * n, dims * n);
    for w in &ws {
        let e = w - &mu;
        cov += &e * e.transpose();
    }
    (mu, cov / (ws.len() - 1) as f64)
}

/// Median wall time of `f` in nanoseconds over `reps` timed batches of `inner` calls.
fn median_ns(reps: usize, inner: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..inner {
                f();
            }
            t.elapsed().as_nanos() as f64 / inner as f64
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let demos = demos();
    let opts = FitOptions::default();
    let p = ProMp::fit(&demos, &opts).expect("fit");
    let goal = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0];
    let one = [Observation::all_dims(1.0, &goal, 1e-8)];
    let three = [
        Observation::all_dims(0.2, &goal, 1e-8),
        Observation::all_dims(0.6, &[0.0, 0.1, 0.2, 0.0, 0.0, 0.0], 1e-8),
        Observation::all_dims(1.0, &[0.1, 0.0, 0.3, 0.0, 0.0, 0.0], 1e-8),
    ];
    let mut e = Evaluator::empty();
    e.configure_mean(&p).expect("configure");
    let sampler = p.sampler();

    let mut c = Criterion::default().configure_from_args();
    c.bench_function("fit/10x1000x6_n18", |b| {
        b.iter(|| ProMp::fit(black_box(&demos), &opts).expect("fit"))
    });
    c.bench_function("condition/1_via_6d", |b| {
        b.iter(|| p.condition(black_box(&one)).expect("condition"))
    });
    c.bench_function("condition/3_via_6d", |b| {
        b.iter(|| p.condition(black_box(&three)).expect("condition"))
    });
    let mut z = 0.0;
    c.bench_function("evaluator/update_6d_n18", |b| {
        b.iter(|| {
            z += 0.001;
            if z > 1.0 {
                z = 0.0;
            }
            e.update(black_box(z))
        })
    });
    let mut seed = 0u64;
    c.bench_function("sample/weights_108", |b| {
        b.iter(|| {
            seed += 1;
            sampler.sample(black_box(seed))
        })
    });
    c.bench_function("sample/sampler_setup_108", |b| b.iter(|| p.sampler()));
    c.final_summary();

    // Ratio table: baseline time / mimic time, both measured now.
    let mut zz = 0.0;
    let upd = median_ns(21, 20_000, || {
        zz = if zz > 1.0 { 0.0 } else { zz + 0.001 };
        black_box(e.update(black_box(zz)));
    });
    let upd_base = median_ns(21, 20_000, || {
        zz = if zz > 1.0 { 0.0 } else { zz + 0.001 };
        black_box(direct_eval(&p.basis, p.mu_w.as_slice(), 6, black_box(zz)));
    });
    let c1 = median_ns(21, 50, || {
        black_box(p.condition(&one).ok());
    });
    let sigma_w = p.sigma_w.to_dense();
    let c1_base = median_ns(21, 50, || {
        black_box(dense_condition(&p, &sigma_w, &one));
    });
    let c3 = median_ns(21, 50, || {
        black_box(p.condition(&three).ok());
    });
    let c3_base = median_ns(21, 50, || {
        black_box(dense_condition(&p, &sigma_w, &three));
    });
    let fit = median_ns(7, 2, || {
        black_box(ProMp::fit(&demos, &opts).ok());
    });
    let fit_base = median_ns(7, 1, || {
        black_box(dense_fit(&demos, &opts));
    });
    println!(
        "\n{:<52} {:>12} {:>12} {:>8}",
        "operation (baseline)", "baseline", "mimic", "ratio"
    );
    for (what, base, ours) in [
        ("Evaluator::update (18 direct exps + sums)", upd_base, upd),
        ("condition, 1 via (dense eqs. 10-12)", c1_base, c1),
        ("condition, 3 via (dense eqs. 10-12)", c3_base, c3),
        ("fit (dense block-diagonal least squares)", fit_base, fit),
    ] {
        println!(
            "{what:<52} {:>9.2} us {:>9.2} us {:>7.1}x",
            base / 1e3,
            ours / 1e3,
            base / ours
        );
    }
    println!("Evaluator::update absolute: {upd:.0} ns per call (target <= 1000 ns)");
}
