//! Bad input gives an `Err` with a useful message, and the process survives.

use mimic_sim::{scene_path, step, Data, Model, SimError};
use std::io::Write;

#[test]
fn missing_file_names_the_path() {
    let err = Model::from_xml("/nonexistent/robot.xml").expect_err("missing file");
    let msg = err.to_string();
    assert!(matches!(err, SimError::File { .. }), "{msg}");
    assert!(msg.contains("/nonexistent/robot.xml"), "{msg}");
}

#[test]
fn malformed_xml_carries_mujocos_message_with_the_line() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("broken.xml");
    let mut f = std::fs::File::create(&path).expect("create");
    writeln!(
        f,
        "<mujoco>\n  <worldbody>\n    <body name=\"a\">\n  </worldbody>\n</mujoco>"
    )
    .expect("write");
    let err = Model::from_xml(&path).expect_err("malformed");
    let msg = err.to_string();
    assert!(matches!(err, SimError::Load { .. }), "{msg}");
    assert!(
        msg.contains("broken.xml") && msg.to_lowercase().contains("line"),
        "{msg}"
    );

    // Well-formed XML that MuJoCo's compiler rejects (unknown joint in an actuator).
    let path = dir.path().join("bad_ref.xml");
    std::fs::write(
        &path,
        "<mujoco><actuator><motor joint=\"nope\"/></actuator></mujoco>",
    )
    .expect("write");
    let msg = Model::from_xml(&path)
        .expect_err("bad reference")
        .to_string();
    assert!(msg.contains("nope"), "{msg}");

    // The process is alive and MuJoCo still works.
    Model::from_xml(scene_path("panda").expect("panda")).expect("good model after bad ones");
}

#[test]
fn unknown_names_list_what_exists() {
    let m = Model::from_xml(scene_path("panda").expect("panda")).expect("load");
    let msg = m.site("tool").expect_err("no such site").to_string();
    assert!(msg.contains("\"tool\"") && msg.contains("tcp"), "{msg}");
    let msg = m.joint("joint8").expect_err("no such joint").to_string();
    assert!(
        msg.contains("joint8") && msg.contains("joint7") && msg.contains("finger_joint1"),
        "{msg}"
    );
    assert!(m
        .key_qpos("away")
        .expect_err("no key")
        .to_string()
        .contains("home"));
    assert!(m.body("").is_err() && m.actuator("a\0b").is_err());
    let mut d = Data::new(&m).expect("data");
    assert!(d.reset_keyframe(&m, "nope").is_err());
    assert!(mimic_sim::scene_path("kitchen")
        .expect_err("unknown scene")
        .to_string()
        .contains("digits"));
}

#[test]
fn wrong_sizes_and_mixed_models_are_errors() {
    let m = Model::from_xml(scene_path("panda").expect("panda")).expect("load");
    let other = Model::from_xml(scene_path("digits").expect("digits")).expect("load");
    let mut d = Data::new(&m).expect("data");
    let tcp = m.site("tcp").expect("tcp");
    let (mut p, mut r) = (vec![0.0; 3], vec![0.0; 3 * m.nv()]);
    let e = d
        .site_jacobian(&m, tcp, &mut p, &mut r)
        .expect_err("short buffer");
    assert!(e.to_string().contains("expected length 27"), "{e}");
    assert!(matches!(step(&other, &mut d), Err(SimError::ModelMismatch)));
}

#[test]
fn mujoco_errors_become_err_and_nan_is_reported() {
    let m = Model::from_xml(scene_path("panda").expect("panda")).expect("load");
    let mut d = Data::new(&m).expect("data");
    // A MuJoCo-internal error (what mju_error does on e.g. stack overflow) must not exit.
    // SAFETY: mju_error only reads the NUL-terminated message.
    unsafe { mimic_sim::ffi::mju_error(c"simulated engine failure".as_ptr()) };
    let e = step(&m, &mut d).expect_err("recorded error");
    assert!(
        matches!(&e, SimError::Mujoco { message } if message.contains("simulated engine failure")),
        "{e}"
    );
    step(&m, &mut d).expect("error was consumed");

    // A NaN in the state is an instability error, not a silent reset.
    d.reset_keyframe(&m, "home").expect("home");
    d.qvel_mut()[2] = f64::NAN;
    let e = step(&m, &mut d).expect_err("nan");
    assert!(matches!(e, SimError::Unstable { .. }), "{e}");
    assert!(e.to_string().contains("unstable"), "{e}");
    assert!(d.warnings().instability() > 0);
    d.reset(&m);
    assert_eq!(d.warnings().total(), 0);
    step(&m, &mut d).expect("fine after reset");
}
