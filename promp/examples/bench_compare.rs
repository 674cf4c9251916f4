//! Times the ProMP engine on a demonstration file, for the side-by-side comparison with the
//! Python package `movement_primitives` (`bench/promp_vs_movement_primitives.py` runs both).
//!
//! Usage: `bench_compare DATA.csv --n-basis 18 --width H --lambda 1e-12 --repeat 20`
//! DATA.csv columns: `demo,t,y0,...,y{d-1}` (one header line). Prints one JSON object:
//! median wall times in microseconds plus the fitted and conditioned mean trajectories at
//! 11 phases, so the caller can check both implementations agree.

use std::time::Instant;

use mimic_promp::{Demo, Evaluator, FitOptions, Observation, ProMp};
use nalgebra::DMatrix;

fn arg<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> Result<T, String> {
    match args.iter().position(|a| a == name) {
        None => Ok(default),
        Some(i) => args
            .get(i + 1)
            .ok_or(format!("{name} needs a value"))?
            .parse()
            .map_err(|_| format!("{name}: invalid value {:?}", args[i + 1])),
    }
}

fn load(path: &str) -> Result<Vec<Demo>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    let mut per: Vec<(Vec<f64>, Vec<Vec<f64>>)> = Vec::new();
    for (ln, line) in text.lines().enumerate().skip(1) {
        let f: Result<Vec<f64>, _> = line.split(',').map(|s| s.trim().parse::<f64>()).collect();
        let f = f.map_err(|e| format!("{path}:{}: {e}", ln + 1))?;
        if f.len() < 3 {
            return Err(format!(
                "{path}:{}: need demo,t and at least one value",
                ln + 1
            ));
        }
        let d = f[0] as usize;
        while per.len() <= d {
            per.push((Vec::new(), Vec::new()));
        }
        per[d].0.push(f[1]);
        per[d].1.push(f[2..].to_vec());
    }
    per.into_iter()
        .enumerate()
        .map(|(i, (t, rows))| {
            let dims = rows.first().map_or(0, |r| r.len());
            let y = DMatrix::from_fn(rows.len(), dims, |r, c| {
                rows[r].get(c).copied().unwrap_or(f64::NAN)
            });
            Demo::new(t, y).map_err(|e| format!("demo {i}: {e}"))
        })
        .collect()
}

fn median_us(repeat: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..repeat)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|r| m.row(r).iter().copied().collect())
        .collect()
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or(
        "usage: bench_compare DATA.csv [--n-basis N] [--width H] [--lambda L] [--repeat R]",
    )?;
    let opts = FitOptions {
        n_basis: arg(&args, "--n-basis", 18)?,
        width: arg(&args, "--width", 0.01)?,
        ridge_lambda: arg(&args, "--lambda", 1e-12)?,
        min_variance: arg(&args, "--min-variance", 0.0)?,
    };
    let repeat: usize = arg(&args, "--repeat", 20)?;
    let demos = load(path)?;
    let p = ProMp::fit(&demos, &opts).map_err(|e| e.to_string())?;
    let dims = p.dims;
    let goal: Vec<f64> = (0..dims).map(|d| 0.05 * (d as f64 + 1.0)).collect();
    let one = [Observation::all_dims(1.0, &goal, 1e-8)];
    let three = [
        Observation::all_dims(0.2, &goal, 1e-8),
        Observation::all_dims(0.6, &goal, 1e-8),
        Observation::all_dims(1.0, &goal, 1e-8),
    ];
    let fit_us = median_us(repeat, || {
        std::hint::black_box(ProMp::fit(&demos, &opts).ok());
    });
    let cond1_us = median_us(repeat * 20, || {
        std::hint::black_box(p.condition(&one).ok());
    });
    let cond3_us = median_us(repeat * 20, || {
        std::hint::black_box(p.condition(&three).ok());
    });
    let mut e = Evaluator::empty();
    e.configure_mean(&p).map_err(|e| e.to_string())?;
    let n_upd = 100_000;
    let t = Instant::now();
    for k in 0..n_upd {
        std::hint::black_box(e.update(std::hint::black_box(k as f64 / n_upd as f64)));
    }
    let update_ns = t.elapsed().as_secs_f64() * 1e9 / n_upd as f64;
    let sampler = p.sampler();
    let sample_us = median_us(repeat * 20, || {
        std::hint::black_box(sampler.sample(7));
    });
    let phases: Vec<f64> = (0..=10).map(|i| i as f64 / 10.0).collect();
    let c1 = p.condition(&one).map_err(|e| e.to_string())?;
    let c3 = p.condition(&three).map_err(|e| e.to_string())?;
    let out = serde_json::json!({
        "dims": dims, "n_basis": opts.n_basis, "n_demos": demos.len(),
        "fit_us": fit_us, "condition1_us": cond1_us, "condition3_us": cond3_us,
        "update_ns": update_ns, "sample_us": sample_us,
        "phases": phases,
        "mean": rows(&p.mean_trajectory(&phases)),
        "mean_cond1": rows(&c1.mean_trajectory(&phases)),
        "mean_cond3": rows(&c3.mean_trajectory(&phases)),
    });
    println!("{out}");
    Ok(())
}
