//! Values of the daemon commands' flags are checked before anything is sent: a speed or
//! duration of 0 (or negative, or NaN) is refused rather than read as the default, values that
//! begin with '-' reach their parser, and a via point's phase outside [0, 1] is refused with a
//! sentence. None of this needs a daemon: every refusal here comes before connecting.

use std::process::{Command, Output};

/// `mimic --instance <none> ARGS`: no daemon serves the instance.
fn mimic(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mimic"))
        .args(["--instance", &format!("nobody-{}", std::process::id())])
        .args(args)
        .output()
        .expect("running mimic")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn zero_negative_and_nan_speeds_and_durations_are_usage_errors() {
    let cases: [(&[&str], &str); 9] = [
        (
            &["run", "angle", "--speed", "0"],
            "speed 0 must be a finite factor > 0",
        ),
        (
            &["run", "angle", "--speed", "-1"],
            "speed -1 must be a finite factor > 0",
        ),
        (
            &["run", "angle", "--speed", "NaN"],
            "speed NaN must be a finite factor > 0",
        ),
        (
            &["run", "angle", "--speed", "inf"],
            "speed inf must be a finite factor > 0",
        ),
        (
            &["run", "angle", "--duration", "0"],
            "duration = 0 s is out of range: a motion takes 0.05 s to 3600 s",
        ),
        (
            &["run", "angle", "--duration", "-2"],
            "duration = -2 s is out of range: a motion takes 0.05 s to 3600 s",
        ),
        (
            &["run", "angle", "--duration", "nan"],
            "duration = NaN s is out of range",
        ),
        (
            &["run", "angle", "--duration", "1e9"],
            "duration = 1000000000 s is out of range",
        ),
        (
            &["move", "--pose", "0.5,0,0.3", "--duration", "0"],
            "duration = 0 s is out of range: a motion takes 0.05 s to 3600 s",
        ),
    ];
    for (args, want) in cases {
        let out = mimic(args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: expected {want:?} in:\n{err}");
    }
}

#[test]
fn valid_speeds_and_durations_pass_the_parser() {
    // They get as far as connecting: the only complaint is that no daemon serves the instance.
    for args in [
        &["run", "angle", "--speed", "0.5"][..],
        &["run", "angle", "--duration", "0.05"],
        &["run", "angle", "--duration", "3600"],
        &["move", "--pose", "0.5,0,0.3", "--duration", "2"],
    ] {
        let out = mimic(args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("no mimicd serves instance"), "{args:?}: {err}");
    }
}

#[test]
fn a_negative_phase_is_parsed_then_refused_with_a_sentence() {
    let out = mimic(&["run", "angle", "--via", "-0.1:0.5,0,0.01"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(
            "--via \"-0.1:0.5,0,0.01\": phase = -0.1 is out of range: a phase in [0, 1] \
             (0 the start of the skill, 1 its end)"
        ),
        "{err}"
    );
    let out = mimic(&["run", "angle", "--via", "1.5:0.5,0,0.01"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("phase = 1.5 is out of range"), "{err}");
}

#[test]
fn negative_coordinates_reach_the_parser() {
    // A goal and a via point whose first number is negative are values, not flags: they parse,
    // and the command gets as far as connecting.
    let out = mimic(&[
        "run",
        "angle",
        "--goal",
        "-0.1,0.2,0.05",
        "--via",
        "0.5:-0.3,-0.1,0.02:0.001",
        "--offset",
        "-0.01,0,0",
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("no mimicd serves instance"), "{err}");
}

#[test]
fn watch_and_record_refuse_a_zero_negative_or_nan_length_before_connecting() {
    for s in ["0", "-1", "NaN", "inf"] {
        let out = mimic(&["watch", "--seconds", s]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "--seconds {s}: {err}");
        assert!(
            err.contains("--seconds must be a positive number"),
            "--seconds {s}: {err}"
        );
        let out = mimic(&["record", "-o", "never-written.csv", "--seconds", s]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "--seconds {s}: {err}");
        assert!(
            err.contains("--seconds must be a positive number"),
            "--seconds {s}: {err}"
        );
    }
}
