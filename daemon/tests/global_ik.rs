//! The global IK on the project's Panda model (real MuJoCo): random reachable poses solved from
//! `home` within 1 mm / 0.01 rad inside the limits, answers that do not depend on anything but
//! the request, unreachable poses reported with their residual.

use mimic_daemon::global_ik::SplitMix64;
use mimic_daemon::global_ik::{GlobalIk, GlobalIkConfig, Tolerance};
use mimic_daemon::ik::{Ik, IkConfig};
use mimic_daemon::limits::JointLimits;
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::{scene_path, Data, Model};
use nalgebra::{UnitQuaternion, Vector3};

const TOL: Tolerance = Tolerance {
    pos_m: 1e-3,
    rot_rad: 1e-2,
};

fn setup() -> (Model, Data, Arm, GlobalIk) {
    let m = Model::from_xml(scene_path("panda").expect("scene")).expect("model");
    let d = Data::new(&m).expect("data");
    let arm = Arm::new(&m).expect("arm");
    let ik = GlobalIk::new(&m, &arm, GlobalIkConfig::default(), None);
    (m, d, arm, ik)
}

/// `n` configurations drawn uniformly inside the limits less `margin`, and their TCP poses.
fn random_poses(
    m: &Model,
    d: &mut Data,
    arm: &Arm,
    seed: u64,
    n: usize,
    margin: f64,
) -> Vec<(Vector7, Vector3<f64>, UnitQuaternion<f64>)> {
    let limits = JointLimits::of(arm);
    let mut rng = SplitMix64(seed);
    (0..n)
        .map(|_| {
            let q = Vector7::from_fn(|i, _| {
                rng.range(limits.q_min[i] + margin, limits.q_max[i] - margin)
            });
            let (p, r) = arm.tcp_pose_at(m, d, &q);
            (q, p, r)
        })
        .collect()
}

#[test]
fn random_reachable_poses_are_solved_from_home_inside_the_limits() {
    let (m, mut d, arm, mut ik) = setup();
    let limits = *ik.limits();
    let margin = ik.config().limit_margin_rad;
    let home = Vector7::from(panda::HOME_Q);
    let poses = random_poses(&m, &mut d, &arm, 11, 300, margin);
    let mut local = Ik::new(&m, &arm, IkConfig::default());
    let (mut solved, mut polished, mut local_solved) = (0, 0, 0);
    for (k, (_, p, r)) in poses.iter().enumerate() {
        let out = ik.solve(&m, &mut d, p, r, &home, TOL);
        // The residual it reports is the truth, and the answer is inside the limits less the
        // loop's margin.
        let (p2, r2) = arm.tcp_pose_at(&m, &mut d, &out.q);
        let (rp, rr) = ((p2 - p).norm(), r2.angle_to(r));
        assert!(
            (rp - out.residual_pos_m).abs() <= 1e-12 && (rr - out.residual_rot_rad).abs() <= 1e-9,
            "pose {k}: reported {} m {} rad, recomputed {rp} m {rr} rad",
            out.residual_pos_m,
            out.residual_rot_rad
        );
        assert!(
            limits
                .first_position_violation(&out.q, margin - 1e-12)
                .is_none(),
            "pose {k}: {:?}",
            out.q
        );
        assert_eq!(out.reached, TOL.accepts(rp, rr), "pose {k}");
        if out.reached {
            solved += 1;
            if rp <= 1e-6 && rr <= 1e-6 {
                polished += 1;
            } else {
                eprintln!("pose {k} solved to {rp:.2e} m {rr:.2e} rad only: {out:?}");
            }
        } else {
            eprintln!("pose {k} not solved: {rp:.2e} m {rr:.2e} rad, {out:?}");
        }
        let old = local.solve(&m, &mut d, p, r, &home, 500);
        if TOL.accepts(old.residual_pos_m, old.residual_rot_rad) {
            local_solved += 1;
        }
    }
    eprintln!(
        "solved {solved}/300 ({polished} to 1 µm and 1 µrad); the local solve from home {local_solved}/300"
    );
    assert!(solved * 1000 >= 300 * 995, "solved {solved} of 300");
    // Solved mostly means converged, not a local minimum that happens to be inside the tolerance.
    assert!(polished * 100 >= 300 * 99, "polished {polished} of 300");
    // The poses are hard for a local solve from home: the restarts are what solves them.
    assert!(local_solved < 295, "local solve: {local_solved} of 300");
}

#[test]
fn the_answer_depends_only_on_the_request() {
    let (m, mut d, arm, mut ik) = setup();
    let margin = ik.config().limit_margin_rad;
    let home = Vector7::from(panda::HOME_Q);
    let poses = random_poses(&m, &mut d, &arm, 23, 40, margin);
    let first: Vec<_> = poses
        .iter()
        .map(|(_, p, r)| ik.solve(&m, &mut d, p, r, &home, TOL))
        .collect();
    // Another solver and other scratch data, left at other configurations, solving the poses
    // in the reverse order.
    let mut other = GlobalIk::new(&m, &arm, GlobalIkConfig::default(), None);
    let mut d2 = Data::new(&m).expect("data");
    for (k, (q, p, r)) in poses.iter().enumerate().rev() {
        arm.tcp_pose_at(&m, &mut d2, q);
        let again = other.solve(&m, &mut d2, p, r, &home, TOL);
        assert_eq!(again, first[k], "pose {k}");
    }
}

#[test]
fn a_seed_that_solves_is_kept_and_restarts_prefer_the_nearest_solution() {
    let (m, mut d, arm, mut ik) = setup();
    let margin = ik.config().limit_margin_rad;
    let home = Vector7::from(panda::HOME_Q);
    let poses = random_poses(&m, &mut d, &arm, 5, 60, margin);
    let mut few = GlobalIk::new(
        &m,
        &arm,
        GlobalIkConfig {
            extra_attempts: 0,
            ..GlobalIkConfig::default()
        },
        None,
    );
    let mut restarted = 0;
    for (k, (q, p, r)) in poses.iter().enumerate() {
        // Seeded with an exact solution, the answer is that solution, found by the first attempt.
        let out = ik.solve(&m, &mut d, p, r, q, TOL);
        assert_eq!(out.attempts, 1, "pose {k}");
        assert!(
            (out.q - q).amax() <= 1e-9,
            "pose {k}: {:?} vs {:?}",
            out.q,
            q
        );
        // From home: with more attempts after the first converged restart, the answer is at
        // least as near the seed as the first one.
        let best = ik.solve(&m, &mut d, p, r, &home, TOL);
        let first = few.solve(&m, &mut d, p, r, &home, TOL);
        if best.reached && first.reached && first.attempts > 1 {
            restarted += 1;
            assert!(
                (best.q - home).norm() <= (first.q - home).norm() + 1e-12,
                "pose {k}: {} vs {}",
                (best.q - home).norm(),
                (first.q - home).norm()
            );
        }
    }
    assert!(restarted > 0, "no pose needed a restart");
}

#[test]
fn unreachable_poses_are_reported_with_their_residual() {
    let (m, mut d, arm, mut ik) = setup();
    let limits = *ik.limits();
    let home = Vector7::from(panda::HOME_Q);
    let cfg = *ik.config();
    let budget = cfg.max_attempts * cfg.iterations_per_attempt;
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(3.0, 0.0, 0.0));
    // 2 m from the base, and inside the reach sphere but with the hand turned where the joints
    // cannot turn it (joint 4 would have to bend the other way to bring the flange that close).
    for (what, p, at_least_m) in [
        ("2 m away", Vector3::new(2.0, 0.0, 0.5), 1.0),
        ("behind, far up", Vector3::new(-1.0, 0.0, 1.6), 0.5),
    ] {
        let out = ik.solve(&m, &mut d, &p, &r, &home, TOL);
        assert!(!out.reached, "{what}: {out:?}");
        assert!(out.residual_pos_m >= at_least_m, "{what}: {out:?}");
        let (p2, r2) = arm.tcp_pose_at(&m, &mut d, &out.q);
        assert!(
            (out.residual_pos_m - (p2 - p).norm()).abs() <= 1e-12,
            "{what}"
        );
        assert!(
            (out.residual_rot_rad - r2.angle_to(&r)).abs() <= 1e-9,
            "{what}"
        );
        assert!(limits.first_position_violation(&out.q, 0.0).is_none());
        assert_eq!(out.attempts, cfg.max_attempts, "{what}");
        assert!(out.iterations <= budget, "{what}: {}", out.iterations);
    }
    // Non-finite requests: refused at once, the seed unchanged.
    let nan = Vector3::new(f64::NAN, 0.0, 0.3);
    let out = ik.solve(&m, &mut d, &nan, &r, &home, TOL);
    assert!(!out.reached && out.residual_pos_m.is_infinite());
    assert_eq!((out.q, out.attempts), (home, 0));
}
