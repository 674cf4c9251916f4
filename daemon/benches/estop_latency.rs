//! E-stop benchmark: from the e-stop request to the real-time loop's first tick that acted on
//! it, with the arm moving, on a quiet daemon and under a flood of slow requests from other
//! processes, beside the ping round trip through the commands service measured in the same run.
//!
//! Each sample: a straight-line move (1.5 s), and once the arm moves, an e-stop. `t0` is taken
//! right before the request; the end is the `stamp_ns` (CLOCK_MONOTONIC at publication) of the
//! first telemetry sample at or after `t0` that shows the motion abandoned (`estopping`, or
//! `holding` when the braking fitted in that tick). Telemetry is what the loop published, so
//! the figure does not rest on the daemon's own account of its e-stop. Two paths are measured:
//!
//! - the e-stop line (what `mimic estop` uses): a counter in shared memory the loop reads
//!   every tick;
//! - `CommandKind::EStop` on the commands service: the supervisor receives it, then bumps the
//!   same line.
//!
//! The flood: four other processes (this binary, re-run with `--flood`), each sending IK
//! queries of 10 000 iterations towards a pose out of reach (hundreds of ms of planner work
//! each) and status requests, as fast as they are answered or refused.
//!
//! Run: `cargo bench -p mimic-daemon --bench estop_latency` (spawns `target/release/mimicd
//! --clock realtime`, building it only when missing). Extra daemon flags come from
//! `MIMIC_BENCH_DAEMON_ARGS` (e.g. `--rt-priority 80 --cpu 1`), `MIMIC_BENCH_SAMPLES` sets the
//! samples per condition (default 100).

mod common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::client::Client;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use mimic_daemon::rt::clock::now_ns;
use mimic_shm_schema::domain::Domain;
use mimic_shm_schema::estop::EStopSegment;
use mimic_shm_schema::{
    service_name, wake_service_name, CommandKind, CommandRequest, CommandResponse, ExecState,
    Service as Svc, TelemetryMsg,
};

type Ipc = ipc::Service;

/// Flooding processes.
const FLOODERS: usize = 4;

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// The ports a bench process uses.
struct Conn {
    commands: Client<Ipc, CommandRequest, (), CommandResponse, ()>,
    wake: Notifier<Ipc>,
    telemetry: Option<Subscriber<Ipc, TelemetryMsg, ()>>,
    _node: Node<Ipc>,
}

impl Conn {
    /// Opens the instance's commands service (and telemetry), retrying while it starts.
    fn open(instance: &str, telemetry: bool) -> Conn {
        let node = NodeBuilder::new()
            .config(&Domain::for_user().config())
            .create::<Ipc>()
            .expect("node");
        let name = |s: Svc| ServiceName::new(&service_name(instance, s)).unwrap();
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let c = node
                .service_builder(&name(Svc::Commands))
                .request_response::<CommandRequest, CommandResponse>()
                .open();
            let w = node
                .service_builder(&ServiceName::new(&wake_service_name(instance)).unwrap())
                .event()
                .open();
            let t = node
                .service_builder(&name(Svc::Telemetry))
                .publish_subscribe::<TelemetryMsg>()
                .open();
            if let (Ok(c), Ok(w), Ok(t)) = (c, w, t) {
                let telemetry = telemetry.then(|| {
                    t.subscriber_builder()
                        .buffer_size(t.static_config().subscriber_max_buffer_size())
                        .create()
                        .unwrap()
                });
                return Conn {
                    commands: c.client_builder().create().unwrap(),
                    wake: w.notifier_builder().create().unwrap(),
                    telemetry,
                    _node: node,
                };
            }
            assert!(Instant::now() < deadline, "mimicd did not start");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// One request and its answer; the round trip in µs. `spin`: poll without pause (the
    /// measuring process); otherwise poll like `mimic` does (yield, then 20 µs naps), so the
    /// flood is of requests, not of spinning CPUs.
    fn request(&self, req: CommandRequest, spin: bool) -> (CommandResponse, f64) {
        let t0 = Instant::now();
        let pending = self.commands.send_copy(req).expect("send");
        let _ = self.wake.notify();
        loop {
            if let Some(r) = pending.receive().expect("receive") {
                return (*r, t0.elapsed().as_secs_f64() * 1e6);
            }
            if spin {
                std::hint::spin_loop();
            } else if t0.elapsed() < Duration::from_micros(200) {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(20));
            }
        }
    }

    /// The latest telemetry sample, draining the buffer.
    fn latest(&self) -> Option<TelemetryMsg> {
        let sub = self.telemetry.as_ref()?;
        let mut last = None;
        while let Some(s) = sub.receive().unwrap() {
            last = Some(*s);
        }
        last
    }
}

/// The flooding process: slow IK queries and status requests, forever.
fn flood(instance: &str) -> ! {
    let conn = Conn::open(instance, false);
    let mut ik = CommandRequest::new(0, CommandKind::Ik);
    ik.ik.pose = [3.0, 0.0, 0.3, 0.0, 1.0, 0.0, 0.0];
    ik.ik.max_iters = u32::MAX;
    let status = CommandRequest::new(0, CommandKind::Status);
    loop {
        conn.request(ik, false);
        conn.request(status, false);
    }
}

/// How an e-stop is sent.
#[derive(Clone, Copy)]
enum Path {
    Line,
    Commands,
}

/// One e-stop of a moving arm: µs from the request to the first published tick that acted.
/// The `n`th sample is requested at a pseudo-random point of the loop's 1 ms period.
fn sample(conn: &Conn, line: &EStopSegment, path: Path, n: usize) -> f64 {
    let target = n;
    const MOVING: u32 = ExecState::Linear as u32;
    let targets = [[0.5, 0.12, 0.2], [0.45, -0.12, 0.3]];
    // Wait for rest, then start a move (the supervisor may still count the last one busy).
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        assert!(Instant::now() < deadline, "the arm did not move again");
        let s = conn.latest();
        if s.is_some_and(|s| ExecState::from_u32(s.state).is_some_and(|e| !e.is_busy())) {
            let mut mv = CommandRequest::new(0, CommandKind::Move);
            let p = targets[target % 2];
            mv.motion.pose = [p[0], p[1], p[2], 0.0, 1.0, 0.0, 0.0];
            mv.motion.has_orientation = 1;
            mv.motion.duration_s = 1.5;
            if conn.request(mv, true).0.accepted == 1 {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // Moving for 50 ticks: at speed.
    let mut moving = 0;
    while moving < 50 {
        if let Some(sub) = &conn.telemetry {
            while let Some(s) = sub.receive().unwrap() {
                moving = if s.state == MOVING { moving + 1 } else { 0 };
            }
        }
        std::hint::spin_loop();
    }
    // Not in step with the telemetry just read: anywhere in the next period.
    let offset = (n as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) % 1_000_000;
    let start = now_ns();
    while now_ns() < start + offset {
        std::hint::spin_loop();
    }
    let t0 = now_ns();
    // The pending answer must live: a dropped one withdraws the request.
    let _pending = match path {
        Path::Line => {
            line.line().request();
            None
        }
        Path::Commands => {
            let p = conn
                .commands
                .send_copy(CommandRequest::new(0, CommandKind::EStop))
                .expect("send");
            let _ = conn.wake.notify();
            Some(p)
        }
    };
    let sub = conn.telemetry.as_ref().unwrap();
    loop {
        if let Some(s) = sub.receive().unwrap() {
            if s.stamp_ns >= t0 && s.state != MOVING {
                return (s.stamp_ns - t0) as f64 / 1e3;
            }
        } else {
            std::hint::spin_loop();
        }
    }
}

fn summary(name: &str, mut us: Vec<f64>) {
    let (p50, p99, max) = (pct(&mut us, 0.5), pct(&mut us, 0.99), pct(&mut us, 1.0));
    println!(
        "{name:<62} {:>9.1} {:>9.1} {:>9.1} {:>6}",
        p50,
        p99,
        max,
        us.len()
    );
}

fn main() {
    set_log_level_from_env_or(LogLevel::Error);
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--flood") {
        flood(&args[i + 1]);
    }
    // The flooding processes are this binary again.
    let exe = std::env::current_exe().expect("benchmark executable path");
    let mimicd = common::mimicd();
    let samples: usize = std::env::var("MIMIC_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100);
    let instance = format!("bench-estop-{}", std::process::id());
    let extra = std::env::var("MIMIC_BENCH_DAEMON_ARGS").unwrap_or_default();
    // Terminates the children even when a measurement panics.
    struct Guard(Vec<Child>);
    impl Drop for Guard {
        fn drop(&mut self) {
            for c in self.0.iter_mut().rev() {
                // SAFETY: signalling our own child.
                unsafe {
                    libc::kill(c.id() as i32, libc::SIGTERM);
                }
                let _ = c.wait();
            }
        }
    }
    let mut children = Guard(vec![Command::new(&mimicd)
        .args(["--clock", "realtime", "--instance", &instance])
        .args(extra.split_whitespace())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn mimicd")]);
    let conn = Conn::open(&instance, true);
    let line = {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            match EStopSegment::open(&Domain::for_user(), &instance) {
                Ok(l) => break l,
                Err(e) => {
                    assert!(Instant::now() < deadline, "no e-stop line: {e}");
                    std::thread::sleep(Duration::from_millis(20));
                }
            }
        }
    };
    std::thread::sleep(Duration::from_millis(300));

    // Quiet daemon.
    let ping = CommandRequest::new(0, CommandKind::Ping);
    let quiet_ping: Vec<f64> = (0..2000).map(|_| conn.request(ping, true).1).collect();
    let quiet_line: Vec<f64> = (0..samples)
        .map(|i| sample(&conn, &line, Path::Line, i))
        .collect();
    let quiet_cmd: Vec<f64> = (0..samples)
        .map(|i| sample(&conn, &line, Path::Commands, i))
        .collect();

    // Under the flood.
    for _ in 0..FLOODERS {
        children.0.push(
            Command::new(&exe)
                .args(["--flood", &instance])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("spawn a flooder"),
        );
    }
    std::thread::sleep(Duration::from_millis(500));
    let flood_ping: Vec<f64> = (0..500).map(|_| conn.request(ping, true).1).collect();
    let flood_line: Vec<f64> = (0..samples)
        .map(|i| sample(&conn, &line, Path::Line, i))
        .collect();
    let flood_cmd: Vec<f64> = (0..samples)
        .map(|i| sample(&conn, &line, Path::Commands, i))
        .collect();
    drop(children);

    println!(
        "{:<62} {:>9} {:>9} {:>9} {:>6}",
        "latency (µs)", "p50", "p99", "max", "n"
    );
    summary("quiet: ping round trip (commands service)", quiet_ping);
    summary("quiet: e-stop line → first tick that acted", quiet_line);
    summary(
        "quiet: EStop on the commands service → first tick",
        quiet_cmd,
    );
    summary(
        &format!("flood ({FLOODERS} processes of IK + status): ping round trip"),
        flood_ping,
    );
    summary("flood: e-stop line → first tick that acted", flood_line);
    summary(
        "flood: EStop on the commands service → first tick",
        flood_cmd,
    );
    println!("mimicd flags: --clock realtime {extra}");
}
