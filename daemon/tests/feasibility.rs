//! Feasibility check before any motion: the workspace, reach, joint limits, and the joints'
//! speed, acceleration and jerk at the duration, over every tick of the loop's own IK.

mod common;

use common::*;
use mimic_daemon::feasibility::{check, check_from, check_linear, InfeasibleKind, APPROACH_LIFT_M};
use mimic_daemon::plan::Plan;
use mimic_promp::{Basis, Evaluator};
use mimic_sim::panda::Vector7;

#[test]
fn a_feasible_plan_comes_back_checked_with_the_start_of_phase_zero() {
    let plan = lasa_plan(1, "Angle", 0.08, SHEET, 4.0);
    let (m, mut d, arm) = digits_model();
    let ok = check(&m, &mut d, &arm, plan, &digits_options()).expect("feasible");
    let (mut plan, rep) = (ok.plan, ok.report);
    assert_eq!(rep.ticks, 4000);
    assert!(rep.max_residual_pos_m < 1e-6, "{}", rep.max_residual_pos_m);
    assert!(rep.peak_velocity_ratio > 0.0 && rep.peak_velocity_ratio < 1.0);
    assert!(rep.peak_acceleration_ratio > 0.0 && rep.peak_acceleration_ratio < 1.0);
    assert!(rep.peak_jerk_ratio > 0.0 && rep.peak_jerk_ratio < 1.0);
    // The shortest duration is set by whichever limit binds first as the motion speeds up.
    let binding = rep
        .peak_velocity_ratio
        .max(rep.peak_acceleration_ratio.sqrt())
        .max(rep.peak_jerk_ratio.cbrt());
    assert!((rep.min_duration_s - 4.0 * binding).abs() < 1e-9);
    assert!((rep.lowest_tcp_z_m - 0.0007).abs() < 1e-6);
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
    let err = check(&m, &mut d, &arm, plan, &digits_options()).expect_err("too fast");
    let msg = err.to_string();
    eprintln!("{msg}");
    let InfeasibleKind::TooFast {
        exceeded,
        min_duration_s,
    } = err.kind
    else {
        panic!("expected a motion too fast, got {err:?}")
    };
    assert!(exceeded.joint < 7 && exceeded.value > exceeded.limit);
    assert!(
        msg.starts_with("phase ")
            && msg.contains(exceeded.quantity.unit())
            && msg.contains("slow down (--duration ≥")
    );
    assert!(msg.contains(&format!("joint{}", exceeded.joint + 1)));
    assert!((0.0..=1.0).contains(&err.phase));
    // The suggested duration, as the message says it, passes.
    let suggested = err.suggested_duration_s().expect("a duration");
    assert!(suggested >= min_duration_s);
    assert!(
        msg.contains(&format!("--duration ≥ {suggested:.1} s")),
        "{msg}"
    );
    let slower = lasa_plan(2, "Angle", 0.08, SHEET, suggested);
    check(&m, &mut d, &arm, slower, &digits_options()).expect("suggested duration works");
}

#[test]
fn out_of_reach_plan_is_unreachable_at_phase_zero() {
    // Inside the workspace box (over the table's far corner), beyond the arm's reach.
    let plan = lasa_plan(3, "Angle", 0.08, (0.9, 0.6), 4.0);
    let (m, mut d, arm) = digits_model();
    let err = check(&m, &mut d, &arm, plan, &digits_options()).expect_err("too far");
    eprintln!("{err}");
    assert!(matches!(err.kind, InfeasibleKind::Unreachable { residual_m, .. } if residual_m > 0.1));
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
    let err = check(&m, &mut d, &arm, plan, &digits_options()).expect_err("joint7 limit");
    eprintln!("{err}");
    match err.kind {
        InfeasibleKind::JointLimit {
            joint,
            value,
            limit,
        } => {
            assert_eq!(joint, 6);
            assert!(value.abs() > limit.abs());
            assert!(err
                .to_string()
                .contains("joint7 reaches its limit (2.877 rad)"));
        }
        other => panic!("expected a joint limit, got {other:?}"),
    }
    assert!(err.phase > 0.3 && err.phase < 1.0);
}

#[test]
fn malformed_plan_is_refused_with_a_reason() {
    let plan = lasa_plan(5, "Angle", 0.08, SHEET, f64::NAN);
    let (m, mut d, arm) = digits_model();
    let err = check(&m, &mut d, &arm, plan, &digits_options()).expect_err("nan duration");
    assert!(matches!(err.kind, InfeasibleKind::Invalid(_)));
    assert!(err.to_string().contains("duration"));
}

#[test]
fn an_abrupt_plan_is_refused_where_it_is_worst_with_the_joint_and_its_limit() {
    // 20 s is slow on average, but each step of the wave moves the target ~34 mm in one tick.
    let (m, mut d, arm) = digits_model();
    let err = check(&m, &mut d, &arm, abrupt_plan(20.0), &digits_options()).expect_err("abrupt");
    let msg = err.to_string();
    eprintln!("{msg}");
    let InfeasibleKind::TooFast {
        exceeded,
        min_duration_s,
    } = err.kind
    else {
        panic!("expected a motion too fast, got {err:?}")
    };
    // Far beyond the limit (not a rounding matter), and at a phase where the wave steps: the
    // steps sit halfway between the basis centres i/63, i.e. at (k + ½)/63.
    assert!(exceeded.value > 10.0 * exceeded.limit, "{exceeded:?}");
    let at = err.phase * 63.0 - 0.5;
    let between = (at - at.round()).abs();
    assert!(between < 0.05, "phase {} is not at a step", err.phase);
    assert!(min_duration_s > 20.0);
    assert!(msg.starts_with(&format!(
        "phase {:.2}: joint{} would need",
        err.phase,
        exceeded.joint + 1
    )));
    assert!(msg.contains(&format!(
        "(limit {:.3} {}",
        exceeded.limit,
        exceeded.quantity.unit()
    )));
}

#[test]
fn a_plan_below_the_floor_is_refused_with_its_height_and_the_floor() {
    // The LASA drawing 5 cm lower: through the sheet and the table.
    let plan = lasa_plan_at(7, "Angle", 0.08, SHEET, 0.0007 - 0.05, 4.0);
    let (m, mut d, arm) = digits_model();
    let err = check(&m, &mut d, &arm, plan, &digits_options()).expect_err("below the floor");
    let msg = err.to_string();
    eprintln!("{msg}");
    let InfeasibleKind::OutsideWorkspace {
        axis,
        value_m,
        bound_m,
        below,
    } = err.kind
    else {
        panic!("expected the floor, got {err:?}")
    };
    assert_eq!((axis, below), (2, true));
    assert!((value_m - (0.0007 - 0.05)).abs() < 1e-6, "{value_m}");
    assert_eq!(bound_m, mimic_sim::scene::DIGITS_WORKSPACE.floor_z());
    assert!(
        msg.contains("z = -49.3 mm, below the workspace floor (z = -1.8 mm)"),
        "{msg}"
    );
}

#[test]
fn a_line_is_checked_over_every_tick_from_the_pose_the_arm_holds() {
    use mimic_daemon::plan::LinearPlan;
    use mimic_sim::panda::{self, Vector7};
    let (m, mut d, arm) = digits_model();
    let home = Vector7::from(panda::HOME_Q);
    let line = |z: f64, duration_s: f64| LinearPlan {
        run_id: 8,
        target_pos: v3(0.5, 0.0, z),
        target_quat: tool_down(),
        duration_s,
    };
    // Down to the sheet in 2 s: fine, and it needs what a smooth line needs.
    let rep = check_linear(
        &m,
        &mut d,
        &arm,
        &line(0.001, 2.0),
        &home,
        &digits_options(),
    )
    .expect("feasible");
    assert_eq!(rep.ticks, 2000);
    assert!((rep.lowest_tcp_z_m - 0.001).abs() < 1e-12);
    assert!(rep.peak_velocity_ratio < 1.0 && rep.peak_acceleration_ratio < 1.0);
    // Through the table: refused where it is lowest, the goal.
    let err = check_linear(
        &m,
        &mut d,
        &arm,
        &line(-0.05, 2.0),
        &home,
        &digits_options(),
    )
    .expect_err("below the floor");
    assert_eq!(err.phase, 1.0);
    assert!(matches!(
        err.kind,
        InfeasibleKind::OutsideWorkspace {
            axis: 2,
            below: true,
            ..
        }
    ));
    // The same 0.6 m in 0.2 s: too fast for the joints, and a duration that works.
    let err = check_linear(
        &m,
        &mut d,
        &arm,
        &line(0.001, 0.2),
        &home,
        &digits_options(),
    )
    .expect_err("too fast");
    eprintln!("{err}");
    let suggested = err.suggested_duration_s().expect("too fast");
    check_linear(
        &m,
        &mut d,
        &arm,
        &line(0.001, suggested),
        &home,
        &digits_options(),
    )
    .expect("the suggested duration works");
}

#[test]
fn an_approach_between_two_poses_on_the_sheet_goes_over_a_lift() {
    // From home (high above the sheet) the joint-space approach descends straight to phase 0;
    // from the end of the same drawing it would sag through the sheet between the two poses on
    // it (the loop faulted on that before the lift), so it rises, crosses and descends.
    let plan = lasa_plan(1, "Angle", 0.08, SHEET, 3.0);
    let (m, mut d, arm) = digits_model();
    let from_home = check(&m, &mut d, &arm, plan.clone(), &digits_options()).expect("feasible");
    assert!(!from_home.plan.approach().is_lifted());
    assert_eq!(
        from_home.plan.approach().waypoints(),
        &[*from_home.plan.q_start()]
    );
    let q_end = Vector7::from(from_home.report.q_end);
    let again = check_from(&m, &mut d, &arm, plan, &q_end, &digits_options())
        .expect("feasible from where it ends");
    let approach = *again.plan.approach();
    assert!(approach.is_lifted());
    let w = approach.waypoints();
    assert_eq!(w.len(), 3);
    // The same phase 0 wherever the arm was: the run does not depend on the approach.
    assert_eq!(w[2], *again.plan.q_start());
    assert_eq!(again.plan.q_start(), from_home.plan.q_start());
    let mut z = |q: &Vector7| arm.tcp_pose_at(&m, &mut d, q).0.z;
    assert!((z(&w[0]) - z(&q_end) - APPROACH_LIFT_M).abs() < 1e-4);
    assert!((z(&w[1]) - z(&w[2]) - APPROACH_LIFT_M).abs() < 1e-4);
}

/// A plan that holds the TCP at `pos` with orientation `quat` (a 3-D ProMP, constant).
fn hold_plan(run_id: u64, pos: [f64; 3], quat: nalgebra::UnitQuaternion<f64>) -> Plan {
    let basis = Basis::new(8, 0.01).expect("basis");
    let w: Vec<f64> = pos.iter().flat_map(|&v| [v; 8]).collect();
    let mut ev = Evaluator::empty();
    ev.configure(&basis, 3, &w).expect("configure");
    Plan::new(run_id, "hold", ev, 1.0, quat)
}

#[test]
fn a_start_the_local_solve_misses_from_home_is_found_and_the_same_wherever_the_arm_is() {
    use mimic_daemon::ik::Ik;
    use mimic_sim::panda::{self, Vector7};
    let (m, mut d, arm) = digits_model();
    let opts = digits_options();
    let mut local = Ik::new(&m, &arm, opts.ik);
    let limits = *local.limits();
    let home = Vector7::from(panda::HOME_Q);
    // Poses of configurations well inside the limits and over the table, that the loop's own
    // solve from home (what phase 0 was solved with alone) does not reach.
    let mut rng = mimic_daemon::global_ik::SplitMix64(0x5eed);
    let mut unit = move || rng.unit();
    let mut found = 0;
    for _ in 0..2000 {
        let q = Vector7::from_fn(|i, _| {
            let (lo, hi) = (limits.q_min[i] + 0.3, limits.q_max[i] - 0.3);
            lo + (hi - lo) * unit()
        });
        let (p, r) = arm.tcp_pose_at(&m, &mut d, &q);
        if opts.workspace.distance_outside([p.x, p.y, p.z]) > 0.0 || p.z < 0.05 {
            continue;
        }
        let old = local.solve(&m, &mut d, &p, &r, &home, opts.max_iters * 10);
        if old.residual_pos_m <= opts.tol_pos_m && old.residual_rot_rad <= opts.tol_rot_rad {
            continue;
        }
        found += 1;
        let plan = hold_plan(10 + found, [p.x, p.y, p.z], r);
        let ok = check(&m, &mut d, &arm, plan.clone(), &opts)
            .unwrap_or_else(|e| panic!("pose {found} at {p:?}: {e}"));
        let q_start = *ok.plan.q_start();
        let (p2, r2) = arm.tcp_pose_at(&m, &mut d, &q_start);
        assert!((p2 - p).norm() <= opts.tol_pos_m && r2.angle_to(&r) <= opts.tol_rot_rad);
        assert!(limits
            .first_position_violation(&q_start, opts.ik.limit_margin_rad - 1e-12)
            .is_none());
        // With the arm resting elsewhere (already at the start, so the approach is no
        // question): the same start.
        let other = check_from(&m, &mut d, &arm, plan, &q_start, &opts).expect("feasible");
        assert_eq!(*other.plan.q_start(), q_start, "pose {found}");
        if found == 3 {
            break;
        }
    }
    assert_eq!(
        found, 3,
        "fewer poses than expected that the local solve misses"
    );
}
