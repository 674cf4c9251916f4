//! What a real `mimicd` refuses before the arm moves, through the `mimic` CLI: a skill too abrupt
//! for the joints at any sensible duration, motions through the table (a run shifted down, a
//! goal below the table, a straight move below it), and a gripper width the fingers cannot open
//! to. Each refusal is exit 3 with a sentence that names the phase and the limit; afterwards the
//! daemon still draws.

mod daemon_common;

use std::process::Command;

use daemon_common::*;
use mimic_promp::skill::{Placement, Provenance, SkillFile};
use mimic_promp::{Basis, ProMp};
use nalgebra::{DMatrix, DVector};

/// `mimic --instance I --json ARGS…`: exit code and the JSON it printed.
fn mimic_json(instance: &str, args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let out = Command::new(bin("mimic"))
        .args(["--instance", instance, "--json"])
        .args(args)
        .output()
        .expect("running mimic");
    let v = serde_json::from_slice(&out.stdout).unwrap_or_else(|_| {
        panic!(
            "mimic {args:?}: no JSON on stdout\nstdout: {}\nstderr: {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out.status.code(), v)
}

/// The refusal sentence of a rejected command (exit 3), or a panic naming what happened.
fn refused(instance: &str, args: &[&str]) -> String {
    let (code, v) = mimic_json(instance, args);
    assert_eq!(code, Some(3), "mimic {args:?} was not refused: {v}");
    v["error"].as_str().expect("an error sentence").to_string()
}

/// A 3-D skill of 64 basis functions of width 1e-6 whose x alternates between 0.50 and 0.55 m
/// (10 cm above the sheet): a square wave, its steps each resolved within about one tick.
fn abrupt_skill() -> SkillFile {
    let basis = Basis::new(64, 1e-6).expect("basis");
    let mut mu = Vec::new();
    for d in 0..3 {
        for i in 0..64 {
            mu.push(match d {
                0 if i % 2 == 0 => 0.50,
                0 => 0.55,
                1 => 0.0,
                _ => 0.1,
            });
        }
    }
    let promp = ProMp::new(
        basis,
        3,
        DVector::from_vec(mu),
        DMatrix::identity(192, 192) * 1e-8,
        DMatrix::identity(3, 3) * 1e-8,
    )
    .expect("ProMP");
    SkillFile::from_promp(
        "abrupt",
        &promp,
        3.0,
        &tool_down(),
        Placement::default(),
        Provenance::default(),
    )
}

/// The LASA Angle skill, drawable at any height: its z weights may shift together with a
/// standard deviation of 5 cm (a rank-one addition to Σ_ω), so a goal pulls the whole drawing up
/// or down.
fn angle_at_any_height() -> SkillFile {
    let (_, p) = lasa_skill("Angle", "angle_z", 0.08, 3.0);
    let n = p.basis.n;
    let mut sigma_w = p.sigma_w.to_dense();
    for i in 2 * n..3 * n {
        for j in 2 * n..3 * n {
            sigma_w[(i, j)] += 0.05 * 0.05;
        }
    }
    let promp =
        ProMp::new(p.basis, p.dims, p.mu_w.clone(), sigma_w, p.sigma_y.clone()).expect("ProMP");
    SkillFile::from_promp(
        "angle_z",
        &promp,
        3.0,
        &tool_down(),
        Placement::default(),
        Provenance::default(),
    )
}

/// A fresh fast daemon with `skills` pushed through the CLI.
fn daemon_with(tag: &str, skills: &[SkillFile]) -> Daemon {
    let d = Daemon::spawn("fast", tag);
    let dir = tempfile::tempdir().expect("temp dir");
    for skill in skills {
        let path = dir.path().join(format!("{}.json", skill.name));
        std::fs::write(&path, serde_json::to_string(skill).expect("json")).expect("write");
        let (code, v) = mimic_json(&d.instance, &["push", path.to_str().expect("utf-8")]);
        assert_eq!(code, Some(0), "{v}");
    }
    d
}

/// The daemon still draws: a run of the Angle skill tracks within a millimetre.
fn still_draws(d: &Daemon) {
    let (code, v) = mimic_json(&d.instance, &["run", "angle", "--wait"]);
    assert_eq!(code, Some(0), "{v}");
    assert!(v["tracking_rms_m"].as_f64().expect("rms") < 1e-3, "{v}");
}

#[test]
fn a_skill_too_abrupt_for_the_joints_is_refused_with_the_joint_and_its_limit() {
    let d = daemon_with(
        "abrupt",
        &[abrupt_skill(), lasa_skill("Angle", "angle", 0.08, 3.0).0],
    );
    // 20 s is slow on average, but each step of the wave moves the target ~34 mm in one tick:
    // refused, naming the phase, the joint, the value and its limit, and a duration.
    let why = refused(
        &d.instance,
        &["run", "abrupt", "--duration", "20", "--wait"],
    );
    eprintln!("abrupt: {why}");
    assert!(
        why.contains("phase ") && why.contains("would need"),
        "{why}"
    );
    assert!(why.contains("joint") && why.contains("(limit "), "{why}");
    assert!(why.contains("rad/s"), "{why}");
    assert!(
        why.contains("--duration ≥") || why.contains("no duration up to"),
        "{why}"
    );
    still_draws(&d);
}

#[test]
fn motions_through_the_table_are_refused_with_the_phase_the_height_and_the_floor() {
    let d = daemon_with(
        "table",
        &[
            lasa_skill("Angle", "angle", 0.08, 3.0).0,
            angle_at_any_height(),
        ],
    );
    // A run shifted 5 cm down.
    let why = refused(
        &d.instance,
        &["run", "angle", "--offset", "0,0,-0.05", "--wait"],
    );
    eprintln!("offset: {why}");
    assert!(why.contains("phase "), "{why}");
    assert!(
        why.contains("z = -49.3 mm, below the workspace floor (z = -1.8 mm)"),
        "{why}"
    );
    // A goal 30 cm below the table top.
    let why = refused(
        &d.instance,
        &[
            "run",
            "angle_z",
            "--goal",
            "0.5,0,-0.3",
            "--duration",
            "20",
            "--wait",
        ],
    );
    eprintln!("goal: {why}");
    assert!(
        why.contains("phase ") && why.contains("below the workspace floor"),
        "{why}"
    );
    // A straight move to 5 cm below the table top: refused where it is lowest, at its end.
    let why = refused(
        &d.instance,
        &["move", "--pose", "0.5,0,-0.05,0,1,0,0", "--wait"],
    );
    eprintln!("move: {why}");
    assert!(why.contains("phase 1.00"), "{why}");
    assert!(
        why.contains("z = -50.0 mm, below the workspace floor"),
        "{why}"
    );
    // Drawing on the sheet, 0.7 mm above the table, is not through it.
    still_draws(&d);
}

#[test]
fn a_gripper_width_beyond_the_fingers_is_refused_with_their_range() {
    let d = daemon_with("gripper", &[]);
    for args in [&["gripper", "0.15"][..], &["gripper", "0.15", "--wait"][..]] {
        let why = refused(&d.instance, args);
        eprintln!("gripper: {why}");
        assert!(
            why.contains("0.1500 m") && why.contains("0.000 … 0.080 m"),
            "{why}"
        );
    }
    // A width inside the range is taken and reached.
    let (code, v) = mimic_json(&d.instance, &["gripper", "0.05", "--wait"]);
    assert_eq!(code, Some(0), "{v}");
    assert!(
        (v["width_m"].as_f64().expect("width") - 0.05).abs() < 1e-3,
        "{v}"
    );
}
