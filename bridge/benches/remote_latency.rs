//! Remote latency over loopback TCP: a real `mimicd`, a real `mimic-bridge` and the client
//! library's remote connection, beside the same requests made locally and beside Zenoh's own
//! round trip and publication latency, measured in the same run by an echo process of this
//! benchmark (one Zenoh query → reply, and one publication → reception, no mimic code).
//!
//! Rows (µs, p50 / p99): ping round trip; push→ack of a 3×18 skill (the bytes the bridge
//! carries: the used part of the skill message); telemetry publish→receive (the daemon's
//! CLOCK_MONOTONIC stamp to reception; the bridge forwards every tick for this).
//!
//! Run: `cargo bench -p mimic-bridge --bench remote_latency` (spawns `mimicd --clock realtime`
//! and `mimic-bridge` from `target/<profile>/`; build them first with
//! `cargo build --release --bins`).

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use mimic_client::ipc::{DaemonClient, Ports, Target};
use mimic_client::remote::{open_session, Role};
use mimic_daemon::rt::clock::now_ns as monotonic_ns;
use mimic_promp::skill::{Placement, Provenance, SkillFile};
use mimic_shm_schema::bytes::wire_bytes;
use mimic_shm_schema::{CommandKind, CommandRequest, SkillMessage, TelemetryMsg};
use zenoh::Wait;

/// Samples per row.
const N: usize = 2000;
/// Skill pushes per row (each replaces the last).
const N_PUSH: usize = 300;
/// Set in the echo child: the endpoint it listens on.
const ECHO_ENV: &str = "MIMIC_BENCH_ZENOH_ECHO";
/// Bytes of the echo's publications (a telemetry sample's size).
const TELEMETRY_BYTES: usize = core::mem::size_of::<TelemetryMsg>();

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn row(name: &str, mut us: Vec<f64>) {
    let p50 = pct(&mut us, 0.5);
    let p99 = pct(&mut us, 0.99);
    println!(
        "{name:<58} p50 {p50:>8.1} µs   p99 {p99:>8.1} µs   (n = {})",
        us.len()
    );
}

fn bin(name: &str) -> std::path::PathBuf {
    let exe = std::env::current_exe().expect("benchmark path");
    let p = exe
        .parent()
        .and_then(|p| p.parent())
        .expect("target dir")
        .join(name);
    assert!(
        p.exists(),
        "{} missing: `cargo build --release --bins` first",
        p.display()
    );
    p
}

fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("free port")
        .port();
    format!("tcp/127.0.0.1:{port}")
}

/// Kills a child when dropped (a panicking measurement included).
struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        // SAFETY: signalling our own child.
        unsafe {
            libc::kill(self.0.id() as i32, libc::SIGTERM);
        }
        let _ = self.0.wait();
    }
}

/// The echo process: replies to every query with its payload, and publishes a stamped
/// telemetry-sized sample every millisecond.
fn serve_echo(endpoint: &str) {
    let session = open_session(&Role::Bridge {
        listen: vec![endpoint.to_string()],
        connect: vec![],
    })
    .expect("echo session");
    let _q = session
        .declare_queryable("bench/echo")
        .callback(|q| {
            let body = q
                .payload()
                .map(|p| p.to_bytes().into_owned())
                .unwrap_or_default();
            let _ = q.reply(q.key_expr().clone(), body).wait();
        })
        .wait()
        .expect("echo queryable");
    let publisher = session
        .declare_publisher("bench/tick")
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .express(true)
        .wait()
        .expect("echo publisher");
    let mut body = vec![0u8; TELEMETRY_BYTES];
    loop {
        body[..8].copy_from_slice(&monotonic_ns().to_le_bytes());
        let _ = publisher.put(body.clone()).wait();
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn zenoh_round_trips(session: &zenoh::Session, bytes: usize, n: usize) -> Vec<f64> {
    let body = vec![7u8; bytes];
    (0..n)
        .map(|_| {
            let t0 = Instant::now();
            let replies = session
                .get("bench/echo")
                .payload(body.clone())
                .timeout(Duration::from_secs(5))
                .wait()
                .expect("query");
            let reply = replies.recv().expect("an echo");
            assert_eq!(reply.result().expect("echo").payload().len(), bytes);
            t0.elapsed().as_secs_f64() * 1e6
        })
        .collect()
}

fn zenoh_publication_latency(session: &zenoh::Session, n: usize) -> Vec<f64> {
    let sub = session
        .declare_subscriber("bench/tick")
        .with(zenoh::handlers::FifoChannel::new(4096))
        .wait()
        .expect("subscriber");
    // Skip what arrived while subscribing.
    let _ = sub.recv_timeout(Duration::from_secs(5));
    (0..n)
        .map(|_| {
            let s = sub
                .recv_timeout(Duration::from_secs(5))
                .expect("receive")
                .expect("an echo tick");
            let mut stamp = [0u8; 8];
            stamp.copy_from_slice(&s.payload().to_bytes()[..8]);
            (monotonic_ns().saturating_sub(u64::from_le_bytes(stamp))) as f64 / 1e3
        })
        .collect()
}

fn telemetry_latency(client: &DaemonClient, n: usize) -> Vec<f64> {
    let stream = client.subscribe_telemetry(4096).expect("telemetry");
    // Drop what was buffered before the measurement.
    std::thread::sleep(Duration::from_millis(50));
    while stream.try_recv().expect("telemetry").is_some() {}
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        match stream.try_recv().expect("telemetry") {
            Some(s) => out.push(monotonic_ns().saturating_sub(s.stamp_ns) as f64 / 1e3),
            None => std::hint::spin_loop(),
        }
    }
    out
}

fn pings(client: &mut DaemonClient, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let t0 = Instant::now();
            client.ping().expect("ping");
            t0.elapsed().as_secs_f64() * 1e6
        })
        .collect()
}

fn pushes(client: &mut DaemonClient, skill: &SkillFile, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| {
            let t0 = Instant::now();
            client.push(skill).expect("push");
            t0.elapsed().as_secs_f64() * 1e6
        })
        .collect()
}

/// A 3×18 skill: a straight line on the sheet.
fn bench_skill() -> SkillFile {
    let n = 18;
    let demos: Vec<mimic_promp::Demo> = (0..3)
        .map(|d| {
            let t: Vec<f64> = (0..200).map(|i| i as f64 / 199.0).collect();
            let y = nalgebra::DMatrix::from_fn(200, 3, |i, j| match j {
                0 => 0.45 + 0.1 * t[i] + 1e-3 * d as f64,
                1 => 0.02 * (t[i] * 6.0).sin(),
                _ => 0.01,
            });
            mimic_promp::Demo::new(t, y).expect("demo")
        })
        .collect();
    let options = mimic_promp::FitOptions {
        n_basis: n,
        ..mimic_promp::FitOptions::default()
    };
    let promp = mimic_promp::ProMp::fit(&demos, &options).expect("fit");
    SkillFile::from_promp(
        "bench",
        &promp,
        2.0,
        &mimic_client::cmd::demo::common::motion::tool_down(),
        Placement::default(),
        Provenance::default(),
    )
}

fn main() {
    if let Ok(endpoint) = std::env::var(ECHO_ENV) {
        serve_echo(&endpoint);
        return;
    }
    let instance = format!("bench-remote-{}", std::process::id());
    let _daemon = Kill(
        Command::new(bin("mimicd"))
            .args(["--headless", "--clock", "realtime", "--instance", &instance])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn mimicd"),
    );
    let mut local =
        DaemonClient::connect_to(&Target::new(&instance), Ports::ALL, Duration::from_secs(30))
            .expect("mimicd");
    let bridge_ep = free_endpoint();
    let _bridge = Kill(
        Command::new(bin("mimic-bridge"))
            .args(["--instance", &instance, "--listen", &bridge_ep])
            .args(["--allow-commands", "--telemetry-every", "1"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn mimic-bridge"),
    );
    let echo_ep = free_endpoint();
    let _echo = Kill(
        Command::new(std::env::current_exe().expect("benchmark path"))
            .env(ECHO_ENV, &echo_ep)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn the echo"),
    );
    let mut remote =
        DaemonClient::connect_remote(&bridge_ep, &instance, Ports::ALL, Duration::from_secs(30))
            .expect("mimic-bridge");
    let echo = {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Ok(s) = open_session(&Role::Client {
                connect: vec![echo_ep.clone()],
            }) {
                break s;
            }
            assert!(Instant::now() < deadline, "the echo did not come up");
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    let skill = bench_skill();
    let mut msg = SkillMessage::new_boxed();
    mimic_client::ipc::skill_to_message(&skill, 1, &mut msg).expect("skill message");
    let skill_bytes = wire_bytes(&*msg).len();
    let command_bytes = wire_bytes(&CommandRequest::new(0, CommandKind::Ping)).len();
    // Warm-up: connections, first allocations.
    let _ = zenoh_round_trips(&echo, 64, 50);
    let _ = pings(&mut remote, 50);
    let _ = pings(&mut local, 50);

    println!(
        "remote latency over loopback TCP ({N} samples; push {N_PUSH}; skill 3×18 = {skill_bytes} bytes on the wire, command {command_bytes} bytes)"
    );
    row(
        &format!("zenoh query→reply echo, {command_bytes} B (baseline)"),
        zenoh_round_trips(&echo, command_bytes, N),
    );
    row(
        "mimic --remote ping (bridge → mimicd → bridge)",
        pings(&mut remote, N),
    );
    row("local ping (iceoryx2)", pings(&mut local, N));
    row(
        &format!("zenoh query→reply echo, {skill_bytes} B (baseline)"),
        zenoh_round_trips(&echo, skill_bytes, N_PUSH),
    );
    row(
        "mimic --remote push→ack, 3×18 skill",
        pushes(&mut remote, &skill, N_PUSH),
    );
    row(
        "local push→ack, 3×18 skill",
        pushes(&mut local, &skill, N_PUSH),
    );
    row(
        &format!("zenoh publication→reception, {TELEMETRY_BYTES} B at 1 kHz (baseline)"),
        zenoh_publication_latency(&echo, N),
    );
    row(
        "mimic --remote telemetry, stamp→reception (every tick)",
        telemetry_latency(&remote, N),
    );
    row(
        "local telemetry, daemon stamp→reception",
        telemetry_latency(&local, N),
    );
}
