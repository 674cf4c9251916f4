//! What recording costs the daemon: a realtime `mimicd` runs a skill back to back in windows
//! of equal length, alternately with and without a `mimic record -o FILE.mcap` process
//! attached. The recorder is a subscriber in its own process; the loop publishes every tick
//! whether anyone listens or not, so its overruns, skipped periods, dropped telemetry and
//! compute time must not change with the recorder attached.
//!
//! Reported per window: ticks, overruns, skipped periods, telemetry dropped, wake-up lateness
//! p99 and compute p99 (the daemon's own counters over the window), and for the recorder the
//! ticks it wrote, gaps, its CPU time and the file size.
//!
//! Run: `cargo bench --profile ci -p mimic-tests --bench record_overhead` (uses the `mimicd`
//! and `mimic` built beside it; build them first with `cargo build --profile ci --bins`).
//! `MIMIC_RECORD_BENCH_SECONDS` sets the window (default 10), `MIMIC_RECORD_BENCH_ROUNDS` the
//! pairs of windows (default 3), `MIMIC_BENCH_DAEMON_ARGS` adds daemon flags.

#[path = "../../daemon/benches/common/mod.rs"]
mod bench_common;
#[path = "../tests/daemon_common/mod.rs"]
mod daemon_common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use daemon_common::{lasa_skill, mimic, unique_instance, Daemon};
use mimic_client::ipc::{DaemonClient, RunRequest};

fn env_u64(key: &str) -> Option<u64> {
    std::env::var(key).ok().and_then(|v| v.parse().ok())
}

/// User + system CPU time of a process so far (s), from /proc.
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command name (which may hold spaces) start after the last ')'.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15 of stat, 12 and 13 after the name and state.
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks(11) + ticks(12)) / hz
}

struct Window {
    recorder: bool,
    ticks: u64,
    overruns: u64,
    skipped: u64,
    dropped: u64,
    wakeup_p99_us: f64,
    compute_p99_us: f64,
    /// Recorder: ticks written, gaps, CPU share, file bytes.
    recorded: Option<(u64, u64, f64, u64)>,
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let seconds = env_u64("MIMIC_RECORD_BENCH_SECONDS").unwrap_or(10);
    let rounds = env_u64("MIMIC_RECORD_BENCH_ROUNDS").unwrap_or(3);
    let mut cmd = Command::new(bench_common::mimicd());
    let extra = std::env::var("MIMIC_BENCH_DAEMON_ARGS").unwrap_or_default();
    cmd.args(extra.split_whitespace());
    let instance = unique_instance("record-bench");
    let d = Daemon::start_with(cmd, "realtime", &instance);
    let mut c = DaemonClient::connect(&instance, Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("mimicd did not come up: {e}\n{}", d.log_text()));
    let (skill, _) = lasa_skill("Angle", "angle", 0.08, 2.0);
    c.push(&skill).expect("pushing the skill");
    let dir = tempfile::tempdir().expect("tempdir");
    let mut windows = Vec::new();
    for round in 0..rounds {
        for recorder in [false, true] {
            let file = dir.path().join(format!("round_{round}.mcap"));
            let spawned = Instant::now();
            let child = recorder.then(|| {
                mimic(&instance)
                    .args(["--json", "record", "--seconds"])
                    .arg((seconds + 5).to_string())
                    .arg("-o")
                    .arg(&file)
                    .stdout(Stdio::piped())
                    .stderr(Stdio::inherit())
                    .spawn()
                    .expect("spawning mimic record")
            });
            if child.is_some() {
                // Let it subscribe before the window opens.
                std::thread::sleep(Duration::from_millis(700));
            }
            c.reset_window().expect("reset window");
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(seconds) {
                let ack = c.run(&RunRequest::new("angle")).expect("run accepted");
                c.wait_finished(ack.run_id, Duration::from_secs(60))
                    .expect("run finished");
            }
            let w = c.window().expect("window");
            let recorded = child.map(|ch| {
                // Its CPU share while it recorded (read just before it ends).
                let cpu = cpu_seconds(ch.id()) / spawned.elapsed().as_secs_f64();
                let out = ch.wait_with_output().expect("mimic record ends");
                assert!(out.status.success(), "mimic record failed");
                let v: serde_json::Value =
                    serde_json::from_slice(&out.stdout).expect("record prints JSON");
                let size = std::fs::metadata(&file).map_or(0, |m| m.len());
                (
                    v["ticks"].as_u64().unwrap_or(0),
                    v["gaps"].as_u64().unwrap_or(0),
                    cpu,
                    size,
                )
            });
            windows.push(Window {
                recorder,
                ticks: w.ticks,
                overruns: w.overruns,
                skipped: w.skipped,
                dropped: w.telemetry_dropped,
                wakeup_p99_us: w.wakeup_latency_us.p99,
                compute_p99_us: w.compute_us.p99,
                recorded,
            });
        }
    }
    println!(
        "record_overhead: {rounds} rounds of {seconds} s windows, realtime mimicd {extra:?}, skill runs back to back"
    );
    println!(
        "{:<10} {:>8} {:>9} {:>8} {:>8} {:>12} {:>12} {:>10} {:>6} {:>10} {:>9}",
        "recorder",
        "ticks",
        "overruns",
        "skipped",
        "dropped",
        "wakeup p99",
        "compute p99",
        "recorded",
        "gaps",
        "CPU %",
        "MB"
    );
    for w in &windows {
        let (rec, gaps, cpu, mb) = match w.recorded {
            Some((t, g, cpu, size)) => (
                t.to_string(),
                g.to_string(),
                format!("{:.1}", 100.0 * cpu),
                format!("{:.1}", size as f64 / 1e6),
            ),
            None => ("-".into(), "-".into(), "-".into(), "-".into()),
        };
        println!(
            "{:<10} {:>8} {:>9} {:>8} {:>8} {:>9.1} µs {:>9.1} µs {:>10} {:>6} {:>10} {:>9}",
            if w.recorder { "mcap" } else { "none" },
            w.ticks,
            w.overruns,
            w.skipped,
            w.dropped,
            w.wakeup_p99_us,
            w.compute_p99_us,
            rec,
            gaps,
            cpu,
            mb
        );
    }
    let sum = |rec: bool, f: &dyn Fn(&Window) -> u64| -> u64 {
        windows.iter().filter(|w| w.recorder == rec).map(f).sum()
    };
    println!(
        "total overruns without / with recorder: {} / {}; telemetry dropped: {} / {}",
        sum(false, &|w| w.overruns),
        sum(true, &|w| w.overruns),
        sum(false, &|w| w.dropped),
        sum(true, &|w| w.dropped)
    );
    drop(d);
}
