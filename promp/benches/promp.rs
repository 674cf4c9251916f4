//! Criterion benchmarks of the ProMP engine. Figures are reported relative to a baseline measured
//! in the same run (`baseline/exp_x18`: the 18 exponentials one basis evaluation needs).
//!
//! Data: 10 synthetic demonstrations × 1000 samples × 6 dimensions, 18 basis functions.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use mimic_promp::{Demo, Evaluator, FitOptions, Observation, ProMp};
use nalgebra::DMatrix;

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

fn bench(c: &mut Criterion) {
    let demos = demos();
    let opts = FitOptions::default();
    let p = ProMp::fit(&demos, &opts).expect("fit");
    c.bench_function("baseline/exp_x18", |b| {
        b.iter(|| {
            let mut s = 0.0;
            for i in 0..18 {
                s += libm::exp(-black_box(i as f64) * 0.01);
            }
            s
        })
    });
    c.bench_function("fit/10x1000x6_n18", |b| {
        b.iter(|| ProMp::fit(black_box(&demos), &opts).expect("fit"))
    });
    let one = [Observation::all_dims(
        1.0,
        &[0.1, 0.2, 0.3, 0.0, 0.0, 0.0],
        1e-8,
    )];
    c.bench_function("condition/1_via_6d", |b| {
        b.iter(|| p.condition(black_box(&one)).expect("condition"))
    });
    let three = [
        Observation::all_dims(0.2, &[0.1, 0.2, 0.3, 0.0, 0.0, 0.0], 1e-8),
        Observation::all_dims(0.6, &[0.0, 0.1, 0.2, 0.0, 0.0, 0.0], 1e-8),
        Observation::all_dims(1.0, &[0.1, 0.0, 0.3, 0.0, 0.0, 0.0], 1e-8),
    ];
    c.bench_function("condition/3_via_6d", |b| {
        b.iter(|| p.condition(black_box(&three)).expect("condition"))
    });
    let mut e = Evaluator::empty();
    e.configure_mean(&p).expect("configure");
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
    let s = p.sampler();
    let mut seed = 0u64;
    c.bench_function("sample/weights_108", |b| {
        b.iter(|| {
            seed += 1;
            s.sample(black_box(seed))
        })
    });
    c.bench_function("sample/sampler_setup_cholesky_108", |b| {
        b.iter(|| p.sampler())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
