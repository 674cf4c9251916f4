//! The CLI against a real mimicd: `mimic forget` removes a stored skill (and frees its slot in a
//! full store) unless a run uses it, and output into a closed pipe ends `mimic` quietly.

mod daemon_common;

use std::os::unix::process::ExitStatusExt;
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

use daemon_common::*;
use mimic_client::ipc::ClientError;
use mimic_shm_schema::{RejectCode, MAX_LISTED_SKILLS};

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn run(d: &Daemon, args: &[&str]) -> Output {
    mimic(&d.instance)
        .args(args)
        .output()
        .expect("running mimic")
}

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not one JSON object ({e}): {}", text(&out.stdout)))
}

#[test]
fn forget_removes_a_skill_and_frees_a_slot_in_a_full_store() {
    let d = Daemon::spawn("fast", "forget");
    let (skill, _) = lasa_skill("Line", "line", 0.06, 1.5);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("line.json");
    std::fs::write(&file, serde_json::to_string(&skill).unwrap()).unwrap();
    let push = mimic(&d.instance).arg("push").arg(&file).output().unwrap();
    assert_eq!(push.status.code(), Some(0), "{}", text(&push.stderr));

    let out = run(&d, &["forget", "line"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("forgot line"),
        "{}",
        text(&out.stdout)
    );
    let listed = json(&run(&d, &["--json", "skills"]));
    assert_eq!(listed["skills"], serde_json::json!([]), "{listed}");
    let status = run(&d, &["status"]);
    assert!(
        text(&status.stdout).contains("skills     (none)"),
        "{}",
        text(&status.stdout)
    );
    let out = run(&d, &["run", "line", "--wait", "--timeout", "30"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stderr));
    let err = text(&out.stderr);
    assert!(
        err.contains("unknown_skill") && err.contains("no skill named \"line\" is stored"),
        "{err}"
    );
    // Forgetting what is not stored: refused with the sentence, exit code 3.
    let out = run(&d, &["--json", "forget", "line"]);
    assert_eq!(out.status.code(), Some(3));
    let v = json(&out);
    assert!(
        v["error"]
            .as_str()
            .unwrap()
            .contains("no skill named \"line\" is stored"),
        "{v}"
    );

    // A full store: the 65th name is refused until one is forgotten.
    let mut c = d.client();
    for i in 0..MAX_LISTED_SKILLS {
        let mut s = skill.clone();
        s.name = format!("s{i:02}");
        let ack = c.push(&s).expect("room in the store");
        assert_eq!(ack.n_skills as usize, i + 1);
    }
    let mut extra = skill.clone();
    extra.name = "extra".into();
    match c.push(&extra) {
        Err(ClientError::Rejected { code, detail }) => {
            assert_eq!(code, RejectCode::StoreFull, "{detail}");
            assert!(detail.contains("mimic forget"), "{detail}");
        }
        other => panic!("a 65th skill: expected StoreFull, got {other:?}"),
    }
    let v = json(&run(&d, &["--json", "forget", "s17"]));
    assert_eq!(v["accepted"], true, "{v}");
    assert_eq!(v["skill"], "s17");
    assert_eq!(v["skills_stored"], MAX_LISTED_SKILLS - 1, "{v}");
    assert!(
        !v["skills"].as_array().unwrap().contains(&"s17".into()),
        "{v}"
    );
    let ack = c.push(&extra).expect("the forgotten skill's slot is free");
    assert_eq!(ack.accepted, 1);
    assert_eq!(ack.n_skills as usize, MAX_LISTED_SKILLS);
    let names = c.skills().unwrap();
    assert!(names.contains(&"extra".to_string()) && !names.contains(&"s17".to_string()));
}

#[test]
fn a_skill_is_not_forgotten_while_it_runs() {
    let d = Daemon::spawn("realtime", "forgetrun");
    let mut c = d.client();
    let (skill, _) = lasa_skill("Line", "line", 0.06, 1.5);
    c.push(&skill).expect("a valid skill");
    let out = run(&d, &["run", "line", "--duration", "20"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let out = run(&d, &["forget", "line"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stdout));
    let err = text(&out.stderr);
    assert!(
        err.contains("busy") && err.contains("skill \"line\" is running"),
        "{err}"
    );
    assert_eq!(c.skills().unwrap(), vec!["line".to_string()]);
    // Once the run is stopped, the skill can go.
    let out = run(&d, &["stop"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let out = run(&d, &["forget", "line"]);
        if out.status.code() == Some(0) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "still refused after the stop: {}",
            text(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(c.skills().unwrap().is_empty());
}

#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    let d = Daemon::spawn("fast", "pipe");
    for args in [&["status"][..], &["--json", "status"], &["skills"]] {
        let mut child = mimic(&d.instance)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawning mimic");
        // The reader goes away before mimic has written anything (like `| head -c0`).
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = text(&out.stderr);
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{args:?}: {err}"
        );
        assert_eq!(
            out.status.signal(),
            Some(libc::SIGPIPE),
            "{args:?}: {:?} {err}",
            out.status
        );
    }
}
