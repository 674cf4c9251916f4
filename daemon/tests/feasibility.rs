//! Feasibility check before any motion: reachable, joint limits, velocity at the duration.

mod common;

use common::*;
use mimic_daemon::feasibility::{check, FeasibilityOptions, InfeasibleKind};
use mimic_daemon::plan::Plan;
use mimic_promp::{Basis, Evaluator};

#[test]
fn a_feasible_plan_comes_back_checked_with_the_start_of_phase_zero() {
    let plan = lasa_plan(1, "Angle", 0.08, SHEET, 4.0);
    let (m, mut d, arm) = digits_model();
    let ok = check(&m, &mut d, &arm, plan, &FeasibilityOptions::default()).expect("feasible");
    let (mut plan, rep) = (ok.plan, ok.report);
    assert_eq!(rep.samples, 200);
    assert!(rep.max_residual_pos_m < 1e-6, "{}", rep.max_residual_pos_m);
    assert!(rep.peak_velocity_ratio > 0.0 && rep.peak_velocity_ratio < 1.0);
    assert!((rep.min_duration_s - 4.0 * rep.peak_velocity_ratio).abs() < 1e-9);
    assert_eq!(plan.q_start().as_slice(), &rep.q_start);
    // q_start really puts the TCP at the plan's phase-0 target.
    let q_start = *plan.q_start();
    let (p, r) = arm.tcp_pose_at(&m, &mut d, &q_start);
    let t = plan.target_at(0.0);
    assert!((p - t.pos).norm() < 1e-6 && r.angle_to(&t.quat) < 1e-6);
}

#[test]
fn too_fast_plan_names_joint_phase_and_a_duration_that_works() {
    let plan = lasa_plan(2, "Angle", 0.08, SHEET, 0.06);
    let (m, mut d, arm) = digits_model();
    let err = check(&m, &mut d, &arm, plan, &FeasibilityOptions::default()).expect_err("too fast");
    let msg = err.to_string();
    eprintln!("{msg}");
    let InfeasibleKind::Velocity {
        joint,
        required,
        limit,
        min_duration_s,
    } = err.kind
    else {
        panic!("expected a velocity violation, got {err:?}")
    };
    assert!(joint < 7 && required > limit);
    assert!(
        msg.starts_with("phase ")
            && msg.contains("rad/s")
            && msg.contains("slow down (--duration ≥")
    );
    assert!(msg.contains(&format!("joint{}", joint + 1)));
    assert!((0.0..=1.0).contains(&err.phase));
    // The suggested duration passes.
    let slower = lasa_plan(2, "Angle", 0.08, SHEET, min_duration_s * 1.02);
    check(&m, &mut d, &arm, slower, &FeasibilityOptions::default())
        .expect("suggested duration works");
}

#[test]
fn out_of_reach_plan_is_unreachable_at_phase_zero() {
    let plan = lasa_plan(3, "Angle", 0.08, (1.4, 0.0), 4.0);
    let (m, mut d, arm) = digits_model();
    let err = check(&m, &mut d, &arm, plan, &FeasibilityOptions::default()).expect_err("too far");
    eprintln!("{err}");
    assert!(matches!(err.kind, InfeasibleKind::Unreachable { residual_m, .. } if residual_m > 0.3));
    assert_eq!(err.phase, 0.0);
    assert!(err.to_string().contains("out of reach"));
}

#[test]
fn rotation_beyond_joint7_is_a_joint_limit() {
    // 6-D plan: fixed position over the sheet, tool rotating about its own axis by 0 → 4 rad.
    // Only joint 7 turns the tool about its axis; its range is ±2.897 rad.
    let basis = Basis::new(18, 0.01).expect("basis");
    let mut w = Vec::new();
    let c = basis.centres();
    for (k, v) in [0.5, 0.0, 0.1, 0.0, 0.0, 0.0].iter().enumerate() {
        for ci in &c {
            w.push(if k == 5 { 4.0 * ci } else { *v });
        }
    }
    let mut ev = Evaluator::empty();
    ev.configure(&basis, 6, &w).expect("configure");
    let plan = Plan::new(4, "twist", ev, 20.0, tool_down());
    let (m, mut d, arm) = digits_model();
    let err =
        check(&m, &mut d, &arm, plan, &FeasibilityOptions::default()).expect_err("joint7 limit");
    eprintln!("{err}");
    match err.kind {
        InfeasibleKind::JointLimit {
            joint,
            value,
            limit,
        } => {
            assert_eq!(joint, 6);
            assert!(value.abs() > limit.abs());
            assert!(err.to_string().contains("joint7 would need"));
        }
        other => panic!("expected a joint limit, got {other:?}"),
    }
    assert!(err.phase > 0.3 && err.phase < 1.0);
}

#[test]
fn malformed_plan_is_refused_with_a_reason() {
    let plan = lasa_plan(5, "Angle", 0.08, SHEET, f64::NAN);
    let (m, mut d, arm) = digits_model();
    let err =
        check(&m, &mut d, &arm, plan, &FeasibilityOptions::default()).expect_err("nan duration");
    assert!(matches!(err.kind, InfeasibleKind::Invalid(_)));
    assert!(err.to_string().contains("duration"));
}
