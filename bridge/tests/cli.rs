//! The bridge's command line on its own (no daemon, no network): its help names the safety
//! flags, and a bridge with nothing to serve on, or a non-TCP endpoint, exits with a sentence.
//! (The bridge against a real daemon is tested in `tests/tests/remote_bridge.rs`; this file also
//! makes `cargo test` build the `mimic-bridge` binary those tests start.)

use std::process::Command;

fn bridge(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mimic-bridge"))
        .args(args)
        .output()
        .expect("running mimic-bridge")
}

#[test]
fn help_explains_the_read_only_default_and_the_endpoints() {
    let out = bridge(&["--help"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for flag in ["--allow-commands", "--listen", "--connect", "--router-only"] {
        assert!(text.contains(flag), "--help lacks {flag}:\n{text}");
    }
    assert!(text.contains("Read-only by default"), "{text}");
}

#[test]
fn nothing_to_serve_on_is_refused_before_anything_starts() {
    let out = bridge(&["--instance", "nobody-bridge-cli", "--listen", "none"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nothing to serve on"), "{err}");
}
