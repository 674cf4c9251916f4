//! Tick compute time (ProMP eval + IK + mj_step + FK + telemetry) against MuJoCo's own
//! `mujoco-testspeed` time per step on the same scene, and against a bare in-process `mj_step`.
//! All figures are measured in this run; the printout is ratios against those baselines.
//!
//! Run: `cargo bench -p mimic-daemon --bench tick`

#[path = "../tests/common/mod.rs"]
mod common;

use std::process::Command;

use crossbeam::queue::ArrayQueue;
use mimic_daemon::ik::{Ik, IkConfig};
use mimic_daemon::protocol::{Outbox, RtCommand, RtEvent, TickInfo};
use mimic_daemon::rt::clock::now_ns;
use mimic_daemon::rt::executor::{Executor, ExecutorConfig};
use mimic_daemon::rt::telemetry::TelemetrySample;
use mimic_shm_schema::ExecState;
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::{forward, scene_path, step, Data, Model};

struct Summary {
    mean_us: f64,
    p50_us: f64,
    p99_us: f64,
}

fn summarise(ns: &mut [u64]) -> Summary {
    ns.sort_unstable();
    let n = ns.len().max(1);
    let mean = ns.iter().sum::<u64>() as f64 / n as f64;
    Summary {
        mean_us: mean / 1e3,
        p50_us: ns[n / 2] as f64 / 1e3,
        p99_us: ns[(n * 99 / 100).min(n - 1)] as f64 / 1e3,
    }
}

/// Smallest mean over consecutive blocks of `block` samples: the least-disturbed stretch, so a
/// loaded machine (other processes) biases neither side of a ratio.
fn min_block_mean_us(ns: &[u64], block: usize) -> f64 {
    ns.chunks_exact(block)
        .map(|c| c.iter().sum::<u64>() as f64 / block as f64 / 1e3)
        .fold(f64::INFINITY, f64::min)
}

/// `mujoco-testspeed SCENE NSTEP 1 0 0` → its "Time per step" in µs.
fn testspeed_us(scene: &str, nstep: u32) -> Option<f64> {
    let out = Command::new("mujoco-testspeed")
        .args([scene, &nstep.to_string(), "1", "0", "0"])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find(|l| l.contains("Time per step"))?;
    let ms: f64 = line
        .split(':')
        .nth(1)?
        .trim()
        .trim_end_matches("ms")
        .trim()
        .parse()
        .ok()?;
    Some(ms * 1e3)
}

fn main() {
    let scene = scene_path("digits").expect("scene");
    let scene_s = scene.to_string_lossy().to_string();
    let m = Model::from_xml(&scene).expect("model");
    let mut d = Data::new(&m).expect("data");
    let mut scratch = Data::new(&m).expect("data");
    d.reset_keyframe(&m, panda::HOME_KEY).expect("home");
    forward(&m, &mut d).expect("forward");

    // Baseline A: bare mj_step in this process, arm holding home under gravity compensation.
    let bare = |d: &mut Data, n: usize| -> Vec<u64> {
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            let t = now_ns();
            step(&m, d).expect("step");
            v.push(now_ns() - t);
        }
        v
    };
    let mut bare_ns = bare(&mut d, 20_000);

    // The full tick, executing a LASA drawing (only executing ticks are timed).
    let (plan, _) = common::checked(common::lasa_plan(1, "Angle", 0.08, common::SHEET, 4.0));
    let arm = Arm::new(&m).expect("arm");
    let mut exec = Executor::new(
        &m,
        &d,
        &arm,
        ExecutorConfig::default(),
        IkConfig::default(),
        mimic_sim::scene::DIGITS_WORKSPACE,
    )
    .expect("executor");
    let events = ArrayQueue::<RtEvent>::new(64);
    let retired = ArrayQueue::new(64);
    let mut pending = [None, None, None, None];
    let mut dropped = 0u64;
    let mut sample = TelemetrySample::default();
    let mut tick_ns = Vec::with_capacity(20_000);
    let mut tick = 0u64;
    // Only references: one outbox serves every command and tick.
    let mut out = Outbox {
        events: &events,
        retired: &retired,
        pending: &mut pending,
        events_dropped: &mut dropped,
    };
    let info_at = |tick| TickInfo {
        tick,
        ..Default::default()
    };
    for rep in 0..4 {
        let mut p = plan.clone();
        p.set_run_id(rep + 1);
        exec.command(RtCommand::Run(p), &info_at(tick), &mut out);
        loop {
            let info = info_at(tick);
            let timed = exec.state() == ExecState::Executing;
            let t = now_ns();
            exec.tick(&m, &mut d, &mut scratch, &info, &mut out, &mut sample);
            std::hint::black_box(&sample);
            let dt = now_ns() - t;
            if timed {
                tick_ns.push(dt);
            }
            tick += 1;
            while events.pop().is_some() {}
            while retired.pop().is_some() {}
            if exec.state() == ExecState::Holding {
                break;
            }
        }
    }

    // Components, on the same plan and state.
    let mut p = plan.clone();
    let mut eval_ns = Vec::with_capacity(4000);
    let mut ik_ns = Vec::with_capacity(4000);
    let mut fk_ns = Vec::with_capacity(4000);
    let mut ik = Ik::new(&m, &arm, IkConfig::default());
    let mut q = *p.q_start();
    for k in 1..=4000 {
        let t = now_ns();
        let target = p.target_at(k as f64 / 4000.0);
        eval_ns.push(now_ns() - t);
        let t = now_ns();
        let out = ik.update(&m, &mut scratch, &target.pos, &target.quat, &q);
        ik_ns.push(now_ns() - t);
        q = out.q;
        let t = now_ns();
        std::hint::black_box(arm.tcp_pose_at(&m, &mut scratch, &q));
        fk_ns.push(now_ns() - t);
    }
    let _: Vector7 = q;

    // Baseline B: MuJoCo's own benchmark on the same scene; like our blocks, the best of
    // several short runs.
    let ts = (0..8)
        .filter_map(|_| testspeed_us(&scene_s, 2_000))
        .fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.min(v))));
    bare_ns.extend(bare(&mut d, 20_000));
    const BLOCK: usize = 500;
    let tick_best = min_block_mean_us(&tick_ns, BLOCK);
    let bare_best = min_block_mean_us(&bare_ns, BLOCK);

    let tick_s = summarise(&mut tick_ns);
    let bare_s = summarise(&mut bare_ns);
    println!("scene {scene_s}");
    println!(
        "{:<34} {:>9} {:>9} {:>9}",
        "per tick", "mean µs", "p50 µs", "p99 µs"
    );
    let row = |name: &str, s: &Summary| {
        println!(
            "{name:<34} {:>9.2} {:>9.2} {:>9.2}",
            s.mean_us, s.p50_us, s.p99_us
        )
    };
    row("full tick (executing)", &tick_s);
    row("  ProMP evaluate", &summarise(&mut eval_ns));
    row(
        &format!(
            "  IK update (<= {} DLS iterations)",
            IkConfig::default().iterations_per_tick
        ),
        &summarise(&mut ik_ns),
    );
    row("  FK of the measured state", &summarise(&mut fk_ns));
    row("bare mj_step (in process)", &bare_s);
    println!(
        "best {BLOCK}-tick block mean: full tick {tick_best:.2} µs, bare mj_step {bare_best:.2} µs"
    );
    match ts {
        Some(ts) => {
            println!("mujoco-testspeed time per step (best of 8 x 2000 steps): {ts:.2} µs");
            println!(
                "ratio full tick / mujoco-testspeed step: {:.2}x (target <= 1.3x)",
                tick_best / ts
            );
        }
        None => println!(
            "mujoco-testspeed not found (Debian package libmujoco-samples); ratio vs it skipped"
        ),
    }
    println!(
        "ratio full tick / bare mj_step:          {:.2}x",
        tick_best / bare_best
    );
    println!("ticks timed: {}", tick_ns.len());
}
