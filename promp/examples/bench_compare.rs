//! Times the ProMP engine on a demonstration file, for the side-by-side comparison with the
//! Python package `movement_primitives` (`bench/promp_vs_movement_primitives.py` runs both).
//!
//! Usage: `bench_compare DATA.csv [--serve] --n-basis 18 --width H --lambda 1e-12 --repeat 20`
//! DATA.csv columns: `demo,t,y0,...,y{d-1}` (one header line). Prints one JSON object:
//! median wall times in microseconds plus the fitted and conditioned mean trajectories at
//! 11 phases, so the caller can check both implementations agree.
//!
//! With `--serve` it fits once, prints one JSON line with the mean trajectories (no timings)
//! and then times on request, so the caller can interleave its own measurements with ours:
//! one command per stdin line, `fit R`, `cond1 R`, `cond3 R`, `sample R` (median of R runs,
//! reply `{"op": .., "us": ..}`), `update N` (mean of N calls, reply `{"op": .., "ns": ..}`)
//! or `quit`. A bad command gets `{"error": ..}` and the server keeps going; EOF ends it.

use std::io::{BufRead, Write};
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

/// The fitted model and the via points every measurement uses.
struct Bench {
    demos: Vec<Demo>,
    opts: FitOptions,
    p: ProMp,
    one: [Observation; 1],
    three: [Observation; 3],
}

impl Bench {
    fn new(demos: Vec<Demo>, opts: FitOptions) -> Result<Bench, String> {
        let p = ProMp::fit(&demos, &opts).map_err(|e| e.to_string())?;
        let goal: Vec<f64> = (0..p.dims).map(|d| 0.05 * (d as f64 + 1.0)).collect();
        let one = [Observation::all_dims(1.0, &goal, 1e-8)];
        let three = [
            Observation::all_dims(0.2, &goal, 1e-8),
            Observation::all_dims(0.6, &goal, 1e-8),
            Observation::all_dims(1.0, &goal, 1e-8),
        ];
        Ok(Bench {
            demos,
            opts,
            p,
            one,
            three,
        })
    }

    fn fit_us(&self, repeat: usize) -> f64 {
        median_us(repeat, || {
            std::hint::black_box(ProMp::fit(&self.demos, &self.opts).ok());
        })
    }

    fn condition_us(&self, obs: &[Observation], repeat: usize) -> f64 {
        median_us(repeat, || {
            std::hint::black_box(self.p.condition(obs).ok());
        })
    }

    /// Mean nanoseconds per `Evaluator::update` over `n` calls sweeping the phase 0..1.
    fn update_ns(&self, n: usize) -> Result<f64, String> {
        let mut e = Evaluator::empty();
        e.configure_mean(&self.p).map_err(|e| e.to_string())?;
        let t = Instant::now();
        for k in 0..n {
            std::hint::black_box(e.update(std::hint::black_box(k as f64 / n as f64)));
        }
        Ok(t.elapsed().as_secs_f64() * 1e9 / n as f64)
    }

    fn sample_us(&self, repeat: usize) -> f64 {
        let sampler = self.p.sampler();
        median_us(repeat, || {
            std::hint::black_box(sampler.sample(7));
        })
    }

    /// Sizes and mean trajectories (plain, conditioned on 1 and on 3 via points) at 11 phases.
    fn correctness(&self) -> Result<serde_json::Value, String> {
        let phases: Vec<f64> = (0..=10).map(|i| i as f64 / 10.0).collect();
        let c1 = self.p.condition(&self.one).map_err(|e| e.to_string())?;
        let c3 = self.p.condition(&self.three).map_err(|e| e.to_string())?;
        Ok(serde_json::json!({
            "dims": self.p.dims, "n_basis": self.opts.n_basis, "n_demos": self.demos.len(),
            "phases": phases,
            "mean": rows(&self.p.mean_trajectory(&phases)),
            "mean_cond1": rows(&c1.mean_trajectory(&phases)),
            "mean_cond3": rows(&c3.mean_trajectory(&phases)),
        }))
    }

    /// Runs one `OP COUNT` command and returns its reply.
    fn run(&self, command: &str) -> Result<serde_json::Value, String> {
        let [op, count] = command.split_whitespace().collect::<Vec<_>>()[..] else {
            return Err(format!("expected `OP COUNT` or `quit`, got {command:?}"));
        };
        // median_us needs at least one sample.
        let n = match count.parse::<usize>() {
            Ok(n) if n > 0 => n,
            _ => return Err(format!("{op}: count must be a positive integer")),
        };
        Ok(match op {
            "fit" => serde_json::json!({"op": op, "us": self.fit_us(n)}),
            "cond1" => serde_json::json!({"op": op, "us": self.condition_us(&self.one, n)}),
            "cond3" => serde_json::json!({"op": op, "us": self.condition_us(&self.three, n)}),
            "sample" => serde_json::json!({"op": op, "us": self.sample_us(n)}),
            "update" => serde_json::json!({"op": op, "ns": self.update_ns(n)?}),
            _ => return Err(format!("unknown operation {op:?}")),
        })
    }
}

fn serve(bench: &Bench) -> Result<(), String> {
    let mut out = std::io::stdout().lock();
    // Flush after every line: the caller waits for each reply before it times its own side.
    let mut reply = |v: serde_json::Value| -> Result<(), String> {
        writeln!(out, "{v}")
            .and_then(|_| out.flush())
            .map_err(|e| format!("stdout: {e}"))
    };
    reply(bench.correctness()?)?;
    for line in std::io::stdin().lock().lines() {
        let line = line.map_err(|e| format!("stdin: {e}"))?;
        if line.trim() == "quit" {
            break;
        }
        match bench.run(&line) {
            Ok(v) => reply(v)?,
            Err(error) => reply(serde_json::json!({ "error": error }))?,
        }
    }
    Ok(())
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or(
        "usage: bench_compare DATA.csv [--serve] [--n-basis N] [--width H] [--lambda L] [--repeat R]",
    )?;
    let opts = FitOptions {
        n_basis: arg(&args, "--n-basis", 18)?,
        width: arg(&args, "--width", 0.01)?,
        ridge_lambda: arg(&args, "--lambda", 1e-12)?,
        min_variance: arg(&args, "--min-variance", 0.0)?,
    };
    let repeat: usize = arg(&args, "--repeat", 20)?;
    let bench = Bench::new(load(path)?, opts)?;
    if args.iter().any(|a| a == "--serve") {
        return serve(&bench);
    }
    // The same object as before `--serve` existed: correctness data plus the timings.
    let mut out = bench.correctness()?;
    out["fit_us"] = bench.fit_us(repeat).into();
    out["condition1_us"] = bench.condition_us(&bench.one, repeat * 20).into();
    out["condition3_us"] = bench.condition_us(&bench.three, repeat * 20).into();
    out["update_ns"] = bench.update_ns(100_000)?.into();
    out["sample_us"] = bench.sample_us(repeat * 20).into();
    println!("{out}");
    Ok(())
}
