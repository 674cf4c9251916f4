//! `mimic ik` without a daemon: solved offline on the project's model, with `--offline` or
//! automatically when no daemon serves the instance, the same JSON either way; the answer checked
//! through `mimic fk`; unreachable poses answered with their residual and exit code 3.

use std::process::{Command, Output};

fn mimic(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mimic"))
        .args(args)
        .output()
        .expect("run mimic")
}

/// The first JSON object on stdout (the answer; a refusal adds its error object on a second line).
fn json(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().next().unwrap_or("")).unwrap_or_else(|e| {
        panic!(
            "one JSON object on stdout ({e}): {}\nstderr: {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

fn csv(v: &serde_json::Value) -> String {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| format!("{:?}", x.as_f64().expect("number")))
        .collect::<Vec<_>>()
        .join(",")
}

/// `mimic fk --json` of `q`: (position, quaternion w,x,y,z).
fn fk(q: &str) -> ([f64; 3], [f64; 4]) {
    let out = mimic(&["--json", "fk", "--model", "digits", "--q", q]);
    assert!(out.status.success(), "{out:?}");
    let v = json(&out);
    let f = |k: &str, i: usize| v[k][i].as_f64().expect("number");
    (
        [f("pos", 0), f("pos", 1), f("pos", 2)],
        [
            f("quat_wxyz", 0),
            f("quat_wxyz", 1),
            f("quat_wxyz", 2),
            f("quat_wxyz", 3),
        ],
    )
}

#[test]
fn offline_ik_solves_a_pose_a_local_solve_from_home_misses() {
    // A configuration whose pose (behind the base) the loop's local solve from home does not
    // reach: it stops 49 mm away with joint 2 pinned at its limit.
    let q_true = "-2.0,1.0,-2.0,-2.5,1.0,0.5,-1.0";
    let (p, w) = fk(q_true);
    let pose = format!(
        "{:?},{:?},{:?},{:?},{:?},{:?},{:?}",
        p[0], p[1], p[2], w[0], w[1], w[2], w[3]
    );
    let home = "0,-0.785398163,0,-2.35619449,0,1.570796327,0.785398163";
    let out = mimic(&[
        "--json",
        "ik",
        "--offline",
        "--pose",
        &pose,
        "--seed-q",
        home,
    ]);
    assert!(out.status.success(), "{out:?}");
    let v = json(&out);
    assert_eq!(v["converged"], true, "{v}");
    assert!(
        v["residual_pos_m"].as_f64().expect("residual") <= 1e-6,
        "{v}"
    );
    assert!(
        v["residual_rot_rad"].as_f64().expect("residual") <= 1e-5,
        "{v}"
    );
    // Checked independently of the solver: the forward kinematics of its answer.
    let q = csv(&v["q"]);
    let (p2, w2) = fk(&q);
    let dp = (0..3).map(|i| (p2[i] - p[i]).powi(2)).sum::<f64>().sqrt();
    let dot = (0..4).map(|i| w2[i] * w[i]).sum::<f64>().abs().min(1.0);
    assert!(dp <= 1e-6, "{dp} m");
    assert!(2.0 * dot.acos() <= 1e-5, "{} rad", 2.0 * dot.acos());
    // Inside Franka's limits (fk warns on stderr otherwise).
    let check = mimic(&["fk", "--model", "digits", "--q", &q]);
    assert!(
        !String::from_utf8_lossy(&check.stderr).contains("outside"),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    // No daemon serves this instance: the same answer, solved offline automatically.
    let instance = format!("nobody-ik-{}", std::process::id());
    let auto = mimic(&[
        "--json",
        "--instance",
        &instance,
        "ik",
        "--pose",
        &pose,
        "--seed-q",
        home,
    ]);
    assert!(auto.status.success(), "{auto:?}");
    assert_eq!(json(&auto), v);
    assert!(String::from_utf8_lossy(&auto.stderr).contains("solving offline"));
}

#[test]
fn offline_ik_answers_unreachable_with_the_residual() {
    let out = mimic(&["--json", "ik", "--offline", "--pose", "2,0,0.5,0,1,0,0"]);
    assert_eq!(out.status.code(), Some(3), "{out:?}");
    let v = json(&out);
    assert_eq!(v["converged"], false, "{v}");
    // 2 m from the base: more than a metre beyond the arm's reach.
    assert!(v["residual_pos_m"].as_f64().expect("residual") > 1.0, "{v}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let err: serde_json::Value =
        serde_json::from_str(stdout.lines().nth(1).expect("the error line")).expect("JSON");
    assert_eq!(err["exit_code"], 3);
    let why = err["error"].as_str().expect("error text");
    assert!(why.contains("unreachable") && why.contains("mm"), "{why}");
    // Bad input names the field.
    let bad = mimic(&["ik", "--offline", "--pose", "0.5,0,0.3,0,2,0,0"]);
    assert_ne!(bad.status.code(), Some(0));
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("ik.pose"),
        "{bad:?}"
    );
}
