//! Bad input never crashes mimicd: each broken skill or request is rejected with its reason
//! (machine-readable code + sentence), and the daemon then serves a valid push and run. A skill
//! that does not fit the wire format is refused by the client without sending anything.

mod daemon_common;

use std::process::Command;
use std::time::Duration;

use daemon_common::*;
use mimic_client::ipc::{skill_to_message, ClientError, RunRequest};
use mimic_shm_schema::{
    packed_index, CommandKind, CommandRequest, EventKind, EventMsg, Name, RejectCode, ViaPointMsg,
    MAX_BASIS, MAX_DIMS,
};

#[test]
fn broken_skills_and_requests_are_rejected_with_reasons() {
    let d = Daemon::spawn("fast", "bad");
    let mut c = d.client();
    let (skill, _) = lasa_skill("Line", "line", 0.06, 1.5);

    let push_broken = |c: &mut mimic_client::ipc::DaemonClient,
                       f: &dyn Fn(&mut mimic_shm_schema::SkillMessage)| {
        c.push_raw(|m| {
            let seq = m.header.seq;
            skill_to_message(&skill, seq, m).expect("valid skill fits");
            f(m);
        })
        .expect("the daemon answers")
    };

    let ack = push_broken(&mut c, &|m| m.mu_w[5] = f64::NAN);
    assert_eq!(ack.accepted, 0);
    assert_eq!(ack.reject_code(), RejectCode::NotFinite);
    assert!(
        ack.detail.to_string_lossy().contains("mu_w[5]"),
        "{}",
        ack.detail.to_string_lossy()
    );

    let ack = push_broken(&mut c, &|m| {
        let k = m.n_weights();
        m.sigma_w_packed[packed_index(k, 0, 1)] = 1.0; // |Σ01| ≫ sqrt(Σ00 Σ11): indefinite
    });
    assert_eq!(
        ack.reject_code(),
        RejectCode::NotPsd,
        "{}",
        ack.detail.to_string_lossy()
    );
    assert!(ack
        .detail
        .to_string_lossy()
        .contains("positive semi-definite"));

    let ack = push_broken(&mut c, &|m| m.dims = 9);
    assert_eq!(ack.reject_code(), RejectCode::Capacity);
    assert!(
        ack.detail.to_string_lossy().contains("dims = 9"),
        "{}",
        ack.detail.to_string_lossy()
    );

    let ack = push_broken(&mut c, &|m| m.n_basis = 0);
    assert_eq!(ack.reject_code(), RejectCode::Capacity);
    assert!(ack.detail.to_string_lossy().contains("basis.n"));

    // ~800 KB of pseudo-random bytes in place of a skill.
    let ack = c
        .push_raw(|m| {
            // SAFETY: viewing the plain-data message as bytes.
            let bytes = unsafe {
                std::slice::from_raw_parts_mut(
                    m as *mut _ as *mut u8,
                    std::mem::size_of::<mimic_shm_schema::SkillMessage>(),
                )
            };
            let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
            for b in bytes.iter_mut() {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                *b = x as u8;
            }
        })
        .expect("the daemon answers garbage");
    assert_eq!(ack.accepted, 0);
    assert_eq!(ack.reject_code(), RejectCode::VersionMismatch);

    // Client-side validation of the run request is bypassed: the daemon checks again.
    let mut req = CommandRequest::new(0, CommandKind::Run);
    req.run.skill = Name::new("line").unwrap();
    req.run.n_via = 1;
    req.run.via[0] = ViaPointMsg::position(1.5, [0.5, 0.0, 0.01], 1e-4);
    let r = c.command_raw(req).expect("the daemon answers");
    assert_eq!(r.accepted, 0);
    assert_eq!(r.reject_code(), RejectCode::OutOfRange);
    assert!(
        r.detail.to_string_lossy().contains("phase"),
        "{}",
        r.detail.to_string_lossy()
    );

    let mut req = CommandRequest::new(0, CommandKind::Run);
    req.kind = 4242;
    assert_eq!(
        c.command_raw(req).unwrap().reject_code(),
        RejectCode::UnknownCommand
    );

    match c.run(&RunRequest::new("no-such-skill")) {
        Err(ClientError::Rejected { code, detail }) => {
            assert_eq!(code, RejectCode::UnknownSkill);
            assert!(detail.contains("no-such-skill"), "{detail}");
        }
        other => panic!("unknown skill: expected a rejection, got {other:?}"),
    }

    // The CLI on a 2 MB garbage file: a clear error, exit 1, nothing sent.
    let dir = tempfile::tempdir().unwrap();
    let garbage = dir.path().join("garbage.json");
    std::fs::write(
        &garbage,
        (0..2_000_000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let out = Command::new(bin("mimic"))
        .args(["--instance", &d.instance, "push"])
        .arg(&garbage)
        .output()
        .expect("running mimic push");
    assert_eq!(
        out.status.code(),
        Some(1),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a skill file"), "{err}");

    // The CLI on a well-formed file with 9 dims: rejected, exit 3, with the reason.
    let mut nine = skill.clone();
    nine.dims = (0..9).map(|i| format!("d{i}")).collect();
    let nine_path = dir.path().join("nine.json");
    std::fs::write(&nine_path, serde_json::to_string(&nine).unwrap()).unwrap();
    let out = Command::new(bin("mimic"))
        .args(["--instance", &d.instance, "--json", "push"])
        .arg(&nine_path)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("--json error object");
    assert!(v["error"].as_str().unwrap().contains("dims"), "{v}");

    // After all that, the daemon still works.
    let good = dir.path().join("line.json");
    std::fs::write(&good, serde_json::to_string(&skill).unwrap()).unwrap();
    let out = Command::new(bin("mimic"))
        .args(["--instance", &d.instance, "--json", "push"])
        .arg(&good)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["accepted"], true);
    let out = Command::new(bin("mimic"))
        .args([
            "--instance",
            &d.instance,
            "--json",
            "run",
            "line",
            "--wait",
            "--timeout",
            "60",
        ])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "skill",
        "ticks",
        "duration_s",
        "tracking_rms_m",
        "tracking_max_m",
        "orientation_rms_rad",
        "overruns",
        "final_tcp",
        "telemetry_hash",
    ] {
        assert!(v.get(key).is_some(), "run --wait output lacks {key}: {v}");
    }
    assert_eq!(v["skill"], "line");
    assert!(v["tracking_rms_m"].as_f64().unwrap() <= 1e-3);
    let skills = c.skills().unwrap();
    assert_eq!(
        skills,
        vec!["line".to_string()],
        "only the valid skill is stored"
    );
    let _ = Duration::ZERO;
}

/// Drains the client's event buffer until `done(events so far)` holds (or 5 s pass) and returns
/// every event seen, in order.
fn events_until(
    c: &mimic_client::ipc::DaemonClient,
    done: impl Fn(&[EventMsg]) -> bool,
) -> Vec<EventMsg> {
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    let mut seen = Vec::new();
    loop {
        while let Some(ev) = c.try_event().expect("event receive") {
            seen.push(ev);
        }
        if done(&seen) || std::time::Instant::now() >= deadline {
            return seen;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn a_skill_that_does_not_fit_the_wire_format_is_not_sent() {
    let d = Daemon::spawn("fast", "nosend");
    let mut c = d.client();
    let (skill, _) = lasa_skill("Line", "line", 0.06, 1.5);

    let first = c.push(&skill).expect("a valid skill is accepted");
    assert_eq!(first.accepted, 1);
    assert_eq!(first.n_skills, 1);

    // Each one fails the client's capacity/shape checks, which run before anything is sent.
    let mut too_many_dims = skill.clone();
    too_many_dims.dims = (0..=MAX_DIMS).map(|i| format!("d{i}")).collect();
    let mut too_many_basis = skill.clone();
    too_many_basis.basis.n = MAX_BASIS + 1;
    let mut ragged_sigma_w = skill.clone();
    ragged_sigma_w.sigma_w[1].pop();
    let n_dims = MAX_DIMS + 1;
    let n_basis = MAX_BASIS + 1;
    let cases = [
        (
            &too_many_dims,
            RejectCode::Capacity,
            format!("dims = {n_dims} is outside 1..={MAX_DIMS}"),
        ),
        (
            &too_many_basis,
            RejectCode::Capacity,
            format!("basis.n = {n_basis} is outside 1..={MAX_BASIS}"),
        ),
        (
            &ragged_sigma_w,
            RejectCode::Inconsistent,
            "sigma_w must be".to_string(),
        ),
    ];
    for (bad, want_code, want_detail) in cases {
        match c.push(bad) {
            Err(ClientError::Rejected { code, detail }) => {
                assert_eq!(code, want_code, "{detail}");
                assert!(detail.contains(&want_detail), "{detail}");
            }
            other => panic!("expected a local rejection ({want_detail}), got {other:?}"),
        }
    }

    // The same client still pushes, and the daemon sees this request right after the first:
    // the failed pushes used no sequence number (the ack echoes the request's).
    let second = c
        .push(&skill)
        .expect("a valid push after the local failures");
    assert_eq!(second.accepted, 1);
    assert_eq!(second.replaced, 1);
    assert_eq!(second.n_skills, 1);
    assert_eq!(second.header.seq, first.header.seq + 1);

    // The daemon publishes a `Rejected` event for every skill message it refuses (its only
    // record of refused pushes; the status has no such counter). Events arrive in order, so
    // none between the two `SkillStored` events means it received none of the failed pushes.
    let stored = |e: &EventMsg| e.event_kind() == Some(EventKind::SkillStored);
    let events = events_until(&c, |seen| seen.iter().filter(|e| stored(e)).count() >= 2);
    let kinds: Vec<_> = events.iter().map(|e| e.event_kind()).collect();
    assert_eq!(
        kinds,
        vec![Some(EventKind::SkillStored), Some(EventKind::SkillStored)],
        "events: {:?}",
        events
            .iter()
            .map(|e| e.detail.to_string_lossy())
            .collect::<Vec<_>>()
    );
    assert_eq!(c.skills().unwrap(), vec!["line".to_string()]);

    // Control: the message the failed pushes used to send (header, zeroed body) is rejected by
    // the daemon and does show up as a `Rejected` event.
    let ack = c.push_raw(|_| {}).expect("the daemon answers");
    assert_eq!(ack.accepted, 0);
    let events = events_until(&c, |seen| !seen.is_empty());
    let rejected = events
        .first()
        .expect("a Rejected event for the zeroed message");
    assert_eq!(rejected.event_kind(), Some(EventKind::Rejected));
    assert_eq!(RejectCode::from_u32(rejected.code), ack.reject_code());
}
