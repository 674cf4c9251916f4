//! Soak benchmark: a realtime `mimicd` runs skills back to back for a long time (10 minutes by
//! default) while `stress-ng --cpu N` loads every core, then a fast-clock daemon runs the same
//! requests once each as the reference.
//!
//! Reported: runs completed and refused or faulted, the loop's overruns and skipped ticks (from
//! the daemon's own counters, and `ticks + skipped == periods` checked), tracking RMS and
//! maximum over all runs, the daemon's resident set (after the first minute and at the end),
//! telemetry dropped, and determinism: every realtime run of a request must carry the same
//! telemetry hash, and that hash must equal the fast clock's for the same request. Skipped
//! periods are never simulated, so load may slow the simulation but must not change it.
//!
//! Run: `cargo bench -p mimic-tests --bench soak` (builds the release `mimicd` when missing;
//! `./x bench` runs it). `MIMIC_SOAK_SECONDS` sets the duration (default 600),
//! `MIMIC_SOAK_STRESS` the stress-ng CPU workers (default: one per core, 0 for none),
//! `MIMIC_BENCH_DAEMON_ARGS` adds daemon flags (e.g. `--rt-priority 80 --cpu 1`).

#[path = "../../daemon/benches/common/mod.rs"]
mod bench_common;
#[path = "../tests/daemon_common/mod.rs"]
mod daemon_common;

use std::collections::BTreeMap;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use daemon_common::{lasa_skill, unique_instance, Daemon};
use mimic_client::ipc::{ClientError, DaemonClient, RunRequest};

/// One request of the soak's cycle: a skill and, for a seeded sample, its seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Request {
    skill: &'static str,
    seed: Option<u64>,
}

/// The cycle the soak repeats: two shapes, each as its mean and as two seeded samples.
const CYCLE: [Request; 6] = [
    Request {
        skill: "angle",
        seed: None,
    },
    Request {
        skill: "sine",
        seed: None,
    },
    Request {
        skill: "angle",
        seed: Some(7),
    },
    Request {
        skill: "sine",
        seed: Some(8),
    },
    Request {
        skill: "angle",
        seed: Some(9),
    },
    Request {
        skill: "sine",
        seed: Some(10),
    },
];

const RUN_TIMEOUT: Duration = Duration::from_secs(120);

fn env_u64(key: &str) -> Option<u64> {
    std::env::var(key).ok().and_then(|v| v.parse().ok())
}

/// Resident set of a process, bytes (from /proc).
fn rss_bytes(pid: i32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

fn spawn_daemon(clock: &str) -> Daemon {
    let mut cmd = Command::new(bench_common::mimicd());
    let extra = std::env::var("MIMIC_BENCH_DAEMON_ARGS").unwrap_or_default();
    cmd.args(extra.split_whitespace());
    let instance = unique_instance(&format!("soak-{clock}"));
    let d = Daemon::start_with(cmd, clock, &instance);
    if let Err(e) = DaemonClient::connect(&instance, Duration::from_secs(30)) {
        panic!("mimicd did not come up: {e}\n{}", d.log_text());
    }
    d
}

fn push_skills(c: &mut DaemonClient) {
    for (shape, name, duration_s) in [("Angle", "angle", 3.0), ("Sine", "sine", 1.5)] {
        let (skill, _) = lasa_skill(shape, name, 0.08, duration_s);
        c.push(&skill).expect("pushing a soak skill");
    }
}

fn run_once(c: &mut DaemonClient, r: Request) -> Result<mimic_client::ipc::RunResult, ClientError> {
    let mut req = RunRequest::new(r.skill);
    req.sample_seed = r.seed;
    let ack = c.run(&req)?;
    c.wait_finished(ack.run_id, RUN_TIMEOUT)
}

/// CPU load on every core, stopped when dropped.
struct Stress(Option<Child>);

impl Stress {
    fn start(workers: u64) -> Stress {
        if workers == 0 {
            return Stress(None);
        }
        match Command::new("stress-ng")
            .args(["--cpu", &workers.to_string(), "--timeout", "0", "--quiet"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
        {
            Ok(c) => Stress(Some(c)),
            Err(e) => {
                eprintln!("stress-ng not available ({e}): soaking without load (apt-get install stress-ng)");
                Stress(None)
            }
        }
    }
}

impl Drop for Stress {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            // SAFETY: signalling our own child; stress-ng stops its workers on SIGTERM.
            unsafe {
                libc::kill(c.id() as i32, libc::SIGTERM);
            }
            let _ = c.wait();
        }
    }
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is taken.
    let seconds = env_u64("MIMIC_SOAK_SECONDS").unwrap_or(600);
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get() as u64);
    let workers = env_u64("MIMIC_SOAK_STRESS").unwrap_or(cores);

    // The reference: each request once on a fast-clock daemon.
    let reference: BTreeMap<Request, String> = {
        let d = spawn_daemon("fast");
        let mut c = d.client();
        push_skills(&mut c);
        let mut sorted = CYCLE;
        sorted.sort();
        sorted
            .iter()
            .map(|&r| {
                let res = run_once(&mut c, r).expect("reference run");
                (r, res.telemetry_hash)
            })
            .collect()
    };

    let d = spawn_daemon("realtime");
    let mut c = d.client();
    push_skills(&mut c);
    let stress = Stress::start(workers);
    let loaded = stress.0.is_some();
    println!(
        "soak: realtime mimicd (pid {}) for {seconds} s, {} stress-ng CPU workers on {cores} cores",
        d.pid(),
        if loaded { workers } else { 0 }
    );
    let before = c.status().expect("status").loop_stats;
    let t0 = Instant::now();
    let (mut runs, mut failed, mut mismatched) = (0u64, 0u64, 0u64);
    let (mut sum_sq, mut samples, mut worst) = (0.0f64, 0u64, 0.0f64);
    let mut run_overruns = 0u64;
    let mut rss_warm = None;
    let mut rss_peak = 0u64;
    let mut next_report = 60u64;
    let mut i = 0usize;
    while t0.elapsed().as_secs() < seconds {
        let r = CYCLE[i % CYCLE.len()];
        i += 1;
        match run_once(&mut c, r) {
            Ok(res) => {
                runs += 1;
                run_overruns += res.overruns;
                sum_sq += res.tracking_rms_m.powi(2) * res.ticks as f64;
                samples += res.ticks;
                worst = worst.max(res.tracking_max_m);
                if reference.get(&r) != Some(&res.telemetry_hash) {
                    mismatched += 1;
                    eprintln!(
                        "run {} ({r:?}): hash {} differs from the fast clock's",
                        res.run_id, res.telemetry_hash
                    );
                }
            }
            Err(e) => {
                failed += 1;
                eprintln!("{r:?}: {e}");
            }
        }
        let rss = rss_bytes(d.pid());
        rss_peak = rss_peak.max(rss);
        let elapsed = t0.elapsed().as_secs();
        if elapsed >= next_report {
            rss_warm.get_or_insert(rss);
            println!(
                "  {elapsed:>4} s: {runs} runs, {failed} failed, RSS {:.1} MiB",
                rss as f64 / 1048576.0
            );
            next_report += 60;
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let after = c.status().expect("status").loop_stats;
    drop(stress);
    let rss_end = rss_bytes(d.pid());
    let rss_warm = rss_warm.unwrap_or(rss_end);

    let ticks = after.ticks - before.ticks;
    let skipped = after.skipped - before.skipped;
    let elapsed = after.elapsed - before.elapsed;
    let overruns = after.overruns - before.overruns;
    let rms = if samples > 0 {
        (sum_sq / samples as f64).sqrt()
    } else {
        f64::NAN
    };
    println!("soak results ({wall:.0} s wall):");
    println!("  runs completed          {runs} ({failed} refused or faulted)");
    println!(
        "  ticks executed/skipped  {ticks} / {skipped} of {elapsed} periods (sum {})",
        if ticks + skipped == elapsed {
            "adds up"
        } else {
            "DOES NOT add up"
        }
    );
    println!(
        "  overruns                {overruns} ({:.3} % of ticks; {run_overruns} during runs)",
        100.0 * overruns as f64 / ticks.max(1) as f64
    );
    println!(
        "  wake-up lateness        p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs (whole soak)",
        after.wakeup_latency_us.p50, after.wakeup_latency_us.p99, after.wakeup_latency_us.max
    );
    println!(
        "  tracking                RMS {:.3} mm, max {:.3} mm over all runs",
        rms * 1e3,
        worst * 1e3
    );
    println!(
        "  RSS                     {:.1} MiB after 1 min, {:.1} MiB at the end (peak {:.1}): growth {:+.1} KiB",
        rss_warm as f64 / 1048576.0,
        rss_end as f64 / 1048576.0,
        rss_peak as f64 / 1048576.0,
        (rss_end as f64 - rss_warm as f64) / 1024.0
    );
    println!(
        "  telemetry dropped       {}",
        after.telemetry_dropped - before.telemetry_dropped
    );
    println!(
        "  determinism             {} of {runs} hashes equal the fast clock's ({} distinct requests)",
        runs - mismatched,
        reference.len()
    );
    let json = serde_json::json!({
        "seconds": wall,
        "stress_workers": if loaded { workers } else { 0 },
        "runs": runs,
        "failed": failed,
        "ticks": ticks,
        "skipped": skipped,
        "periods": elapsed,
        "overruns": overruns,
        "tracking_rms_m": rms,
        "tracking_max_m": worst,
        "rss_after_first_minute_bytes": rss_warm,
        "rss_end_bytes": rss_end,
        "hash_mismatches": mismatched,
    });
    println!("{json}");
    let ok = failed == 0 && mismatched == 0 && ticks + skipped == elapsed;
    if !ok {
        std::process::exit(1);
    }
}
