//! Retarget latency: `mimic retarget` request → the first control tick on the new plan (the
//! first telemetry sample with the new plan revision, stamped by the loop), with the daemon
//! choosing the tick (the earliest its check can make), beside the ping round trip of the same
//! run. A realtime `mimicd` runs a 4 s skill; each run is retargeted twice, at about 30 % and
//! 60 % of its time.
//!
//! Run: `cargo bench -p mimic-tests --bench retarget_latency` (builds the release `mimicd` when
//! missing; `MIMIC_BENCH_RUNS` sets the runs, default 10; `MIMIC_BENCH_DAEMON_ARGS` adds daemon
//! flags, e.g. `--rt-priority 80 --cpu 1`).

#[path = "../../daemon/benches/common/mod.rs"]
mod bench_common;
#[path = "../tests/daemon_common/mod.rs"]
mod daemon_common;

use std::process::Command;
use std::time::{Duration, Instant};

use daemon_common::{lasa_skill_spread, unique_instance, Daemon};
use mimic_client::ipc::{ChangeRequest, DaemonClient, RunRequest, Via};
use mimic_daemon::rt::clock::now_ns;
use mimic_shm_schema::{qos::TELEMETRY_BUFFER, ExecState};

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let runs: usize = std::env::var("MIMIC_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    let mut cmd = Command::new(bench_common::mimicd());
    let extra = std::env::var("MIMIC_BENCH_DAEMON_ARGS").unwrap_or_default();
    cmd.args(extra.split_whitespace());
    let instance = unique_instance("retarget-bench");
    let d = Daemon::start_with(cmd, "realtime", &instance);
    let mut c = DaemonClient::connect(&instance, Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("mimicd did not come up: {e}\n{}", d.log_text()));
    let (skill, promp) = lasa_skill_spread("Angle", "angle", 0.08, 4.0, 0.03);
    c.push(&skill).expect("push");
    let end = promp.mean_at(1.0);
    let stream = c.subscribe_telemetry(TELEMETRY_BUFFER).expect("telemetry");

    let (mut switch_us, mut answer_us, mut lead_ticks, mut ping_us) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for run in 0..runs {
        let ack = c.run(&RunRequest::new("angle")).expect("run accepted");
        let mut revision = 0;
        let mut run_tick = 0;
        let mut next_at = [1200u64, 2400];
        let mut i = 0;
        loop {
            let Some(s) = stream.try_recv().expect("telemetry") else {
                std::thread::sleep(Duration::from_micros(100));
                continue;
            };
            if s.run_id != ack.run_id {
                continue;
            }
            if s.state != ExecState::Executing.code() {
                if run_tick > 0 {
                    break;
                }
                continue;
            }
            run_tick = s.run_tick;
            if i < next_at.len() && run_tick >= next_at[i] {
                next_at[i] = u64::MAX;
                i += 1;
                // Pings between the retargets: the baseline of the same run.
                for _ in 0..10 {
                    let t = Instant::now();
                    c.ping().expect("ping");
                    ping_us.push(t.elapsed().as_secs_f64() * 1e6);
                }
                let shift = 0.01 * (1.0 + (run + i) as f64 % 3.0);
                let goal = Via {
                    phase: 1.0,
                    xyz: [end[0] + shift, end[1] - shift, end[2]],
                    sigma_m: 1e-4,
                };
                let sent = now_ns();
                let t = Instant::now();
                let reply = c.change(&ChangeRequest {
                    run_id: ack.run_id,
                    goal: Some(goal),
                    ..ChangeRequest::default()
                });
                let answered = t.elapsed().as_secs_f64() * 1e6;
                let Ok(a) = reply else {
                    eprintln!("run {run}: retarget refused: {reply:?}");
                    continue;
                };
                answer_us.push(answered);
                lead_ticks.push(a.at_tick.saturating_sub(run_tick) as f64);
                revision += 1;
                // The first sample on the new plan.
                loop {
                    let Some(s) = stream.try_recv().expect("telemetry") else {
                        std::thread::sleep(Duration::from_micros(50));
                        continue;
                    };
                    if s.run_id == ack.run_id && s.plan_revision == revision {
                        switch_us.push(s.stamp_ns.saturating_sub(sent) as f64 / 1e3);
                        run_tick = s.run_tick;
                        break;
                    }
                }
            }
        }
        c.wait_finished(ack.run_id, Duration::from_secs(60))
            .expect("run finished");
    }
    let n = switch_us.len();
    println!(
        "retarget latency, realtime mimicd, {runs} runs of a 4 s skill, {n} retargets (the daemon chooses the tick)"
    );
    println!(
        "  request → first tick on the new plan: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        pct(&mut switch_us, 0.5) / 1e3,
        pct(&mut switch_us, 0.99) / 1e3,
        pct(&mut switch_us, 1.0) / 1e3
    );
    println!(
        "  request → accepted answer (conditioning + dry run of the whole run): p50 {:.1} ms, p99 {:.1} ms",
        pct(&mut answer_us, 0.5) / 1e3,
        pct(&mut answer_us, 0.99) / 1e3
    );
    println!(
        "  ticks between the request and the tick chosen: p50 {:.0}, p99 {:.0}",
        pct(&mut lead_ticks, 0.5),
        pct(&mut lead_ticks, 0.99)
    );
    println!(
        "  ping round trip (baseline, same run, {} pings): p50 {:.0} µs, p99 {:.0} µs",
        ping_us.len(),
        pct(&mut ping_us, 0.5),
        pct(&mut ping_us, 0.99)
    );
    drop(d);
}
