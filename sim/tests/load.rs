//! The Panda model and both scenes load in real MuJoCo 2.2.2 and agree with the Rust constants.

use mimic_sim::{panda, scene, scene_path, Data, Model};

fn load(name: &str) -> Model {
    let path = scene_path(name).expect("known scene");
    Model::from_xml(&path).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn version_is_222() {
    assert_eq!(mimic_sim::version(), 222);
    assert_eq!(mimic_sim::EXPECTED_VERSION, 222);
    mimic_sim::check_version().expect("MuJoCo 2.2.2 linked");
}

#[test]
fn all_scenes_load_with_the_panda_and_home() {
    for name in ["panda", "digits", "place"] {
        let m = load(name);
        assert_eq!(m.timestep(), 0.001, "{name}: 1 kHz timestep");
        let arm = panda::Arm::new(&m).unwrap_or_else(|e| panic!("{name}: {e}"));
        for b in panda::LINK_NAMES.iter().chain(&[
            panda::HAND_BODY,
            panda::LEFT_FINGER_BODY,
            panda::RIGHT_FINGER_BODY,
        ]) {
            m.body(b).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
        let mut d = Data::new(&m).expect("data");
        d.reset_keyframe(&m, panda::HOME_KEY).expect("home key");
        let q = arm.q(&d);
        for i in 0..panda::NJ {
            assert!((q[i] - panda::HOME_Q[i]).abs() < 1e-15, "{name}: home q{i}");
            assert!(
                (d.ctrl()[arm.actuator[i].index()] - panda::HOME_Q[i]).abs() < 1e-15,
                "{name}: home ctrl{i}"
            );
        }
        assert!(
            (arm.gripper_opening(&d) - panda::FINGER_MAX).abs() < 1e-15,
            "{name}: fingers open at home"
        );
        assert_eq!(m.nu(), 8, "{name}: 7 arm actuators + gripper");
    }
}

#[test]
fn joint_and_actuator_ranges_match_the_datasheet_constants() {
    let m = load("panda");
    for i in 0..panda::NJ {
        let j = m.joint(panda::JOINT_NAMES[i]).expect("joint");
        assert_eq!(
            m.joint_range(j),
            Some((panda::Q_MIN[i], panda::Q_MAX[i])),
            "joint{}",
            i + 1
        );
        let a = m.actuator(panda::ACTUATOR_NAMES[i]).expect("actuator");
        assert_eq!(
            m.actuator_ctrl_range(a),
            Some((panda::Q_MIN[i], panda::Q_MAX[i])),
            "actuator{}",
            i + 1
        );
    }
    for f in panda::FINGER_JOINT_NAMES {
        assert_eq!(
            m.joint_range(m.joint(f).expect("finger")),
            Some((0.0, panda::FINGER_MAX))
        );
    }
    // The arm binding reads the same ranges from the model.
    let arm = panda::Arm::new(&m).expect("arm");
    assert_eq!((arm.q_min, arm.q_max), (panda::Q_MIN, panda::Q_MAX));
    assert_eq!(arm.finger_range, (0.0, panda::FINGER_MAX));
    assert_eq!(arm.gripper_width_range(), (0.0, 2.0 * panda::FINGER_MAX));
    assert!(panda::within_limits(&panda::HOME_Q));
    assert_eq!(
        m.actuator_ctrl_range(m.actuator(panda::GRIPPER_ACTUATOR).expect("gripper")),
        Some((0.0, panda::FINGER_MAX))
    );
}

#[test]
fn actuator_gains_and_biases_are_the_position_servos_of_the_model() {
    // panda_robot.xml: force = kp·ctrl − kp·q − kv·q̇, i.e. gainprm = [kp], biasprm = [0, −kp, −kv].
    let m = load("panda");
    for i in 0..panda::NJ {
        let a = m.actuator(panda::ACTUATOR_NAMES[i]).expect("actuator");
        let (gain, bias) = (m.actuator_gainprm(a), m.actuator_biasprm(a));
        assert_eq!(gain.len(), 10);
        assert_eq!(bias.len(), 10);
        assert_eq!(gain[0], panda::KP[i], "actuator{} kp", i + 1);
        assert_eq!(
            &bias[..3],
            &[0.0, -panda::KP[i], -panda::KV[i]],
            "actuator{}",
            i + 1
        );
        assert!(gain[1..].iter().chain(&bias[3..]).all(|v| *v == 0.0));
    }
    // The gripper's own servo (on the finger tendon), read through the last actuator id.
    let g = m.actuator(panda::GRIPPER_ACTUATOR).expect("gripper");
    assert_eq!(g.index(), m.nu() - 1);
    assert_eq!(m.actuator_gainprm(g)[0], 2000.0);
    assert_eq!(&m.actuator_biasprm(g)[..3], &[0.0, -2000.0, -100.0]);
}

#[test]
fn clearing_the_warm_start_makes_a_reassembled_state_step_like_a_fresh_one() {
    // Two runs of the place scene (contacts, so the solver's warm start matters): one stepped
    // from `home`, the other first driven elsewhere and then put back into `home` by hand.
    let m = load("place");
    let mut fresh = Data::new(&m).expect("data");
    fresh.reset_keyframe(&m, panda::HOME_KEY).expect("home");
    let mut used = Data::new(&m).expect("data");
    used.reset_keyframe(&m, panda::HOME_KEY).expect("home");
    let arm = panda::Arm::new(&m).expect("arm");
    arm.set_ctrl(
        &mut used,
        &panda::Vector7::from([0.3, -0.5, 0.2, -2.0, 0.1, 1.8, 0.5]),
    );
    for _ in 0..300 {
        mimic_sim::step(&m, &mut used).expect("step");
    }
    assert!(used.qacc_warmstart().iter().any(|v| *v != 0.0));
    used.qpos_mut().copy_from_slice(fresh.qpos());
    used.qvel_mut().copy_from_slice(fresh.qvel());
    used.ctrl_mut().copy_from_slice(fresh.ctrl());
    let step_both = |a: &mut Data, b: &mut Data| {
        for _ in 0..50 {
            mimic_sim::step(&m, a).expect("step");
            mimic_sim::step(&m, b).expect("step");
        }
        a.qpos() == b.qpos()
    };
    // With the old warm start the solver starts elsewhere and lands on other bits …
    let mut kept = Data::new(&m).expect("data");
    kept.copy_from(&m, &used).expect("copy");
    let mut reference = Data::new(&m).expect("data");
    reference.copy_from(&m, &fresh).expect("copy");
    assert!(
        !step_both(&mut kept, &mut reference),
        "the warm start had no effect"
    );
    // … cleared, the reassembled state steps exactly like the fresh one.
    used.clear_warmstart();
    assert!(used.qacc_warmstart().iter().all(|v| *v == 0.0));
    assert!(
        step_both(&mut used, &mut fresh),
        "cleared state differs from a fresh one"
    );
}

fn geom_pose(m: &Model, d: &mut Data, name: &str) -> (nalgebra::Vector3<f64>, [f64; 3]) {
    let g = m.geom(name).expect("geom");
    mimic_sim::forward(m, d).expect("forward");
    (d.geom_pos(g), m.geom_size(g))
}

#[test]
fn digits_scene_geometry_matches_scene_constants() {
    let m = load("digits");
    let mut d = Data::new(&m).expect("data");
    d.reset_keyframe(&m, "home").expect("home");
    let (p, s) = geom_pose(&m, &mut d, scene::SHEET_GEOM);
    assert!(
        (p.x - scene::SHEET_CENTER[0]).abs() < 1e-12
            && (p.y - scene::SHEET_CENTER[1]).abs() < 1e-12
    );
    assert!(
        (2.0 * s[0] - scene::SHEET_SIZE[0]).abs() < 1e-12
            && (2.0 * s[1] - scene::SHEET_SIZE[1]).abs() < 1e-12
    );
    assert!(
        (p.z + s[2] - scene::SHEET_TOP_Z).abs() < 1e-12,
        "sheet top at z = {}",
        p.z + s[2]
    );
    let (t, ts) = geom_pose(&m, &mut d, "table");
    assert!(
        (t.z + ts[2] - scene::TABLE_TOP_Z).abs() < 1e-12,
        "table top at z = 0"
    );
    assert!((t.x - ts[0] - scene::TABLE_X_MIN).abs() < 1e-12);
    // The robot base stands on the table at the origin.
    let base = m.body("link0").expect("link0");
    assert!(d.body_pos(base).norm() < 1e-12);
    // The hand and the fingers, holding a pen that is not modelled, pass through the sheet and
    // the table (see scene_digits.xml); the arm links do not.
    // SAFETY: geom ids from the model; contype/conaffinity have ngeom entries.
    let (ct, ca) = unsafe {
        (
            std::slice::from_raw_parts((*m.raw()).geom_contype, m.ngeom()),
            std::slice::from_raw_parts((*m.raw()).geom_conaffinity, m.ngeom()),
        )
    };
    let collide = |a: &str, b: &str| {
        let (a, b) = (
            m.geom(a).expect("geom").index(),
            m.geom(b).expect("geom").index(),
        );
        (ct[a] & ca[b]) != 0 || (ct[b] & ca[a]) != 0
    };
    for finger_geom in [
        "hand_body",
        "left_pad",
        "right_pad",
        "left_knuckle",
        "right_knuckle",
    ] {
        assert!(
            !collide(finger_geom, "sheet") && !collide(finger_geom, "table"),
            "{finger_geom} must pass through the sheet and the table"
        );
    }
    assert!(
        collide("link4_elbow", "table"),
        "arm links rest on the table"
    );
}

#[test]
fn place_scene_geometry_matches_scene_constants() {
    let m = load("place");
    let mut d = Data::new(&m).expect("data");
    d.reset_keyframe(&m, "home").expect("home");
    for (i, name) in scene::CUBE_NAMES.iter().enumerate() {
        let (p, s) = geom_pose(&m, &mut d, name);
        let b = m.body(name).expect("cube body");
        for k in 0..3 {
            assert!(
                (p[k] - scene::CUBE_POSITIONS[i][k]).abs() < 1e-12,
                "{name} position"
            );
            assert!((2.0 * s[k] - scene::CUBE_SIZE).abs() < 1e-12, "{name} size");
        }
        assert!((d.body_pos(b) - p).norm() < 1e-12);
    }
    // The loose bodies are exactly the cubes, each with its own 7 qpos coordinates.
    let free: Vec<_> = m
        .free_joints()
        .into_iter()
        .map(|j| m.joint_name(j).unwrap_or("").to_string())
        .collect();
    let expected: Vec<_> = scene::CUBE_NAMES
        .iter()
        .map(|n| format!("{n}_joint"))
        .collect();
    assert_eq!(free, expected);
    let drawing = load("digits");
    assert!(
        drawing.free_joints().is_empty(),
        "the drawing scene has no loose bodies"
    );
    let (t, s) = geom_pose(&m, &mut d, scene::TARGET_GEOM);
    assert!(
        (t.x - scene::TARGET_CENTER[0]).abs() < 1e-12
            && (t.y - scene::TARGET_CENTER[1]).abs() < 1e-12
    );
    assert!(
        (2.0 * s[0] - scene::TARGET_SIZE[0]).abs() < 1e-12
            && (2.0 * s[1] - scene::TARGET_SIZE[1]).abs() < 1e-12
    );
    assert!(scene::in_target(0.5, -0.3) && !scene::in_target(0.5, 0.0));
    // At home the cubes rest on the table: 4 contacts each, none with the robot.
    let table = m.geom("table").expect("table");
    let n = d.contacts();
    assert_eq!(n, 12, "cube-table contacts at home");
    for i in 0..n {
        let c = d.contact(i).expect("contact");
        assert!(
            c.geom1 == table || c.geom2 == table,
            "unexpected contact {:?}",
            c
        );
        assert!(c.pos.z.abs() < 1e-3, "contact on the table top");
    }
    assert!(d.contact(n).is_none());
}

#[test]
fn the_finger_pads_end_short_of_the_tcp_by_the_stated_clearance() {
    // Along the tool axis (the TCP's z), each pad's tip lies TCP_BEYOND_PADS before the TCP, in
    // any arm pose and at any opening.
    let m = load("digits");
    let mut d = Data::new(&m).expect("data");
    let arm = panda::Arm::new(&m).expect("arm");
    for (q5, opening) in [(0.0, panda::FINGER_MAX), (0.7, 0.01)] {
        d.reset_keyframe(&m, "home").expect("home");
        let mut q = arm.q(&d);
        q[4] = q5;
        arm.set_q(&mut d, &q);
        for a in arm.finger_qpos_adr {
            d.qpos_mut()[a] = opening;
        }
        mimic_sim::forward(&m, &mut d).expect("forward");
        let tcp = d.site_pos(arm.tcp);
        let axis = d.site_rot(arm.tcp).column(2).into_owned();
        for pad in ["left_pad", "right_pad"] {
            let g = m.geom(pad).expect("pad");
            let tip = (d.geom_pos(g) - tcp).dot(&axis) + m.geom_size(g)[2];
            assert!(
                (tip + panda::TCP_BEYOND_PADS).abs() < 1e-12,
                "{pad} tip {tip} m along the tool axis from the TCP"
            );
        }
    }
}
