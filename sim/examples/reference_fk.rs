//! Writes the forward-kinematics fixture `tests/fixtures/panda_reference_fk.csv` from a reference
//! Panda model (the MuJoCo Menagerie Panda, meshes removed, with a `tcp` site 0.1034 m past the
//! hand). The fixture is what `tests/fk_reference.rs` compares our own model against; the
//! reference model itself is not part of this repository.
//!
//! ```text
//! cargo run -p mimic-sim --example reference_fk -- panda_menagerie_kinematic.xml \
//!     > sim/tests/fixtures/panda_reference_fk.csv
//! ```
//!
//! Configurations: q = 0 (the hand mount), home, the lower and the upper limits, then 100 uniform
//! draws within the limits from ChaCha8 seeded with 0x5eed.

use mimic_sim::{kinematics, panda, Data, Model};
use rand::{Rng, SeedableRng};

/// Every configuration of the fixture, in order.
fn configurations() -> Vec<[f64; 7]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
    let mut configs = vec![[0.0; 7], panda::HOME_Q, panda::Q_MIN, panda::Q_MAX];
    for _ in 0..100 {
        configs.push(std::array::from_fn(|i| {
            rng.gen_range(panda::Q_MIN[i]..=panda::Q_MAX[i])
        }));
    }
    configs
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: reference_fk MODEL.xml > panda_reference_fk.csv")?;
    let m = Model::from_xml(&path)?;
    let mut d = Data::new(&m)?;
    let qadr: Vec<usize> = panda::JOINT_NAMES
        .iter()
        .map(|n| m.joint(n).map(|j| m.joint_qpos_adr(j)))
        .collect::<Result<_, _>>()?;
    let tcp = m.site(panda::TCP_SITE)?;
    let link7 = m.body(panda::LINK_NAMES[7])?;
    println!(
        "# Forward kinematics of the MuJoCo Menagerie Panda (Apache-2.0, Google DeepMind), meshes"
    );
    println!("# removed, tcp site at z = 0.1034 m in the hand body. Written by sim/examples/reference_fk.rs.");
    println!("# q1..q7 (rad); tcp position (m); tcp rotation matrix, row-major; link7 position (m); link7 quaternion w,x,y,z");
    let mut header: Vec<String> = (1..=7).map(|i| format!("q{i}")).collect();
    header.extend(["tcp_x", "tcp_y", "tcp_z"].map(String::from));
    header.extend((0..9).map(|k| format!("tcp_r{}{}", k / 3, k % 3)));
    header.extend(
        [
            "flange_x",
            "flange_y",
            "flange_z",
            "flange_qw",
            "flange_qx",
            "flange_qy",
            "flange_qz",
        ]
        .map(String::from),
    );
    println!("{}", header.join(","));
    for q in configurations() {
        for (adr, qi) in qadr.iter().zip(&q) {
            d.qpos_mut()[*adr] = *qi;
        }
        kinematics(&m, &mut d);
        let p = d.site_pos(tcp);
        let r = d.site_rot(tcp);
        let fp = d.body_pos(link7);
        let fq = d.body_quat(link7);
        let mut row: Vec<f64> = q.to_vec();
        row.extend(p.iter());
        row.extend((0..9).map(|k| r[(k / 3, k % 3)]));
        row.extend(fp.iter());
        row.extend([fq.w, fq.i, fq.j, fq.k]);
        let cells: Vec<String> = row.iter().map(|v| format!("{v:?}")).collect();
        println!("{}", cells.join(","));
    }
    Ok(())
}
