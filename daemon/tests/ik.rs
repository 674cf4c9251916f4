//! IK on the project's Panda model (real MuJoCo): random reachable poses, limits, singularities.

use mimic_daemon::global_ik::SplitMix64;
use mimic_daemon::ik::{Ik, IkConfig, IkStatus};
use mimic_daemon::limits::JointLimits;
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::{scene_path, Data, Model};
use nalgebra::{UnitQuaternion, Vector3};

fn setup() -> (Model, Data, Ik) {
    let m = Model::from_xml(scene_path("panda").expect("scene")).expect("model");
    let d = Data::new(&m).expect("data");
    let arm = Arm::new(&m).expect("arm");
    let ik = Ik::new(&m, &arm, IkConfig::default());
    (m, d, ik)
}

#[test]
fn random_reachable_poses_converge_to_micrometres() {
    let (m, mut d, mut ik) = setup();
    let limits = JointLimits::of(ik.arm());
    assert_eq!(limits, *ik.limits());
    let mut rng = SplitMix64(7);
    let mut worst = (0.0f64, 0.0f64);
    for trial in 0..100 {
        let q_true =
            Vector7::from_fn(|i, _| rng.range(limits.q_min[i] + 0.15, limits.q_max[i] - 0.15));
        let (p, r) = ik.arm().tcp_pose_at(&m, &mut d, &q_true);
        // Warm start near the answer, as the loop and the feasibility check do.
        let mut warm = q_true + Vector7::from_fn(|_, _| rng.range(-0.2, 0.2));
        limits.clamp_position(&mut warm, 0.05);
        let out = ik.solve(&m, &mut d, &p, &r, &warm, 500);
        if out.residual_pos_m > 1e-6 {
            eprintln!(
                "q_true {:?}\nwarm {:?}\nout {:?}\nw {}",
                q_true.as_slice(),
                warm.as_slice(),
                out.q.as_slice(),
                out.manipulability
            );
        }
        assert!(
            out.residual_pos_m <= 1e-6 && out.residual_rot_rad <= 1e-6,
            "trial {trial}: residual {:e} m {:e} rad after {} iterations ({:?})",
            out.residual_pos_m,
            out.residual_rot_rad,
            out.iterations,
            out.status
        );
        // The reported residual is the truth: recompute it independently.
        let (p2, r2) = ik.arm().tcp_pose_at(&m, &mut d, &out.q);
        assert!((p2 - p).norm() <= 1e-6 && r2.angle_to(&r) <= 1e-6);
        assert!(
            limits.first_position_violation(&out.q, 0.0).is_none(),
            "trial {trial}: {:?}",
            out.q
        );
        worst = (
            worst.0.max(out.residual_pos_m),
            worst.1.max(out.residual_rot_rad),
        );
    }
    eprintln!("worst residual {:.2e} m, {:.2e} rad", worst.0, worst.1);
}

#[test]
fn joint_limits_hold_for_targets_beyond_them() {
    let (m, mut d, mut ik) = setup();
    let limits = *ik.limits();
    let margin = ik.config().limit_margin_rad;
    // A pose that needs joint4 beyond its upper limit (−0.0698): an almost straight elbow.
    let mut q = Vector7::from(panda::HOME_Q);
    q[3] = 0.3;
    let (p, r) = ik.arm().tcp_pose_at(&m, &mut d, &q);
    let out = ik.solve(&m, &mut d, &p, &r, &Vector7::from(panda::HOME_Q), 300);
    assert!(out.q.iter().all(|v| v.is_finite()));
    assert!(
        limits
            .first_position_violation(&out.q, margin - 1e-12)
            .is_none(),
        "{:?}",
        out.q
    );
    // Per tick, the step is bounded by the iterations' step limit and stays inside the position
    // limits; it is not slowed to the joint velocity limits (the loop's guard checks those).
    let warm = Vector7::from(panda::HOME_Q);
    let far = Vector3::new(0.3, 0.3, 0.3);
    let tick = ik.update(&m, &mut d, &far, &r, &warm);
    let cfg = *ik.config();
    let step = (tick.q - warm).amax();
    assert!(
        step <= f64::from(cfg.iterations_per_tick) * cfg.max_step_rad + 1e-12,
        "{step}"
    );
    assert!(step > limits.qd_max.amax() * 0.001, "{step}");
    assert!(limits
        .first_position_violation(&tick.q, margin - 1e-12)
        .is_none());
    assert_eq!(tick.status, IkStatus::MaxIterations);
}

#[test]
fn near_singular_and_unreachable_targets_stay_bounded() {
    let (m, mut d, mut ik) = setup();
    let limits = *ik.limits();
    // Wrist singularity: joint6 = 0 aligns the axes of joints 5 and 7.
    let mut q = Vector7::from(panda::HOME_Q);
    q[5] = 0.0;
    let (p, r) = ik.arm().tcp_pose_at(&m, &mut d, &q);
    // A target 1 mm and 0.02 rad away, partly along the lost direction: an undamped pseudo-
    // inverse would answer with huge joint steps; the damped solve must stay near `q`.
    let target_r = UnitQuaternion::from_scaled_axis(Vector3::new(0.02, 0.0, 0.0)) * r;
    let target_p = p + Vector3::new(0.001, 0.0, 0.0);
    let mut warm = q;
    let mut max_step: f64 = 0.0;
    for _ in 0..300 {
        let out = ik.update(&m, &mut d, &target_p, &target_r, &warm);
        assert!(out.q.iter().all(|v| v.is_finite()));
        assert!(out.manipulability >= 0.0);
        max_step = max_step.max((out.q - warm).amax());
        warm = out.q;
    }
    // Damped, every tick's step stays of the order of the task error (0.02 rad).
    assert!(max_step <= 0.03, "step {max_step}");
    let one_shot = ik.solve(&m, &mut d, &target_p, &target_r, &q, 1);
    assert!(
        (one_shot.q - q).amax() < 0.5,
        "first damped step {:?}",
        one_shot.q - q
    );
    assert!(one_shot.manipulability < ik.config().manipulability_threshold);
    let (p_end, r_end) = ik.arm().tcp_pose_at(&m, &mut d, &warm);
    assert!(
        (p_end - target_p).norm() < 1e-3,
        "position error {}",
        (p_end - target_p).norm()
    );
    assert!(r_end.angle_to(&target_r) < 0.02);

    // Far outside the workspace: the solution stays finite and inside the limits.
    let out = ik.solve(
        &m,
        &mut d,
        &Vector3::new(2.0, 0.0, 0.5),
        &r,
        &Vector7::from(panda::HOME_Q),
        300,
    );
    assert!(out.q.iter().all(|v| v.is_finite()));
    assert!(limits.first_position_violation(&out.q, 0.0).is_none());
    assert!(out.residual_pos_m > 0.5);
    assert_ne!(out.status, IkStatus::Converged);

    // NaN targets are refused without touching the warm start.
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    let out = ik.solve(&m, &mut d, &nan, &r, &q, 10);
    assert_eq!(out.status, IkStatus::NonFinite);
    assert_eq!(out.q, q);
}
