//! Process-level faults with real processes: a client killed mid-run, a daemon killed with
//! SIGKILL and restarted, SIGTERM, a second daemon on a live instance, no daemon at all, and the
//! realtime loop's tick accounting over a 2 s window.

mod daemon_common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use daemon_common::*;
use mimic_client::ipc::{DaemonClient, RunRequest};
use mimic_shm_schema::EventKind;

fn wait_event(c: &DaemonClient, kind: EventKind, timeout: Duration) -> mimic_shm_schema::EventMsg {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if let Some(e) = c.try_event().unwrap() {
            if e.event_kind() == Some(kind) {
                return e;
            }
        } else {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    panic!("no {kind:?} event within {timeout:?}");
}

#[test]
fn killed_client_sigkilled_daemon_and_sigterm() {
    let (skill, _) = lasa_skill("Angle", "angle", 0.08, 3.0);
    let instance = unique_instance("fault");
    let mut d = Daemon::spawn_on("realtime", &instance);
    let mut c = d.client();
    c.push(&skill).unwrap();

    // A client killed in the middle of `run --wait` leaves the daemon serving.
    let mut child = Command::new(bin("mimic"))
        .args(["--instance", &instance, "run", "angle", "--wait"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let accepted = wait_event(&c, EventKind::Accepted, Duration::from_secs(10));
    wait_event(&c, EventKind::Started, Duration::from_secs(10));
    child.kill().unwrap();
    let _ = child.wait();
    let status = c
        .status()
        .expect("daemon still answers after the client died");
    assert_eq!(status.skills, vec!["angle".to_string()]);
    let r = c
        .wait_finished(accepted.run_id, Duration::from_secs(30))
        .expect("the run completes anyway");
    assert!(r.tracking_rms_m <= 1e-3);

    // SIGTERM mid-run: the arm is stopped, the daemon exits 0.
    let a = c.run(&RunRequest::new("angle")).unwrap();
    wait_event(&c, EventKind::Started, Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(300));
    d.signal(libc::SIGTERM);
    let stopped = wait_event(&c, EventKind::Stopped, Duration::from_secs(10));
    assert_eq!(stopped.run_id, a.run_id);
    let bye = wait_event(&c, EventKind::Shutdown, Duration::from_secs(10));
    assert!(bye.detail.to_string_lossy().contains("at rest"));
    let code = d
        .wait_exit(Duration::from_secs(10))
        .expect("mimicd exits after SIGTERM");
    assert_eq!(code.code(), Some(0), "log:\n{}", d.log_text());
    drop(c);

    // SIGKILL leaves stale shared memory; a new daemon on the same instance cleans it and works.
    let mut d2 = Daemon::spawn_on("fast", &instance);
    d2.signal(libc::SIGKILL);
    d2.wait_exit(Duration::from_secs(5)).expect("killed");
    let d3 = Daemon::spawn_on("fast", &instance);
    let mut c3 = d3.client();
    c3.push(&skill).expect("push to the restarted daemon");
    let a = c3.run(&RunRequest::new("angle")).unwrap();
    let r = c3.wait_finished(a.run_id, Duration::from_secs(30)).unwrap();
    assert_eq!(r.ticks, 3000);

    // A second daemon on the live instance refuses to start: exit 2 with a clear message.
    let mut second = Daemon::start("fast", &instance);
    let code = second
        .wait_exit(Duration::from_secs(20))
        .expect("the second daemon exits");
    assert_eq!(code.code(), Some(2));
    assert!(
        second.log_text().contains("already serves"),
        "{}",
        second.log_text()
    );
    c3.status().expect("the first daemon still serves");
}

#[test]
fn no_daemon_means_exit_2_within_a_second() {
    let instance = unique_instance("none");
    for args in [
        vec!["status"],
        vec!["run", "x", "--wait"],
        vec!["jitter", "--seconds", "1"],
    ] {
        let t0 = Instant::now();
        let out = Command::new(bin("mimic"))
            .args(["--instance", &instance])
            .args(&args)
            .output()
            .unwrap();
        let took = t0.elapsed();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(took < Duration::from_secs(1), "{args:?} took {took:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("mimicd --instance {instance}")),
            "{err}"
        );
    }
}

#[test]
fn realtime_jitter_accounts_for_every_tick() {
    let d = Daemon::spawn("realtime", "jitter");
    let out = Command::new(bin("mimic"))
        .args([
            "--instance",
            &d.instance,
            "--json",
            "jitter",
            "--seconds",
            "2",
        ])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("jitter --json");
    let ticks = v["ticks"].as_u64().unwrap();
    let skipped = v["skipped"].as_u64().unwrap();
    let elapsed = v["elapsed"].as_u64().unwrap();
    assert_eq!(ticks + skipped, elapsed, "{v}");
    // ~2000 periods in 2 s of wall clock; only the order of magnitude is checked, not timing.
    assert!(elapsed > 500 && elapsed < 10_000, "{v}");
    for key in ["wakeup_latency_us", "compute_us"] {
        let p = &v[key];
        let (p50, p99, p999, max) = (
            p["p50"].as_f64().unwrap(),
            p["p99"].as_f64().unwrap(),
            p["p999"].as_f64().unwrap(),
            p["max"].as_f64().unwrap(),
        );
        assert!(p50 <= p99 && p99 <= p999 && p999 <= max, "{key}: {p}");
        assert!(max > 0.0, "{key} is empty: {p}");
    }
    assert!(v["overruns"].as_u64().is_some());
    let mut c = d.client();
    let s = c.status().unwrap();
    assert_eq!(s.clock, "realtime");
    assert_eq!(
        s.loop_stats.ticks + s.loop_stats.skipped,
        s.loop_stats.elapsed
    );
}
