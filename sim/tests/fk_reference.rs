//! Forward kinematics of our `tcp` site equals the reference Panda's (MuJoCo Menagerie skeleton)
//! at random configurations within the joint limits.
//!
//! Orientation: our hand is mounted at exactly -pi/4 about the flange z axis; the reference
//! writes that mount as the 7-digit quaternion (0.9238795, 0, 0, -0.3826834), which is
//! -pi/4 + 4.7e-8 rad. The test measures that rounding from the reference model itself, checks it
//! is only rounding (< 1e-7 rad, about the tool axis), and compares orientations to 1e-9 rad with
//! it removed. The flange (link7) frames, which carry no such rounding, are compared directly.

use mimic_sim::{kinematics, panda, scene_path, Data, Model};
use rand::{Rng, SeedableRng};

const REFERENCE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/reference/panda_menagerie_kinematic.xml"
);

struct Fk {
    m: Model,
    d: Data,
    qadr: [usize; 7],
    tcp: mimic_sim::SiteId,
    link7: mimic_sim::BodyId,
}

impl Fk {
    fn new(path: &std::path::Path) -> Fk {
        let m = Model::from_xml(path).unwrap_or_else(|e| panic!("{e}"));
        let d = Data::new(&m).expect("data");
        let qadr = std::array::from_fn(|i| {
            m.joint_qpos_adr(m.joint(panda::JOINT_NAMES[i]).expect("joint"))
        });
        let tcp = m.site("tcp").expect("tcp site");
        let link7 = m.body("link7").expect("link7");
        Fk {
            m,
            d,
            qadr,
            tcp,
            link7,
        }
    }

    fn pose(&mut self, q: &[f64; 7]) -> (nalgebra::Vector3<f64>, nalgebra::Matrix3<f64>) {
        for (adr, qi) in self.qadr.iter().zip(q) {
            self.d.qpos_mut()[*adr] = *qi;
        }
        kinematics(&self.m, &mut self.d);
        (self.d.site_pos(self.tcp), self.d.site_rot(self.tcp))
    }

    fn flange(&self) -> (nalgebra::Vector3<f64>, nalgebra::UnitQuaternion<f64>) {
        (self.d.body_pos(self.link7), self.d.body_quat(self.link7))
    }
}

/// Angle (rad) of the hand mount about the flange z axis, measured from the model's FK at q = 0.
fn hand_mount(fk: &mut Fk) -> f64 {
    let (_, r) = fk.pose(&[0.0; 7]);
    fk.pose(&[0.0; 7]);
    let (_, flange) = fk.flange();
    let rel = flange.to_rotation_matrix().matrix().transpose() * r;
    let axis_err = (rel.column(2) - nalgebra::Vector3::z()).norm();
    assert!(
        axis_err < 1e-12,
        "hand mount must be a pure rotation about z"
    );
    rel[(1, 0)].atan2(rel[(0, 0)])
}

/// Rotation angle of `r`, accurate near zero (acos of the trace loses half the digits there).
fn rotation_angle(r: nalgebra::Matrix3<f64>) -> f64 {
    let s = nalgebra::Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    )
    .norm()
        / 2.0;
    let c = (r.trace() - 1.0) / 2.0;
    s.atan2(c)
}

#[test]
fn tcp_matches_reference_model_at_random_configurations() {
    let mut ours = Fk::new(&scene_path("panda").expect("panda"));
    let mut reference = Fk::new(std::path::Path::new(REFERENCE));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
    let mut configs: Vec<[f64; 7]> = vec![panda::HOME_Q, panda::Q_MIN, panda::Q_MAX];
    for _ in 0..100 {
        configs.push(std::array::from_fn(|i| {
            rng.gen_range(panda::Q_MIN[i]..=panda::Q_MAX[i])
        }));
    }
    let ours_mount = hand_mount(&mut ours);
    let ref_mount = hand_mount(&mut reference);
    assert!(
        (ours_mount + std::f64::consts::FRAC_PI_4).abs() < 1e-15,
        "our hand is at -pi/4: {ours_mount}"
    );
    let delta = ref_mount - ours_mount;
    assert!(
        delta.abs() < 1e-7,
        "reference hand mount differs by more than rounding: {delta:e}"
    );
    // Rotation that maps our TCP frame onto the reference's (about the shared tool z axis).
    let fix = *nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), delta).matrix();
    let (mut worst_p, mut worst_r, mut worst_flange, mut worst_raw) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut spread = 0.0f64;
    let (p0, _) = ours.pose(&panda::HOME_Q);
    for q in &configs {
        let (p, r) = ours.pose(q);
        let (pr, rr) = reference.pose(q);
        worst_p = worst_p.max((p - pr).norm());
        // Angle of the relative rotation R_ref^T R (with the reference's mount rounding removed).
        let angle = rotation_angle;
        worst_r = worst_r.max(angle(rr.transpose() * r * fix));
        worst_raw = worst_raw.max(angle(rr.transpose() * r));
        let ((fp, fq), (fpr, fqr)) = (ours.flange(), reference.flange());
        worst_flange = worst_flange.max((fp - fpr).norm()).max(rotation_angle(
            fqr.to_rotation_matrix().matrix().transpose() * fq.to_rotation_matrix().matrix(),
        ));
        assert!(
            (r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-12,
            "orthonormal"
        );
        spread = spread.max((p - p0).norm());
    }
    assert!(
        worst_p <= 1e-9,
        "worst TCP position difference {worst_p:e} m"
    );
    assert!(
        worst_r <= 1e-9,
        "worst TCP orientation difference {worst_r:e} rad"
    );
    assert!(
        worst_flange <= 1e-9,
        "worst flange pose difference {worst_flange:e}"
    );
    assert!(
        worst_raw <= 1e-7,
        "raw TCP orientation difference {worst_raw:e} rad"
    );
    eprintln!("FK vs reference over {} configs: pos {worst_p:e} m, rot {worst_r:e} rad (raw {worst_raw:e}), flange {worst_flange:e}", configs.len());
    // The sample really exercised the workspace (guards against FK that ignores q).
    assert!(spread > 0.5, "TCP spread {spread} m");
}

#[test]
fn home_tcp_points_down_in_front_of_the_robot() {
    let mut ours = Fk::new(&scene_path("digits").expect("digits"));
    let (p, r) = ours.pose(&panda::HOME_Q);
    // Franka's well-known home pose: TCP about 0.307 m in front, 0.487 m above the base, z down.
    assert!(
        (p.x - 0.3069).abs() < 1e-3 && p.y.abs() < 1e-9 && (p.z - 0.4869).abs() < 1e-3,
        "home TCP {p}"
    );
    assert!(
        (r.column(2) - nalgebra::Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-9,
        "tool z axis points down"
    );
}
