//! Commands that talk to a running mimicd over iceoryx2 (see [`crate::ipc`]).

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::Context;
use mimic_promp::skill::SkillFile;
use mimic_shm_schema::{
    check_phase, is_motion_duration, ExecState, SchemaError, MAX_DURATION_S, MAX_LISTED_SKILLS,
    MIN_DURATION_S,
};

use crate::exit::{self, Exit};
use crate::ipc::{
    ChangeRequest, ClientError, DaemonClient, Ports, RunRequest, Target, Via, DEFAULT_VIA_SIGMA_M,
};
use crate::Global;

/// How long the CLI waits for a daemon to show up before saying there is none.
pub const CONNECT_TIMEOUT: Duration = Duration::from_millis(500);

/// The daemon-facing subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Upload a skill file to the daemon (replaces a skill of the same name).
    Push(PushArgs),
    /// Execute a stored skill: condition it, check it, approach its start, follow it.
    Run(RunArgs),
    /// Change the goal or add via points of the running skill while it moves.
    #[command(
        long_about = "Change the goal or add via points of the running skill while it moves. \
The daemon conditions the rest of the run on the new observations, starting from where the run's \
reference is at the tick of the change (the ProMP posterior given what has happened), checks the \
whole run with the change at the control rate (reach, joint limits, speed/acceleration/jerk, the \
workspace box), and the control loop blends from the old reference into the new one over 100 ms \
(minimum-jerk weight: position, velocity and acceleration stay continuous). Via points behind \
the tick of the change are dropped (where the run is stands for them); a new goal replaces the \
old. A change applies at its run tick (telemetry run_tick, 1 on the first executing tick) or not \
at all: give --at-tick N to choose it (the same changes at the same ticks give the same \
telemetry hash), or leave it to the daemon (the earliest its check can make). Refused (exit code \
3, with the reason) when nothing runs, the change is infeasible, or its tick has passed; the \
running motion then goes on untouched.",
        after_help = "Examples:\n  mimic retarget 0 --goal 0.55,-0.1,0.05\n  mimic retarget 3 --via 0.7:0.5,0.1,0.1 --goal 0.6,0,0.05:0.0002 --at-tick 1500 --json"
    )]
    Retarget(RetargetArgs),
    /// Change the phase rate of the running skill while it moves.
    #[command(
        long_about = "Change the phase rate of the running skill while it moves: FACTOR times the \
run's own rate (2 = twice as fast, 0.5 = half as fast; at most 10). The rate ramps from its value \
to the new one over 0.5 s along a minimum-jerk profile, and the daemon checks the whole run with \
the change at the control rate against the arm's speed, acceleration and jerk limits first. A \
change applies at its run tick or not at all (--at-tick, as for retarget). Refused (exit code 3, \
with the largest factor that would work when it is too fast) with the running motion untouched.",
        after_help = "Examples:\n  mimic speed 0 1.5\n  mimic speed 3 0.5 --at-tick 800 --json"
    )]
    Speed(SpeedArgs),
    /// Move the TCP along a straight line to a pose.
    Move(MoveArgs),
    /// Open, close or set the gripper.
    Gripper(GripperArgs),
    /// Stop the arm smoothly (jerk-limited) and hold.
    Stop,
    /// Emergency stop: fastest jerk-limited stop, then hold. Acted on by the control loop
    /// within a tick, whatever else the daemon is doing and however many clients are connected.
    Estop,
    /// Daemon state, stored skills and control-loop statistics.
    Status,
    /// List the stored skills.
    Skills,
    /// Remove a stored skill from the daemon, freeing its slot.
    #[command(
        long_about = format!("Remove a stored skill from the daemon, freeing its slot: the daemon stores at \
most {MAX_LISTED_SKILLS} skills, and a push of a new name into a full store is refused until one is forgotten. \
Refused (exit code 3, with the reason) when no skill of that name is stored, or while a run of it \
is executing or being planned (wait for it to finish or `mimic stop` first). The skill file on \
disk is not touched: push it again to restore the skill."),
        after_help = "Examples:\n  mimic forget angle\n  mimic --json forget angle"
    )]
    Forget(ForgetArgs),
    /// Print a live line of telemetry at 10 Hz.
    Watch(WatchArgs),
    /// Record telemetry (every tick) to a CSV file, or to MCAP for Foxglove (`-o run.mcap`).
    Record(crate::cmd::record::RecordArgs),
    /// Solve inverse kinematics for a TCP pose on the daemon's model, or offline on the
    /// project's model when no daemon serves the instance (no motion).
    Ik(crate::cmd::ik::IkArgs),
    /// Measure the control loop over a window: wake-up latency, compute time, overruns.
    Jitter(JitterArgs),
}

/// `mimic push`.
#[derive(Debug, clap::Args)]
pub struct PushArgs {
    /// Skill file (JSON, as written by `mimic learn`).
    pub skill: std::path::PathBuf,
    /// Store it under this name instead of the one in the file.
    #[arg(long)]
    pub name: Option<String>,
}

/// `mimic forget`.
#[derive(Debug, clap::Args)]
pub struct ForgetArgs {
    /// Name of the stored skill to remove.
    pub name: String,
}

/// `mimic run`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  mimic run angle --wait\n  mimic run angle --duration 6 --via 0.5:0.5,0.02,0.01:0.0001 --wait\n  mimic run place --offset 0.1,0,0 --goal 0.6,-0.2,0.05\n  mimic run angle --sample --seed 7 --wait --json"
)]
pub struct RunArgs {
    /// Name of a pushed skill.
    pub name: String,
    /// Execution time in seconds (default: the skill's own).
    #[arg(long, conflicts_with = "speed", value_parser = motion_duration, allow_negative_numbers = true,
        help = format!("Execution time in seconds, {MIN_DURATION_S} to {MAX_DURATION_S} (default: the skill's own)"))]
    pub duration: Option<f64>,
    /// Speed factor on the skill's own duration, > 0 (2 = twice as fast; default 1).
    #[arg(long, value_parser = speed_factor, allow_negative_numbers = true)]
    pub speed: Option<f64>,
    /// Via point PHASE:x,y,z[:sigma_m]: PHASE in [0, 1], metres in the robot frame, sigma
    /// default 0.0001. Repeatable.
    #[arg(long, value_name = "PHASE:x,y,z[:SIGMA]", allow_hyphen_values = true)]
    pub via: Vec<String>,
    /// Goal position at phase 1: x,y,z[:sigma_m].
    #[arg(long, value_name = "x,y,z[:SIGMA]", allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// Shift the whole trajectory by dx,dy,dz metres (pick-and-place).
    #[arg(long, value_name = "dx,dy,dz", allow_hyphen_values = true)]
    pub offset: Option<String>,
    /// Execute one trajectory sampled from the distribution instead of its mean.
    #[arg(long, requires = "seed")]
    pub sample: bool,
    /// Seed of the sample (same seed, same trajectory).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Simulator only: when execution begins, put every loose object (the cubes of the place
    /// scene) back where the scene started it, at rest, so the same request gives the same
    /// telemetry hash whatever earlier motions did to the objects.
    #[arg(long)]
    pub reset_objects: bool,
    /// Wait until the skill has finished and print its result.
    #[arg(long)]
    pub wait: bool,
    /// Give up waiting after this many seconds.
    #[arg(long, default_value_t = 120.0)]
    pub timeout: f64,
}

/// `mimic retarget`.
#[derive(Debug, clap::Args)]
pub struct RetargetArgs {
    /// The run to change (its id, from `mimic run`); 0: the one running.
    pub run: u64,
    /// New goal position at phase 1: x,y,z[:sigma_m] (replaces the run's goal).
    #[arg(long, value_name = "x,y,z[:SIGMA]", allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// Via point PHASE:x,y,z[:sigma_m] ahead of the change (as for `mimic run`). Repeatable.
    #[arg(long, value_name = "PHASE:x,y,z[:SIGMA]", allow_hyphen_values = true)]
    pub via: Vec<String>,
    /// Run tick the change applies at (default: the earliest the daemon's check can make).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub at_tick: Option<u64>,
}

/// `mimic speed`.
#[derive(Debug, clap::Args)]
pub struct SpeedArgs {
    /// The run to change (its id, from `mimic run`); 0: the one running.
    pub run: u64,
    /// The new phase rate, a factor on the run's own (> 0; 2 = twice as fast).
    #[arg(value_parser = speed_factor)]
    pub factor: f64,
    /// Run tick the change applies at (default: the earliest the daemon's check can make).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub at_tick: Option<u64>,
}

/// `mimic move`.
#[derive(Debug, clap::Args)]
pub struct MoveArgs {
    /// Target pose x,y,z[,qw,qx,qy,qz] (metres; without a quaternion the orientation is kept).
    #[arg(long, allow_hyphen_values = true)]
    pub pose: String,
    /// Duration in seconds (default: 10 cm/s, at least 0.5 s).
    #[arg(long, value_parser = motion_duration, allow_negative_numbers = true,
        help = format!("Duration in seconds, {MIN_DURATION_S} to {MAX_DURATION_S} (default: 10 cm/s, at least 0.5 s)"))]
    pub duration: Option<f64>,
    /// Wait until the move has finished.
    #[arg(long)]
    pub wait: bool,
}

/// `mimic gripper`.
#[derive(Debug, clap::Args)]
pub struct GripperArgs {
    /// `open` (0.08 m), `close` (0 m) or a width in metres.
    pub width: String,
    /// Wait until the fingers have reached the width (or stalled on an object).
    #[arg(long)]
    pub wait: bool,
}

/// `mimic watch`.
#[derive(Debug, clap::Args)]
pub struct WatchArgs {
    /// Stop after this many seconds (default: until interrupted).
    #[arg(long, allow_negative_numbers = true)]
    pub seconds: Option<f64>,
}

/// `mimic jitter`.
#[derive(Debug, clap::Args)]
pub struct JitterArgs {
    /// Length of the measurement window.
    #[arg(long, default_value_t = 2.0, allow_negative_numbers = true)]
    pub seconds: f64,
}

pub(crate) fn usage(msg: impl Into<String>) -> anyhow::Error {
    Exit::new(exit::UNAVAILABLE, msg).into()
}

/// Parses a `--duration`: a duration the daemon executes ([`is_motion_duration`]). An explicit
/// 0 is refused rather than read as "the default" (leave the flag out for that).
pub fn motion_duration(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number of seconds"))?;
    if is_motion_duration(value) {
        Ok(value)
    } else {
        Err(SchemaError::Duration {
            field: "duration",
            value,
            default: "",
        }
        .to_string())
    }
}

/// Parses a `--speed`: a finite factor > 0 (an explicit 0 is refused rather than read as 1).
pub fn speed_factor(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number"))?;
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(format!(
            "speed {value} must be a finite factor > 0 (2 = twice as fast, 0.5 = half as fast)"
        ))
    }
}

/// The comma-separated numbers of option `what`, `n` of them (one of the counts), all finite.
pub(crate) fn numbers(text: &str, what: &str, n: &[usize]) -> anyhow::Result<Vec<f64>> {
    let v: Result<Vec<f64>, _> = text.split(',').map(|s| s.trim().parse::<f64>()).collect();
    let v = v.map_err(|_| {
        usage(format!(
            "{what}: {text:?} is not a comma-separated list of numbers"
        ))
    })?;
    if !n.contains(&v.len()) {
        return Err(usage(format!(
            "{what}: expected {} numbers, got {}",
            n.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(" or "),
            v.len()
        )));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(usage(format!(
            "{what}: {text:?} contains a non-finite number"
        )));
    }
    Ok(v)
}

fn xyz_sigma(text: &str, what: &str) -> anyhow::Result<([f64; 3], f64)> {
    let mut parts = text.split(':');
    let xyz = numbers(parts.next().unwrap_or(""), what, &[3])?;
    let sigma = match parts.next() {
        Some(s) => s
            .parse::<f64>()
            .map_err(|_| usage(format!("{what}: sigma {s:?} is not a number")))?,
        None => DEFAULT_VIA_SIGMA_M,
    };
    if parts.next().is_some() {
        return Err(usage(format!("{what}: {text:?} has too many ':' fields")));
    }
    Ok(([xyz[0], xyz[1], xyz[2]], sigma))
}

/// Parses `PHASE:x,y,z[:sigma]`.
pub fn parse_via(text: &str) -> anyhow::Result<Via> {
    let (phase, rest) = text
        .split_once(':')
        .ok_or_else(|| usage(format!("--via {text:?}: expected PHASE:x,y,z[:sigma_m]")))?;
    let phase: f64 = phase
        .parse()
        .map_err(|_| usage(format!("--via {text:?}: phase {phase:?} is not a number")))?;
    check_phase("phase", phase).map_err(|e| usage(format!("--via {text:?}: {e}")))?;
    let (xyz, sigma_m) = xyz_sigma(rest, "--via")?;
    Ok(Via {
        phase,
        xyz,
        sigma_m,
    })
}

/// Maps a client error onto the CLI's exit codes.
pub fn to_exit(e: ClientError) -> anyhow::Error {
    let code = match &e {
        ClientError::NoDaemon { .. }
        | ClientError::NoBridge { .. }
        | ClientError::PermissionDenied(_)
        | ClientError::Limit { .. }
        | ClientError::GroupTelemetry { .. } => exit::UNAVAILABLE,
        ClientError::Rejected { .. } | ClientError::Invalid(_) | ClientError::InvalidSkill(_) => {
            exit::REJECTED
        }
        _ => exit::FAILURE,
    };
    Exit::new(code, e.to_string()).into()
}

/// The daemon the global flags name.
pub(crate) fn target(global: &Global) -> anyhow::Result<Target> {
    Target::in_group(&global.instance, global.group.as_deref()).map_err(to_exit)
}

/// Connects with only the `ports` the command uses (each takes one of the daemon's slots), or,
/// with `--remote`, through the bridge at that endpoint.
pub(crate) fn connect(global: &Global, ports: Ports) -> anyhow::Result<DaemonClient> {
    match &global.remote {
        Some(endpoint) => {
            if global.group.is_some() {
                return Err(usage(
                    "--group names a local domain; with --remote the bridge's host chooses it",
                ));
            }
            DaemonClient::connect_remote(endpoint, &global.instance, ports, CONNECT_TIMEOUT)
        }
        None => DaemonClient::connect_to(&target(global)?, ports, CONNECT_TIMEOUT),
    }
    .map_err(to_exit)
}

/// Prints `v` as one line of JSON on stdout.
pub(crate) fn print_json(v: &serde_json::Value) {
    println!("{v}");
}

/// Runs a daemon subcommand.
pub fn run(command: &Command, global: &Global) -> anyhow::Result<()> {
    match command {
        Command::Push(a) => push(a, global),
        Command::Run(a) => run_skill(a, global),
        Command::Retarget(a) => retarget(a, global),
        Command::Speed(a) => speed(a, global),
        Command::Move(a) => move_cmd(a, global),
        Command::Gripper(a) => gripper(a, global),
        Command::Stop => stop(global),
        Command::Estop => estop(global),
        Command::Status => status(global),
        Command::Skills => skills(global),
        Command::Forget(a) => forget(a, global),
        Command::Watch(a) => watch(a, global),
        Command::Record(a) => crate::cmd::record::run(a, global),
        Command::Ik(a) => crate::cmd::ik::run(a, global),
        Command::Jitter(a) => jitter(a, global),
    }
}

fn push(a: &PushArgs, global: &Global) -> anyhow::Result<()> {
    let text = std::fs::read(&a.skill)
        .with_context(|| format!("reading skill file {}", a.skill.display()))?;
    let text = String::from_utf8(text).map_err(|e| {
        anyhow::anyhow!(
            "{} is not a skill file: not UTF-8 text (byte {})",
            a.skill.display(),
            e.utf8_error().valid_up_to()
        )
    })?;
    // Only parsed here: `--name` replaces the file's name before the skill's rules are checked
    // (by `DaemonClient::push`, before anything is sent).
    let mut skill: SkillFile = serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "{} is not a skill file: line {}, column {}: {e}; write one with `mimic learn`",
            a.skill.display(),
            e.line(),
            e.column()
        )
    })?;
    if let Some(n) = &a.name {
        skill.name = n.clone();
    }
    let mut client = connect(global, Ports::SKILLS)?;
    let ack = client.push(&skill).map_err(to_exit)?;
    if global.json {
        print_json(&serde_json::json!({
            "accepted": true, "skill": ack.name.to_string_lossy(), "replaced": ack.replaced == 1,
            "skills_stored": ack.n_skills, "detail": ack.detail.to_string_lossy(),
        }));
    } else {
        println!(
            "{}{}",
            ack.detail.to_string_lossy(),
            if ack.replaced == 1 { " (replaced)" } else { "" }
        );
    }
    Ok(())
}

fn run_skill(a: &RunArgs, global: &Global) -> anyhow::Result<()> {
    let mut req = RunRequest::new(&a.name);
    req.duration_s = a.duration;
    req.speed = a.speed;
    for v in &a.via {
        req.via.push(parse_via(v)?);
    }
    req.goal = a.goal.as_deref().map(parse_goal).transpose()?;
    if let Some(o) = &a.offset {
        let v = numbers(o, "--offset", &[3])?;
        req.offset = Some([v[0], v[1], v[2]]);
    }
    req.reset_objects = a.reset_objects;
    if a.sample {
        req.sample_seed = a.seed;
    } else if a.seed.is_some() {
        return Err(usage("--seed only applies with --sample"));
    }
    if !(a.timeout.is_finite() && a.timeout > 0.0) {
        return Err(usage("--timeout must be a positive number of seconds"));
    }
    let ports = if a.wait {
        Ports::COMMANDS.with_events()
    } else {
        Ports::COMMANDS
    };
    let mut client = connect(global, ports)?;
    let ack = client.run(&req).map_err(to_exit)?;
    if !a.wait {
        if global.json {
            print_json(
                &serde_json::json!({"accepted": true, "run_id": ack.run_id, "duration_s": ack.duration_s, "detail": ack.detail}),
            );
        } else {
            println!("{}", ack.detail);
        }
        return Ok(());
    }
    if !global.json {
        eprintln!("{}", ack.detail);
    }
    let result = client
        .wait_finished(ack.run_id, Duration::from_secs_f64(a.timeout))
        .map_err(to_exit)?;
    if global.json {
        print_json(&serde_json::to_value(&result)?);
    } else {
        println!(
            "{}: {} ticks, {:.3} s, tracking rms {:.3} mm, max {:.3} mm, orientation rms {:.4} rad, overruns {}, hash {}",
            result.skill,
            result.ticks,
            result.duration_s,
            result.tracking_rms_m * 1e3,
            result.tracking_max_m * 1e3,
            result.orientation_rms_rad,
            result.overruns,
            &result.telemetry_hash[..16.min(result.telemetry_hash.len())]
        );
    }
    Ok(())
}

/// Parses a `--goal x,y,z[:sigma]` (an observation at phase 1).
pub fn parse_goal(text: &str) -> anyhow::Result<Via> {
    let (xyz, sigma_m) = xyz_sigma(text, "--goal")?;
    Ok(Via {
        phase: 1.0,
        xyz,
        sigma_m,
    })
}

fn retarget(a: &RetargetArgs, global: &Global) -> anyhow::Result<()> {
    if a.goal.is_none() && a.via.is_empty() {
        return Err(usage("retarget needs --goal or at least one --via"));
    }
    let mut req = ChangeRequest {
        run_id: a.run,
        at_tick: a.at_tick,
        ..ChangeRequest::default()
    };
    for v in &a.via {
        req.via.push(parse_via(v)?);
    }
    req.goal = a.goal.as_deref().map(parse_goal).transpose()?;
    send_change(&req, global)
}

fn speed(a: &SpeedArgs, global: &Global) -> anyhow::Result<()> {
    let req = ChangeRequest {
        run_id: a.run,
        at_tick: a.at_tick,
        speed: Some(a.factor),
        ..ChangeRequest::default()
    };
    send_change(&req, global)
}

fn send_change(req: &ChangeRequest, global: &Global) -> anyhow::Result<()> {
    let mut client = connect(global, Ports::COMMANDS)?;
    let ack = client.change(req).map_err(to_exit)?;
    if global.json {
        print_json(&serde_json::json!({
            "accepted": true, "run_id": ack.run_id, "at_tick": ack.at_tick, "detail": ack.detail,
        }));
    } else {
        println!("{}", ack.detail);
    }
    Ok(())
}

fn move_cmd(a: &MoveArgs, global: &Global) -> anyhow::Result<()> {
    let pose = numbers(&a.pose, "--pose", &[3, 7])?;
    let ports = if a.wait {
        Ports::COMMANDS.with_events()
    } else {
        Ports::COMMANDS
    };
    let mut client = connect(global, ports)?;
    let ack = client
        .move_to(&pose, a.duration.unwrap_or(0.0))
        .map_err(to_exit)?;
    if a.wait {
        let timeout = Duration::from_secs_f64(ack.duration_s + 30.0);
        let r = client.wait_finished(ack.run_id, timeout).map_err(to_exit)?;
        if global.json {
            print_json(&serde_json::to_value(&r)?);
        } else {
            let p = r.final_tcp;
            println!(
                "arrived at {:.4},{:.4},{:.4} (tracking max {:.3} mm)",
                p[0],
                p[1],
                p[2],
                r.tracking_max_m * 1e3
            );
        }
    } else if global.json {
        print_json(
            &serde_json::json!({"accepted": true, "run_id": ack.run_id, "duration_s": ack.duration_s}),
        );
    } else {
        println!("{}", ack.detail);
    }
    Ok(())
}

fn gripper(a: &GripperArgs, global: &Global) -> anyhow::Result<()> {
    let width = match a.width.as_str() {
        "open" => 0.08,
        "close" => 0.0,
        w => w.parse::<f64>().map_err(|_| {
            usage(format!(
                "gripper: {w:?} is not open, close or a width in metres"
            ))
        })?,
    };
    let ports = if a.wait {
        Ports::COMMANDS.with_telemetry()
    } else {
        Ports::COMMANDS
    };
    let mut client = connect(global, ports)?;
    let stream = if a.wait {
        Some(client.subscribe_telemetry(64).map_err(to_exit)?)
    } else {
        None
    };
    client.gripper(width).map_err(to_exit)?;
    let mut reached = None;
    if let Some(stream) = stream {
        // Done when the width is within 1 mm or has stopped changing (an object in the way).
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut last = f64::NAN;
        let mut still = 0;
        while Instant::now() < deadline {
            if let Some(s) = stream
                .recv_timeout(Duration::from_millis(50))
                .map_err(to_exit)?
            {
                let w = s.gripper_width_m;
                if (w - width).abs() < 1e-3 {
                    reached = Some(w);
                    break;
                }
                still = if (w - last).abs() < 1e-6 {
                    still + 1
                } else {
                    0
                };
                last = w;
                if still > 200 {
                    reached = Some(w);
                    break;
                }
            }
        }
        if reached.is_none() {
            return Err(Exit::new(exit::FAILURE, "gripper did not settle within 5 s").into());
        }
    }
    if global.json {
        print_json(
            &serde_json::json!({"accepted": true, "target_width_m": width, "width_m": reached}),
        );
    } else {
        match reached {
            Some(w) => println!("gripper at {w:.4} m"),
            None => println!("gripper commanded to {width:.4} m"),
        }
    }
    Ok(())
}

fn stop(global: &Global) -> anyhow::Result<()> {
    let mut client = connect(global, Ports::COMMANDS)?;
    client.stop().map_err(to_exit)?;
    if global.json {
        print_json(&serde_json::json!({"accepted": true, "command": "stop"}));
    } else {
        println!("stop sent");
    }
    Ok(())
}

/// E-stop on the e-stop line: no service port, no wait for the supervisor.
fn estop(global: &Global) -> anyhow::Result<()> {
    let r = match &global.remote {
        Some(_) => connect(global, Ports::NONE)?.estop().map_err(to_exit)?,
        None => crate::ipc::emergency_stop(&target(global)?, CONNECT_TIMEOUT).map_err(to_exit)?,
    };
    if global.json {
        let mut v = serde_json::to_value(r)?;
        v["accepted"] = true.into();
        v["command"] = "estop".into();
        print_json(&v);
    } else if r.stopped_motion {
        println!(
            "estop: stopped run {} ({}) at full limits, now {}; acted on at tick {}, {:.2} ms after the request",
            r.run_id,
            r.state_before,
            r.state,
            r.tick,
            r.acknowledged_after_s * 1e3
        );
    } else {
        println!(
            "estop: the arm was at rest ({}); acted on at tick {}, {:.2} ms after the request",
            r.state,
            r.tick,
            r.acknowledged_after_s * 1e3
        );
    }
    Ok(())
}

fn status(global: &Global) -> anyhow::Result<()> {
    let mut client = connect(global, Ports::COMMANDS)?;
    let s = client.status().map_err(to_exit)?;
    if global.json {
        print_json(&serde_json::to_value(&s)?);
        return Ok(());
    }
    let l = &s.loop_stats;
    println!(
        "instance   {} (pid {}, {} clock, rss {:.1} MB)",
        global.instance,
        s.pid,
        s.clock,
        s.rss_bytes as f64 / 1e6
    );
    println!("state      {} (run {})", s.state, s.run_id);
    println!(
        "ticks      {} executed, {} skipped, {} overruns; sim time {:.3} s",
        l.ticks, l.skipped, l.overruns, s.sim_time
    );
    println!(
        "tcp        {:.4} {:.4} {:.4}  quat {:.4} {:.4} {:.4} {:.4}",
        s.tcp[0], s.tcp[1], s.tcp[2], s.tcp[3], s.tcp[4], s.tcp[5], s.tcp[6]
    );
    print_percentiles(l, 10);
    println!(
        "skills     {}",
        if s.skills.is_empty() {
            "(none)".to_string()
        } else {
            s.skills.join(", ")
        }
    );
    Ok(())
}

/// One line per loop figure (wake-up, compute, period): p50, p99, p99.9 and max, the names
/// padded to `width`.
fn print_percentiles(l: &crate::ipc::LoopStats, width: usize) {
    for (name, p) in [
        ("wakeup", &l.wakeup_latency_us),
        ("compute", &l.compute_us),
        ("period", &l.period_us),
    ] {
        println!(
            "{name:<width$} p50 {:.1} µs  p99 {:.1} µs  p99.9 {:.1} µs  max {:.1} µs",
            p.p50, p.p99, p.p999, p.max
        );
    }
}

fn skills(global: &Global) -> anyhow::Result<()> {
    let mut client = connect(global, Ports::COMMANDS)?;
    let names = client.skills().map_err(to_exit)?;
    if global.json {
        print_json(&serde_json::json!({ "skills": names }));
    } else if names.is_empty() {
        println!("(no skills stored; push one with `mimic push SKILL.json`)");
    } else {
        for n in names {
            println!("{n}");
        }
    }
    Ok(())
}

fn forget(a: &ForgetArgs, global: &Global) -> anyhow::Result<()> {
    let mut client = connect(global, Ports::COMMANDS)?;
    let f = client.forget(&a.name).map_err(to_exit)?;
    if global.json {
        print_json(&serde_json::json!({
            "accepted": true, "skill": a.name, "skills_stored": f.skills.len(),
            "skills": f.skills, "detail": f.detail,
        }));
    } else {
        println!("{}", f.detail);
    }
    Ok(())
}

fn watch(a: &WatchArgs, global: &Global) -> anyhow::Result<()> {
    if let Some(s) = a.seconds {
        if !(s.is_finite() && s > 0.0) {
            return Err(usage("--seconds must be a positive number"));
        }
    }
    let client = connect(global, Ports::TELEMETRY)?;
    let stream = client.subscribe_telemetry(256).map_err(to_exit)?;
    let end = a
        .seconds
        .map(|s| Instant::now() + Duration::from_secs_f64(s));
    let mut next = Instant::now();
    let mut latest = None;
    let mut last_data = Instant::now();
    loop {
        while let Some(s) = stream.try_recv().map_err(to_exit)? {
            latest = Some(s);
            last_data = Instant::now();
        }
        if last_data.elapsed() > Duration::from_secs(2) && !client.alive() {
            return Err(to_exit(ClientError::NoDaemon {
                instance: global.instance.clone(),
            }));
        }
        if Instant::now() >= next {
            next += Duration::from_millis(100);
            if let Some(s) = latest {
                let err = ((s.tcp_target[0] - s.tcp_actual[0]).powi(2)
                    + (s.tcp_target[1] - s.tcp_actual[1]).powi(2)
                    + (s.tcp_target[2] - s.tcp_actual[2]).powi(2))
                .sqrt();
                if global.json {
                    print_json(&serde_json::json!({
                        "tick": s.tick, "sim_time": s.sim_time, "run_id": s.run_id, "state": ExecState::name_of(s.state),
                        "phase": s.phase, "tcp": s.tcp_actual, "target": s.tcp_target, "tracking_error_m": err,
                        "gripper_width_m": s.gripper_width_m, "dropped": s.dropped,
                    }));
                } else {
                    println!(
                        "tick {:>9}  {:<11} run {:>3} phase {:.3}  tcp {:+.4} {:+.4} {:+.4}  err {:.3} mm  grip {:.3}",
                        s.tick, ExecState::name_of(s.state), s.run_id, s.phase, s.tcp_actual[0], s.tcp_actual[1], s.tcp_actual[2], err * 1e3, s.gripper_width_m
                    );
                }
                let _ = std::io::stdout().flush();
            }
        }
        if end.is_some_and(|e| Instant::now() >= e) {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn jitter(a: &JitterArgs, global: &Global) -> anyhow::Result<()> {
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0) {
        return Err(usage("--seconds must be in (0, 3600]"));
    }
    let mut client = connect(global, Ports::COMMANDS)?;
    client.reset_window().map_err(to_exit)?;
    std::thread::sleep(Duration::from_secs_f64(a.seconds));
    let w = client.window().map_err(to_exit)?;
    if global.json {
        print_json(&serde_json::json!({
            "wakeup_latency_us": w.wakeup_latency_us, "compute_us": w.compute_us, "period_us": w.period_us,
            "overruns": w.overruns, "ticks": w.ticks, "skipped": w.skipped, "elapsed": w.elapsed,
            "window_s": w.window_s, "telemetry_dropped": w.telemetry_dropped,
        }));
    } else {
        println!(
            "window {:.2} s: {} ticks executed, {} skipped, {} periods, {} overruns",
            w.window_s, w.ticks, w.skipped, w.elapsed, w.overruns
        );
        print_percentiles(&w, 8);
    }
    Ok(())
}
