//! A pushed skill is held to the skill file's own rules (format version, name, placement mode)
//! and the motion duration limits, by `mimic push` before sending and by mimicd on receipt: each
//! broken skill is refused with a code and a sentence naming the field, the daemon keeps serving,
//! and the store keeps what it held.

mod daemon_common;

use std::process::Output;
use std::time::{Duration, Instant};

use daemon_common::*;
use mimic_client::ipc::{skill_to_message, DaemonClient};
use mimic_promp::skill::SkillFile;
use mimic_shm_schema::{EventKind, RejectCode, SkillMessage};

/// A skill sent with the raw client API, a change to its message, and the refusal expected.
type RawCase = (
    SkillFile,
    Box<dyn Fn(&mut SkillMessage)>,
    RejectCode,
    String,
);

/// Names `mimic learn` refuses (`mimic_promp::skill::check_name`).
const BAD_NAMES: [&str; 4] = ["../x", "/etc/passwd", "a b", "grüße"];

/// Events the client has buffered within `wait`.
fn drain_events(c: &DaemonClient, wait: Duration) -> Vec<mimic_shm_schema::EventMsg> {
    let end = Instant::now() + wait;
    let mut seen = Vec::new();
    while Instant::now() < end {
        while let Some(ev) = c.try_event().expect("event receive") {
            seen.push(ev);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    seen
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// `mimic --json push FILE [--name NAME]`.
fn cli_push(d: &Daemon, path: &std::path::Path, name: Option<&str>) -> Output {
    let mut cmd = mimic(&d.instance);
    cmd.args(["--json", "push"]).arg(path);
    if let Some(n) = name {
        cmd.args(["--name", n]);
    }
    cmd.output().expect("running mimic push")
}

#[test]
fn broken_skills_are_refused_by_the_cli_and_by_the_daemon_and_the_store_keeps_its_skills() {
    let d = Daemon::spawn("fast", "rules");
    let mut c = d.client();
    let (skill, _) = lasa_skill("Line", "line", 0.06, 1.5);
    assert_eq!(c.push(&skill).expect("a valid skill").accepted, 1);
    let stored_event = drain_events(&c, Duration::from_millis(200));
    assert!(stored_event
        .iter()
        .any(|e| e.event_kind() == Some(EventKind::SkillStored)));

    // --- `mimic push`: each refused before anything is sent (exit code 3, the field named). ---
    let dir = tempfile::tempdir().unwrap();
    let write = |file: &str, s: &SkillFile| {
        let p = dir.path().join(file);
        std::fs::write(&p, serde_json::to_string(s).unwrap()).unwrap();
        p
    };
    let mut cases: Vec<(std::path::PathBuf, Option<&str>, &str)> = Vec::new();
    let mut v99 = skill.clone();
    v99.format_version = 99;
    cases.push((
        write("v99.json", &v99),
        None,
        "format_version: 99, this program reads version 3",
    ));
    for (i, bad) in BAD_NAMES.iter().enumerate() {
        let mut named = skill.clone();
        named.name = bad.to_string();
        cases.push((write(&format!("name{i}.json"), &named), None, "name: "));
    }
    let good = write("good.json", &skill);
    cases.push((good.clone(), Some("../x"), "name: \"../x\""));
    let mut long = skill.clone();
    long.duration_s = 1e9;
    cases.push((
        write("long.json", &long),
        None,
        "duration_s = 1000000000 s is out of range: a motion takes 0.05 s to 3600 s",
    ));
    for (path, name, want) in &cases {
        let out = cli_push(&d, path, *name);
        assert_eq!(
            out.status.code(),
            Some(3),
            "{} {name:?}: stdout {} stderr {}",
            path.display(),
            text(&out.stdout),
            text(&out.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_slice(&out.stdout).expect("one JSON error object");
        let err = v["error"].as_str().unwrap_or_default();
        assert!(
            err.contains(want),
            "{}: expected {want:?} in {err}",
            path.display()
        );
    }
    // A placement mode the format does not define: not a skill file (exit code 1).
    let bogus = dir.path().join("bogus.json");
    let mut json: serde_json::Value = serde_json::to_value(&skill).unwrap();
    json["placement"]["mode"] = "bogus".into();
    std::fs::write(&bogus, json.to_string()).unwrap();
    let out = cli_push(&d, &bogus, None);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stdout));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let err = v["error"].as_str().unwrap_or_default();
    assert!(
        err.contains("not a skill file") && err.contains("bogus"),
        "{err}"
    );
    // The daemon received none of them: it publishes a `Rejected` event for every skill
    // message it refuses, and a `SkillStored` one for every skill it stores.
    let events = drain_events(&c, Duration::from_millis(300));
    assert!(
        events.is_empty(),
        "the CLI sent refused skills: {:?}",
        events
            .iter()
            .map(|e| (e.event_kind(), e.detail.to_string_lossy()))
            .collect::<Vec<_>>()
    );

    // --- The raw client API (no client-side check): the daemon refuses each. ---
    let raw = |c: &mut DaemonClient, s: &SkillFile, patch: &dyn Fn(&mut SkillMessage)| {
        c.push_raw(|m| {
            let seq = m.header.seq;
            skill_to_message(s, seq, m).expect("the skill fits the wire format");
            patch(m);
        })
        .expect("the daemon answers")
    };
    let mut raw_cases: Vec<RawCase> = vec![
        (
            v99.clone(),
            Box::new(|_| {}),
            RejectCode::VersionMismatch,
            "format_version: 99, this program reads version 3".into(),
        ),
        (
            skill.clone(),
            Box::new(|m| m.placement_mode = 99),
            RejectCode::OutOfRange,
            "placement.mode: code 99 is unknown (0 none, 1 draw, 2 place)".into(),
        ),
        (
            long.clone(),
            Box::new(|_| {}),
            RejectCode::OutOfRange,
            "duration_s = 1000000000 s is out of range: a motion takes 0.05 s to 3600 s".into(),
        ),
    ];
    for bad in BAD_NAMES {
        let mut named = skill.clone();
        named.name = bad.to_string();
        raw_cases.push((
            named,
            Box::new(|_| {}),
            RejectCode::BadName,
            format!("name: {bad:?}"),
        ));
    }
    for (s, patch, code, want) in &raw_cases {
        let ack = raw(&mut c, s, patch.as_ref());
        let detail = ack.detail.to_string_lossy();
        assert_eq!(ack.accepted, 0, "stored {:?} ({want}): {detail}", s.name);
        assert_eq!(ack.reject_code(), *code, "{detail}");
        assert!(
            detail.contains(want.as_str()),
            "expected {want:?} in {detail}"
        );
        assert_eq!(ack.n_skills, 1, "{detail}");
    }
    let events = drain_events(&c, Duration::from_millis(300));
    let rejected = events
        .iter()
        .filter(|e| e.event_kind() == Some(EventKind::Rejected))
        .count();
    assert_eq!(
        rejected,
        raw_cases.len(),
        "one Rejected event per refused push"
    );

    // Nothing stored was lost or replaced, and the daemon still serves pushes and runs.
    assert_eq!(c.skills().unwrap(), vec!["line".to_string()]);
    let out = cli_push(&d, &good, Some("line2"));
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(
        c.skills().unwrap(),
        vec!["line".to_string(), "line2".to_string()]
    );
    let out = mimic(&d.instance)
        .args(["--json", "run", "line", "--wait", "--timeout", "60"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["skill"], "line");
}
