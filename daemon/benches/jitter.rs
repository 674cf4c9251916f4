//! Wake-up lateness of the real-time loop against `cyclictest` (rt-tests) in the same run:
//! `cyclictest -p80 -i1000 -l 5000 -q` vs mimicd's loop at SCHED_FIFO 80 (when permitted),
//! with a pure `clock_nanosleep` wait and with the hybrid sleep-then-spin wait (50 µs, the
//! default, and 200 µs, longer than this VM's p99 wake-up lateness; `mimicd --spin-us`).
//!
//! Run: `cargo bench -p mimic-daemon --bench jitter`

use std::process::Command;
use std::time::Duration;

use mimic_daemon::protocol::RtCommand;
use mimic_daemon::rt::telemetry::{NullSink, TelemetrySink};
use mimic_daemon::rt::{spawn, Clock, RtConfig};
use mimic_sim::scene_path;

const LOOPS: u64 = 5000;

/// Runs cyclictest with a 1 µs histogram; returns (p50, p99, max) in µs.
fn cyclictest() -> Option<(f64, f64, f64)> {
    let out = Command::new("cyclictest")
        .args(["-p80", "-i1000", &format!("-l{LOOPS}"), "-q", "-h2000"])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let mut hist = Vec::new();
    let mut max = 0.0;
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max = rest.split_whitespace().next()?.parse().ok()?;
        }
        if line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        if let (Some(a), Some(b)) = (it.next(), it.next()) {
            if let (Ok(us), Ok(n)) = (a.parse::<u64>(), b.parse::<u64>()) {
                hist.push((us, n));
            }
        }
    }
    let total: u64 = hist.iter().map(|h| h.1).sum();
    if total == 0 {
        return None;
    }
    let q = |f: f64| {
        let want = (f * total as f64).ceil() as u64;
        let mut acc = 0;
        for (us, n) in &hist {
            acc += n;
            if acc >= want {
                return *us as f64;
            }
        }
        max
    };
    Some((q(0.5), q(0.99), max))
}

/// Runs the loop for LOOPS ticks; returns (p50, p99, max) lateness in µs and the FIFO grant.
fn ours(spin_ns: u64) -> (f64, f64, f64, bool) {
    let mut cfg = RtConfig::new(scene_path("digits").expect("scene"));
    cfg.clock = Clock::Realtime;
    cfg.rt_priority = Some(80);
    cfg.lock_memory = true;
    cfg.spin_ns = spin_ns;
    let h = spawn(
        cfg,
        Box::new(|| Box::new(NullSink) as Box<dyn TelemetrySink>),
    )
    .expect("spawn");
    let fifo = h.setup.fifo_priority.is_some();
    for w in &h.setup.warnings {
        eprintln!("warning: {w}");
    }
    // Skip the first 100 ms (page faults, cache warm-up), then measure a fresh window.
    std::thread::sleep(Duration::from_millis(100));
    h.send(RtCommand::ResetWindow).expect("queue");
    while h.stats.snapshot().window_ticks < LOOPS {
        std::thread::sleep(Duration::from_millis(20));
    }
    // Give the round-robin percentile refresh time to cover the window histograms.
    std::thread::sleep(Duration::from_millis(200));
    let s = h.stats.snapshot();
    h.shutdown().expect("shutdown");
    let w = s.window.wakeup_lateness;
    (
        w.p50_ns as f64 / 1e3,
        w.p99_ns as f64 / 1e3,
        w.max_ns as f64 / 1e3,
        fifo,
    )
}

fn main() {
    let ct = cyclictest();
    let sleep = ours(0);
    let hybrid = ours(50_000);
    let wide = ours(200_000);
    println!("wake-up lateness over {LOOPS} periods of 1 ms (µs)");
    println!("{:<38} {:>8} {:>8} {:>8}", "", "p50", "p99", "max");
    match ct {
        Some((a, b, c)) => println!(
            "{:<38} {a:>8.1} {b:>8.1} {c:>8.1}",
            "cyclictest -p80 -i1000 -l5000 -q"
        ),
        None => println!("cyclictest unavailable (Debian package rt-tests); baseline skipped"),
    }
    let fifo = if sleep.3 { "FIFO 80" } else { "normal sched." };
    println!(
        "{:<38} {:>8.1} {:>8.1} {:>8.1}",
        format!("mimicd loop, clock_nanosleep ({fifo})"),
        sleep.0,
        sleep.1,
        sleep.2
    );
    println!(
        "{:<38} {:>8.1} {:>8.1} {:>8.1}",
        "mimicd loop, sleep + 50 µs spin", hybrid.0, hybrid.1, hybrid.2
    );
    println!(
        "{:<38} {:>8.1} {:>8.1} {:>8.1}",
        "mimicd loop, sleep + 200 µs spin", wide.0, wide.1, wide.2
    );
    if let Some((a, b, _)) = ct {
        println!(
            "ratio vs cyclictest: sleep p50 {:.2}x p99 {:.2}x; hybrid 50 µs p50 {:.2}x p99 {:.2}x; \
             hybrid 200 µs p50 {:.2}x p99 {:.2}x",
            sleep.0 / a.max(0.1),
            sleep.1 / b.max(0.1),
            hybrid.0 / a.max(0.1),
            hybrid.1 / b.max(0.1),
            wide.0 / a.max(0.1),
            wide.1 / b.max(0.1)
        );
    }
}
