//! The fingers really grasp a 4 cm cube by contact and friction and lift it off the table
//! (scene_place, real MuJoCo contacts; the arm follows joint targets from a small IK solve).

use mimic_sim::panda::{self, Arm, JacobianScratch, Matrix6x7, Vector7};
use mimic_sim::{forward, kinematics, scene_path, step, Data, Model};
use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};

/// Damped-least-squares IK for the TCP to (p, home orientation), on a scratch `Data`.
fn ik(
    m: &Model,
    arm: &Arm,
    target: Vector3<f64>,
    rot: UnitQuaternion<f64>,
    q0: Vector7,
) -> Vector7 {
    let mut d = Data::new(m).expect("data");
    let mut q = q0;
    let mut jac = Matrix6x7::zeros();
    let mut scratch = JacobianScratch::new(m);
    for _ in 0..200 {
        arm.set_q(&mut d, &q);
        kinematics(m, &mut d);
        let (p, r) = arm.tcp_pose(&d);
        let e_rot = (rot * r.inverse()).scaled_axis();
        let e = Vector6::new(
            target.x - p.x,
            target.y - p.y,
            target.z - p.z,
            e_rot.x,
            e_rot.y,
            e_rot.z,
        );
        if e.norm() < 1e-10 {
            break;
        }
        arm.tcp_jacobian(m, &mut d, &mut scratch, &mut jac)
            .expect("jacobian");
        let jjt = jac * jac.transpose() + Matrix6::identity() * 1e-6;
        let dq = jac.transpose() * jjt.cholesky().expect("spd").solve(&e);
        q += dq;
    }
    arm.set_q(&mut d, &q);
    kinematics(m, &mut d);
    assert!(
        (arm.tcp_pose(&d).0 - target).norm() < 1e-6,
        "IK reached {target}"
    );
    assert!(
        panda::within_limits(&q.into()),
        "IK solution within limits: {q}"
    );
    q
}

fn smooth(a: &Vector7, b: &Vector7, s: f64) -> Vector7 {
    let s = s.clamp(0.0, 1.0);
    let s = s * s * (3.0 - 2.0 * s);
    a + (b - a) * s
}

#[test]
fn fingers_grasp_and_lift_a_cube() {
    let m = Model::from_xml(scene_path("place").expect("place")).expect("load");
    let mut d = Data::new(&m).expect("data");
    d.reset_keyframe(&m, "home").expect("home");
    forward(&m, &mut d).expect("forward");
    let arm = Arm::new(&m).expect("arm");
    let cube = m.body("cube0").expect("cube0");
    let c0 = d.body_pos(cube);
    let home = Vector7::from(panda::HOME_Q);
    let rot = arm.tcp_pose(&d).1;
    // The fingers close along world y, across the cube's faces.
    let hand_y = d.body_quat(arm.hand) * Vector3::y();
    assert!(hand_y.y.abs() > 0.999, "finger axis {hand_y}");

    let q_pre = ik(&m, &arm, Vector3::new(c0.x, c0.y, 0.12), rot, home);
    let q_grasp = ik(&m, &arm, Vector3::new(c0.x, c0.y, 0.015), rot, q_pre);
    let q_lift = ik(&m, &arm, Vector3::new(c0.x, c0.y, 0.15), rot, q_grasp);

    // (duration s, from, to, gripper opening)
    let phases = [
        (1.0, home, q_pre, 0.04),
        (0.8, q_pre, q_grasp, 0.04),
        (0.6, q_grasp, q_grasp, 0.0),
        (1.0, q_grasp, q_lift, 0.0),
        (0.5, q_lift, q_lift, 0.0),
    ];
    let pads = [
        m.geom("left_pad").expect("pad"),
        m.geom("right_pad").expect("pad"),
    ];
    let cube_geom = m.geom("cube0").expect("cube geom");
    let mut pad_contacts = 0;
    for (duration, from, to, grip) in phases {
        let n = (duration / m.timestep()).round() as usize;
        for k in 0..n {
            arm.set_ctrl(&mut d, &smooth(&from, &to, (k + 1) as f64 / n as f64));
            arm.set_gripper(&mut d, grip);
            arm.compensate_gravity(&mut d);
            step(&m, &mut d).unwrap_or_else(|e| panic!("{e}"));
        }
    }
    for i in 0..d.contacts() {
        let c = d.contact(i).expect("contact");
        if pads.iter().any(|p| {
            (c.geom1 == *p && c.geom2 == cube_geom) || (c.geom2 == *p && c.geom1 == cube_geom)
        }) {
            pad_contacts += 1;
        }
    }
    let c1 = d.body_pos(cube);
    let tcp = arm.tcp_pose(&d).0;
    eprintln!(
        "cube lifted to {c1:?}, TCP {tcp:?}, opening {:.4}",
        arm.gripper_opening(&d)
    );
    assert!(c1.z > 0.12, "cube lifted with the hand: z = {}", c1.z);
    assert!((c1 - tcp).norm() < 0.02, "cube stays between the fingers");
    assert!(
        (arm.gripper_opening(&d) - 0.02).abs() < 2e-3,
        "fingers stopped by the 4 cm cube: {}",
        arm.gripper_opening(&d)
    );
    assert!(
        pad_contacts >= 2,
        "both pads touch the cube ({pad_contacts} contacts)"
    );
}
