//! `mimicd`: the headless 1 kHz real-time control daemon of mimic.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use mimic_daemon::config::{supervisor_priority, ClockArg, DaemonConfig, FileConfig, LogFormat};
use mimic_daemon::feasibility::FeasibilityOptions;
use mimic_daemon::rt::clock::setup_rt_thread;
use mimic_daemon::rt::telemetry::TelemetrySink;
use mimic_daemon::rt::{self, Clock, RtConfig};
use mimic_daemon::supervisor::services::{
    scan_nodes, Instance, IpcTelemetrySink, ServiceError, Services, Sharing,
};
use mimic_daemon::supervisor::signals::Termination;
use mimic_daemon::supervisor::{Supervisor, SupervisorConfig};
use mimic_shm_schema::domain::{Domain, DomainError};
use mimic_shm_schema::estop::EStopSegment;

/// Exit code: the daemon could not start because another one serves the instance, or bad usage.
const EXIT_UNAVAILABLE: u8 = 2;

#[derive(Parser, Debug)]
#[command(
    name = "mimicd",
    version,
    about = "The mimic control daemon: runs a simulated Franka Panda at 1 kHz and executes learned skills",
    long_about = "mimicd owns one simulated robot (MuJoCo 2.2.2). A real-time thread runs the control \
loop at 1 kHz (simulated time advances exactly 1 ms per tick); a supervisor thread serves the \
`mimic` client over iceoryx2 shared memory: it stores pushed skills, conditions and checks each \
run before the arm moves (an IK dry run over every tick of the motion and of the approach to it: \
reach, joint limits, joint speed, acceleration and jerk, and the workspace box of the scene, \
whose floor keeps the tool above the table; a `[workspace]` table with `min`/`max` corners in \
the configuration file replaces it), and publishes telemetry every tick plus lifecycle events. \
The loop itself stops any motion whose commanded step exceeds a joint's speed or acceleration \
limit or leaves the workspace, with a fault that names it.\n\n\
Services (per instance): mimic/<instance>/skills, /commands (request/response), /telemetry, \
/events (publish/subscribe), and the e-stop line, a shared-memory word the control loop reads \
every tick (`mimic estop` needs no service slot and never waits for the supervisor). Several \
daemons can run side by side with different --instance names.\n\n\
Who may command the robot: the user running mimicd, and with --group G the members of G. The \
services live in the user's own folder ($MIMIC_IPC_ROOT, else $XDG_RUNTIME_DIR/mimic, else \
/tmp/mimic-<uid>, mode 0700); with --group in /tmp/mimic-group-<gid> (2770), which clients \
reach with `mimic --group G`.\n\n\
Service limits (defaults): --max-command-clients 64, --max-skill-clients 16, \
--max-event-subscribers 64, --max-telemetry-subscribers 16 (the daemon's own included; each \
costs about 1 MB of shared memory). Clients read them from the services and say which one is \
exhausted.\n\n\
Examples:\n  mimicd                          # instance \"default\", realtime clock, digits scene\n  \
mimicd --clock fast --instance test1\n  mimicd --scene place --rt-priority 80 --cpu 1\n\n\
Scheduling: --rt-priority P runs the control loop SCHED_FIFO P and the supervisor SCHED_FIFO \
P-10 (at least 1); --cpu C pins the loop to C and the supervisor to another CPU \
(--supervisor-cpu to choose it). Both shorten request latency on a busy machine; refusals are \
warnings. The planner thread (feasibility dry runs, IK queries) keeps normal scheduling.\n\n\
SIGINT/SIGTERM stop the arm smoothly, remove the services and exit 0 (SIGSTOP/SIGCONT do not: \
the daemon resumes serving). Exit code 2: another mimicd already serves the instance, the \
domain folder is not ours (permission denied), or bad usage; 1: any other failure."
)]
struct Cli {
    /// Run without a viewer (the only mode; accepted for scripts).
    #[arg(long, default_value_t = true)]
    headless: bool,
    /// Pacing of the loop: `realtime` (1 kHz wall clock) or `fast` (free-running, same results).
    #[arg(long, value_enum)]
    clock: Option<ClockArg>,
    /// Scene: `digits`, `place` or a path to an MJCF file [default: digits].
    #[arg(long)]
    scene: Option<String>,
    /// Instance name; prefixes every service name (one daemon per instance) [default: default].
    #[arg(long, env = "MIMIC_INSTANCE")]
    instance: Option<String>,
    /// SCHED_FIFO priority (1-99) of the real-time thread; the supervisor thread gets SCHED_FIFO
    /// 10 levels lower (at least 1). Needs CAP_SYS_NICE (warns otherwise).
    #[arg(long)]
    rt_priority: Option<i32>,
    /// Pin the real-time thread to this CPU (the supervisor thread then takes another one).
    #[arg(long)]
    cpu: Option<usize>,
    /// Pin the supervisor thread (which answers requests) to this CPU [default: with --cpu, the
    /// lowest other allowed CPU; without, unpinned].
    #[arg(long)]
    supervisor_cpu: Option<usize>,
    /// TOML file with the same settings (flags given here win over it).
    #[arg(long, value_name = "FILE.toml")]
    config: Option<PathBuf>,
    /// Log format on stderr.
    #[arg(long, value_enum)]
    log_format: Option<LogFormat>,
    /// Overrun policy: ticks run back to back after a late wake-up before the rest are skipped.
    #[arg(long)]
    max_catchup_ticks: Option<u32>,
    /// Last part of each 1 ms wait spent spinning instead of sleeping, in µs (0-900, default
    /// 50). Longer than the machine's wake-up lateness (see `cyclictest -p80`) hides it, at the
    /// cost of that share of the loop's CPU.
    #[arg(long, value_name = "US")]
    spin_us: Option<u32>,
    /// Let the members of this group (name or gid) command the robot too: serve in the group's
    /// domain (/tmp/mimic-group-<gid>) instead of the user's own.
    #[arg(long, value_name = "GROUP")]
    group: Option<String>,
    /// Processes that may hold a commands-service client at once [default: 64].
    #[arg(long, value_name = "N")]
    max_command_clients: Option<usize>,
    /// Concurrent `mimic push` processes [default: 16].
    #[arg(long, value_name = "N")]
    max_skill_clients: Option<usize>,
    /// Event subscribers (`run --wait`, `move --wait`) [default: 64].
    #[arg(long, value_name = "N")]
    max_event_subscribers: Option<usize>,
    /// Telemetry subscribers (`watch`, `record`, `gripper --wait`), the daemon's own included
    /// [default: 16].
    #[arg(long, value_name = "N")]
    max_telemetry_subscribers: Option<usize>,
}

fn init_logging(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_env("MIMICD_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // Colour codes only for a terminal: a log file gets plain text.
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr);
    match format {
        LogFormat::Json => builder.json().init(),
        LogFormat::Text => builder.init(),
    }
}

fn main() -> ExitCode {
    // First, while this is the only thread: SIGINT/SIGTERM go to the daemon's own signal thread
    // (every thread started later inherits the blocked signals).
    let termination = match Termination::install() {
        Ok(t) => t,
        Err(e) => {
            eprintln!("mimicd: error: cannot take over SIGINT/SIGTERM: {e}");
            return ExitCode::from(1);
        }
    };
    // iceoryx2 warns about its missing optional config file on every start; keep only errors.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    let file = match &cli.config {
        Some(p) => match FileConfig::load(p) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("mimicd: {e}");
                return ExitCode::from(EXIT_UNAVAILABLE);
            }
        },
        None => FileConfig::default(),
    };
    let flags = FileConfig {
        instance: cli.instance.clone(),
        scene: cli.scene.clone(),
        clock: cli.clock,
        rt_priority: cli.rt_priority,
        cpu: cli.cpu,
        supervisor_cpu: cli.supervisor_cpu,
        log_format: cli.log_format,
        max_catchup_ticks: cli.max_catchup_ticks,
        spin_us: cli.spin_us,
        group: cli.group.clone(),
        max_command_clients: cli.max_command_clients,
        max_skill_clients: cli.max_skill_clients,
        max_event_subscribers: cli.max_event_subscribers,
        max_telemetry_subscribers: cli.max_telemetry_subscribers,
        workspace: None,
    };
    let cfg = match DaemonConfig::resolve(flags, file) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("mimicd: {e}");
            return ExitCode::from(EXIT_UNAVAILABLE);
        }
    };
    init_logging(cfg.log_format);
    match run(&cfg, termination) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let unavailable = e
                .downcast_ref::<ServiceError>()
                .is_some_and(|s| matches!(s, ServiceError::AlreadyRunning { .. }))
                || e.downcast_ref::<DomainError>().is_some();
            let code = if unavailable { EXIT_UNAVAILABLE } else { 1 };
            tracing::error!("{e:#}");
            eprintln!("mimicd: error: {e:#}");
            ExitCode::from(code)
        }
    }
}

/// The lowest CPU this process may run on other than `rt_cpu`, if any.
fn other_allowed_cpu(rt_cpu: usize) -> Option<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; the kernel fills it.
    let set = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return None;
        }
        set
    };
    // SAFETY: CPU_ISSET reads the set within its size.
    (0..8 * std::mem::size_of::<libc::cpu_set_t>())
        .find(|&c| c != rt_cpu && unsafe { libc::CPU_ISSET(c, &set) })
}

fn run(cfg: &DaemonConfig, termination: Termination) -> anyhow::Result<()> {
    // The default 50 µs timer slack would delay every timed wake-up (the supervisor's periodic
    // pass, the RT loop's sleeps). Threads spawned later (the RT loop) inherit it.
    // SAFETY: prctl with integer arguments only.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
    mimic_sim::check_version().context("MuJoCo library")?;
    let scene = mimic_sim::scene_path(&cfg.scene).with_context(|| {
        format!(
            "scene {:?}: use digits, place or a path to an MJCF file",
            cfg.scene
        )
    })?;

    let domain = Domain::select(cfg.group.as_deref())?;
    domain.prepare()?;
    let instance = Instance {
        name: cfg.instance.clone(),
        domain,
        limits: cfg.limits,
    };

    // Dead daemons and clients leave shared memory behind; clean it, then refuse to start twice.
    let scan = scan_nodes(&instance.domain, &cfg.instance, Duration::from_millis(500))?;
    if scan.cleaned > 0 || scan.failed > 0 {
        tracing::info!(
            cleaned = scan.cleaned,
            failed = scan.failed,
            "removed stale iceoryx2 resources of dead processes"
        );
    }
    if let Some(pid) = scan.live_daemon_pid {
        return Err(ServiceError::AlreadyRunning {
            instance: cfg.instance.clone(),
            pid,
        }
        .into());
    }
    let services = Services::create(&instance)?;
    let estop = Arc::new(
        EStopSegment::create(&instance.domain, &cfg.instance)
            .context("creating the e-stop line")?,
    );

    let mut rt_cfg = RtConfig::new(&scene);
    rt_cfg.clock = match cfg.clock {
        ClockArg::Realtime => Clock::Realtime,
        ClockArg::Fast => Clock::Fast,
    };
    rt_cfg.rt_priority = cfg.rt_priority;
    rt_cfg.cpu = cfg.cpu;
    rt_cfg.max_catchup_ticks = cfg.max_catchup_ticks;
    rt_cfg.spin_ns = u64::from(cfg.spin_us) * 1000;
    rt_cfg.workspace = cfg.workspace;
    let ik_cfg = rt_cfg.ik;
    let dropped = Arc::new(AtomicU64::new(0));
    let sink_instance = instance.clone();
    let sink_dropped = dropped.clone();
    let make_sink: Box<dyn FnOnce() -> Box<dyn TelemetrySink> + Send> = Box::new(move || {
        let (sink, err) = IpcTelemetrySink::create(&sink_instance, sink_dropped);
        if let Some(e) = err {
            tracing::warn!("telemetry disabled: {e}");
        }
        Box::new(sink)
    });
    let handle =
        rt::spawn_with_estop(rt_cfg, make_sink, estop).context("starting the real-time thread")?;
    for w in handle.setup.warnings.iter() {
        tracing::warn!("{w}");
    }
    let sup_cfg = SupervisorConfig {
        instance: instance.clone(),
        clock: if cfg.clock == ClockArg::Realtime {
            Clock::Realtime
        } else {
            Clock::Fast
        },
        feasibility: FeasibilityOptions::with_loop(ik_cfg, cfg.workspace),
    };
    // Starts the planner thread before this thread's scheduling is raised, so the long work
    // (dry runs, IK queries) runs at normal priority and never holds up the supervisor.
    let mut sup = Supervisor::new(sup_cfg, services, handle, &scene, dropped, termination)?;
    // In a group's domain, the daemon's files are opened to the group (now and as iceoryx2
    // creates more), so the group's members can reach the services.
    let sharing = Sharing::start(&instance.domain).context("sharing the domain with its group")?;
    // The supervisor runs on this thread; set it up after the RT and planner threads started
    // so they do not inherit these settings.
    let sup_cpu = cfg
        .supervisor_cpu
        .or_else(|| cfg.cpu.and_then(other_allowed_cpu));
    let sup_prio = cfg.rt_priority.and_then(supervisor_priority);
    if sup_cpu.is_some() || sup_prio.is_some() {
        let rep = setup_rt_thread(sup_prio, false, sup_cpu);
        for w in &rep.warnings {
            tracing::warn!("supervisor: {w}");
        }
        tracing::info!(priority = ?rep.fifo_priority, cpu = ?rep.cpu, "supervisor scheduling");
    }
    tracing::info!(
        instance = %cfg.instance,
        scene = %scene.display(),
        clock = ?cfg.clock,
        domain = %instance.domain.root().display(),
        workspace_min = ?cfg.workspace.min,
        workspace_max = ?cfg.workspace.max,
        pid = std::process::id(),
        "mimicd started"
    );
    let result = sup.run();
    drop(sharing);
    let (services, handle) = sup.into_parts();
    handle.shutdown().context("stopping the real-time thread")?;
    drop(services);
    tracing::info!("mimicd stopped");
    result
}
