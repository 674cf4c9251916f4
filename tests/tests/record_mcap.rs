//! `mimic record -o run.mcap` against a real daemon: the file reads back with the `mcap` crate,
//! with Foxglove's schemas, one message per tick on every per-tick channel, the simulated time
//! as log time, the link frames consistent with the daemon's own TCP, the ProMP band where the
//! arm drew, and the daemon's events.

mod daemon_common;

use std::collections::BTreeMap;
use std::process::Stdio;
use std::time::Duration;

use daemon_common::*;
use mimic_client::ipc::RunRequest;
use mimic_mcap::channel::{TCP_FRAME, WORLD_FRAME};
use mimic_mcap::message::{FrameTransforms, JointStates, Log, PoseInFrame, SceneUpdate, Telemetry};
use mimic_mcap::Channel;
use mimic_shm_schema::ExecState;

/// Messages of one topic: (log time, JSON payload).
type Topic = Vec<(u64, Vec<u8>)>;

fn read_back(path: &std::path::Path) -> (mcap::Summary, BTreeMap<String, Topic>) {
    let bytes = std::fs::read(path).expect("reading the recording");
    let summary = mcap::Summary::read(&bytes)
        .expect("a valid summary")
        .expect("the recording has a summary");
    let mut topics: BTreeMap<String, Topic> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("every message reads");
        topics
            .entry(m.channel.topic.clone())
            .or_default()
            .push((m.log_time, m.data.to_vec()));
    }
    (summary, topics)
}

fn decode<T: serde::de::DeserializeOwned>(topic: &Topic) -> Vec<(u64, T)> {
    topic
        .iter()
        .map(|(t, d)| {
            (
                *t,
                serde_json::from_slice(d).expect("message matches its schema type"),
            )
        })
        .collect()
}

#[test]
fn a_run_recorded_to_mcap_reads_back_tick_for_tick_on_simulated_time() {
    let d = Daemon::spawn("realtime", "mcap");
    let dir = tempfile::tempdir().expect("tempdir");
    let (skill, promp) = lasa_skill("Angle", "angle", 0.12, 1.5);
    let skill_path = dir.path().join("angle.json");
    skill.save(&skill_path).expect("saving the skill");
    let mut client = d.client();
    client.push(&skill).expect("push");
    let before = client.status().expect("status");

    let out = dir.path().join("run.mcap");
    let recorder = mimic(&d.instance)
        .args(["--json", "record", "--seconds", "7", "--skill"])
        .arg(&skill_path)
        .arg("-o")
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning mimic record");
    std::thread::sleep(Duration::from_millis(600));
    let ack = client.run(&RunRequest::new("angle")).expect("run accepted");
    let result = client
        .wait_finished(ack.run_id, Duration::from_secs(30))
        .expect("the run finishes");
    let output = recorder.wait_with_output().expect("mimic record ends");
    assert!(
        output.status.success(),
        "mimic record failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    // The status is a snapshot the loop refreshes every few ticks: ask once it has moved on.
    std::thread::sleep(Duration::from_millis(100));
    let after = client.status().expect("status");
    let report: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("record prints JSON");

    let (summary, topics) = read_back(&out);
    // Every channel, with Foxglove's schema names, JSON schemas and JSON messages.
    assert_eq!(summary.channels.len(), Channel::ALL.len());
    for c in Channel::ALL {
        let ch = summary
            .channels
            .values()
            .find(|ch| ch.topic == c.topic())
            .unwrap_or_else(|| panic!("no channel {}", c.topic()));
        let schema = ch.schema.as_ref().expect("a schema");
        assert_eq!(schema.name, c.schema_name(), "{}", c.topic());
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(ch.message_encoding, "json");
    }
    for name in [
        "foxglove.FrameTransforms",
        "foxglove.JointStates",
        "foxglove.PoseInFrame",
        "foxglove.SceneUpdate",
        "foxglove.Log",
    ] {
        assert!(
            summary.schemas.values().any(|s| s.name == name),
            "schema {name} missing"
        );
    }

    // One message per tick: the ticks are consecutive and within the daemon's own tick count
    // before and after the recording.
    let telemetry: Vec<(u64, Telemetry)> = decode(&topics["/telemetry"]);
    let n = telemetry.len() as u64;
    assert!(n > 5000, "only {n} ticks in 7 s at 1 kHz");
    assert_eq!(report["ticks"], n);
    assert_eq!(report["gaps"], 0);
    let first = telemetry[0].1.tick;
    let last = telemetry[telemetry.len() - 1].1.tick;
    assert_eq!(
        last - first + 1,
        n,
        "every tick between the first and last is recorded"
    );
    assert!(
        first >= before.ticks && last <= after.ticks,
        "recorded ticks {first}..={last}, daemon ticks {} before and {} after",
        before.ticks,
        after.ticks
    );
    for c in Channel::PER_TICK {
        assert_eq!(topics[c.topic()].len() as u64, n, "{}", c.topic());
        assert_eq!(
            summary
                .stats
                .as_ref()
                .expect("statistics")
                .channel_message_counts[&summary
                .channels
                .values()
                .find(|ch| ch.topic == c.topic())
                .expect("channel")
                .id],
            n
        );
    }

    // Log times are the simulated time: the daemon starts at 0 and each tick steps 1 ms, so
    // tick k (from 0) ends at (k + 1) ms; the same on every per-tick channel.
    assert!(
        (before.sim_time - before.ticks as f64 * 1e-3).abs() < 2e-3,
        "status: {before:?}"
    );
    for (t, m) in &telemetry {
        assert_eq!(*t, m.timestamp.nanos());
        assert_eq!(
            *t,
            (m.tick + 1) * 1_000_000,
            "tick {}: log time {t} ns",
            m.tick
        );
    }
    for w in telemetry.windows(2) {
        let dt = w[1].0 as i64 - w[0].0 as i64;
        assert!(
            (dt - 1_000_000).abs() <= 1,
            "consecutive ticks {dt} ns apart"
        );
    }
    for c in Channel::PER_TICK {
        let times: Vec<u64> = topics[c.topic()].iter().map(|(t, _)| *t).collect();
        let tel: Vec<u64> = telemetry.iter().map(|(t, _)| *t).collect();
        assert_eq!(times, tel, "{} log times", c.topic());
    }

    // The run: as many executing ticks as the daemon counted for it.
    let executing: Vec<usize> = telemetry
        .iter()
        .enumerate()
        .filter(|(_, (_, m))| m.run_id == ack.run_id && m.state == ExecState::Executing.name())
        .map(|(k, _)| k)
        .collect();
    assert_eq!(
        executing.len() as u64,
        result.ticks,
        "executing ticks of run {}",
        ack.run_id
    );

    // Link frames from the project's forward kinematics agree with the daemon's own TCP.
    let tf: Vec<(u64, FrameTransforms)> = decode(&topics["/tf"]);
    let actual: Vec<(u64, PoseInFrame)> = decode(&topics["/tcp/actual"]);
    let mut worst = 0.0f64;
    for ((_, frames), (_, pose)) in tf.iter().zip(&actual) {
        assert_eq!(
            frames.transforms.len(),
            13,
            "link0..7, hand, fingers, tcp, tcp_target"
        );
        let tcp = frames
            .transforms
            .iter()
            .find(|f| f.child_frame_id == TCP_FRAME)
            .expect("a tcp frame");
        assert_eq!(tcp.parent_frame_id, WORLD_FRAME);
        let p = pose.pose.position;
        let e = ((tcp.translation.x - p.x).powi(2)
            + (tcp.translation.y - p.y).powi(2)
            + (tcp.translation.z - p.z).powi(2))
        .sqrt();
        worst = worst.max(e);
    }
    assert!(worst < 1e-6, "FK tcp frame vs the daemon's TCP: {worst} m");
    let joints: Vec<(u64, JointStates)> = decode(&topics["/joint_states"]);
    assert_eq!(joints[0].1.joints.len(), 7);
    assert_eq!(joints[0].1.joints[0].name, "joint1");

    // The band: the executed path lies along the drawn mean, inside the ±2σ ellipsoids.
    let scenes: Vec<(u64, SceneUpdate)> = decode(&topics["/promp"]);
    assert_eq!(scenes.len() as u64, n.div_ceil(1000));
    let entity = &scenes[0].1.entities[0];
    assert_eq!(entity.id, "angle");
    let mean = &entity.lines[0].points;
    let std = promp.std_trajectory(&[0.5]);
    let mid = &entity.spheres[entity.spheres.len() / 2];
    assert!((mid.size.x - 4.0 * std[(0, 0)]).abs() < 0.2 * std[(0, 0)] + 1e-9);
    for &k in &executing {
        let p = actual[k].1.pose.position;
        let near = mean
            .iter()
            .map(|q| ((q.x - p.x).powi(2) + (q.y - p.y).powi(2) + (q.z - p.z).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        assert!(
            near < 2e-3,
            "tick {k}: the TCP is {near} m from the drawn mean"
        );
    }

    // Events: accepted, started and finished of the run, at simulated times inside the run.
    let logs: Vec<(u64, Log)> = decode(&topics["/events"]);
    let of_run: Vec<&(u64, Log)> = logs
        .iter()
        .filter(|(_, l)| l.message.contains(&format!("run {} ", ack.run_id)))
        .collect();
    for kind in ["accepted", "started", "finished"] {
        assert!(
            of_run.iter().any(|(_, l)| l.message.starts_with(kind)),
            "no {kind} event in {logs:?}"
        );
    }
    let started = of_run
        .iter()
        .find(|(_, l)| l.message.starts_with("started"))
        .expect("started");
    // The run starts (its approach) at the first tick that carries its id.
    let first_of_run = telemetry
        .iter()
        .find(|(_, m)| m.run_id == ack.run_id)
        .expect("ticks of the run")
        .0;
    assert!(
        (started.0 as i64 - first_of_run as i64).abs() <= 2_000_000,
        "started logged at {} ns, the run's first tick at {first_of_run} ns",
        started.0
    );

    // The recording becomes a skill again (`mimic learn --format mcap`; a ProMP needs two
    // demonstrations, so the run is given twice), and a wrong topic is refused naming the file
    // and the topic.
    let learned = dir.path().join("relearned.json");
    let o = mimic(&d.instance)
        .args(["learn", "--format", "mcap"])
        .arg(&out)
        .arg(&out)
        .arg("-o")
        .arg(&learned)
        .output()
        .expect("mimic learn");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let relearned = mimic_promp::skill::SkillFile::load(&learned).expect("a skill file");
    assert!(
        relearned
            .provenance
            .inputs
            .iter()
            .any(|s| s.contains("run.mcap")),
        "{:?}",
        relearned.provenance.inputs
    );
    let o = mimic(&d.instance)
        .args(["learn", "--format", "mcap", "--topic", "/nope"])
        .arg(&out)
        .arg("-o")
        .arg(&learned)
        .output()
        .expect("mimic learn");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("run.mcap") && err.contains("\"/nope\"") && err.contains("/tcp/actual"),
        "{err}"
    );
}
