//! `mimic-bridge`: one mimicd instance on Zenoh, for clients on other hosts
//! (`mimic --remote tcp/HOST:7447 …`).
//!
//! A separate process rather than a mode of the daemon: the network, its threads and its
//! allocations stay out of the real-time process, and the bridge reaches the daemon through the
//! same iceoryx2 services and e-stop line as every local client, with the same limits. The wire
//! protocol is [`mimic_client::remote`].
//!
//! Safety policy:
//! - read-only unless started with `--allow-commands`: queries and the stops pass, everything
//!   else (runs, moves, the gripper, pushes, forgets, and command kinds this build does not
//!   know) is refused with a [`Refusal::ReadOnly`];
//! - e-stop always passes, on its own Zenoh callback, straight to the daemon's e-stop line: it
//!   does not wait behind a slow request;
//! - a lost connection (the remote client's, or the bridge itself ending) changes nothing on the
//!   robot: each command reaches the daemon whole and validated or not at all, a run is checked
//!   before it moves and executed by the daemon alone, so it goes on to its end and the arm
//!   holds there. The daemon keeps serving its local clients throughout.

mod forward;
mod streams;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use mimic_client::ipc::{daemon_alive_at, DaemonClient, Ports, Target};
use mimic_client::remote::{self, BridgeInfo, Refusal, Role};
use mimic_shm_schema::{Service, PROTOCOL_VERSION};
use zenoh::Wait;

/// Command-line flags.
#[derive(Debug, Parser)]
#[command(
    name = "mimic-bridge",
    version,
    about = "Serve one mimicd instance on Zenoh for clients on other hosts (mimic --remote tcp/HOST:7447)",
    long_about = "Serve one mimicd instance on Zenoh for clients on other hosts \
(`mimic --remote tcp/HOST:7447 status|push|run|watch|record|estop`).\n\n\
Read-only by default: status, skills, IK queries, telemetry, events, stop and e-stop pass; runs, \
moves, the gripper, pushes and forgets need --allow-commands. E-stop always works. A lost \
connection leaves every run as it is: each command reaches the daemon whole or not at all, and \
a started run goes on to its end, where the arm holds.\n\n\
Multicast scouting and gossip are off: clients connect to an endpoint this bridge listens on \
(--listen), or both connect to one Zenoh router (--connect)."
)]
struct Args {
    /// Name of the mimicd instance to serve (also the Zenoh key prefix `mimic/<instance>/`).
    #[arg(long, default_value = "default", env = "MIMIC_INSTANCE")]
    instance: String,
    /// Serve a daemon started with `mimicd --group GROUP` (you must be a member).
    #[arg(long, env = "MIMIC_GROUP", value_name = "GROUP")]
    group: Option<String>,
    /// Endpoint to listen on for clients (repeatable; `none` to only connect to a router).
    #[arg(long, default_value = "tcp/0.0.0.0:7447", value_name = "tcp/HOST:PORT")]
    listen: Vec<String>,
    /// Zenoh router to connect to (repeatable).
    #[arg(long, value_name = "tcp/HOST:PORT")]
    connect: Vec<String>,
    /// Forward commands that move the arm or change the daemon (run, move, gripper, push,
    /// forget, ...); without it the bridge is read-only (stop and e-stop always pass).
    #[arg(long)]
    allow_commands: bool,
    /// Run only a Zenoh router on --listen, serving no daemon: the bridges of several robots
    /// --connect to it, and clients reach each of them there (`mimic --remote` to the router,
    /// `--instance` picks the robot).
    #[arg(long, conflicts_with_all = ["connect", "allow_commands"])]
    router_only: bool,
    /// Forward every Nth telemetry tick (10: 100 Hz of the 1 kHz loop; 1: every tick).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    telemetry_every: u64,
}

/// Set by SIGINT/SIGTERM.
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::Relaxed);
}

fn install_signal_handlers() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores to an atomic.
        unsafe {
            libc::signal(sig, on_signal as *const () as libc::sighandler_t);
        }
    }
}

/// How long the bridge waits for its daemon at start.
const DAEMON_WAIT: Duration = Duration::from_secs(10);

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("mimic-bridge: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    install_signal_handlers();
    let target = Target::in_group(&args.instance, args.group.as_deref())?;
    let listen: Vec<String> = args
        .listen
        .iter()
        .filter(|e| e.as_str() != "none")
        .cloned()
        .collect();
    if listen.is_empty() && args.connect.is_empty() {
        anyhow::bail!(
            "nothing to serve on: give --listen tcp/HOST:PORT or --connect tcp/ROUTER:PORT"
        );
    }
    if args.router_only {
        return route(listen);
    }
    let requests = DaemonClient::connect_to(
        &target,
        Ports {
            commands: true,
            skills: true,
            ..Ports::NONE
        },
        DAEMON_WAIT,
    )
    .with_context(|| format!("connecting to mimicd instance {:?}", args.instance))?;
    let session = remote::open_session(&Role::Bridge {
        listen: listen.clone(),
        connect: args.connect.clone(),
    })
    .context("opening the Zenoh session")?;
    let instance = args.instance.clone();

    // E-stop and the description answer on Zenoh's own threads, whatever the request loop does.
    let estop_target = target.clone();
    let _estop = session
        .declare_queryable(remote::estop_key(&instance))
        .callback(move |q| forward::estop(&estop_target, &q))
        .wait()
        .map_err(zerr)?;
    let info = BridgeInfo {
        protocol_version: PROTOCOL_VERSION,
        instance: instance.clone(),
        allow_commands: args.allow_commands,
        telemetry_every: args.telemetry_every,
    };
    let info_json = serde_json::to_vec(&info)?;
    let info_target = target.clone();
    let _info = session
        .declare_queryable(remote::info_key(&instance))
        .callback(move |q| {
            let _ = if daemon_alive_at(&info_target) {
                q.reply(q.key_expr().clone(), info_json.clone()).wait()
            } else {
                let refusal = Refusal::NoDaemon {
                    instance: info_target.instance.clone(),
                };
                q.reply_err(refusal.to_json()).wait()
            };
        })
        .wait()
        .map_err(zerr)?;

    // Skills and commands go through one queue to the one thread that owns their ports.
    let (tx, rx) = mpsc::channel::<forward::Request>();
    let mut queryables = Vec::new();
    for (service, wrap) in [
        (Service::Commands, forward::Request::Command as fn(_) -> _),
        (Service::Skills, forward::Request::Skill as fn(_) -> _),
    ] {
        let tx = tx.clone();
        queryables.push(
            session
                .declare_queryable(remote::service_key(&instance, service))
                .callback(move |q| {
                    let _ = tx.send(wrap(q));
                })
                .wait()
                .map_err(zerr)?,
        );
    }
    drop(tx);

    let streams = streams::spawn(target.clone(), session.clone(), args.telemetry_every, &STOP)?;

    eprintln!(
        "mimic-bridge: serving instance {instance:?} on {} ({}; telemetry every {} ticks; protocol {PROTOCOL_VERSION})",
        if listen.is_empty() {
            format!("router {}", args.connect.join(", "))
        } else {
            listen.join(", ")
        },
        if args.allow_commands {
            "commands allowed"
        } else {
            "read-only"
        },
        args.telemetry_every
    );

    let mut forwarder = forward::Forwarder::new(requests, args.allow_commands, instance.clone());
    let mut last_check = Instant::now();
    while !STOP.load(Ordering::Relaxed) {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(req) => forwarder.handle(req),
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if last_check.elapsed() > Duration::from_millis(500) {
            last_check = Instant::now();
            if !daemon_alive_at(&target) {
                STOP.store(true, Ordering::Relaxed);
                let _ = streams.join();
                anyhow::bail!("mimicd instance {instance:?} ended");
            }
        }
    }
    STOP.store(true, Ordering::Relaxed);
    let _ = streams.join();
    eprintln!("mimic-bridge: stopped");
    Ok(())
}

/// A Zenoh error as an `anyhow` one.
fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("zenoh: {e}")
}

/// `--router-only`: a Zenoh router (scouting and gossip off) until SIGINT/SIGTERM.
fn route(listen: Vec<String>) -> anyhow::Result<()> {
    if listen.is_empty() {
        anyhow::bail!("--router-only needs an endpoint to --listen on");
    }
    let _session = remote::open_session(&Role::Router {
        listen: listen.clone(),
    })
    .context("opening the Zenoh router")?;
    eprintln!(
        "mimic-bridge: serving as a Zenoh router on {} (no daemon)",
        listen.join(", ")
    );
    while !STOP.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(100));
    }
    eprintln!("mimic-bridge: stopped");
    Ok(())
}
