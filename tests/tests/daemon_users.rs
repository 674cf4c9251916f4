//! Who may command the robot, with real Unix users: the daemon's owner, the members of the
//! group it was started for (`mimicd --group`), nobody else. Each user has a domain of their
//! own, so another user can run a daemon beside ours.
//!
//! Needs root (to create the test users and run processes as them); otherwise each test says
//! why it is skipped.

mod daemon_common;

use std::os::unix::process::CommandExt;
use std::process::{Command, Output};

use daemon_common::*;
use mimic_shm_schema::domain::Domain;

/// The test users' group, shared by the daemon's owner and a member.
const CREW: &str = "mimic-test-crew";

/// A user (uid, gid) for the tests, created on first use: in `group` (as its primary group),
/// or in a group of its own. `None` (with the reason printed) when users cannot be made here.
fn test_user(name: &str, group: Option<&str>) -> Option<(u32, u32)> {
    // SAFETY: geteuid cannot fail.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: creating test users needs root");
        return None;
    }
    // Both tests want the same users: create them one at a time.
    static CREATING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one_at_a_time = CREATING.lock().unwrap_or_else(|e| e.into_inner());
    let id = |flag: &str| -> Option<u32> {
        let out = Command::new("id").args([flag, name]).output().ok()?;
        String::from_utf8_lossy(&out.stdout).trim().parse().ok()
    };
    if id("-u").is_none() {
        if let Some(g) = group {
            let exists = Command::new("getent")
                .args(["group", g])
                .output()
                .is_ok_and(|o| o.status.success());
            if !exists {
                let ok = Command::new("groupadd")
                    .args(["-r", g])
                    .status()
                    .is_ok_and(|s| s.success());
                if !ok {
                    eprintln!("skipped: groupadd {g} failed");
                    return None;
                }
            }
        }
        let mut add = Command::new("useradd");
        add.args(["-r", "-M", "-s", "/usr/sbin/nologin"]);
        match group {
            Some(g) => add.args(["-N", "-g", g]),
            None => add.arg("-U"),
        };
        if !add.arg(name).status().is_ok_and(|s| s.success()) {
            eprintln!("skipped: useradd {name} failed (or is not installed)");
            return None;
        }
    }
    Some((id("-u")?, id("-g")?))
}

/// `cmd` run as `user`, with an environment of its own (its own domain: no inherited
/// runtime folder or domain root).
fn as_user(mut cmd: Command, user: (u32, u32)) -> Command {
    cmd.uid(user.0)
        .gid(user.1)
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("MIMIC_IPC_ROOT")
        .env_remove("MIMIC_GROUP")
        .env("HOME", "/");
    cmd
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn pid_of(o: &Output) -> u64 {
    let v: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", stderr(o)));
    v["pid"].as_u64().expect("status has the daemon's pid")
}

#[test]
fn another_user_is_refused_with_permission_denied_and_may_run_a_daemon_of_their_own() {
    let Some(other) = test_user("mimic-test-other", None) else {
        return;
    };
    let instance = unique_instance("owner");
    let ours = Daemon::spawn_on("fast", &instance);

    // Aimed at our daemon (our domain), the other user is refused and told why.
    for cmd in ["status", "estop"] {
        let out = as_user(mimic(&instance), other)
            .env("MIMIC_IPC_ROOT", Domain::for_user().root())
            .arg(cmd)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{cmd}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("permission denied"),
            "{cmd}: {}",
            stderr(&out)
        );
    }

    // In their own domain no daemon serves the instance, and they may start one there, under
    // the same instance name, beside ours.
    let out = as_user(mimic(&instance), other)
        .arg("status")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("no mimicd serves instance"),
        "{}",
        stderr(&out)
    );
    let mut theirs = Daemon::launch(
        as_user(Command::new(bin("mimicd")), other),
        "fast",
        &instance,
    );
    let out = as_user(mimic(&instance), other)
        .args(["--json", "status"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(pid_of(&out), theirs.pid() as u64);
    let out = mimic(&instance)
        .args(["--json", "status"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(pid_of(&out), ours.pid() as u64);

    theirs.signal(libc::SIGTERM);
    let code = theirs.wait_exit(std::time::Duration::from_secs(15));
    assert_eq!(
        code.and_then(|c| c.code()),
        Some(0),
        "{}",
        theirs.log_text()
    );
}

#[test]
fn group_members_command_and_estop_and_outsiders_are_refused() {
    let (Some(owner), Some(member), Some(outsider)) = (
        test_user("mimic-test-owner", Some(CREW)),
        test_user("mimic-test-member", Some(CREW)),
        test_user("mimic-test-other", None),
    ) else {
        return;
    };
    let instance = unique_instance("crew");
    let mut daemon = Command::new(bin("mimicd"));
    daemon.args(["--group", CREW]);
    let mut d = Daemon::launch(as_user(daemon, owner), "fast", &instance);
    let crew = |user: (u32, u32), args: &[&str]| -> Output {
        let mut c = as_user(mimic(&instance), user);
        c.args(["--group", CREW]).args(args).output().unwrap()
    };

    // A member (not the daemon's user) commands the robot: status, a move it waits for, an
    // e-stop of another move.
    let out = crew(member, &["--json", "status"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert_eq!(pid_of(&out), d.pid() as u64);
    let out = crew(member, &["move", "--pose", "0.5,0.1,0.2,0,1,0,0", "--wait"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let out = crew(
        member,
        &["move", "--pose", "0.45,0,0.3,0,1,0,0", "--duration", "20"],
    );
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let out = crew(member, &["--json", "estop"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["stopped_motion"], true, "{v}");

    // Telemetry is the owner's; a member is told why.
    let out = crew(member, &["watch", "--seconds", "0.3"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("owner only"), "{}", stderr(&out));
    let out = crew(owner, &["watch", "--seconds", "0.3"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));

    // Outside the group: refused, with the reason, e-stop included.
    for cmd in ["status", "estop"] {
        let out = crew(outsider, &[cmd]);
        assert_eq!(out.status.code(), Some(2), "{cmd}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("permission denied"),
            "{cmd}: {}",
            stderr(&out)
        );
    }

    d.signal(libc::SIGTERM);
    let code = d.wait_exit(std::time::Duration::from_secs(15));
    assert_eq!(code.and_then(|c| c.code()), Some(0), "{}", d.log_text());
}
