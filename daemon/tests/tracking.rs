//! A LASA shape drawn on the sheet through the whole real-time pipeline (fast clock).

mod common;

use std::time::Duration;

use common::*;
use mimic_daemon::protocol::{RtCommand, RtEvent};
use mimic_daemon::rt::Clock;
use mimic_shm_schema::ExecState;
use mimic_sim::panda;

#[test]
fn lasa_angle_tracks_within_a_millimetre() {
    let (plan, rep) = checked(lasa_plan(11, "Angle", 0.08, SHEET, 4.0));
    assert!(rep.peak_velocity_ratio < 1.0);
    let (h, tel) = start(Clock::Fast, 200_000);
    h.send(RtCommand::Run(plan)).expect("queue");
    let ev = wait_for(&h, Duration::from_secs(120), |e| {
        matches!(e, RtEvent::Finished(_))
    });
    let RtEvent::Finished(r) = ev else {
        unreachable!()
    };
    eprintln!(
        "tracking rms {:.3} mm max {:.3} mm, orientation rms {:.2e} rad, approach {:.2} s, correction {:.2e} rad",
        r.tracking_rms_m * 1e3,
        r.tracking_max_m * 1e3,
        r.orientation_rms_rad,
        r.approach_s,
        r.start_correction_rad
    );
    assert_eq!(r.run_id, 11);
    assert_eq!(r.skill_name(), "Angle");
    assert_eq!(r.ticks, 4000);
    assert!(r.tracking_rms_m <= 1e-3, "rms {} m", r.tracking_rms_m);
    assert!(r.tracking_max_m <= 3e-3, "max {} m", r.tracking_max_m);
    assert!(r.start_correction_rad < 1e-3);
    h.shutdown().expect("shutdown");

    // Telemetry of the executing phase: one sample per tick, phase rising to 1, on the sheet.
    let samples = drain(&tel);
    let exec: Vec<_> = samples
        .iter()
        .filter(|s| s.state == ExecState::Executing)
        .collect();
    assert_eq!(exec.len() as u64, r.ticks);
    assert!(exec
        .windows(2)
        .all(|w| w[1].phase > w[0].phase && w[1].tick == w[0].tick + 1));
    assert!((exec.last().map(|s| s.phase).unwrap_or(0.0) - 1.0).abs() < 1e-12);
    for s in &exec {
        assert!(
            (s.tcp_actual[2] - 0.0007).abs() < 3e-3,
            "z {}",
            s.tcp_actual[2]
        );
        assert!(within_limits(&s.q));
    }
}

#[test]
fn linear_move_is_straight_and_gripper_reaches_its_width() {
    use mimic_daemon::plan::LinearPlan;
    let (h, tel) = start(Clock::Fast, 100_000);
    let goal = v3(0.45, 0.1, 0.15);
    h.send(RtCommand::Gripper { width_m: 0.03 }).expect("queue");
    h.send(RtCommand::Linear(Box::new(LinearPlan {
        run_id: 5,
        target_pos: goal,
        target_quat: tool_down(),
        duration_s: 2.0,
    })))
    .expect("queue");
    let RtEvent::Finished(r) = wait_for(&h, Duration::from_secs(60), |e| {
        matches!(e, RtEvent::Finished(_))
    }) else {
        unreachable!()
    };
    let t = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < t + 500 {
        std::thread::sleep(Duration::from_millis(1));
    }
    h.shutdown().expect("shutdown");
    eprintln!(
        "linear: rms {:.3} mm max {:.3} mm",
        r.tracking_rms_m * 1e3,
        r.tracking_max_m * 1e3
    );
    assert!(r.linear && r.skill_name() == "linear" && r.ticks == 2000);
    assert!(r.tracking_max_m < 3e-3);
    let end = nalgebra::Vector3::new(r.final_tcp[0], r.final_tcp[1], r.final_tcp[2]);
    assert!((end - goal).norm() < 2e-3, "ended at {end}");

    let samples = drain(&tel);
    let line: Vec<_> = samples
        .iter()
        .filter(|s| s.state == ExecState::Linear)
        .collect();
    let p0 = nalgebra::Vector3::new(
        line[0].tcp_target[0],
        line[0].tcp_target[1],
        line[0].tcp_target[2],
    );
    let dir = (goal - p0).normalize();
    for s in &line {
        let p = nalgebra::Vector3::new(s.tcp_target[0], s.tcp_target[1], s.tcp_target[2]);
        let off = (p - p0) - dir * (p - p0).dot(&dir);
        assert!(off.norm() < 1e-9, "target left the line by {}", off.norm());
    }
    // Minimum-jerk timing: slow at both ends, fastest in the middle.
    let speed = |i: usize| {
        let a = &line[i].tcp_target;
        let b = &line[i + 1].tcp_target;
        ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt()
    };
    assert!(speed(5) < 0.1 * speed(1000) && speed(1990) < 0.1 * speed(1000));
    let last = samples.last().expect("samples");
    assert!(
        (last.gripper_width - 0.03).abs() < 1e-3,
        "gripper at {}",
        last.gripper_width
    );
}

#[test]
fn a_drawing_is_commanded_within_the_joint_limits_from_rest_to_rest() {
    // The commanded joints of a whole run, approach to hold: every tick's velocity, acceleration
    // and jerk (finite differences of the command, as the loop commands it) within Franka's
    // limits, through the start of the drawing from rest and its end back at rest.
    let (plan, _) = checked(lasa_plan(12, "Angle", 0.08, SHEET, 4.0));
    let (h, tel) = start(Clock::Fast, 200_000);
    h.send(RtCommand::Run(plan)).expect("queue");
    wait_for(&h, Duration::from_secs(120), |e| {
        matches!(e, RtEvent::Finished(_))
    });
    let t = h.stats.snapshot().ticks_executed;
    while h.stats.snapshot().ticks_executed < t + 5 {
        std::thread::sleep(Duration::from_millis(1));
    }
    h.shutdown().expect("shutdown");
    let s = drain(&tel);
    let first = s
        .iter()
        .position(|x| x.state == ExecState::Executing)
        .expect("executing");
    let last = s
        .iter()
        .rposition(|x| x.state == ExecState::Executing)
        .expect("executing");
    // From three ticks before the drawing starts (settled at rest) to three after it ends.
    let window = &s[first - 3..=last + 3];
    assert!(window.windows(2).all(|w| w[1].tick == w[0].tick + 1));
    let dt = 1e-3;
    let (mut worst_v, mut worst_a, mut worst_j) = (0.0f64, 0.0f64, 0.0f64);
    for w in window.windows(4) {
        for j in 0..7 {
            let q = |k: usize| w[k].q_cmd[j];
            let v = (q(3) - q(2)) / dt;
            let a = (q(3) - 2.0 * q(2) + q(1)) / (dt * dt);
            let jerk = (q(3) - 3.0 * q(2) + 3.0 * q(1) - q(0)) / (dt * dt * dt);
            worst_v = worst_v.max(v.abs() / panda::QD_MAX[j]);
            worst_a = worst_a.max(a.abs() / panda::QDD_MAX[j]);
            worst_j = worst_j.max(jerk.abs() / panda::QDDD_MAX[j]);
        }
    }
    eprintln!(
        "peak command: {:.1}% of the speed, {:.1}% of the acceleration, {:.1}% of the jerk limit",
        worst_v * 100.0,
        worst_a * 100.0,
        worst_j * 100.0
    );
    assert!(worst_v <= 0.9 && worst_a <= 0.9 && worst_j <= 0.9);
}
