//! Use the mimicd that serves the instance, or start a private headless one and stop it at the end.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

use crate::exit::{Exit, UNAVAILABLE};
use crate::ipc::{daemon_alive, DaemonClient};

/// Which daemon the demo drove.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DaemonKind {
    /// A mimicd that was already serving the instance.
    Existing,
    /// A private headless mimicd started (and stopped) by the demo.
    Private,
}

/// Which daemon a demo drove, as its report says (flattened into the report's fields).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct DaemonReport {
    /// `"private"` or `"existing"` (absent when nothing ran, e.g. with `--no-run`).
    pub daemon: Option<DaemonKind>,
    /// Instance used.
    pub instance: Option<String>,
    /// Exit code of the private daemon after SIGTERM.
    pub daemon_exit_code: Option<i32>,
    /// The private daemon's clock (`fast` or `realtime`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clock: Option<&'static str>,
}

impl DaemonReport {
    /// The human summary's line about the daemon.
    pub fn describe(&self) -> String {
        let instance = self.instance.as_deref().unwrap_or("?");
        match self.daemon {
            Some(DaemonKind::Private) => format!(
                "daemon: private headless mimicd {instance:?} ({} clock), stopped with exit code {}",
                self.clock.unwrap_or("fast"),
                self.daemon_exit_code
                    .map_or_else(|| "?".into(), |c| c.to_string())
            ),
            Some(DaemonKind::Existing) => format!("daemon: existing mimicd {instance:?}"),
            None => "daemon: not used (--no-run)".into(),
        }
    }
}

/// A connection to the demo's daemon; a private daemon is stopped by [`DaemonGuard::shutdown`]
/// (or, as a last resort, killed on drop).
pub struct DaemonGuard {
    /// The connection.
    pub client: DaemonClient,
    /// Existing or private.
    pub kind: DaemonKind,
    /// Instance name in use.
    pub instance: String,
    /// The daemon's log file (private daemons).
    pub log: Option<PathBuf>,
    /// The private daemon's clock.
    clock: &'static str,
    child: Option<Child>,
}

/// Where `mimicd` is: `$MIMICD`, else next to the running `mimic` binary, else `PATH`.
pub fn mimicd_path() -> PathBuf {
    if let Some(p) = std::env::var_os("MIMICD").filter(|p| !p.is_empty()) {
        return PathBuf::from(p);
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(dir) = exe.parent() {
            for cand in [dir.join("mimicd"), dir.join("../mimicd")] {
                if cand.is_file() {
                    return cand;
                }
            }
        }
    }
    PathBuf::from("mimicd")
}

impl DaemonGuard {
    /// Connects to the daemon serving `instance`; if there is none, starts a private
    /// `mimicd --clock fast --scene SCENE` under a unique instance name, logging to `log_dir`.
    pub fn acquire(instance: &str, scene: &str, log_dir: &Path) -> anyhow::Result<DaemonGuard> {
        Self::acquire_clocked(instance, scene, log_dir, "fast")
    }

    /// [`acquire`](Self::acquire), starting a private daemon with `clock` (`fast` or
    /// `realtime`: for experiments whose requests must keep up with the motion).
    pub fn acquire_clocked(
        instance: &str,
        scene: &str,
        log_dir: &Path,
        clock: &'static str,
    ) -> anyhow::Result<DaemonGuard> {
        if daemon_alive(instance) {
            let client =
                DaemonClient::connect(instance, Duration::from_secs(2)).with_context(|| {
                    format!("connecting to the mimicd serving instance {instance:?}")
                })?;
            return Ok(DaemonGuard {
                client,
                kind: DaemonKind::Existing,
                instance: instance.into(),
                log: None,
                clock,
                child: None,
            });
        }
        let private = format!("demo-{scene}-{}", std::process::id());
        let exe = mimicd_path();
        std::fs::create_dir_all(log_dir)
            .with_context(|| format!("creating {}", log_dir.display()))?;
        let log = log_dir.join("mimicd.log");
        let log_file =
            std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
        let child = Command::new(&exe)
            .args(["--headless", "--clock", clock, "--scene", scene, "--instance", &private])
            .stdin(Stdio::null())
            .stdout(log_file.try_clone().context("duplicating the log file handle")?)
            .stderr(log_file)
            .spawn()
            .map_err(|e| {
                Exit::new(
                    UNAVAILABLE,
                    format!(
                        "no mimicd serves instance {instance:?} and starting {} failed: {e}; build it with \
                         `cargo build --release -p mimic-daemon`, set $MIMICD to its path, or start one with \
                         `mimicd --instance {instance}`",
                        exe.display()
                    ),
                )
            })?;
        let mut child = Some(child);
        let kill = |child: &mut Option<Child>| {
            if let Some(mut c) = child.take() {
                let _ = c.kill();
                let _ = c.wait();
            }
        };
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(status) = child.as_mut().and_then(|c| c.try_wait().ok().flatten()) {
                let tail = log_tail(&log);
                return Err(Exit::new(
                    UNAVAILABLE,
                    format!("the private mimicd exited at start-up ({status}); its log {} ends with:\n{tail}", log.display()),
                )
                .into());
            }
            match DaemonClient::connect(&private, Duration::from_millis(200)) {
                Ok(client) => {
                    return Ok(DaemonGuard {
                        client,
                        kind: DaemonKind::Private,
                        instance: private,
                        log: Some(log),
                        clock,
                        child,
                    });
                }
                Err(crate::ipc::ClientError::NoDaemon { .. }) if Instant::now() < deadline => {
                    continue
                }
                Err(e) => {
                    kill(&mut child);
                    return Err(Exit::new(
                        UNAVAILABLE,
                        format!("the private mimicd did not come up: {e}"),
                    )
                    .into());
                }
            }
        }
    }

    /// The line that tells the user which daemon the demo uses (`requested`: the instance of
    /// `--instance`).
    pub fn announcement(&self, requested: &str) -> String {
        match self.kind {
            DaemonKind::Existing => {
                format!("using the mimicd serving instance {:?}", self.instance)
            }
            DaemonKind::Private => format!(
                "no mimicd served {requested:?}: started a private headless one ({:?}, {} clock)",
                self.instance, self.clock
            ),
        }
    }

    /// [`shutdown`](Self::shutdown), and what the report says about the daemon.
    pub fn finish(self) -> anyhow::Result<DaemonReport> {
        let (kind, instance, clock) = (self.kind, self.instance.clone(), self.clock);
        let daemon_exit_code = self.shutdown()?;
        Ok(DaemonReport {
            daemon: Some(kind),
            instance: Some(instance),
            daemon_exit_code,
            clock: (kind == DaemonKind::Private).then_some(clock),
        })
    }

    /// Stops a private daemon with SIGTERM and checks that it exits with status 0 (an existing
    /// daemon is left running). Returns the exit code of the private daemon, if any.
    pub fn shutdown(mut self) -> anyhow::Result<Option<i32>> {
        let Some(mut child) = self.child.take() else {
            return Ok(None);
        };
        let pid = child.id() as libc::pid_t;
        // SAFETY: plain syscall on the pid of our own child process.
        unsafe { libc::kill(pid, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(status) = child.try_wait().context("waiting for the private mimicd")? {
                let code = status.code().unwrap_or(-1);
                if code != 0 {
                    bail!(
                        "the private mimicd exited with {status} after SIGTERM (expected 0); see {}",
                        self.log.as_ref().map_or_else(|| "its log".into(), |l| l.display().to_string())
                    );
                }
                return Ok(Some(code));
            }
            if Instant::now() >= deadline {
                let _ = child.kill();
                let _ = child.wait();
                bail!("the private mimicd did not exit within 10 s of SIGTERM; killed it");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for DaemonGuard {
    fn drop(&mut self) {
        // Only reached on an error path: never leave a private daemon behind.
        if let Some(c) = self.child.as_mut() {
            // SAFETY: plain syscall on our own child.
            unsafe { libc::kill(c.id() as libc::pid_t, libc::SIGTERM) };
            let deadline = Instant::now() + Duration::from_secs(5);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = c.try_wait() {
                    self.child = None;
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        self.kill();
    }
}

fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(10)..].join("\n")
}
