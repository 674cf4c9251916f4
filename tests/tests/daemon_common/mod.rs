//! Shared helpers of the daemon integration tests: spawn a real `mimicd`, learn a LASA skill.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use mimic_client::ipc::DaemonClient;
use mimic_promp::skill::{Placement, Provenance, SkillFile};
use mimic_promp::{Demo, FitOptions, ProMp};
use nalgebra::DMatrix;

/// Directory of the binaries built with this test (`target/<profile>`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> → target/<profile>
    exe.parent()
        .and_then(|p| p.parent())
        .expect("target dir")
        .to_path_buf()
}

/// Path of a workspace binary, with a clear message when it was not built.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "{} not found; build the binaries first (`cargo build --bins`, or `--release` for release tests)",
        p.display()
    );
    p
}

/// A unique instance name for this test process.
pub fn unique_instance(tag: &str) -> String {
    static N: AtomicUsize = AtomicUsize::new(0);
    format!(
        "t{}-{}-{}",
        std::process::id(),
        tag,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A `mimicd` child process; killed (SIGTERM, then SIGKILL) when dropped.
pub struct Daemon {
    /// Its instance name.
    pub instance: String,
    /// The child.
    pub child: Option<Child>,
    /// Its log file.
    pub log: PathBuf,
}

impl Daemon {
    /// Starts `mimicd --clock <clock> --instance <unique>` and waits until it serves.
    pub fn spawn(clock: &str, tag: &str) -> Daemon {
        Self::spawn_on(clock, &unique_instance(tag))
    }

    /// Starts a daemon on a given instance and waits until it serves.
    pub fn spawn_on(clock: &str, instance: &str) -> Daemon {
        let d = Self::start(clock, instance);
        // Wait for the services (MuJoCo model load + RT thread start).
        let c = DaemonClient::connect(instance, Duration::from_secs(30));
        if let Err(e) = c {
            let log = std::fs::read_to_string(&d.log).unwrap_or_default();
            panic!("mimicd {instance} did not come up: {e}\n--- log ---\n{log}");
        }
        d
    }

    /// Starts the process without waiting.
    pub fn start(clock: &str, instance: &str) -> Daemon {
        Self::start_with(Command::new(bin("mimicd")), clock, instance)
    }

    /// Starts `mimicd` as `cmd` (extra flags, environment, user already set) without waiting.
    pub fn start_with(mut cmd: Command, clock: &str, instance: &str) -> Daemon {
        // Two daemons may serve one instance name in two domains (two users): one log each.
        static STARTED: AtomicUsize = AtomicUsize::new(0);
        let n = STARTED.fetch_add(1, Ordering::Relaxed);
        let log = std::env::temp_dir().join(format!("mimicd-{instance}-{n}.log"));
        let file = std::fs::File::create(&log).expect("daemon log file");
        let child = cmd
            .args(["--headless", "--clock", clock, "--instance", instance])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(file)
            .spawn()
            .expect("spawning mimicd");
        Daemon {
            instance: instance.to_string(),
            child: Some(child),
            log,
        }
    }

    /// [`Daemon::start_with`], then waits until its log says it serves (for daemons a client
    /// of this process cannot reach: another user's, another domain's).
    pub fn launch(cmd: Command, clock: &str, instance: &str) -> Daemon {
        let mut d = Self::start_with(cmd, clock, instance);
        let deadline = Instant::now() + Duration::from_secs(30);
        while !d.log_text().contains("serving") {
            if let Some(code) = d.wait_exit(Duration::from_millis(20)) {
                panic!(
                    "mimicd {instance} exited ({code}) before serving:\n{}",
                    d.log_text()
                );
            }
            assert!(
                Instant::now() < deadline,
                "mimicd {instance} did not come up:\n{}",
                d.log_text()
            );
        }
        d
    }

    /// A connected client.
    pub fn client(&self) -> DaemonClient {
        DaemonClient::connect(&self.instance, Duration::from_secs(10))
            .expect("connecting to the test daemon")
    }

    /// Process id.
    pub fn pid(&self) -> i32 {
        self.child.as_ref().map_or(0, |c| c.id() as i32)
    }

    /// Sends a signal.
    pub fn signal(&self, sig: i32) {
        // SAFETY: plain kill(2) on our own child.
        unsafe {
            libc::kill(self.pid(), sig);
        }
    }

    /// Waits for the process to exit (up to `timeout`) and returns its exit code.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let child = self.child.as_mut()?;
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(s)) = child.try_wait() {
                self.child = None;
                return Some(s);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The daemon's log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if self.child.is_some() {
            self.signal(libc::SIGTERM);
            if self.wait_exit(Duration::from_secs(5)).is_none() {
                if let Some(c) = self.child.as_mut() {
                    let _ = c.kill();
                    let _ = c.wait();
                }
            }
        }
    }
}

/// `mimic --instance <instance>`, to be given a subcommand.
pub fn mimic(instance: &str) -> Command {
    let mut c = Command::new(bin("mimic"));
    c.args(["--instance", instance]);
    c
}

/// Tool pointing down (rotation of π about x), as the demos hold it.
pub use mimic_client::cmd::demo::common::motion::tool_down;

/// Height of the drawing above the table (just above the sheet surface).
pub const DRAW_Z: f64 = 0.0007;

/// Learns a 3-D (x, y, z) skill from one LASA shape: every demonstration scaled so the shape
/// spans `size_m`, centred on the sheet at (0.5, 0), at height [`DRAW_Z`]; 18 basis functions.
pub fn lasa_skill(shape: &str, name: &str, size_m: f64, duration_s: f64) -> (SkillFile, ProMp) {
    lasa_skill_spread(shape, name, size_m, duration_s, 0.0)
}

/// [`lasa_skill`] with demonstrations that end apart: demonstration i drifts, linearly in time
/// from its start, to an end moved by up to `spread_m` in x and y and up to `spread_m` upwards
/// (a fixed pattern), so the ProMP has room to move its goal.
pub fn lasa_skill_spread(
    shape: &str,
    name: &str,
    size_m: f64,
    duration_s: f64,
    spread_m: f64,
) -> (SkillFile, ProMp) {
    let path = concat!(env!("MIMIC_DATA_DIR"), "/lasa/").to_string() + shape + ".csv";
    let raw = mimic_learn::io::read_lasa_csv(std::path::Path::new(&path))
        .unwrap_or_else(|e| panic!("reading {path}: {e}"));
    let xy = |d: &mimic_learn::io::RawDemo| -> Vec<[f64; 2]> {
        d.poses
            .iter()
            .flatten()
            .map(|p| [p.position.x, p.position.y])
            .collect()
    };
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in raw.iter().flat_map(xy) {
        xmin = xmin.min(p[0]);
        xmax = xmax.max(p[0]);
        ymin = ymin.min(p[1]);
        ymax = ymax.max(p[1]);
    }
    let s = size_m / (xmax - xmin).max(ymax - ymin);
    let (cx, cy) = ((xmin + xmax) / 2.0, (ymin + ymax) / 2.0);
    let demos: Vec<Demo> = raw
        .iter()
        .enumerate()
        .map(|(k, d)| {
            let pts = xy(d);
            // A fixed pattern of ends in [-1, 1]² (and [0, 1] upwards).
            let a = k as f64 * 2.399_963;
            let end = [a.cos(), a.sin(), 0.5 + 0.5 * (1.7 * a).sin()];
            let n = pts.len().max(2) - 1;
            let drift = |i: usize, j: usize| spread_m * end[j] * i as f64 / n as f64;
            let y = DMatrix::from_fn(pts.len(), 3, |i, j| match j {
                0 => 0.5 + s * (pts[i][0] - cx) + drift(i, 0),
                1 => s * (pts[i][1] - cy) + drift(i, 1),
                _ => DRAW_Z + drift(i, 2),
            });
            Demo::new(d.t.clone(), y).expect("LASA demo")
        })
        .collect();
    let promp = ProMp::fit(&demos, &FitOptions::default()).expect("fitting the LASA ProMP");
    let skill = SkillFile::from_promp(
        name,
        &promp,
        duration_s,
        &tool_down(),
        Placement::default(),
        Provenance::default(),
    );
    (skill, promp)
}

/// Telemetry samples of one run's executing phase, collected by a polling thread.
pub fn collect_executing(
    stream: &mimic_client::ipc::TelemetryStream,
    run_id: u64,
    timeout: Duration,
) -> Vec<mimic_shm_schema::TelemetryMsg> {
    let mut out = Vec::new();
    let deadline = Instant::now() + timeout;
    let mut seen_exec = false;
    while Instant::now() < deadline {
        match stream.try_recv().expect("telemetry") {
            Some(s) => {
                if s.run_id == run_id && s.state == mimic_shm_schema::ExecState::Executing.code() {
                    seen_exec = true;
                    out.push(s);
                } else if seen_exec && s.run_id == run_id {
                    return out;
                }
            }
            None => std::thread::sleep(Duration::from_micros(50)),
        }
    }
    out
}
