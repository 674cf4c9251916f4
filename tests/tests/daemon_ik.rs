//! `mimic ik` against a real mimicd: the daemon's answer and the offline one on the same model
//! are the same JSON, for a pose a local solve from home misses, an easy one and an unreachable
//! one.

mod daemon_common;

use daemon_common::*;

const HOME: &str =
    "0,-0.7853981633974483,0,-2.356194490192345,0,1.5707963267948966,0.7853981633974483";

/// `mimic ik --json` with `extra` flags: exit code, the first JSON line (the answer), stderr.
fn ik(instance: &str, pose: &str, extra: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let out = mimic(instance)
        .args(["--json", "ik", "--pose", pose, "--seed-q", HOME])
        .args(extra)
        .output()
        .expect("run mimic");
    let text = String::from_utf8_lossy(&out.stdout);
    let v = serde_json::from_str(text.lines().next().unwrap_or("")).unwrap_or_else(|e| {
        panic!(
            "{e}: {text}\nstderr: {}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (
        out.status.code(),
        v,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn daemon_and_offline_answers_are_the_same() {
    let d = Daemon::spawn("fast", "ik");
    let instance = d.instance.clone();
    for (pose, code) in [
        // Behind the base: a local solve from home stops with joint 2 at its limit.
        (
            "-0.285791755887235,-0.0024991483485242855,0.35573209995139643,\
             0.05987929621005252,0.16911591601789835,-0.7784448312780952,0.6015296513815708",
            0,
        ),
        ("0.5,0.1,0.2,0,1,0,0", 0),
        ("2,0,0.5,0,1,0,0", 3),
    ] {
        let (daemon_code, daemon, stderr) = ik(&instance, pose, &[]);
        // Answered by the daemon, not by the fallback for an instance nobody serves.
        assert!(!stderr.contains("offline"), "{pose}: {stderr}");
        let (offline_code, offline, _) = ik(&instance, pose, &["--offline"]);
        assert_eq!(daemon_code, Some(code), "{pose}: {daemon}");
        assert_eq!(offline_code, Some(code), "{pose}");
        assert_eq!(daemon, offline, "{pose}");
        assert_eq!(daemon["converged"], code == 0, "{pose}: {daemon}");
    }
}
