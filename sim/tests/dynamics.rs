//! Stepping the real MuJoCo model: holding `home`, long runs without NaN, Jacobian vs FD.

use mimic_sim::panda::{self, Arm, JacobianScratch, Matrix6x7};
use mimic_sim::{forward, kinematics, scene_path, step, Data, Model};
use rand::{Rng, SeedableRng};

fn load(name: &str) -> (Model, Data, Arm) {
    let m = Model::from_xml(scene_path(name).expect("scene")).unwrap_or_else(|e| panic!("{e}"));
    let mut d = Data::new(&m).expect("data");
    d.reset_keyframe(&m, panda::HOME_KEY).expect("home");
    forward(&m, &mut d).expect("forward");
    let arm = Arm::new(&m).expect("arm");
    (m, d, arm)
}

/// Max |q - home| over `steps` steps with the servos at home and gravity compensated.
fn hold(m: &Model, d: &mut Data, arm: &Arm, steps: usize) -> f64 {
    let mut drift = 0.0f64;
    for _ in 0..steps {
        arm.compensate_gravity(d);
        step(m, d).unwrap_or_else(|e| panic!("{e}"));
        let q = arm.q(d);
        for i in 0..panda::NJ {
            drift = drift.max((q[i] - panda::HOME_Q[i]).abs());
        }
    }
    drift
}

#[test]
fn home_is_held_within_1e3_rad_for_2s_in_every_scene() {
    for name in ["panda", "digits", "place"] {
        let (m, mut d, arm) = load(name);
        let drift = hold(&m, &mut d, &arm, 2000);
        assert!(drift < 1e-3, "{name}: drift {drift} rad");
        assert!((d.time() - 2.0).abs() < 1e-9, "{name}: 2000 steps of 1 ms");
        assert_eq!(d.warnings().instability(), 0);
    }
}

#[test]
fn gravity_compensation_is_what_makes_the_hold_precise() {
    // Documents why the model expects the controller's gravity compensation.
    let (m, mut d, arm) = load("panda");
    let mut sag = 0.0f64;
    for _ in 0..2000 {
        step(&m, &mut d).expect("step");
        let q = arm.q(&d);
        for i in 0..panda::NJ {
            sag = sag.max((q[i] - panda::HOME_Q[i]).abs());
        }
    }
    let (m, mut d, arm) = load("panda");
    let held = hold(&m, &mut d, &arm, 2000);
    eprintln!("2 s at home: max drift {sag:e} rad without, {held:e} rad with gravity compensation");
    assert!(
        sag < 0.05,
        "the servos alone still hold the arm roughly: {sag}"
    );
    assert!(
        held * 10.0 < sag,
        "compensation reduces drift ten-fold: {held} vs {sag}"
    );
}

#[test]
fn ten_seconds_of_stepping_stay_finite_and_cubes_stay_put() {
    let (m, mut d, arm) = load("place");
    let cube = m.body("cube0").expect("cube0");
    let start = d.body_pos(cube);
    let drift = hold(&m, &mut d, &arm, 10_000);
    assert!(d.qpos().iter().chain(d.qvel()).all(|x| x.is_finite()));
    assert!(drift < 1e-3, "drift {drift}");
    assert!(
        (d.body_pos(cube) - start).norm() < 1e-3,
        "cube moved {}",
        (d.body_pos(cube) - start).norm()
    );
    assert_eq!(d.warnings().instability(), 0);
}

#[test]
fn tcp_jacobian_matches_central_finite_differences() {
    let (m, mut d, arm) = load("place");
    let mut scratch = JacobianScratch::new(&m);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let h = 1e-6;
    let mut worst = 0.0f64;
    for _ in 0..20 {
        let q0 = panda::Vector7::from_fn(|i, _| rng.gen_range(panda::Q_MIN[i]..=panda::Q_MAX[i]));
        arm.set_q(&mut d, &q0);
        kinematics(&m, &mut d);
        let mut jac = Matrix6x7::zeros();
        arm.tcp_jacobian(&m, &mut d, &mut scratch, &mut jac)
            .expect("jacobian");
        for j in 0..panda::NJ {
            let mut qp = q0;
            qp[j] += h;
            arm.set_q(&mut d, &qp);
            kinematics(&m, &mut d);
            let (pp, rp) = (d.site_pos(arm.tcp), d.site_rot(arm.tcp));
            let mut qm = q0;
            qm[j] -= h;
            arm.set_q(&mut d, &qm);
            kinematics(&m, &mut d);
            let (pm, rm) = (d.site_pos(arm.tcp), d.site_rot(arm.tcp));
            let v = (pp - pm) / (2.0 * h);
            // World angular velocity: vee of the skew part of R+ R-^T, over 2h.
            let dr = rp * rm.transpose();
            let w = nalgebra::Vector3::new(
                dr[(2, 1)] - dr[(1, 2)],
                dr[(0, 2)] - dr[(2, 0)],
                dr[(1, 0)] - dr[(0, 1)],
            ) / (4.0 * h);
            for r in 0..3 {
                worst = worst
                    .max((jac[(r, j)] - v[r]).abs())
                    .max((jac[(r + 3, j)] - w[r]).abs());
            }
        }
    }
    assert!(worst <= 1e-6, "Jacobian vs finite differences: {worst:e}");
    // The Jacobian is not trivially zero.
    let mut jac = Matrix6x7::zeros();
    arm.set_q(&mut d, &panda::Vector7::from(panda::HOME_Q));
    kinematics(&m, &mut d);
    arm.tcp_jacobian(&m, &mut d, &mut scratch, &mut jac)
        .expect("jacobian");
    assert!(jac.norm() > 0.5);
}
