//! The daemon under pressure from outside, with real processes: SIGSTOP/SIGCONT, forty
//! clients at once, a flood of slow requests, exhausted service limits. Through all of it the
//! daemon keeps serving and an e-stop gets through and stops the arm.

mod daemon_common;

use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Barrier, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use daemon_common::*;
use mimic_client::ipc::{ClientError, DaemonClient, RunRequest};
use mimic_shm_schema::{CommandKind, CommandRequest, CommandResponse, EventKind, RejectCode};

/// Each test here starts dozens of processes: one at a time on a 2-core machine.
static HEAVY: Mutex<()> = Mutex::new(());

fn heavy() -> MutexGuard<'static, ()> {
    HEAVY.lock().unwrap_or_else(|e| e.into_inner())
}

fn wait_event(c: &DaemonClient, kind: EventKind, run_id: u64) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        match c.try_event().unwrap_or_else(|e| panic!("events: {e}")) {
            Some(e) if e.event_kind() == Some(kind) && e.run_id == run_id => return,
            Some(_) => {}
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    panic!("no {kind:?} event of run {run_id}");
}

/// A slow straight-line move (30 s), running when this returns: something for an e-stop to stop.
fn start_long_move(c: &mut DaemonClient) -> u64 {
    // Tool pointing down (qw, qx, qy, qz = 0, 1, 0, 0): no telemetry needed for the orientation.
    let ack = c
        .move_to(&[0.5, 0.1, 0.2, 0.0, 1.0, 0.0, 0.0], 30.0)
        .expect("a long move");
    wait_event(c, EventKind::Started, ack.run_id);
    ack.run_id
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {:?} / {}", o.stdout, stderr(o)))
}

/// The run was abandoned by a stop (its end event says so), not finished.
fn assert_stopped(c: &mut DaemonClient, run_id: u64) {
    match c.wait_finished(run_id, Duration::from_secs(20)) {
        Err(ClientError::RunEnded { kind, .. }) => assert_eq!(kind, "stopped"),
        other => panic!("run {run_id} should have been stopped, got {other:?}"),
    }
}

fn spawn_quiet(mut c: Command) -> Child {
    c.stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning mimic")
}

#[test]
fn sigstop_and_sigcont_leave_the_daemon_serving() {
    let _g = heavy();
    let (skill, _) = lasa_skill("Angle", "angle", 0.08, 3.0);
    let mut d = Daemon::spawn("realtime", "sigstop");
    let mut c = d.client();
    c.push(&skill).unwrap();
    for cycle in 0..10 {
        // Every other cycle during a run.
        let run = (cycle % 2 == 1).then(|| {
            let a = c.run(&RunRequest::new("angle")).expect("run");
            wait_event(&c, EventKind::Started, a.run_id);
            a.run_id
        });
        d.signal(libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(300));
        d.signal(libc::SIGCONT);
        std::thread::sleep(Duration::from_millis(200));
        assert!(
            d.wait_exit(Duration::ZERO).is_none(),
            "cycle {cycle}: mimicd ended after SIGSTOP/SIGCONT:\n{}",
            d.log_text()
        );
        let out = mimic(&d.instance).arg("status").output().unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "cycle {cycle}: {}",
            stderr(&out)
        );
        if let Some(run_id) = run {
            let r = c
                .wait_finished(run_id, Duration::from_secs(60))
                .expect("a run paused by SIGSTOP finishes after SIGCONT");
            assert_eq!(r.ticks, 3000);
        }
    }
    // SIGTERM still ends it, cleanly.
    d.signal(libc::SIGTERM);
    let code = d
        .wait_exit(Duration::from_secs(15))
        .expect("mimicd exits on SIGTERM");
    assert_eq!(code.code(), Some(0), "{}", d.log_text());
    assert!(d.log_text().contains("mimicd stopped"), "{}", d.log_text());
}

#[test]
fn an_estop_gets_through_forty_concurrent_clients() {
    let _g = heavy();
    let d = Daemon::spawn("realtime", "crowd");
    let inst = d.instance.clone();
    let mut c = d.client();
    let dir = tempfile::tempdir().unwrap();
    let skill_file = dir.path().join("line.json");
    lasa_skill("Line", "line", 0.06, 1.5)
        .0
        .save(&skill_file)
        .unwrap();
    let run_id = start_long_move(&mut c);

    // Forty processes on the daemon's services at once: 14 watching telemetry, 22 holding a
    // commands client (statistics windows), 4 running `status` and `push` over and over.
    let mut watchers: Vec<Child> = (0..14)
        .map(|_| {
            spawn_quiet({
                let mut m = mimic(&inst);
                m.args(["watch", "--seconds", "12"]);
                m
            })
        })
        .collect();
    let mut holders: Vec<Child> = (0..22)
        .map(|_| {
            spawn_quiet({
                let mut m = mimic(&inst);
                m.args(["jitter", "--seconds", "10"]);
                m
            })
        })
        .collect();
    let stop = Arc::new(AtomicBool::new(false));
    let runs = Arc::new(AtomicUsize::new(0));
    let failures = Arc::new(Mutex::new(Vec::new()));
    let loops: Vec<_> = (0..4)
        .map(|i| {
            let (stop, runs, failures, inst) =
                (stop.clone(), runs.clone(), failures.clone(), inst.clone());
            let skill_file = skill_file.clone();
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let mut m = mimic(&inst);
                    if i % 2 == 0 {
                        m.arg("status");
                    } else {
                        m.arg("push").arg(&skill_file);
                    }
                    let out = m.output().unwrap();
                    if !out.status.success() {
                        failures.lock().unwrap().push(stderr(&out));
                    }
                    runs.fetch_add(1, Ordering::Relaxed);
                    std::thread::sleep(Duration::from_millis(20));
                }
            })
        })
        .collect();
    std::thread::sleep(Duration::from_secs(3));
    for (name, group) in [("watch", &mut watchers), ("jitter", &mut holders)] {
        for ch in group.iter_mut() {
            if let Some(code) = ch.try_wait().unwrap() {
                let mut err = String::new();
                use std::io::Read;
                ch.stderr.take().unwrap().read_to_string(&mut err).unwrap();
                panic!("a `mimic {name}` ended early ({code}) among 40 clients: {err}");
            }
        }
    }

    let t0 = Instant::now();
    let out = mimic(&inst).args(["--json", "estop"]).output().unwrap();
    let took = t0.elapsed();
    eprintln!(
        "mimic estop with 40 clients connected: {:.1} ms wall (process start to exit)",
        took.as_secs_f64() * 1e3
    );
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let v = json(&out);
    assert_eq!(v["state_before"], "linear", "{v}");
    assert_eq!(v["stopped_motion"], true, "{v}");
    assert_eq!(v["run_id"].as_u64(), Some(run_id), "{v}");
    // Generous: it must not hang behind the crowd (the figure goes to the benchmark).
    assert!(took < Duration::from_secs(5), "{took:?}");
    assert_stopped(&mut c, run_id);

    stop.store(true, Ordering::Relaxed);
    for l in loops {
        l.join().unwrap();
    }
    for ch in watchers.iter_mut().chain(holders.iter_mut()) {
        let status = ch.wait().unwrap();
        assert!(status.success(), "a watcher or jitter failed: {status}");
    }
    let failures = failures.lock().unwrap();
    assert!(
        failures.is_empty(),
        "{} of {} status/push runs failed: {:?}",
        failures.len(),
        runs.load(Ordering::Relaxed),
        &failures[..failures.len().min(3)]
    );
    assert!(runs.load(Ordering::Relaxed) >= 4);
}

#[test]
fn an_estop_overtakes_slow_requests_and_a_full_planner_refuses() {
    let _g = heavy();
    let d = Daemon::spawn("realtime", "slow");
    let inst = d.instance.clone();
    let mut c = d.client();
    // Slow planner work: a run of ten minutes, whose dry run replays all 600 000 ticks with the
    // loop's IK (seconds of work); IK queries sent after it wait behind it on the planner.
    let (skill, _) = lasa_skill("Angle", "long", 0.08, 600.0);
    c.push(&skill).expect("push");
    let ask = |inst: &str, req: CommandRequest| -> (Instant, CommandResponse) {
        let mut k = DaemonClient::connect(inst, Duration::from_secs(10)).unwrap();
        k.request_timeout = Duration::from_secs(120);
        let resp = k.command_raw(req).expect("an answer");
        (Instant::now(), resp)
    };
    let run = {
        let inst = inst.clone();
        let req = RunRequest::new("long").to_wire(0).expect("run request");
        std::thread::spawn(move || ask(&inst, req))
    };
    // The run request reaches the planner first (well under 200 ms), then six IK queries
    // towards a pose out of reach: some queue behind the dry run, the rest find the queue full.
    std::thread::sleep(Duration::from_millis(200));
    let go = Arc::new(Barrier::new(7));
    let queries: Vec<_> = (0..6)
        .map(|_| {
            let (go, inst) = (go.clone(), inst.clone());
            std::thread::spawn(move || {
                let mut r = CommandRequest::new(0, CommandKind::Ik);
                r.ik.pose = [3.0, 0.0, 0.3, 0.0, 1.0, 0.0, 0.0];
                r.ik.max_iters = u32::MAX;
                go.wait();
                ask(&inst, r)
            })
        })
        .collect();
    go.wait();
    std::thread::sleep(Duration::from_millis(20));
    // A status request and an e-stop, from this process (no process start-up time blurs the
    // order), while the planner is in the middle of the dry run.
    c.status().expect("status");
    let status_done = Instant::now();
    let estop = c.estop().expect("e-stop");
    let estop_done = Instant::now();
    let run = run.join().unwrap();
    let answers: Vec<(Instant, CommandResponse)> =
        queries.into_iter().map(|q| q.join().unwrap()).collect();

    // Neither waited for the planner: both were done before its first answer (the run's).
    let worked: Vec<&(Instant, CommandResponse)> = answers
        .iter()
        .filter(|(_, r)| r.reject_code() != RejectCode::Busy)
        .collect();
    let first_answer = worked
        .iter()
        .map(|(t, _)| *t)
        .chain([run.0])
        .min()
        .expect("answers");
    assert!(status_done < first_answer, "status waited for the planner");
    assert!(
        estop_done < first_answer,
        "the e-stop waited for the planner"
    );
    assert!(!estop.stopped_motion, "{estop:?}");
    // The e-stop came in while the run was being checked: it is not started.
    assert_eq!(run.1.accepted, 0);
    assert!(
        run.1
            .detail
            .to_string_lossy()
            .contains("arrived while the motion was being checked"),
        "{}",
        run.1.detail.to_string_lossy()
    );
    for (_, r) in &worked {
        assert_eq!(
            r.reject_code(),
            RejectCode::IkFailed,
            "{}",
            r.detail.to_string_lossy()
        );
        assert!(r.ik.iterations <= 10_000, "{}", r.ik.iterations);
    }
    // The planner takes a bounded number of jobs; the rest is refused at once, with the reason.
    let busy: Vec<String> = answers
        .iter()
        .filter(|(_, r)| r.reject_code() == RejectCode::Busy)
        .map(|(_, r)| r.detail.to_string_lossy())
        .collect();
    assert!(
        !busy.is_empty(),
        "six queries behind a dry run: none refused"
    );
    assert!(
        busy.iter().all(|b| b.contains("planner is busy")),
        "{busy:?}"
    );
}

#[test]
fn exhausted_service_limits_are_named_and_do_not_block_the_estop() {
    let _g = heavy();
    let mut cmd = Command::new(bin("mimicd"));
    cmd.args([
        "--max-telemetry-subscribers",
        "2",
        "--max-command-clients",
        "3",
    ]);
    let d = Daemon::launch(cmd, "fast", &unique_instance("limits"));
    let inst = d.instance.clone();

    // The daemon holds one telemetry subscription of its own; one watcher takes the other.
    let mut watcher = spawn_quiet({
        let mut m = mimic(&inst);
        m.args(["watch", "--seconds", "30"]);
        m
    });
    let mut holders: Vec<Child> = (0..3)
        .map(|_| {
            spawn_quiet({
                let mut m = mimic(&inst);
                m.args(["jitter", "--seconds", "30"]);
                m
            })
        })
        .collect();
    std::thread::sleep(Duration::from_secs(2));

    let out = mimic(&inst)
        .args(["watch", "--seconds", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("all 2 telemetry-subscriber slots"), "{err}");
    assert!(err.contains("--max-telemetry-subscribers"), "{err}");

    let out = mimic(&inst).arg("status").output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("all 3 command-client slots"), "{err}");
    assert!(err.contains("--max-command-clients"), "{err}");

    // The e-stop needs no slot.
    let out = mimic(&inst).arg("estop").output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));

    watcher.kill().unwrap();
    let _ = watcher.wait();
    for h in holders.iter_mut() {
        h.kill().unwrap();
        let _ = h.wait();
    }
}
