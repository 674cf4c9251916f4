//! The `mimic` command-line tool as a library, so integration tests can drive it in-process too.

pub mod cmd;
pub mod exit;
pub mod figures;
pub mod ipc;
pub mod recorder;
pub mod remote;
pub mod video;

/// Flags every subcommand accepts.
#[derive(Debug, Clone, clap::Args)]
pub struct Global {
    /// Print one JSON object on stdout instead of the human summary.
    #[arg(long, global = true)]
    pub json: bool,
    /// Name of the mimicd instance to talk to (prefixes every service name; one per robot).
    #[arg(long, global = true, default_value = "default", env = "MIMIC_INSTANCE")]
    pub instance: String,
    /// Talk to a daemon started with `mimicd --group GROUP` (a name or gid; you must be a
    /// member) instead of your own.
    #[arg(long, global = true, env = "MIMIC_GROUP", value_name = "GROUP")]
    pub group: Option<String>,
    /// Talk to the daemon on another host through its `mimic-bridge`, over Zenoh:
    /// `tcp/HOST:PORT` (the bridge, or a Zenoh router it is connected to; port 7447 by default).
    /// push, run, status, watch, record, stop and estop work as locally, with the same output.
    #[arg(
        long,
        global = true,
        env = "MIMIC_REMOTE",
        value_name = "tcp/HOST:PORT"
    )]
    pub remote: Option<String>,
}
