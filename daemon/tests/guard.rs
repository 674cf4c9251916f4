//! The loop's last line behind the feasibility check: unchecked straight lines sent straight to
//! the real-time loop (fast clock) that are too fast for the joints, or that go through the
//! table, stop with a fault naming the limit; nothing beyond the limit is ever commanded, and
//! the loop brakes, holds and takes the next command. And the scenes themselves: the finger pads
//! meet the table where the workspace floor says, not before; in the digits scene the hand,
//! holding a pen that is not modelled, passes through the sheet (the floor check keeps the tip
//! above it).

mod common;

use std::time::Duration;

use common::*;
use mimic_daemon::ik::{Ik, IkConfig};
use mimic_daemon::limits::MotionQuantity;
use mimic_daemon::plan::LinearPlan;
use mimic_daemon::protocol::{FaultReason, RtCommand, RtEvent};
use mimic_daemon::rt::telemetry::TelemetrySample;
use mimic_daemon::rt::Clock;
use mimic_shm_schema::ExecState;
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::scene::TABLE_WORKSPACE;
use mimic_sim::{scene_path, Data, Model};

/// The fault of `line`, sent to a fresh loop in `scene`; then a slow line back up must finish.
/// Returns the fault and the telemetry of the faulted line.
fn fault_of(scene: &str, line: LinearPlan) -> (FaultReason, Vec<TelemetrySample>) {
    let (h, tel) = start_in(scene, Clock::Fast, 100_000);
    h.send(RtCommand::Linear(Box::new(line))).expect("queue");
    let RtEvent::Faulted { run_id, reason } = wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Faulted { .. } | RtEvent::Finished(_))
    }) else {
        panic!("the line finished: nothing stopped it")
    };
    assert_eq!(run_id, line.run_id);
    eprintln!("fault: {reason}");
    // It brakes to rest, holds, and takes the next command.
    let t0 = std::time::Instant::now();
    while h.stats.snapshot().state != ExecState::Holding {
        assert!(t0.elapsed() < Duration::from_secs(30), "never came to rest");
        std::thread::sleep(Duration::from_millis(1));
    }
    let back = LinearPlan {
        run_id: line.run_id + 1,
        target_pos: v3(0.45, 0.0, 0.2),
        duration_s: 3.0,
        ..line
    };
    h.send(RtCommand::Linear(Box::new(back))).expect("queue");
    let RtEvent::Finished(r) = wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Finished(_))
    }) else {
        unreachable!()
    };
    assert_eq!(r.run_id, back.run_id);
    h.shutdown().expect("shutdown");
    let samples = drain(&tel)
        .into_iter()
        .filter(|s| s.run_id == line.run_id)
        .collect();
    (reason, samples)
}

#[test]
fn a_line_too_fast_for_the_joints_stops_before_any_joint_exceeds_its_limits() {
    // 0.6 m down to the sheet in 0.2 s: the middle of the line needs ~8× joint2's speed limit.
    let (reason, s) = fault_of(
        "digits",
        LinearPlan {
            run_id: 40,
            target_pos: v3(0.5, 0.0, 0.001),
            target_quat: tool_down(),
            duration_s: 0.2,
        },
    );
    let FaultReason::JointMotion(e) = reason else {
        panic!("expected a joint motion fault, got {reason:?}")
    };
    assert!(e.value > e.limit && e.joint < 7, "{e:?}");
    assert!(matches!(
        e.quantity,
        MotionQuantity::Velocity | MotionQuantity::Acceleration
    ));
    assert!(reason
        .to_string()
        .contains(&format!("joint{}", e.joint + 1)));
    // What the loop commanded during the line stayed within Franka's speed and acceleration
    // limits, tick by tick (backward differences of q_cmd, as the loop forms them).
    let line: Vec<_> = s.iter().filter(|x| x.state == ExecState::Linear).collect();
    assert!(!line.is_empty());
    for w in s.windows(3) {
        if w[2].state != ExecState::Linear {
            continue;
        }
        for j in 0..7 {
            let v = (w[2].q_cmd[j] - w[1].q_cmd[j]) / 1e-3;
            let a = (w[2].q_cmd[j] - 2.0 * w[1].q_cmd[j] + w[0].q_cmd[j]) / 1e-6;
            assert!(
                v.abs() <= panda::QD_MAX[j] + 1e-9,
                "joint{} at {v} rad/s",
                j + 1
            );
            assert!(
                a.abs() <= panda::QDD_MAX[j] + 1e-6,
                "joint{} at {a} rad/s²",
                j + 1
            );
        }
    }
}

#[test]
fn a_line_through_the_table_stops_at_the_floor() {
    // The pick-and-place table, away from the cubes.
    let floor = TABLE_WORKSPACE.floor_z();
    let (reason, s) = fault_of(
        "place",
        LinearPlan {
            run_id: 50,
            target_pos: v3(0.4, 0.25, -0.05),
            target_quat: tool_down(),
            duration_s: 3.0,
        },
    );
    let FaultReason::OutsideWorkspace {
        axis,
        value_m,
        bound_m,
        below,
    } = reason
    else {
        panic!("expected the floor, got {reason:?}")
    };
    assert_eq!((axis, below, bound_m), (2, true, floor));
    // It stopped on the first tick below the floor: one tick's travel under it at most.
    assert!(value_m < floor && value_m > floor - 1e-3, "{value_m}");
    assert!(reason
        .to_string()
        .contains("below the workspace floor (z = -2.0 mm)"));
    // No tracked target below the floor was ever commanded.
    for x in s.iter().filter(|x| x.state == ExecState::Linear) {
        assert!(
            x.tcp_target[2] >= floor,
            "target at z = {}",
            x.tcp_target[2]
        );
    }
    // Braking from the line's speed carries the command on below the floor, but the table holds
    // the hand up: the finger pads meet the table at the floor and press in by millimetres.
    let lowest = |f: fn(&TelemetrySample) -> f64| s.iter().map(f).fold(f64::INFINITY, f64::min);
    let (commanded, actual) = (lowest(|x| x.tcp_target[2]), lowest(|x| x.tcp_actual[2]));
    eprintln!(
        "braking: commanded down to z = {:.1} mm, the TCP stopped at {:.1} mm",
        commanded * 1e3,
        actual * 1e3
    );
    assert!(commanded < floor - 5e-3, "{commanded}");
    assert!(
        actual > commanded + 3e-3 && actual > floor - 5e-3,
        "{actual}"
    );
}

/// Contacts between the hand (`geoms`) and the `surfaces` of `scene` with the tool pointing
/// down, the TCP at (x, y, z).
fn contacts_at(scene: &str, geoms: &[&str], surfaces: &[&str], xyz: [f64; 3]) -> usize {
    let m = Model::from_xml(scene_path(scene).expect("scene")).expect("model");
    let mut d = Data::new(&m).expect("data");
    let arm = Arm::new(&m).expect("arm");
    let mut ik = Ik::new(&m, &arm, IkConfig::default());
    let ids =
        |names: &[&str]| -> Vec<_> { names.iter().map(|g| m.geom(g).expect("geom")).collect() };
    let (hand, surfaces) = (ids(geoms), ids(surfaces));
    let sol = ik.solve(
        &m,
        &mut d,
        &v3(xyz[0], xyz[1], xyz[2]),
        &tool_down(),
        &Vector7::from(panda::HOME_Q),
        500,
    );
    assert!(sol.residual_pos_m < 1e-9, "IK at {xyz:?}");
    arm.set_q(&mut d, &sol.q);
    mimic_sim::forward(&m, &mut d).expect("forward");
    (0..d.contacts())
        .filter_map(|i| d.contact(i))
        .filter(|c| {
            let (a, b) = (c.geom1, c.geom2);
            (hand.contains(&a) && surfaces.contains(&b))
                || (hand.contains(&b) && surfaces.contains(&a))
        })
        .count()
}

const PADS: [&str; 4] = ["left_pad", "right_pad", "left_knuckle", "right_knuckle"];

#[test]
fn the_finger_pads_meet_the_table_at_the_workspace_floor_and_not_above() {
    let floor = TABLE_WORKSPACE.floor_z();
    let hand = ["hand_body", PADS[0], PADS[1], PADS[2], PADS[3]];
    for z in [0.05, 0.001, 0.0, floor + 2e-4] {
        assert_eq!(
            contacts_at("place", &hand, &["table"], [0.4, 0.25, z]),
            0,
            "contact with the TCP at z = {z}"
        );
    }
    assert!(
        contacts_at("place", &PADS, &["table"], [0.4, 0.25, floor - 1e-3]) >= 2,
        "both pads meet the table"
    );
}

#[test]
fn in_the_digits_scene_the_hand_passes_through_the_sheet_where_the_place_table_stops_it() {
    // The hand holds the (not modelled) pen, tilted as a person holds one: it passes through the
    // sheet where the table of the place scene stops it (the arm links collide with both, see
    // sim/tests/load.rs).
    let hand = ["hand_body", PADS[0], PADS[1], PADS[2], PADS[3]];
    assert_eq!(
        contacts_at("digits", &hand, &["sheet", "table"], [0.5, 0.02, -0.055]),
        0
    );
    assert!(contacts_at("place", &["hand_body"], &["table"], [0.4, 0.25, -0.055]) >= 1);
}
