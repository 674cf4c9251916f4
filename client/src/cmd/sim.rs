//! `mimic sim`: run a scene headless from `home` with the servos holding it.

use std::time::Instant;

use anyhow::Context;
use mimic_sim::{forward, panda, step, Data, Model};
use serde::Serialize;

use crate::exit::{Exit, UNAVAILABLE};
use crate::Global;

/// Arguments of `mimic sim`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  mimic sim --scene digits --seconds 2\n  \
mimic sim --scene place --seconds 10 --json\n  mimic sim --scene ./my_scene.xml --seconds 1 --no-gravity-compensation",
    after_long_help = concat!(
        "Load a scene, reset it to the `home` keyframe and step MuJoCo (1 ms per step) \
for the given simulated time, as fast as possible, with the position servos commanding `home` \
and gravity compensated through qfrc_applied (what the model expects from a controller). \
Reports the simulation speed, the final TCP pose and the largest joint drift from `home`: a \
quick check that MuJoCo, the model and the machine work.",
        "\n\nExit codes: 0 ok, 1 the scene failed to load or the simulation became unstable, 2 bad --seconds or unknown scene.\n\n",
        "Examples:\n  mimic sim --scene digits --seconds 2\n  \
mimic sim --scene place --seconds 10 --json\n  mimic sim --scene ./my_scene.xml --seconds 1 --no-gravity-compensation"
    )
)]
pub struct Args {
    /// Scene: `digits`, `place`, `panda` (robot only), or a path to an MJCF file with the Panda.
    #[arg(long, default_value = "digits", value_name = "SCENE|PATH")]
    pub scene: String,
    /// Simulated time to run, in seconds (> 0, at most 3600).
    #[arg(
        long,
        default_value_t = 2.0,
        value_name = "S",
        allow_negative_numbers = true
    )]
    pub seconds: f64,
    /// Hold with the servos alone (shows the sag the model has without a controller).
    #[arg(long)]
    pub no_gravity_compensation: bool,
}

/// Result of a `mimic sim` run (the `--json` output).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The scene file.
    pub scene: String,
    /// Steps taken.
    pub steps: u64,
    /// Simulated time at the end (s).
    pub sim_seconds: f64,
    /// Wall-clock time spent stepping (s).
    pub wall_seconds: f64,
    /// Steps per wall-clock second.
    pub steps_per_second: f64,
    /// Simulated seconds per wall-clock second.
    pub realtime_factor: f64,
    /// Final TCP pose.
    pub tcp: super::fk::Pose,
    /// Largest |q_i - home_i| over the run and the arm joints (rad).
    pub max_joint_drift_rad: f64,
    /// Contacts at the end.
    pub contacts: usize,
    /// Whether gravity compensation was applied.
    pub gravity_compensation: bool,
}

/// Runs the hold simulation and returns its report.
pub fn simulate(args: &Args) -> anyhow::Result<Report> {
    if !args.seconds.is_finite() || args.seconds <= 0.0 || args.seconds > 3600.0 {
        return Err(Exit::new(
            UNAVAILABLE,
            format!("--seconds must be in (0, 3600], got {}", args.seconds),
        )
        .into());
    }
    let path =
        mimic_sim::scene_path(&args.scene).map_err(|e| Exit::new(UNAVAILABLE, e.to_string()))?;
    let m = Model::from_xml(&path).with_context(|| format!("loading scene {}", path.display()))?;
    let arm = panda::Arm::new(&m).context("the scene does not contain the project's Panda")?;
    let mut d = Data::new(&m)?;
    d.reset_keyframe(&m, panda::HOME_KEY)
        .context("the scene needs a `home` keyframe (see sim/models/scene_digits.xml)")?;
    forward(&m, &mut d)?;
    let home = panda::Vector7::from(panda::HOME_Q);
    arm.set_ctrl(&mut d, &home);
    let steps = (args.seconds / m.timestep()).round().max(1.0) as u64;
    let mut drift = 0.0f64;
    let start = Instant::now();
    for k in 0..steps {
        if !args.no_gravity_compensation {
            arm.compensate_gravity(&mut d);
        }
        step(&m, &mut d).with_context(|| format!("step {k} of {steps}"))?;
        drift = drift.max((arm.q(&d) - home).amax());
    }
    let wall = start.elapsed().as_secs_f64().max(1e-9);
    let (p, r) = arm.tcp_pose(&d);
    let mut quat = [r.w, r.i, r.j, r.k];
    if quat[0] < 0.0 {
        quat.iter_mut().for_each(|x| *x = -*x);
    }
    Ok(Report {
        scene: path.display().to_string(),
        steps,
        sim_seconds: d.time(),
        wall_seconds: wall,
        steps_per_second: steps as f64 / wall,
        realtime_factor: d.time() / wall,
        tcp: super::fk::Pose {
            pos: [p.x, p.y, p.z],
            quat_wxyz: quat,
        },
        max_joint_drift_rad: drift,
        contacts: d.contacts(),
        gravity_compensation: !args.no_gravity_compensation,
    })
}

/// Runs `mimic sim`.
pub fn run(args: &Args, global: &Global) -> anyhow::Result<()> {
    let r = simulate(args)?;
    if global.json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!("scene            {}", r.scene);
        println!(
            "simulated        {:.3} s in {} steps ({:.3} s wall)",
            r.sim_seconds, r.steps, r.wall_seconds
        );
        println!(
            "speed            {:.0} steps/s ({:.1}x real time)",
            r.steps_per_second, r.realtime_factor
        );
        let [x, y, z] = r.tcp.pos;
        let [w, qx, qy, qz] = r.tcp.quat_wxyz;
        println!(
            "final tcp        pos {x:.6} {y:.6} {z:.6}  quat(wxyz) {w:.6} {qx:.6} {qy:.6} {qz:.6}"
        );
        println!(
            "max joint drift  {:.3e} rad{}",
            r.max_joint_drift_rad,
            if r.gravity_compensation {
                ""
            } else {
                " (no gravity compensation)"
            }
        );
        println!("contacts         {}", r.contacts);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_home_in_the_digits_scene_and_rejects_bad_input() {
        let args = Args {
            scene: "digits".into(),
            seconds: 0.2,
            no_gravity_compensation: false,
        };
        let r = simulate(&args).expect("simulate");
        assert_eq!(r.steps, 200);
        assert!((r.sim_seconds - 0.2).abs() < 1e-9);
        assert!(
            r.max_joint_drift_rad < 1e-3,
            "drift {}",
            r.max_joint_drift_rad
        );
        assert!(
            (r.tcp.pos[2] - 0.4869).abs() < 1e-3,
            "home TCP height {:?}",
            r.tcp.pos
        );
        assert!(r.steps_per_second > 0.0);

        let bad = Args {
            scene: "digits".into(),
            seconds: f64::NAN,
            no_gravity_compensation: false,
        };
        let e = simulate(&bad).expect_err("nan seconds");
        assert_eq!(crate::exit::code_of(&e), UNAVAILABLE);
        let bad = Args {
            scene: "nowhere".into(),
            seconds: 1.0,
            no_gravity_compensation: false,
        };
        let e = simulate(&bad).expect_err("unknown scene");
        assert!(format!("{e:#}").contains("digits"));
    }
}
