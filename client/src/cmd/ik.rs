//! `mimic ik`: inverse kinematics for a TCP pose, by the daemon on its model, or offline on the
//! project's model (`--offline`, or when no daemon serves the instance) with the daemon's own
//! solver and answer ([`mimic_daemon::supervisor::planning::answer_ik`]), so both print the same.

use anyhow::Context;
use mimic_daemon::feasibility::FeasibilityOptions;
use mimic_daemon::global_ik::GlobalIk;
use mimic_daemon::supervisor::planning::answer_ik;
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::{Data, Model};

use crate::cmd::control::{numbers, print_json, target, to_exit, CONNECT_TIMEOUT};
use crate::exit::{self, Exit};
use crate::ipc::{ik_request, ClientError, DaemonClient, IkAnswer, Ports};
use crate::Global;

/// `mimic ik`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:\n  \
mimic ik --pose 0.5,0,0.3,0,1,0,0\n  \
mimic ik --offline --json --pose 0.5,0.1,0.2,0,1,0,0 --seed-q 0,-0.785,0,-2.356,0,1.571,0.785\n\n\
Exit codes: 0 solved, 2 bad --pose/--seed-q or unknown --model, 3 unreachable inside the joint \
limits (the answer is printed with its smallest residual).")]
pub struct IkArgs {
    /// TCP pose x,y,z,qw,qx,qy,qz (metres, unit quaternion).
    #[arg(long, allow_hyphen_values = true)]
    pub pose: String,
    /// Joint angles q1..q7 (rad) the answer should stay near (default: the arm's current
    /// configuration; offline: home).
    #[arg(long, allow_hyphen_values = true)]
    pub seed_q: Option<String>,
    /// Solve here on the project's model instead of asking the daemon (also what happens when
    /// no daemon serves the instance).
    #[arg(long)]
    pub offline: bool,
    /// Model of an offline solve: `digits`, `place`, `panda` or a path to an MJCF file with the
    /// Panda (default: the scene a daemon loads by default).
    #[arg(long, value_name = "SCENE|PATH", default_value = mimic_daemon::config::DEFAULT_SCENE)]
    pub model: String,
}

/// Runs `mimic ik`.
pub fn run(a: &IkArgs, global: &Global) -> anyhow::Result<()> {
    let p = numbers(&a.pose, "--pose", &[7])?;
    let mut pose = [0.0; 7];
    pose.copy_from_slice(&p);
    let seed = match &a.seed_q {
        Some(s) => {
            let q = numbers(s, "--seed-q", &[7])?;
            let mut out = [0.0; 7];
            out.copy_from_slice(&q);
            Some(out)
        }
        None => None,
    };
    let ans = if a.offline {
        offline(a, pose, seed)?
    } else {
        match DaemonClient::connect_to(&target(global)?, Ports::COMMANDS, CONNECT_TIMEOUT) {
            Ok(mut client) => client.ik(pose, seed).map_err(to_exit)?,
            Err(ClientError::NoDaemon { instance }) => {
                eprintln!(
                    "mimic: no mimicd serves instance {instance:?}: solving offline on the {} model",
                    a.model
                );
                offline(a, pose, seed)?
            }
            Err(e) => return Err(to_exit(e)),
        }
    };
    if global.json {
        print_json(&serde_json::to_value(ans)?);
    } else {
        let q: Vec<String> = ans.q.iter().map(|v| format!("{v:.6}")).collect();
        println!(
            "q = {}  (residual {:.2e} m, {:.2e} rad, {} iterations{})",
            q.join(","),
            ans.residual_pos_m,
            ans.residual_rot_rad,
            ans.iterations,
            if ans.converged { "" } else { ", UNREACHABLE" }
        );
    }
    if !ans.converged {
        return Err(Exit::new(
            exit::REJECTED,
            format!(
                "pose unreachable inside the joint limits: smallest residual {:.3} mm, {:.4} rad",
                ans.residual_pos_m * 1e3,
                ans.residual_rot_rad
            ),
        )
        .into());
    }
    Ok(())
}

/// The daemon's answer to the same request, computed here on `a.model` (no seed: home, as on a
/// daemon that has not moved yet).
fn offline(a: &IkArgs, pose: [f64; 7], seed: Option<[f64; 7]>) -> anyhow::Result<IkAnswer> {
    let req = ik_request(pose, seed).map_err(to_exit)?.ik;
    let path =
        mimic_sim::scene_path(&a.model).map_err(|e| Exit::new(exit::UNAVAILABLE, e.to_string()))?;
    let m = Model::from_xml(&path).with_context(|| format!("loading {}", path.display()))?;
    let mut d = Data::new(&m).context("allocating MuJoCo data")?;
    let arm = Arm::new(&m)
        .with_context(|| format!("{} does not contain the project's Panda", path.display()))?;
    // The daemon's planner configuration (its defaults), so both answer alike.
    let opts = FeasibilityOptions::default();
    let mut ik = GlobalIk::new(&m, &arm, opts.global_ik, opts.ik.posture);
    let seed = if req.has_seed == 1 {
        Vector7::from(req.seed_q)
    } else {
        Vector7::from(panda::HOME_Q)
    };
    Ok(IkAnswer::from(answer_ik(
        &mut ik,
        &m,
        &mut d,
        &req.pose,
        &seed,
        req.max_iters,
    )))
}
