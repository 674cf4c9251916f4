//! A skill's plan as the daemon would execute it, without a daemon: the skill checked as the
//! daemon checks a push, the run request conditioned as the daemon conditions it, and the
//! feasibility dry run of the daemon's planner (the loop's IK, tick by tick) recording the joint
//! command of every tick. What `mimic render SKILL.json` shows.

use anyhow::Context;
use mimic_daemon::feasibility::FeasibilityOptions;
use mimic_daemon::plan;
use mimic_daemon::rt::RtConfig;
use mimic_daemon::supervisor::condition;
use mimic_daemon::supervisor::planning::Planner;
use mimic_daemon::supervisor::store::StoredSkill;
use mimic_promp::skill::SkillFile;
use mimic_shm_schema::SkillMessage;
use mimic_sim::panda::{self, Arm, Vector7};
use mimic_sim::{scene, scene_path, Data, Model};

use super::replay::{band_of_targets, State};
use crate::ipc::{skill_to_message, RunRequest};

/// The executing phase of one run of a skill, tick by tick.
#[derive(Debug, Clone)]
pub struct PlannedMotion {
    /// States from phase 0 (at t = 0) to the end of the last tick (t = the run's duration).
    pub states: Vec<State>,
    /// The ±2σ band of the run's (conditioned) ProMP around its targets.
    pub band: Vec<Vec<[f64; 3]>>,
    /// The run's duration (s).
    pub duration_s: f64,
    /// The planner's account of the run (as `mimic run` prints it).
    pub detail: String,
}

/// Plans run `req` of `skill` in scene `scene_name` (`digits`, `place` or an MJCF path) as a
/// `mimicd --scene scene_name` with its default configuration would, from the arm at home.
pub fn plan_motion(
    scene_name: &str,
    skill: &SkillFile,
    req: &RunRequest,
) -> anyhow::Result<PlannedMotion> {
    skill.validate().context("the skill file")?;
    // The message the daemon receives, checked as the daemon checks it on receipt.
    // SAFETY: all-zero bytes are a valid SkillMessage (plain data).
    let mut msg: Box<SkillMessage> = unsafe { Box::new_zeroed().assume_init() };
    skill_to_message(skill, 0, &mut msg).context("the skill file")?;
    let stored = StoredSkill::from_message_with(&msg, &mut Vec::new())
        .map_err(|r| anyhow::anyhow!("the daemon would refuse the skill: {r}"))?;
    let mut req = req.clone();
    req.skill = stored.name.clone();
    let run = req.to_wire(0)?.run;
    let prepared = condition::prepare(&stored, &run)
        .map_err(|r| anyhow::anyhow!("the daemon would refuse the run: {r}"))?;

    let path = scene_path(scene_name).with_context(|| format!("scene {scene_name:?}"))?;
    let opts =
        FeasibilityOptions::with_loop(RtConfig::new(&path).ik, scene::workspace_of(scene_name));
    let mut planner = Planner::new(&path, opts)?;
    let mut trace = Vec::new();
    let planned = planner
        .plan_run_traced(
            1,
            &stored.name,
            &stored,
            &prepared,
            &run,
            None,
            Some(&mut trace),
        )
        .map_err(|r| anyhow::anyhow!("the daemon would refuse the run: {r}"))?;
    let mut checked = *planned.plan;

    // The TCP of each tick's command, and the gripper as the home keyframe holds it.
    let m = Model::from_xml(&path)?;
    let mut d = Data::new(&m)?;
    if m.key(panda::HOME_KEY).is_ok() {
        d.reset_keyframe(&m, panda::HOME_KEY)?;
    }
    let arm = Arm::new(&m)?;
    let gripper_width_m: f64 = arm.finger_qpos_adr.iter().map(|&a| d.qpos()[a]).sum();
    let dt = m.timestep();
    let ticks = trace.len() as u64;
    let mut states = Vec::with_capacity(trace.len() + 1);
    let q_start: [f64; 7] = (*checked.q_start()).into();
    let commands = std::iter::once((0.0, q_start)).chain(
        trace
            .iter()
            .enumerate()
            .map(|(k, q)| (plan::promp_phase(plan::progress(k as u64, ticks)), *q)),
    );
    for (k, (phase, q)) in commands.enumerate() {
        let (tcp, _) = arm.tcp_pose_at(&m, &mut d, &Vector7::from(q));
        let target = checked.target_at(phase).pos;
        states.push(State {
            t: k as f64 * dt,
            q,
            gripper_width_m,
            object: None,
            tcp: [tcp.x, tcp.y, tcp.z],
            target: Some([target.x, target.y, target.z]),
            phase: Some(phase),
        });
    }
    let band = band_of_targets(&prepared.promp, &states);
    Ok(PlannedMotion {
        states,
        band,
        duration_s: planned.duration_s,
        detail: planned.detail,
    })
}
