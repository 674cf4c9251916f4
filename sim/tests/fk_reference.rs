//! Forward kinematics of our `tcp` site equals the reference Panda's (MuJoCo Menagerie skeleton)
//! at random configurations within the joint limits. The reference poses are a committed fixture
//! (`fixtures/panda_reference_fk.csv`, written once by `examples/reference_fk.rs` from the Menagerie
//! model); nothing outside this repository is read.
//!
//! Orientation: our hand is mounted at exactly -pi/4 about the flange z axis; the reference
//! writes that mount as the 7-digit quaternion (0.9238795, 0, 0, -0.3826834), which is
//! -pi/4 + 4.7e-8 rad. The test measures that rounding from the reference model itself, checks it
//! is only rounding (< 1e-7 rad, about the tool axis), and compares orientations to 1e-9 rad with
//! it removed. The flange (link7) frames, which carry no such rounding, are compared directly.

use mimic_sim::{kinematics, panda, scene_path, Data, Model};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Reference poses computed once from the Menagerie Panda by `examples/reference_fk.rs`.
const REFERENCE: &str = include_str!("fixtures/panda_reference_fk.csv");

/// One row of the fixture: a configuration and the reference model's poses there.
struct Reference {
    q: [f64; 7],
    tcp_pos: Vector3<f64>,
    tcp_rot: Matrix3<f64>,
    flange_pos: Vector3<f64>,
    flange_quat: UnitQuaternion<f64>,
}

fn reference_rows() -> Vec<Reference> {
    let mut lines = REFERENCE.lines().filter(|l| !l.starts_with('#'));
    let header = lines.next().expect("fixture header");
    assert_eq!(header.split(',').count(), 26, "fixture columns");
    lines
        .enumerate()
        .map(|(i, l)| {
            let v: Vec<f64> = l
                .split(',')
                .map(|c| {
                    c.parse()
                        .unwrap_or_else(|e| panic!("fixture row {i}: {c:?}: {e}"))
                })
                .collect();
            assert_eq!(v.len(), 26, "fixture row {i}");
            Reference {
                q: std::array::from_fn(|k| v[k]),
                tcp_pos: Vector3::new(v[7], v[8], v[9]),
                tcp_rot: Matrix3::from_row_slice(&v[10..19]),
                flange_pos: Vector3::new(v[19], v[20], v[21]),
                flange_quat: UnitQuaternion::from_quaternion(Quaternion::new(
                    v[22], v[23], v[24], v[25],
                )),
            }
        })
        .collect()
}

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

    fn pose(&mut self, q: &[f64; 7]) -> (Vector3<f64>, Matrix3<f64>) {
        for (adr, qi) in self.qadr.iter().zip(q) {
            self.d.qpos_mut()[*adr] = *qi;
        }
        kinematics(&self.m, &mut self.d);
        (self.d.site_pos(self.tcp), self.d.site_rot(self.tcp))
    }

    fn flange(&self) -> (Vector3<f64>, UnitQuaternion<f64>) {
        (self.d.body_pos(self.link7), self.d.body_quat(self.link7))
    }
}

/// Angle (rad) of the hand mount about the flange z axis, from the TCP and flange frames at q = 0.
fn hand_mount(tcp_rot: &Matrix3<f64>, flange: &UnitQuaternion<f64>) -> f64 {
    let rel = flange.to_rotation_matrix().matrix().transpose() * tcp_rot;
    let axis_err = (rel.column(2) - Vector3::z()).norm();
    assert!(
        axis_err < 1e-12,
        "hand mount must be a pure rotation about z"
    );
    rel[(1, 0)].atan2(rel[(0, 0)])
}

/// Rotation angle of `r`, accurate near zero (acos of the trace loses half the digits there).
fn rotation_angle(r: Matrix3<f64>) -> f64 {
    let s = Vector3::new(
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
    let reference = reference_rows();
    assert_eq!(
        reference.len(),
        104,
        "q = 0, home, both limits and 100 random configurations"
    );
    assert_eq!(
        reference[0].q, [0.0; 7],
        "the fixture starts at q = 0 (the hand mount)"
    );
    assert_eq!(reference[1].q, panda::HOME_Q, "then home");
    let mut ours = Fk::new(&scene_path("panda").expect("panda"));
    let (_, r0) = ours.pose(&[0.0; 7]);
    let ours_mount = hand_mount(&r0, &ours.flange().1);
    let ref_mount = hand_mount(&reference[0].tcp_rot, &reference[0].flange_quat);
    assert!(
        (ours_mount + std::f64::consts::FRAC_PI_4).abs() < 1e-15,
        "our hand is at -pi/4: {ours_mount}"
    );
    let delta = ref_mount - ours_mount;
    assert!(
        delta.abs() < 1e-7,
        "reference hand mount differs by more than rounding: {delta:e}"
    );
    // Rotation that maps our TCP frame onto the reference's (about the common tool z axis).
    let fix = *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), delta).matrix();
    let (mut worst_p, mut worst_r, mut worst_flange, mut worst_raw) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut spread = 0.0f64;
    let (p0, _) = ours.pose(&panda::HOME_Q);
    for row in &reference {
        let (p, r) = ours.pose(&row.q);
        let (pr, rr) = (row.tcp_pos, row.tcp_rot);
        worst_p = worst_p.max((p - pr).norm());
        // Angle of the relative rotation R_ref^T R (with the reference's mount rounding removed).
        worst_r = worst_r.max(rotation_angle(rr.transpose() * r * fix));
        worst_raw = worst_raw.max(rotation_angle(rr.transpose() * r));
        let (fp, fq) = ours.flange();
        worst_flange = worst_flange
            .max((fp - row.flange_pos).norm())
            .max(rotation_angle(
                row.flange_quat.to_rotation_matrix().matrix().transpose()
                    * fq.to_rotation_matrix().matrix(),
            ));
        assert!(
            (r.transpose() * r - Matrix3::identity()).norm() < 1e-12,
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
    eprintln!("FK vs reference over {} configs: pos {worst_p:e} m, rot {worst_r:e} rad (raw {worst_raw:e}), flange {worst_flange:e}", reference.len());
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
