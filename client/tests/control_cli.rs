//! The `mimic` binary's daemon commands without a daemon: help text and the exit code 2 promise.
//! (Also makes `cargo test` build the `mimic` binary the daemon integration tests drive.)

use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn help_lists_daemon_commands() {
    let out = Command::new(env!("CARGO_BIN_EXE_mimic"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for cmd in [
        "push", "run", "move", "gripper", "stop", "estop", "status", "skills", "forget", "watch",
        "record", "ik", "jitter",
    ] {
        assert!(text.contains(cmd), "--help lacks {cmd}:\n{text}");
    }
}

#[test]
fn status_without_daemon_exits_2_quickly_in_json() {
    let t0 = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_mimic"))
        .args([
            "--json",
            "--instance",
            &format!("nobody-{}", std::process::id()),
            "status",
        ])
        .output()
        .unwrap();
    assert!(t0.elapsed() < Duration::from_secs(1));
    assert_eq!(out.status.code(), Some(2));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(v["exit_code"], 2);
    assert!(v["error"]
        .as_str()
        .unwrap()
        .contains("no mimicd serves instance"));
}

#[test]
fn bad_via_syntax_is_a_usage_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_mimic"))
        .args(["--instance", "nobody", "run", "x", "--via", "0.5:1,2"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--via"));
}
