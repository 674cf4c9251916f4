//! `mimic`: learn robot skills from demonstrations and drive the mimicd control daemon.

use clap::{Parser, Subcommand};
use mimic_client::{cmd, exit, Global};

#[derive(Parser)]
#[command(
    name = "mimic",
    version,
    about = "Teach a robot arm skills from human demonstrations and run them on mimicd",
    long_about = "mimic learns Probabilistic Movement Primitives (ProMPs) from demonstrations \
(hand keypoint recordings, TCP pose CSVs, LASA handwriting) and drives mimicd, the 1 kHz \
real-time control daemon that executes them on a simulated Franka Emika Panda.\n\n\
Offline commands (fk, sim, learn, synth, track) need no daemon. Daemon commands (push, run, stop, \
status, ...) talk to a running `mimicd` over iceoryx2 shared memory; start one with `mimicd`.\n\n\
Who may command a daemon: the user who started it and, with `mimicd --group G`, the members \
of G (`mimic --group G ...`); everyone else is refused (permission denied). `mimic estop` \
reaches the control loop directly, within one tick, however busy or crowded the daemon is.\n\n\
Exit codes: 0 ok, 1 failure, 2 usage error, no daemon, permission denied or a daemon limit \
reached (the message names the flag that raises it), 3 rejected (by the daemon, or before \
sending by the rules the daemon applies). Output into a closed pipe (`mimic status | head -1`) \
ends mimic quietly by SIGPIPE, as it does other Unix tools (status 141 in the shell)."
)]
struct Cli {
    #[command(flatten)]
    global: Global,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Forward kinematics: the TCP pose of the project's Panda model for joint angles q.
    Fk(cmd::fk::Args),
    /// Run a scene headless from `home` with the actuators holding it; report drift and speed.
    Sim(cmd::sim::Args),
    /// Learn a ProMP skill file from demonstrations.
    Learn(cmd::learn::Args),
    /// Generate synthetic hand recordings (digits, placing) with ground truth.
    Synth(cmd::synth::Args),
    /// Track a hand through an RGB-D video (MediaPipe Hands) and write a recording.
    Track(cmd::track::Args),
    /// Run the paper's experiments end to end (digits, place, lasa).
    Demo(cmd::demo::Args),
    /// Replay a recorded run in its MuJoCo scene to an MP4 video, or render a skill's plan.
    Render(cmd::render::RenderArgs),
    /// Show a running daemon's scene live in a window, from its telemetry.
    View(cmd::view::ViewArgs),
    #[command(flatten)]
    Control(cmd::control::Command),
}

fn main() {
    exit::die_quietly_on_closed_stdout();
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Fk(a) => cmd::fk::run(a, &cli.global),
        Command::Sim(a) => cmd::sim::run(a, &cli.global),
        Command::Learn(a) => cmd::learn::run(a, &cli.global),
        Command::Synth(a) => cmd::synth::run(a, &cli.global),
        Command::Track(a) => cmd::track::run(a, &cli.global),
        Command::Demo(a) => cmd::demo::run(a, &cli.global),
        Command::Render(a) => cmd::render::run(a, &cli.global),
        Command::View(a) => cmd::view::run(a, &cli.global),
        Command::Control(c) => cmd::control::run(c, &cli.global),
    };
    if let Err(err) = result {
        let code = exit::code_of(&err);
        if cli.global.json {
            let msg = format!("{err:#}");
            println!("{}", serde_json::json!({ "error": msg, "exit_code": code }));
        } else {
            eprintln!("mimic: error: {err:#}");
        }
        std::process::exit(code);
    }
}
