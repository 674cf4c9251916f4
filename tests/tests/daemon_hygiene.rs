//! What clients leave in the daemon's log and in its domain: their text escaped, their
//! mistakes counted instead of echoed without bound, and nothing a killed client leaves behind
//! that a later start cannot clean.

mod daemon_common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use daemon_common::*;
use mimic_client::ipc::skill_to_message;
use mimic_shm_schema::{CommandKind, CommandRequest, Name, RejectCode};

/// A name that would clear the terminal and start a forged log line if written raw.
const EVIL: &str = "inj\u{1b}[2J\nFAKE-LINE mimicd: forged";

#[test]
fn client_text_reaches_the_log_escaped() {
    let d = Daemon::spawn("fast", "inject");
    let mut c = d.client();
    let (skill, _) = lasa_skill("Line", "line", 0.06, 1.5);
    // A rejected push under that name, and a run request naming it.
    let ack = c
        .push_raw(|m| {
            let seq = m.header.seq;
            skill_to_message(&skill, seq, m).expect("valid skill fits");
            m.name = Name::new(EVIL).expect("fits");
            m.mu_w[0] = f64::NAN;
        })
        .expect("the daemon answers");
    assert_eq!(ack.accepted, 0);
    let mut run = CommandRequest::new(0, CommandKind::Run);
    run.run.skill = Name::new(EVIL).expect("fits");
    let r = c.command_raw(run).expect("the daemon answers");
    assert_eq!(r.accepted, 0);
    c.status().expect("still serving");
    std::thread::sleep(Duration::from_millis(200));

    let log = std::fs::read(&d.log).expect("the daemon's log");
    let text = String::from_utf8_lossy(&log);
    assert!(
        !log.windows(4).any(|w| w == b"\x1b[2J"),
        "a client's escape sequence reached the log:\n{text}"
    );
    assert!(
        !text.lines().any(|l| l.starts_with("FAKE-LINE")),
        "a client forged a log line:\n{text}"
    );
    // The name is there, escaped, so the line can still be read.
    assert!(text.contains(r"inj\u{1b}[2J\nFAKE-LINE"), "{text}");
}

#[test]
fn warnings_about_bad_requests_are_rate_limited_and_counted() {
    let d = Daemon::spawn("fast", "flood");
    let mut c = d.client();
    let n = 3000;
    let t0 = Instant::now();
    for _ in 0..n {
        let mut r = CommandRequest::new(0, CommandKind::Ping);
        r.kind = 4242;
        let resp = c.command_raw(r).expect("the daemon answers");
        assert_eq!(resp.reject_code(), RejectCode::UnknownCommand);
    }
    let elapsed = t0.elapsed();
    // The limiter's window closes and its summary is written.
    std::thread::sleep(Duration::from_millis(1600));
    c.status().expect("still serving");

    let log = d.log_text();
    let logged = log
        .lines()
        .filter(|l| l.contains("unknown command kind 4242"))
        .count();
    let suppressed: usize = log
        .lines()
        .filter_map(|l| {
            let rest = l.split("suppressed ").nth(1)?;
            rest.split_whitespace().next()?.parse::<usize>().ok()
        })
        .sum();
    // At most 20 a second (a window can straddle the start and the end).
    let bound = 20.0 * (elapsed.as_secs_f64() + 2.0);
    assert!(
        (logged as f64) <= bound,
        "{logged} warning lines for {n} bad requests in {elapsed:?}"
    );
    assert_eq!(
        logged + suppressed,
        n,
        "every bad request is either logged or counted as suppressed ({logged} + {suppressed})"
    );
}

#[test]
fn clients_killed_while_connecting_leave_nothing_a_later_start_cannot_clean() {
    // A private domain: only this test's processes in it.
    let domain = tempfile::tempdir().unwrap();
    let root = domain.path().join("ipc");
    let in_domain = |mut c: Command| {
        c.env("MIMIC_IPC_ROOT", &root);
        c
    };
    let instance = unique_instance("leftovers");
    let mut d = Daemon::launch(in_domain(Command::new(bin("mimicd"))), "fast", &instance);

    // Clients killed at every point of connecting (SIGKILL after 0–9 ms).
    let mut x: u64 = 0x2545_F491_4F6C_DD1D;
    for _ in 0..80 {
        let mut client = in_domain(mimic(&instance))
            .arg("status")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        std::thread::sleep(Duration::from_micros(x % 9000));
        let _ = client.kill();
        let _ = client.wait();
    }
    d.signal(libc::SIGTERM);
    assert_eq!(
        d.wait_exit(Duration::from_secs(15)).and_then(|s| s.code()),
        Some(0),
        "{}",
        d.log_text()
    );
    // A node killed before it was complete is left until it is older than any node in the
    // making could be (10 s); then the next start removes it with the rest.
    std::thread::sleep(Duration::from_secs(11));

    let failures = |log: &str| -> Vec<String> {
        log.lines()
            .filter(|l| l.contains("failed=") && !l.contains("failed=0"))
            .map(String::from)
            .collect()
    };
    let mut later = Daemon::launch(in_domain(Command::new(bin("mimicd"))), "fast", &instance);
    assert!(
        failures(&later.log_text()).is_empty(),
        "{}",
        later.log_text()
    );
    let out = in_domain(mimic(&instance)).arg("status").output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    later.signal(libc::SIGTERM);
    assert_eq!(
        later
            .wait_exit(Duration::from_secs(15))
            .and_then(|s| s.code()),
        Some(0)
    );

    // The one after it finds nothing to clean, and leaves no node behind when it stops.
    let mut last = Daemon::launch(in_domain(Command::new(bin("mimicd"))), "fast", &instance);
    last.signal(libc::SIGTERM);
    assert_eq!(
        last.wait_exit(Duration::from_secs(15))
            .and_then(|s| s.code()),
        Some(0)
    );
    let log = last.log_text();
    assert!(!log.contains("stale"), "{log}");
    let nodes: Vec<_> = std::fs::read_dir(root.join("nodes"))
        .map(|d| d.flatten().map(|e| e.file_name()).collect())
        .unwrap_or_default();
    assert!(nodes.is_empty(), "nodes left in the domain: {nodes:?}");
}
