//! Both scenes and the robot load and run in Debian's own MuJoCo tools (`mujoco-testspeed` from
//! libmujoco-samples uses the same loader as `mujoco-simulate`).

use mimic_sim::scene_path;
use std::process::Command;

#[test]
fn scenes_run_in_mujoco_testspeed() {
    for name in ["panda", "digits", "place"] {
        let path = scene_path(name).expect("scene");
        let out = Command::new("mujoco-testspeed")
            .arg(&path)
            .args(["200", "1", "0"])
            .output()
            .expect("mujoco-testspeed runs (install Debian's libmujoco-samples: ./x setup)");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{name}: {text}");
        assert!(!text.contains("Error"), "{name}: {text}");
        let sps: f64 = text
            .lines()
            .find(|l| l.trim_start().starts_with("Steps per second"))
            .and_then(|l| l.split(':').nth(1))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("{name}: no speed line in {text}"));
        assert!(sps > 0.0);
    }
}

#[test]
fn copy_from_duplicates_state_without_a_new_allocation() {
    let m = mimic_sim::Model::from_xml(scene_path("place").expect("place")).expect("load");
    let mut a = mimic_sim::Data::new(&m).expect("data");
    let mut b = mimic_sim::Data::new(&m).expect("data");
    a.reset_keyframe(&m, "home").expect("home");
    for _ in 0..50 {
        mimic_sim::step(&m, &mut a).expect("step");
    }
    b.copy_from(&m, &a).expect("copy");
    assert_eq!(a.qpos(), b.qpos());
    assert_eq!(a.time(), b.time());
    mimic_sim::step(&m, &mut a).expect("step");
    mimic_sim::step(&m, &mut b).expect("step");
    assert_eq!(a.qpos(), b.qpos(), "deterministic: same state, same step");
}
