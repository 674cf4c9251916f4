//! `cargo bench -p mimic-sim`: time per `mj_step` through our bindings next to Debian's
//! `mujoco-testspeed` on the same model file, in the same run, as a ratio (target ≤ 1.05).
//!
//! Both sides simulate the same thing: `mujoco-testspeed FILE NSTEP 1 0` starts from the model's
//! default state (`qpos0`, zero controls, no noise) on one thread, so the Rust side does the same
//! (`Data::reset`, zero `ctrl`) and calls `mimic_sim::step` NSTEP times. Runs alternate between
//! the two and the fastest of `REPS` runs is kept on each side, which filters scheduler noise.
//! A second figure times the `home` hold with gravity compensation (what the daemon does).
//!
//! Environment: `MIMIC_BENCH_STEPS` (default 20000), `MIMIC_BENCH_REPS` (default 5).

use std::process::Command;
use std::time::Instant;

use mimic_sim::{forward, panda, scene_path, step, Data, Model};

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&v| v > 0)
        .unwrap_or(default)
}

/// Seconds per step reported by `mujoco-testspeed` (from its "Steps per second" line).
fn testspeed(path: &std::path::Path, nstep: usize) -> Result<f64, String> {
    let out = Command::new("mujoco-testspeed")
        .arg(path)
        .arg(nstep.to_string())
        .arg("1")
        .arg("0")
        .output()
        .map_err(|e| {
            format!("cannot run mujoco-testspeed ({e}); install Debian's libmujoco-samples")
        })?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(format!(
            "mujoco-testspeed failed on {}: {text}",
            path.display()
        ));
    }
    let sps = text
        .lines()
        .find(|l| l.trim_start().starts_with("Steps per second"))
        .and_then(|l| l.split(':').nth(1))
        .and_then(|v| v.trim().parse::<f64>().ok())
        .ok_or_else(|| format!("no 'Steps per second' line in mujoco-testspeed output:\n{text}"))?;
    Ok(1.0 / sps)
}

/// Seconds per step of `mimic_sim::step` from the default state, like testspeed.
fn ours_default(m: &Model, d: &mut Data, nstep: usize) -> f64 {
    d.reset(m);
    d.ctrl_mut().iter_mut().for_each(|c| *c = 0.0);
    let t = Instant::now();
    for _ in 0..nstep {
        // The default state of a scene may legitimately fall/collide; any error is a bug here.
        if let Err(e) = step(m, d) {
            panic!("step failed in benchmark: {e}");
        }
    }
    t.elapsed().as_secs_f64() / nstep as f64
}

/// Seconds per step of the `home` hold with gravity compensation (the daemon's per-tick work
/// on the simulator side).
fn ours_home(m: &Model, d: &mut Data, arm: &panda::Arm, nstep: usize) -> f64 {
    if let Err(e) = d
        .reset_keyframe(m, panda::HOME_KEY)
        .and_then(|_| forward(m, d))
    {
        panic!("home: {e}");
    }
    let t = Instant::now();
    for _ in 0..nstep {
        arm.compensate_gravity(d);
        if let Err(e) = step(m, d) {
            panic!("step failed in benchmark: {e}");
        }
    }
    t.elapsed().as_secs_f64() / nstep as f64
}

fn main() {
    let nstep = env_usize("MIMIC_BENCH_STEPS", 20_000);
    let reps = env_usize("MIMIC_BENCH_REPS", 5);
    println!(
        "mj_step through mimic-sim vs mujoco-testspeed ({nstep} steps, best of {reps}, 1 thread)"
    );
    println!(
        "{:<8} {:>14} {:>14} {:>8} {:>16} {:>10}",
        "scene", "testspeed µs", "mimic-sim µs", "ratio", "home-hold µs", "hold/ts"
    );
    let mut worst: f64 = 0.0;
    for name in ["panda", "digits", "place"] {
        let path = match scene_path(name) {
            Ok(p) => p,
            Err(e) => panic!("{e}"),
        };
        let m = Model::from_xml(&path).unwrap_or_else(|e| panic!("{e}"));
        let mut d = Data::new(&m).unwrap_or_else(|e| panic!("{e}"));
        let arm = panda::Arm::new(&m).unwrap_or_else(|e| panic!("{e}"));
        // Warm up caches and the CPU clock on both sides.
        let _ = ours_default(&m, &mut d, nstep / 10 + 1);
        let (mut ts, mut ours, mut hold) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
        for _ in 0..reps {
            match testspeed(&path, nstep) {
                Ok(t) => ts = ts.min(t),
                Err(e) => {
                    eprintln!("{e}");
                    std::process::exit(1);
                }
            }
            ours = ours.min(ours_default(&m, &mut d, nstep));
            hold = hold.min(ours_home(&m, &mut d, &arm, nstep));
        }
        let ratio = ours / ts;
        worst = worst.max(ratio);
        println!(
            "{name:<8} {:>14.2} {:>14.2} {:>8.3} {:>16.2} {:>10.3}",
            ts * 1e6,
            ours * 1e6,
            ratio,
            hold * 1e6,
            hold / ts
        );
    }
    println!("worst ratio mimic-sim/testspeed: {worst:.3} (target <= 1.05)");
}
