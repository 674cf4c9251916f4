//! Robots on other hosts: a real `mimicd`, a real `mimic-bridge` listening on a free loopback
//! port (or connected to a Zenoh router, `mimic-bridge --router-only`), and `mimic --remote`
//! clients over Zenoh (TCP on 127.0.0.1 only; scouting is off).
//! A remote push, run, status, watch and record give what the same commands give locally; a
//! bridge killed mid-run leaves the run to finish and the daemon serving; a read-only bridge
//! refuses what would move the arm; e-stop passes through any bridge.

mod daemon_common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use daemon_common::*;
use mimic_client::ipc::{ClientError, DaemonClient, Ports, RunRequest};
use mimic_shm_schema::{CommandKind, CommandRequest, ExecState, RejectCode, PROTOCOL_VERSION};

/// A `mimic-bridge` child process; killed when dropped.
struct Bridge {
    child: Option<Child>,
    log: PathBuf,
    endpoint: String,
}

/// A TCP port nobody listens on right now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free loopback port")
        .port()
}

impl Bridge {
    /// Starts `mimic-bridge --instance <instance> --listen tcp/127.0.0.1:<free>` with `extra`
    /// flags and waits until it serves.
    fn spawn(instance: &str, extra: &[&str]) -> Bridge {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let mut args = vec!["--instance", instance, "--listen", &endpoint];
        args.extend(extra);
        Self::start(&args, instance, endpoint.clone())
    }

    /// A Zenoh router (`mimic-bridge --router-only`) on a free loopback port.
    fn router() -> Bridge {
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        Self::start(
            &["--router-only", "--listen", &endpoint],
            "router",
            endpoint.clone(),
        )
    }

    /// A bridge that listens on nothing and connects to `router`; clients reach it there.
    fn via(router: &Bridge, instance: &str, extra: &[&str]) -> Bridge {
        let mut args = vec![
            "--instance",
            instance,
            "--listen",
            "none",
            "--connect",
            &router.endpoint,
        ];
        args.extend(extra);
        Self::start(&args, instance, router.endpoint.clone())
    }

    fn start(args: &[&str], tag: &str, endpoint: String) -> Bridge {
        let log = std::env::temp_dir().join(format!(
            "mimic-bridge-{tag}-{}-{}.log",
            std::process::id(),
            free_port()
        ));
        let child = Command::new(bin("mimic-bridge"))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).expect("bridge log"))
            .spawn()
            .expect("spawning mimic-bridge");
        let mut b = Bridge {
            child: Some(child),
            log,
            endpoint,
        };
        let deadline = Instant::now() + Duration::from_secs(30);
        while !b.log_text().contains("serving") {
            if let Some(Ok(Some(s))) = b.child.as_mut().map(|c| c.try_wait()) {
                panic!("mimic-bridge exited ({s}):\n{}", b.log_text());
            }
            assert!(
                Instant::now() < deadline,
                "mimic-bridge did not come up:\n{}",
                b.log_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        b
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// SIGKILL: no clean-up of any kind, as when its host or network goes away.
    fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        self.kill();
    }
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// `mimic --instance <instance> --remote <endpoint> <args>`.
fn remote(instance: &str, endpoint: &str, args: &[&str]) -> Output {
    mimic(instance)
        .args(["--remote", endpoint])
        .args(args)
        .output()
        .expect("running mimic --remote")
}

fn local(instance: &str, args: &[&str]) -> Output {
    mimic(instance).args(args).output().expect("running mimic")
}

fn json(out: &Output) -> serde_json::Value {
    assert_eq!(
        out.status.code(),
        Some(0),
        "stdout {}\nstderr {}",
        text(&out.stdout),
        text(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not one JSON object ({e}): {}", text(&out.stdout)))
}

fn keys(v: &serde_json::Value) -> Vec<String> {
    let mut k: Vec<String> = v.as_object().expect("an object").keys().cloned().collect();
    k.sort();
    k
}

fn skill_file(dir: &Path, name: &str, duration_s: f64) -> PathBuf {
    let (skill, _) = lasa_skill("Line", name, 0.06, duration_s);
    let file = dir.join(format!("{name}.json"));
    std::fs::write(&file, serde_json::to_string(&skill).unwrap()).unwrap();
    file
}

/// Waits until the local telemetry shows run `run_id` executing.
fn wait_executing(stream: &mimic_client::ipc::TelemetryStream, run_id: u64) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while Instant::now() < deadline {
        if let Some(s) = stream.try_recv().expect("telemetry") {
            if s.run_id == run_id && s.state == ExecState::Executing.code() {
                return;
            }
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    panic!("run {run_id} never executed");
}

#[test]
fn remote_push_run_status_watch_record_match_local_and_a_killed_bridge_leaves_the_daemon_safe() {
    let d = Daemon::spawn("realtime", "zenoh");
    let inst = d.instance.clone();
    let mut b = Bridge::spawn(&inst, &["--allow-commands", "--telemetry-every", "10"]);
    let ep = b.endpoint.clone();
    let dir = tempfile::tempdir().unwrap();
    let line = skill_file(dir.path(), "line", 1.0);

    // Status: the same JSON fields as locally, from the same daemon.
    let st_remote = json(&remote(&inst, &ep, &["--json", "status"]));
    let st_local = json(&local(&inst, &["--json", "status"]));
    assert_eq!(keys(&st_remote), keys(&st_local));
    assert_eq!(st_remote["pid"], d.pid());

    // Push remotely; the daemon (asked locally) stores it.
    let pushed = json(&remote(
        &inst,
        &ep,
        &["--json", "push", line.to_str().unwrap()],
    ));
    assert_eq!(pushed["accepted"], true, "{pushed}");
    let listed = json(&local(&inst, &["--json", "skills"]));
    assert_eq!(listed["skills"], serde_json::json!(["line"]), "{listed}");

    // A remote run gives the result a local run of the same request gives (its telemetry hash
    // is bit-identical whatever the arm did before).
    let r_remote = json(&remote(&inst, &ep, &["--json", "run", "line", "--wait"]));
    let r_local = json(&local(&inst, &["--json", "run", "line", "--wait"]));
    assert_eq!(keys(&r_remote), keys(&r_local));
    assert_eq!(r_remote["ticks"], 1000, "{r_remote}");
    assert_eq!(r_remote["telemetry_hash"], r_local["telemetry_hash"]);
    assert_ne!(r_remote["run_id"], r_local["run_id"]);

    // Telemetry: every 10th tick, each sample the very bytes the daemon published locally.
    let lc = DaemonClient::connect_to(
        &mimic_client::ipc::Target::new(&inst),
        Ports::TELEMETRY.with_events(),
        Duration::from_secs(5),
    )
    .unwrap();
    let lstream = lc.subscribe_telemetry(4096).unwrap();
    let rc = DaemonClient::connect_remote(&ep, &inst, Ports::TELEMETRY, Duration::from_secs(5))
        .expect("remote connection");
    let rstream = rc.subscribe_telemetry(1024).unwrap();
    assert_eq!(rstream.tick_step(), 10);
    let mut remote_samples = Vec::new();
    let mut local_samples = std::collections::HashMap::new();
    let until = Instant::now() + Duration::from_millis(600);
    while Instant::now() < until || remote_samples.len() < 20 {
        assert!(
            Instant::now() < until + Duration::from_secs(10),
            "too few remote samples"
        );
        while let Some(s) = lstream.try_recv().unwrap() {
            local_samples.insert(s.tick, s);
        }
        while let Some(s) = rstream.try_recv().unwrap() {
            remote_samples.push(s);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(50));
    while let Some(s) = lstream.try_recv().unwrap() {
        local_samples.insert(s.tick, s);
    }
    let mut matched = 0;
    for s in &remote_samples {
        assert_eq!(s.tick % 10, 0, "tick {} is not a multiple of 10", s.tick);
        if let Some(l) = local_samples.get(&s.tick) {
            assert_eq!(l, s, "remote sample of tick {} differs", s.tick);
            matched += 1;
        }
    }
    assert!(
        matched >= 10,
        "only {matched} remote samples seen locally too"
    );
    assert!(remote_samples.windows(2).all(|w| w[1].tick > w[0].tick));

    // watch and record remotely: the local commands' output, at the bridge's rate.
    let w = remote(&inst, &ep, &["--json", "watch", "--seconds", "0.5"]);
    assert_eq!(w.status.code(), Some(0), "{}", text(&w.stderr));
    let lines: Vec<serde_json::Value> = text(&w.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    assert!(lines.len() >= 2, "{}", text(&w.stdout));
    for l in &lines {
        assert_eq!(l["tick"].as_u64().unwrap() % 10, 0, "{l}");
    }
    let csv = dir.path().join("run.csv");
    let rec = json(&remote(
        &inst,
        &ep,
        &[
            "--json",
            "record",
            "-o",
            csv.to_str().unwrap(),
            "--seconds",
            "0.5",
        ],
    ));
    let body = std::fs::read_to_string(&csv).unwrap();
    let ticks: Vec<u64> = body
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(rec["rows"], ticks.len(), "{rec}");
    assert!(ticks.len() >= 10, "{rec}");
    let gaps = ticks.windows(2).filter(|w| w[1] != w[0] + 10).count();
    assert_eq!(rec["gaps"], gaps, "{rec}");
    assert!(ticks.iter().all(|t| t % 10 == 0));

    // The bridge dies mid-run (SIGKILL). Policy: the run, checked and started whole, goes on to
    // its end and the arm holds; the daemon keeps serving its local clients.
    let long = skill_file(dir.path(), "long", 3.0);
    json(&remote(
        &inst,
        &ep,
        &["--json", "push", long.to_str().unwrap()],
    ));
    let started = json(&remote(&inst, &ep, &["--json", "run", "long"]));
    let run_id = started["run_id"].as_u64().expect("run id");
    wait_executing(&lstream, run_id);
    b.kill();
    let mut lc = lc;
    let finished = lc
        .wait_finished(run_id, Duration::from_secs(30))
        .expect("the remotely started run finishes after the bridge died");
    assert_eq!(finished.ticks, 3000, "the whole run, not a part of it");
    // The daemon's state snapshot can lag the finished event by a few ticks.
    let settled = Instant::now() + Duration::from_secs(2);
    let status = loop {
        let status = lc_status(&inst);
        if matches!(status.state, "holding" | "idle") || Instant::now() >= settled {
            break status;
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    assert!(
        matches!(status.state, "holding" | "idle"),
        "state {} 2 s after the run finished",
        status.state
    );
    assert_eq!(status.pid, d.pid() as u32);
    let again = json(&local(&inst, &["--json", "run", "line", "--wait"]));
    assert_eq!(again["telemetry_hash"], r_local["telemetry_hash"]);

    // The remote side says so within the connect timeout, exit code 2.
    let t0 = Instant::now();
    let gone = remote(&inst, &ep, &["status"]);
    assert_eq!(gone.status.code(), Some(2), "{}", text(&gone.stderr));
    assert!(
        text(&gone.stderr).contains("no mimic-bridge answers"),
        "{}",
        text(&gone.stderr)
    );
    assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
}

fn lc_status(inst: &str) -> mimic_client::ipc::Status {
    DaemonClient::connect_to(
        &mimic_client::ipc::Target::new(inst),
        Ports::COMMANDS,
        Duration::from_secs(5),
    )
    .unwrap()
    .status()
    .unwrap()
}

#[test]
fn a_read_only_bridge_behind_a_router_refuses_what_moves_the_arm_and_its_estop_stops_a_run() {
    // Through a router, as robots on several hosts would be reached: the client names the
    // router, the bridge connects to it.
    let d = Daemon::spawn("realtime", "zenoh-ro");
    let inst = d.instance.clone();
    let router = Bridge::router();
    let b = Bridge::via(&router, &inst, &[]);
    let ep = router.endpoint.clone();
    let dir = tempfile::tempdir().unwrap();
    let long = skill_file(dir.path(), "long", 4.0);

    // Refused: push and run, exit 2, naming the flag; nothing reached the daemon.
    let push = remote(&inst, &ep, &["push", long.to_str().unwrap()]);
    assert_eq!(push.status.code(), Some(2), "{}", text(&push.stderr));
    let err = text(&push.stderr);
    assert!(
        err.contains("read-only") && err.contains("--allow-commands"),
        "{err}"
    );
    assert_eq!(
        json(&local(&inst, &["--json", "skills"]))["skills"],
        serde_json::json!([])
    );
    let mut c = d.client();
    let (skill, _) = lasa_skill("Line", "long", 0.06, 4.0);
    c.push(&skill).unwrap();
    let run = remote(&inst, &ep, &["run", "long"]);
    assert_eq!(run.status.code(), Some(2), "{}", text(&run.stderr));
    assert!(text(&run.stderr).contains("read-only"));
    let gripper = remote(&inst, &ep, &["gripper", "open"]);
    assert_eq!(gripper.status.code(), Some(2), "{}", text(&gripper.stderr));
    let st = json(&remote(&inst, &ep, &["--json", "status"]));
    assert_eq!(st["state"], "idle", "no motion was started: {st}");
    assert_eq!(st["run_id"], 0, "{st}");

    // A message that fails the schema's validation is answered as the daemon answers it.
    let mut rc = DaemonClient::connect_remote(&ep, &inst, Ports::NONE, Duration::from_secs(5))
        .expect("remote connection");
    let mut bad = CommandRequest::new(0, CommandKind::Status);
    bad.header.version = PROTOCOL_VERSION + 1;
    let remote_answer = rc.command_raw(bad).expect("an answer");
    let local_answer = c.command_raw(bad).expect("an answer");
    assert_eq!(remote_answer.accepted, 0);
    assert_eq!(remote_answer.reject_code(), RejectCode::VersionMismatch);
    assert_eq!(local_answer.reject_code(), RejectCode::VersionMismatch);

    // E-stop through the read-only bridge stops a run started locally.
    let stream = c.subscribe_telemetry(4096).unwrap();
    let ack = c.run(&RunRequest::new("long")).expect("local run");
    wait_executing(&stream, ack.run_id);
    let e = json(&remote(&inst, &ep, &["--json", "estop"]));
    assert_eq!(e["accepted"], true, "{e}");
    assert_eq!(e["stopped_motion"], true, "{e}");
    assert_eq!(e["run_id"], ack.run_id, "{e}");
    match c.wait_finished(ack.run_id, Duration::from_secs(30)) {
        Err(ClientError::RunEnded { kind, .. }) => assert_eq!(kind, "stopped"),
        other => panic!("the run was not stopped: {other:?}"),
    }
    let s = c.wait_idle(Duration::from_secs(10)).unwrap();
    assert!(matches!(s.state, "holding" | "idle"), "{}", s.state);
    // The stop command passes a read-only bridge too.
    let stop = remote(&inst, &ep, &["--json", "stop"]);
    assert_eq!(json(&stop)["accepted"], true);
    drop(b);
}

#[test]
fn no_bridge_at_the_endpoint_is_said_within_the_connect_timeout() {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let t0 = Instant::now();
    let out = remote("nobody", &ep, &["--json", "status"]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stdout));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains("no mimic-bridge answers"),
        "{v}"
    );
    assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
}
