//! mimicd's configuration: command-line flags, optionally layered over a TOML file.
//!
//! Precedence: a flag given on the command line wins over the file, the file over the defaults.
//!
//! The workspace (the box the TCP stays in, [`mimic_sim::scene::Workspace`]) is the scene's
//! (`mimic_sim::scene::workspace_of`); a `[workspace]` table in the file replaces either corner:
//!
//! ```toml
//! [workspace]
//! min = [-0.2, -0.8, -0.0018]   # x, y, z (m); z is the floor
//! max = [1.0, 0.8, 1.0]
//! ```
//!
//! Scheduling: `rt_priority` gives the RT thread SCHED_FIFO at that priority and the supervisor
//! thread (which answers requests) SCHED_FIFO [`SUPERVISOR_PRIORITY_BELOW_RT`] levels lower
//! (at least 1; none when `rt_priority` is 1). `cpu` pins the RT thread; `supervisor_cpu` pins
//! the supervisor, which otherwise takes the lowest other allowed CPU when `cpu` is given. Every
//! refusal by the OS is a logged warning, never an error.
//!
//! Service limits (`max_command_clients`, `max_skill_clients`, `max_event_subscribers`,
//! `max_telemetry_subscribers`): how many processes may use each service at once; defaults
//! and bounds are [`mimic_shm_schema::qos::Limits`]. Clients read them from the services.
//!
//! `group`: the daemon serves in the domain of that group (see [`mimic_shm_schema::domain`])
//! instead of its owner's alone.

use std::path::{Path, PathBuf};

use mimic_shm_schema::qos::Limits;
use mimic_sim::scene::{workspace_of, Workspace};
use serde::Deserialize;

/// How many SCHED_FIFO levels the supervisor thread runs below the RT thread.
pub const SUPERVISOR_PRIORITY_BELOW_RT: i32 = 10;

/// The scene a daemon loads when neither its flags nor its file name one.
pub const DEFAULT_SCENE: &str = "digits";

/// SCHED_FIFO priority of the supervisor for an RT priority: lower than it, at least 1.
pub fn supervisor_priority(rt_priority: i32) -> Option<i32> {
    let p = rt_priority - SUPERVISOR_PRIORITY_BELOW_RT;
    if p >= 1 {
        Some(p)
    } else if rt_priority > 1 {
        Some(1)
    } else {
        None
    }
}

/// How the control loop is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ClockArg {
    /// Paced at 1 kHz on CLOCK_MONOTONIC absolute deadlines.
    Realtime,
    /// Free-running (tests, batch evaluation); simulated results are identical.
    Fast,
}

/// Log line format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line.
    Json,
}

/// Default spin window of the hybrid wait, µs.
pub const DEFAULT_SPIN_US: u32 = 50;

/// Everything `mimicd` can be configured with (the TOML file uses the same names).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileConfig {
    /// Instance name.
    pub instance: Option<String>,
    /// Scene: `digits`, `place` or a path to an MJCF file.
    pub scene: Option<String>,
    /// Clock.
    pub clock: Option<ClockArg>,
    /// SCHED_FIFO priority.
    pub rt_priority: Option<i32>,
    /// CPU to pin the RT thread to.
    pub cpu: Option<usize>,
    /// CPU to pin the supervisor (request serving) thread to. Without it, a given `cpu` makes
    /// the supervisor take the lowest other CPU it may run on, so the two never share one.
    pub supervisor_cpu: Option<usize>,
    /// Log format.
    pub log_format: Option<LogFormat>,
    /// Ticks run back to back after a late wake-up before the rest are skipped.
    pub max_catchup_ticks: Option<u32>,
    /// Last part of each 1 ms wait spent spinning instead of sleeping, µs (0 = pure sleep). A
    /// window longer than the machine's wake-up lateness (cyclictest's p99) hides it, at the
    /// cost of that share of a CPU.
    pub spin_us: Option<u32>,
    /// Group (name or gid) whose members may command the robot besides the owner.
    pub group: Option<String>,
    /// Clients of the commands service.
    pub max_command_clients: Option<usize>,
    /// Clients of the skills service.
    pub max_skill_clients: Option<usize>,
    /// Subscribers of the events service.
    pub max_event_subscribers: Option<usize>,
    /// Subscribers of the telemetry service, the daemon's own one included.
    pub max_telemetry_subscribers: Option<usize>,
    /// The box the TCP stays in, replacing the scene's (file only).
    pub workspace: Option<WorkspaceConfig>,
}

/// A `[workspace]` table: either corner of the box replaces the scene's, metres (world frame).
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceConfig {
    /// Lower corner x, y, z; z is the floor.
    pub min: Option<[f64; 3]>,
    /// Upper corner x, y, z.
    pub max: Option<[f64; 3]>,
}

/// The resolved configuration.
#[derive(Debug, Clone)]
pub struct DaemonConfig {
    /// Instance name (prefixes every service name).
    pub instance: String,
    /// Scene argument as given (resolved with `mimic_sim::scene_path`).
    pub scene: String,
    /// Clock.
    pub clock: ClockArg,
    /// SCHED_FIFO priority, if requested.
    pub rt_priority: Option<i32>,
    /// CPU pinning, if requested.
    pub cpu: Option<usize>,
    /// CPU pinning of the supervisor thread, if requested (see [`FileConfig::supervisor_cpu`]).
    pub supervisor_cpu: Option<usize>,
    /// Log format.
    pub log_format: LogFormat,
    /// Overrun policy: catch-up ticks.
    pub max_catchup_ticks: u32,
    /// Spin window of the hybrid wait, µs (see [`FileConfig::spin_us`]).
    pub spin_us: u32,
    /// Group sharing the robot (see [`FileConfig::group`]).
    pub group: Option<String>,
    /// Service limits.
    pub limits: Limits,
    /// The box the TCP stays in: the scene's, or the file's `[workspace]`.
    pub workspace: Workspace,
}

/// Why the configuration file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Could not read it.
    #[error("cannot read config file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid TOML for this schema.
    #[error("config file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// Parser message (with line and column).
        message: String,
    },
    /// A value is unusable.
    #[error("{0}")]
    Invalid(String),
}

impl FileConfig {
    /// Reads and parses a TOML file.
    pub fn load(path: &Path) -> Result<FileConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }
}

impl DaemonConfig {
    /// Resolves flags (`Some` = given on the command line) over the file over defaults.
    pub fn resolve(cli: FileConfig, file: FileConfig) -> Result<DaemonConfig, ConfigError> {
        let cfg = DaemonConfig {
            instance: cli
                .instance
                .or(file.instance)
                .unwrap_or_else(|| "default".into()),
            scene: cli
                .scene
                .or(file.scene)
                .unwrap_or_else(|| DEFAULT_SCENE.into()),
            clock: cli.clock.or(file.clock).unwrap_or(ClockArg::Realtime),
            rt_priority: cli.rt_priority.or(file.rt_priority),
            cpu: cli.cpu.or(file.cpu),
            supervisor_cpu: cli.supervisor_cpu.or(file.supervisor_cpu),
            log_format: cli
                .log_format
                .or(file.log_format)
                .unwrap_or(LogFormat::Text),
            max_catchup_ticks: cli
                .max_catchup_ticks
                .or(file.max_catchup_ticks)
                .unwrap_or(10),
            spin_us: cli.spin_us.or(file.spin_us).unwrap_or(DEFAULT_SPIN_US),
            group: cli.group.or(file.group),
            limits: Limits {
                command_clients: cli
                    .max_command_clients
                    .or(file.max_command_clients)
                    .unwrap_or(Limits::DEFAULT.command_clients),
                skill_clients: cli
                    .max_skill_clients
                    .or(file.max_skill_clients)
                    .unwrap_or(Limits::DEFAULT.skill_clients),
                event_subscribers: cli
                    .max_event_subscribers
                    .or(file.max_event_subscribers)
                    .unwrap_or(Limits::DEFAULT.event_subscribers),
                telemetry_subscribers: cli
                    .max_telemetry_subscribers
                    .or(file.max_telemetry_subscribers)
                    .unwrap_or(Limits::DEFAULT.telemetry_subscribers),
            },
            workspace: Workspace {
                min: [0.0; 3],
                max: [0.0; 3],
            },
        };
        for (key, value, max) in cfg.limits.entries() {
            // The daemon holds one telemetry subscription of its own.
            let min = if key == "max_telemetry_subscribers" {
                2
            } else {
                1
            };
            if !(min..=max).contains(&value) {
                return Err(ConfigError::Invalid(format!(
                    "{key} {value} is outside {min}..={max}"
                )));
            }
        }
        let scene_box = workspace_of(&cfg.scene);
        let given = cli.workspace.or(file.workspace).unwrap_or_default();
        let cfg = DaemonConfig {
            workspace: Workspace {
                min: given.min.unwrap_or(scene_box.min),
                max: given.max.unwrap_or(scene_box.max),
            },
            ..cfg
        };
        if !cfg.workspace.is_valid() {
            return Err(ConfigError::Invalid(format!(
                "workspace min {:?} / max {:?}: each coordinate must be finite, min below max",
                cfg.workspace.min, cfg.workspace.max
            )));
        }
        mimic_shm_schema::validate_instance(&cfg.instance)
            .map_err(|e| ConfigError::Invalid(e.to_string()))?;
        if let Some(p) = cfg.rt_priority {
            if !(1..=99).contains(&p) {
                return Err(ConfigError::Invalid(format!(
                    "rt_priority {p} is outside 1..=99 (SCHED_FIFO)"
                )));
            }
        }
        if cfg.spin_us > 900 {
            return Err(ConfigError::Invalid(format!(
                "spin_us {} is above 900 (the period is 1000 µs)",
                cfg.spin_us
            )));
        }
        if cfg.max_catchup_ticks > 1000 {
            return Err(ConfigError::Invalid(format!(
                "max_catchup_ticks {} is above 1000",
                cfg.max_catchup_ticks
            )));
        }
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_override_file() {
        let file: FileConfig =
            toml::from_str("instance = \"a\"\nclock = \"fast\"\ncpu = 1\n").unwrap();
        let cli = FileConfig {
            instance: Some("b".into()),
            ..FileConfig::default()
        };
        let c = DaemonConfig::resolve(cli, file).unwrap();
        assert_eq!(c.instance, "b");
        assert_eq!(c.clock, ClockArg::Fast);
        assert_eq!(c.cpu, Some(1));
        assert_eq!(c.supervisor_cpu, None);
    }

    #[test]
    fn supervisor_runs_below_the_rt_thread() {
        assert_eq!(supervisor_priority(80), Some(70));
        assert_eq!(supervisor_priority(5), Some(1));
        assert_eq!(supervisor_priority(1), None);
    }

    #[test]
    fn spin_window_defaults_and_is_bounded() {
        let c = DaemonConfig::resolve(FileConfig::default(), FileConfig::default()).unwrap();
        assert_eq!(c.spin_us, DEFAULT_SPIN_US);
        let file: FileConfig = toml::from_str("spin_us = 200").unwrap();
        assert_eq!(
            DaemonConfig::resolve(FileConfig::default(), file)
                .unwrap()
                .spin_us,
            200
        );
        let cli = FileConfig {
            spin_us: Some(950),
            ..FileConfig::default()
        };
        let e = DaemonConfig::resolve(cli, FileConfig::default()).unwrap_err();
        assert!(e.to_string().contains("spin_us"));
    }

    #[test]
    fn limits_default_and_are_bounded() {
        let c = DaemonConfig::resolve(FileConfig::default(), FileConfig::default()).unwrap();
        assert_eq!(c.limits, Limits::DEFAULT);
        let file: FileConfig = toml::from_str("max_telemetry_subscribers = 40").unwrap();
        let c = DaemonConfig::resolve(FileConfig::default(), file).unwrap();
        assert_eq!(c.limits.telemetry_subscribers, 40);
        let cli = FileConfig {
            max_command_clients: Some(0),
            ..FileConfig::default()
        };
        let e = DaemonConfig::resolve(cli, FileConfig::default()).unwrap_err();
        assert!(e.to_string().contains("max_command_clients 0"), "{e}");
    }

    #[test]
    fn the_workspace_is_the_scenes_unless_the_file_replaces_a_corner() {
        let c = DaemonConfig::resolve(FileConfig::default(), FileConfig::default()).unwrap();
        assert_eq!(c.workspace, mimic_sim::scene::DIGITS_WORKSPACE);
        let file: FileConfig =
            toml::from_str("scene = \"place\"\n[workspace]\nmin = [0.1, -0.5, 0.02]\n").unwrap();
        let c = DaemonConfig::resolve(FileConfig::default(), file).unwrap();
        assert_eq!(c.workspace.min, [0.1, -0.5, 0.02]);
        assert_eq!(c.workspace.max, mimic_sim::scene::TABLE_WORKSPACE.max);
        let file: FileConfig = toml::from_str("[workspace]\nmax = [1.0, 0.8, -0.5]\n").unwrap();
        let e = DaemonConfig::resolve(FileConfig::default(), file).unwrap_err();
        assert!(e.to_string().contains("workspace"), "{e}");
        assert!(toml::from_str::<FileConfig>("[workspace]\nfloor = 0.0\n").is_err());
    }

    #[test]
    fn bad_values_are_named() {
        let e = toml::from_str::<FileConfig>("clok = \"fast\"").unwrap_err();
        assert!(e.to_string().contains("clok"));
        let cli = FileConfig {
            instance: Some("bad name".into()),
            ..FileConfig::default()
        };
        assert!(DaemonConfig::resolve(cli, FileConfig::default()).is_err());
    }
}
