//! IPC benchmark: request→response and telemetry publish→receive latency of a real `mimicd`,
//! each printed next to an in-process iceoryx2 baseline of the same message types measured in
//! the same run (ratio = mimicd / baseline), plus the daemon's resident memory.
//!
//! Run: `cargo bench -p mimic-daemon --bench ipc_latency` (spawns `target/release/mimicd
//! --clock realtime`, building it only when missing: run `cargo build --release --bins` after a
//! change). Extra daemon flags come from `MIMIC_BENCH_DAEMON_ARGS`, e.g.
//! `MIMIC_BENCH_DAEMON_ARGS="--rt-priority 80 --cpu 1"` (RT thread SCHED_FIFO 80 on CPU 1,
//! supervisor SCHED_FIFO 70 on another CPU); the flags used are printed with the results.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::prelude::*;
use mimic_daemon::rt::clock::now_ns as monotonic_ns;
use mimic_shm_schema::{
    qos, service_name, wake_service_name, CommandKind, CommandRequest, CommandResponse, Header,
    Service as Svc, SkillAck, SkillMessage, TelemetryMsg,
};

type Ipc = ipc::Service;

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

struct Row {
    name: &'static str,
    p50: f64,
    p99: f64,
}

fn summarize(name: &'static str, mut us: Vec<f64>) -> Row {
    Row {
        name,
        p50: pct(&mut us, 0.5),
        p99: pct(&mut us, 0.99),
    }
}

type Wake = iceoryx2::port::notifier::Notifier<Ipc>;

/// `wake`: the daemon's wake-up event, notified right after the send like `mimic` does (`None`
/// for the baseline, whose server never sleeps).
fn request<Req: Copy + core::fmt::Debug + ZeroCopySend, Resp: core::fmt::Debug + ZeroCopySend>(
    client: &iceoryx2::port::client::Client<Ipc, Req, (), Resp, ()>,
    wake: Option<&Wake>,
    req: Req,
) -> f64 {
    let t0 = Instant::now();
    let pending = client.send_copy(req).expect("send");
    if let Some(w) = wake {
        let _ = w.notify();
    }
    loop {
        if pending.receive().expect("receive").is_some() {
            return t0.elapsed().as_secs_f64() * 1e6;
        }
        std::hint::spin_loop();
    }
}

fn skill_message(m: &mut SkillMessage, dims: usize, n: usize, seq: u64) {
    let names = ["x", "y", "z", "rx", "ry", "rz"];
    let k = dims * n;
    let mu: Vec<f64> = (0..k)
        .map(|i| {
            if i / n == 0 {
                0.5
            } else if i / n == 2 {
                0.05
            } else {
                0.0
            }
        })
        .collect();
    m.fill_used(
        seq,
        "bench",
        &names[..dims],
        n,
        0.01,
        3.0,
        [0.0, 1.0, 0.0, 0.0],
        &mu,
        |i, j| if i == j { 1e-6 } else { 0.0 },
        |i, j| {
            if i == j {
                1e-8
            } else {
                0.0
            }
        },
    )
    .expect("bench skill");
    m.format_version = mimic_promp::skill::SKILL_FORMAT_VERSION;
}

fn push(
    client: &iceoryx2::port::client::Client<Ipc, SkillMessage, (), SkillAck, ()>,
    wake: &Wake,
    dims: usize,
    n: usize,
) -> f64 {
    let t0 = Instant::now();
    let mut req = client.loan_uninit().expect("loan");
    // Like `mimic push`: only the used part of the ~800 KB message is written.
    // SAFETY: a shared-memory sample (initialised memory, any bit pattern is valid).
    let m = unsafe { SkillMessage::prepare_in_place(req.payload_mut()) };
    skill_message(m, dims, n, 1);
    // SAFETY: initialised above.
    let pending = unsafe { req.assume_init() }.send().expect("send");
    let _ = wake.notify();
    loop {
        if let Some(ack) = pending.receive().expect("receive") {
            assert_eq!(ack.accepted, 1, "{}", ack.detail.to_string_lossy());
            return t0.elapsed().as_secs_f64() * 1e6;
        }
        std::hint::spin_loop();
    }
}

/// The baseline's command service.
type CommandsFactory = iceoryx2::service::port_factory::request_response::PortFactory<
    Ipc,
    CommandRequest,
    (),
    CommandResponse,
    (),
>;

/// The baseline's telemetry service.
type TelemetryFactory =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, TelemetryMsg, ()>;

/// The in-process baseline's command and telemetry services under `base`, opened or created by
/// whichever side (echo server or client) gets there first.
fn baseline_services(node: &Node<Ipc>, base: &str) -> (CommandsFactory, TelemetryFactory) {
    let commands = node
        .service_builder(&ServiceName::new(&format!("{base}/cmd")).unwrap())
        .request_response::<CommandRequest, CommandResponse>()
        .open_or_create()
        .unwrap();
    let telemetry = node
        .service_builder(&ServiceName::new(&format!("{base}/tel")).unwrap())
        .publish_subscribe::<TelemetryMsg>()
        .subscriber_max_buffer_size(qos::TELEMETRY_BUFFER)
        .open_or_create()
        .unwrap();
    (commands, telemetry)
}

fn main() {
    set_log_level_from_env_or(LogLevel::Error);
    let mimicd = common::mimicd();
    let instance = format!("bench-{}", std::process::id());
    let extra = std::env::var("MIMIC_BENCH_DAEMON_ARGS").unwrap_or_default();
    let child = Command::new(&mimicd)
        .args(["--clock", "realtime", "--instance", &instance])
        .args(extra.split_whitespace())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn mimicd");
    // Terminates the daemon even when a measurement panics.
    struct Guard(std::process::Child);
    impl Drop for Guard {
        fn drop(&mut self) {
            // SAFETY: signalling our own child.
            unsafe {
                libc::kill(self.0.id() as i32, libc::SIGTERM);
            }
            let _ = self.0.wait();
        }
    }
    let child = Guard(child);

    // mimicd serves in the user's domain (its iceoryx2 root and prefix).
    let node = NodeBuilder::new()
        .config(&mimic_shm_schema::domain::Domain::for_user().config())
        .create::<Ipc>()
        .unwrap();
    let open = |s: Svc| ServiceName::new(&service_name(&instance, s)).unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    // The daemon creates its services one after the other: retry until all of them exist.
    let (commands, skills, telemetry, wake) = loop {
        let c = node
            .service_builder(&open(Svc::Commands))
            .request_response::<CommandRequest, CommandResponse>()
            .open();
        let s = node
            .service_builder(&open(Svc::Skills))
            .request_response::<SkillMessage, SkillAck>()
            .open();
        let t = node
            .service_builder(&open(Svc::Telemetry))
            .publish_subscribe::<TelemetryMsg>()
            .open();
        let w = node
            .service_builder(&ServiceName::new(&wake_service_name(&instance)).unwrap())
            .event()
            .open();
        if let (Ok(c), Ok(s), Ok(t), Ok(w)) = (c, s, t, w) {
            break (c, s, t, w);
        }
        assert!(Instant::now() < deadline, "mimicd did not start");
        std::thread::sleep(Duration::from_millis(20));
    };
    let cmd_client = commands.client_builder().create().unwrap();
    let skill_client = skills.client_builder().create().unwrap();
    let notifier = wake.notifier_builder().create().unwrap();
    let sub = telemetry
        .subscriber_builder()
        .buffer_size(qos::TELEMETRY_BUFFER)
        .create()
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));

    // --- mimicd ---
    let ping = CommandRequest::new(0, CommandKind::Ping);
    let status = CommandRequest::new(0, CommandKind::Status);
    let d_ping: Vec<f64> = (0..2000)
        .map(|_| request(&cmd_client, Some(&notifier), ping))
        .collect();
    let d_status: Vec<f64> = (0..500)
        .map(|_| request(&cmd_client, Some(&notifier), status))
        .collect();
    let d_push_small: Vec<f64> = (0..200)
        .map(|_| push(&skill_client, &notifier, 3, 18))
        .collect();
    let d_push_6x18: Vec<f64> = (0..200)
        .map(|_| push(&skill_client, &notifier, 6, 18))
        .collect();
    let d_push_full: Vec<f64> = (0..10)
        .map(|_| push(&skill_client, &notifier, 6, 64))
        .collect();
    let mut d_tel = Vec::new();
    while sub.receive().unwrap().is_some() {}
    while d_tel.len() < 3000 {
        if let Some(s) = sub.receive().unwrap() {
            d_tel.push((monotonic_ns().saturating_sub(s.stamp_ns)) as f64 / 1e3);
        } else {
            std::hint::spin_loop();
        }
    }
    let rss = std::fs::read_to_string(format!("/proc/{}/status", child.0.id()))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS"))
                .map(|l| l.to_string())
        })
        .unwrap_or_default();

    // The daemon is stopped before the baseline runs: its RT thread and supervisor would
    // otherwise compete with the two spinning baseline threads for the CPUs (on a 2-CPU machine
    // that alone shows up as millisecond p99s).
    drop(child);

    // --- in-process baseline: same types, an echo server thread polling without sleeping ---
    let base = format!("mimic-bench-base-{}", std::process::id());
    let b1 = base.clone();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop2 = stop.clone();
    let server = std::thread::spawn(move || {
        let node = NodeBuilder::new().create::<Ipc>().unwrap();
        let (svc, tel) = baseline_services(&node, &b1);
        let server = svc
            .server_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .unwrap();
        let publisher = tel.publisher_builder().create().unwrap();
        let mut next = Instant::now();
        let mut sample: TelemetryMsg = unsafe { core::mem::zeroed() };
        sample.header = Header::new(0);
        while !stop2.load(std::sync::atomic::Ordering::Relaxed) {
            while let Ok(Some(r)) = server.receive() {
                let _ = r.send_copy(CommandResponse::for_request(0, r.payload().kind));
            }
            if Instant::now() >= next {
                next += Duration::from_millis(1);
                sample.stamp_ns = monotonic_ns();
                let _ = publisher.send_copy(sample);
            }
            std::hint::spin_loop();
        }
    });
    std::thread::sleep(Duration::from_millis(200));
    let (bsvc, btel) = baseline_services(&node, &base);
    let bclient = bsvc.client_builder().create().unwrap();
    let bsub = btel
        .subscriber_builder()
        .buffer_size(qos::TELEMETRY_BUFFER)
        .create()
        .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let b_ping: Vec<f64> = (0..2000).map(|_| request(&bclient, None, ping)).collect();
    // Samples published while the ping loop ran wait in the subscriber's buffer (up to
    // TELEMETRY_BUFFER ms old): drop them, like for mimicd above, and time fresh ones only.
    while bsub.receive().unwrap().is_some() {}
    let mut b_tel = Vec::new();
    while b_tel.len() < 3000 {
        if let Some(s) = bsub.receive().unwrap() {
            b_tel.push((monotonic_ns().saturating_sub(s.stamp_ns)) as f64 / 1e3);
        } else {
            std::hint::spin_loop();
        }
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = server.join();

    let bp = summarize(
        "baseline request/response (in-process echo, busy server)",
        b_ping,
    );
    let bt = summarize("baseline publish→receive (in-process, 1 kHz)", b_tel);
    let rows = [
        (summarize("mimicd ping (commands service)", d_ping), &bp),
        (summarize("mimicd status", d_status), &bp),
        (
            summarize(
                "mimicd push→ack, 3 dims × 18 basis (800 KB message)",
                d_push_small,
            ),
            &bp,
        ),
        (
            summarize(
                "mimicd push→ack, 6 dims × 18 basis (digits/place size)",
                d_push_6x18,
            ),
            &bp,
        ),
        (
            summarize(
                "mimicd push→ack, 6 dims × 64 basis (full Σ_ω check)",
                d_push_full,
            ),
            &bp,
        ),
        (summarize("mimicd telemetry publish→receive", d_tel), &bt),
    ];
    println!(
        "{:<58} {:>10} {:>10} {:>10} {:>10}",
        "latency (µs)", "p50", "p99", "p50 ratio", "p99 ratio"
    );
    for b in [&bp, &bt] {
        println!(
            "{:<58} {:>10.1} {:>10.1} {:>10} {:>10}",
            b.name, b.p50, b.p99, "1.0", "1.0"
        );
    }
    for (r, b) in &rows {
        println!(
            "{:<58} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
            r.name,
            r.p50,
            r.p99,
            r.p50 / b.p50,
            r.p99 / b.p99
        );
    }
    println!("mimicd resident memory: {rss}");
    println!("mimicd flags: --clock realtime {extra}");
}
