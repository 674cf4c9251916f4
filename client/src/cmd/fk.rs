//! `mimic fk`: forward kinematics of the project's Panda model (no daemon needed).

use anyhow::Context;
use mimic_sim::{kinematics, panda, Data, Model};
use serde::Serialize;

use crate::exit::{Exit, UNAVAILABLE};
use crate::Global;

/// Arguments of `mimic fk`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  mimic fk --q 0,-0.785398,0,-2.356194,0,1.570796,0.785398\n  \
mimic fk --json --q=0,0,0,-1.57,0,1.57,0.785",
    after_long_help = concat!(
        "Print the pose of the Panda's tool centre point (the `tcp` site, between the \
fingertips) for seven joint angles, computed by MuJoCo on the project's model \
(sim/models/panda.xml). Position in metres in the world frame (z = 0 is the table top, the \
robot base at the origin facing +x); orientation as a unit quaternion w, x, y, z.\n\n\
Joint angles outside Franka's limits are still evaluated, with a warning on stderr.",
        "\n\nExit codes: 0 ok, 1 the model failed to load, 2 bad --q (count, not a number, NaN) or unknown model.\n\n",
        "Examples:\n  mimic fk --q 0,-0.785398,0,-2.356194,0,1.570796,0.785398\n  \
mimic fk --json --q=0,0,0,-1.57,0,1.57,0.785"
    )
)]
pub struct Args {
    /// Seven joint angles in radians, joint1..joint7, separated by commas.
    #[arg(long, value_name = "Q1,..,Q7", allow_hyphen_values = true)]
    pub q: String,
    /// Model to evaluate: `panda`, `digits`, `place`, or a path to an MJCF file with the Panda.
    #[arg(long, default_value = "panda", value_name = "SCENE|PATH")]
    pub model: String,
}

/// A TCP pose as printed by `mimic fk --json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Position (m), world frame.
    pub pos: [f64; 3],
    /// Orientation quaternion (w, x, y, z), with w ≥ 0.
    pub quat_wxyz: [f64; 4],
}

/// Parses "q1,...,q7" into joint angles; the error says what is wrong and carries exit code 2.
pub fn parse_q(text: &str) -> Result<[f64; panda::NJ], Exit> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != panda::NJ {
        return Err(Exit::new(
            UNAVAILABLE,
            format!(
                "--q needs {} comma-separated joint angles (rad), got {}: {text:?}",
                panda::NJ,
                parts.len()
            ),
        ));
    }
    let mut q = [0.0; panda::NJ];
    for (i, p) in parts.iter().enumerate() {
        let v: f64 = p.parse().map_err(|_| {
            Exit::new(
                UNAVAILABLE,
                format!("--q: joint{} value {p:?} is not a number", i + 1),
            )
        })?;
        if !v.is_finite() {
            return Err(Exit::new(
                UNAVAILABLE,
                format!("--q: joint{} value {p:?} is not finite", i + 1),
            ));
        }
        q[i] = v;
    }
    Ok(q)
}

/// The `tcp` pose of `model` at arm configuration `q` (other coordinates at their defaults).
pub fn tcp_pose(model: &Model, q: &[f64; panda::NJ]) -> anyhow::Result<Pose> {
    let arm = panda::Arm::new(model).context("the model does not contain the project's Panda")?;
    let mut d = Data::new(model)?;
    arm.set_q(&mut d, &panda::Vector7::from(*q));
    kinematics(model, &mut d);
    let (p, r) = arm.tcp_pose(&d);
    let mut w = [r.w, r.i, r.j, r.k];
    if w[0] < 0.0 {
        w.iter_mut().for_each(|x| *x = -*x);
    }
    Ok(Pose {
        pos: [p.x, p.y, p.z],
        quat_wxyz: w,
    })
}

/// Runs `mimic fk`.
pub fn run(args: &Args, global: &Global) -> anyhow::Result<()> {
    let q = parse_q(&args.q)?;
    let path =
        mimic_sim::scene_path(&args.model).map_err(|e| Exit::new(UNAVAILABLE, e.to_string()))?;
    let model = Model::from_xml(&path).with_context(|| format!("loading {}", path.display()))?;
    let pose = tcp_pose(&model, &q)?;
    for (i, (&qi, (&lo, &hi))) in q
        .iter()
        .zip(panda::Q_MIN.iter().zip(&panda::Q_MAX))
        .enumerate()
    {
        if qi < lo || qi > hi {
            eprintln!(
                "mimic: warning: joint{} = {qi} is outside Franka's limits [{lo}, {hi}]",
                i + 1
            );
        }
    }
    if global.json {
        println!("{}", serde_json::to_string(&pose)?);
    } else {
        let [x, y, z] = pose.pos;
        let [w, qx, qy, qz] = pose.quat_wxyz;
        println!("tcp position (m):      x {x:.6}  y {y:.6}  z {z:.6}");
        println!("tcp orientation (wxyz): {w:.6} {qx:.6} {qy:.6} {qz:.6}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_q_rejects_wrong_count_and_nan() {
        assert!(parse_q("0,0,0,0,0,0,0").is_ok());
        assert_eq!(parse_q("-1, 2,3,4,5,6,7").expect("ok")[0], -1.0);
        assert!(parse_q("0,0,0")
            .expect_err("count")
            .message
            .contains("got 3"));
        assert!(parse_q("0,0,0,0,0,0,NaN")
            .expect_err("nan")
            .message
            .contains("joint7"));
        assert!(parse_q("0,0,x,0,0,0,0")
            .expect_err("text")
            .message
            .contains("joint3"));
        assert_eq!(parse_q("").expect_err("empty").code, UNAVAILABLE);
    }
}
