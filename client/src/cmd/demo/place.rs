//! `mimic demo place`: the paper's pick-and-place experiment (Figure 6).
//!
//! Ten synthetic placing demonstrations (keypoints + depth) → the pipeline in place mode (start
//! subtracted) → a 12-basis ProMP. In `scene_place`, per target: straight line above the cube and
//! down, close the gripper (a real contact grasp: the cube has its weight and is held by friction
//! between the finger pads and its faces, no weld), execute the ProMP shifted to the cube and
//! conditioned at its start (phase 0) on the grasp and at its end (phase 1) on the target, open,
//! and measure from the telemetry's object position (the simulator's state) whether the cube
//! rests on the table half a second later; retreat, and measure where it ended. Between targets
//! the cube is carried back to the table centre with straight-line moves.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use mimic_learn::pipeline;
use mimic_learn::workspace::{PlaceOptions, PlacementMode, Workspace};
use mimic_promp::task_space::pose_from_task;
use mimic_promp::{Observation, ProMp};
use mimic_shm_schema::TelemetryMsg;
use mimic_sim::scene::{CUBE_SIZE, TABLE_TOP_Z};
use mimic_synth::SetKind;
use nalgebra::UnitQuaternion;
use serde::Serialize;

use super::common::daemon_guard::{DaemonGuard, DaemonReport};
use super::common::motion::{self, tool_down, RecordRuns, RunRecorder, Sample};
use super::common::progress::Progress;
use super::common::recordings;
use super::common::report;
use super::common::skill::{self, LearnedSkill};
use super::common::video::{self, VideoArgs};
use crate::exit::{Exit, FAILURE, REJECTED, UNAVAILABLE};
use crate::ipc::{
    ChangeRequest, ClientError, DaemonClient, RunRequest, TelemetryStream, Via, DEFAULT_VIA_SIGMA_M,
};
use crate::recorder::TargetPath;
use crate::Global;

/// Arguments of `mimic demo place`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Target cube positions x,y (m, robot frame) separated by ';' (default: five spread over the
    /// 0.2 × 0.2 m target area centred at (0.5, −0.3)).
    #[arg(long, allow_hyphen_values = true)]
    pub targets: Option<String>,
    /// Synthetic placing demonstrations (the paper uses 10; at least 2).
    #[arg(long, default_value_t = 10)]
    pub demos: usize,
    /// Basis functions per dimension (the paper uses 12 for pick-and-place).
    #[arg(long, default_value_t = 12)]
    pub basis: usize,
    /// Seed of the synthetic demonstrations.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder: skill file, figure and report.json.
    #[arg(long, default_value = "out/place")]
    pub out: PathBuf,
    /// Probe only: shift the skill's start by dx,dy (m) away from the cube (the paper's failure
    /// case: far shifts become infeasible) and report whether mimicd's feasibility check refuses
    /// it before any motion (exit code 3, naming the phase and the limit).
    #[arg(long, value_name = "DX,DY", allow_hyphen_values = true)]
    pub start_shift: Option<String>,
    /// Execution speed as a fraction of the demonstrated speed (the human's 2 s motion would
    /// need more than the arm's joint velocity limits allow; 0.5 = twice as long).
    #[arg(long, default_value_t = 0.5)]
    pub speed: f64,
    /// Keep the synthetic recordings in OUT/recordings.
    #[arg(long)]
    pub keep_recordings: bool,
    #[command(flatten)]
    pub record: RecordRuns,
    /// execution.mp4.
    #[command(flatten)]
    pub video: VideoArgs,
    /// The target moves while the cube is carried: it starts 4 cm off in x and y, slides to its
    /// place by phase 0.6, and the demo retargets the running skill (`mimic retarget`) to where
    /// the target is at phases 0.15, 0.3, 0.45 and 0.6; the cube must land within 2 cm of
    /// where the target is at the release.
    #[arg(long)]
    pub moving_target: bool,
}

/// Where a moving target starts, relative to where it stops (m).
pub const MOVING_FROM_M: [f64; 2] = [-0.04, 0.04];
/// The phase by which a moving target has reached its place.
pub const MOVING_UNTIL_PHASE: f64 = 0.6;
/// The phases at which the demo observes a moving target and retargets the run to it.
pub const RETARGET_PHASES: [f64; 4] = [0.15, 0.3, 0.45, 0.6];

/// Where a target that stops at `target` is at phase `z` of the carry: sliding linearly from
/// `target + MOVING_FROM_M` until [`MOVING_UNTIL_PHASE`].
pub fn moving_target_at(target: [f64; 2], z: f64) -> [f64; 2] {
    let left = 1.0 - (z / MOVING_UNTIL_PHASE).clamp(0.0, 1.0);
    [
        target[0] + MOVING_FROM_M[0] * left,
        target[1] + MOVING_FROM_M[1] * left,
    ]
}

/// Success threshold on the cube's final x–y distance to its target (m).
pub const PLACE_OK_M: f64 = 0.02;
/// The TCP sits this far below the cube centre when grasping, so the finger pads (2.7 cm long,
/// ending at the TCP) hold the cube's middle without touching the table.
pub const GRASP_BELOW_CENTRE_M: f64 = 0.008;
/// Height of the cube centre above its resting height at the end of the placing motion (m).
pub const RELEASE_HEIGHT_M: f64 = 0.003;
/// Clearance of the pre-grasp and retreat poses above the grasp (m).
pub const HOVER_M: f64 = 0.10;
/// Gripper opening when open (m).
pub const OPEN_M: f64 = 0.08;
/// Gripper opening commanded to hold a cube: 4 mm less than its width. The fingers stop at
/// its faces and the gripper's position servo (about 1 N per finger per mm the opening stays
/// above the command) presses each pad with about 2 N: friction (μ 1.5) holds up to about 6 N
/// against the cube's 0.5 N weight. A full squeeze (command 0, about 18 N a finger) would sink
/// the soft pads 1.5 mm into the cube; the daemon's start-of-run reset puts the fingers at
/// their commanded opening, so the command stays close to the held opening.
pub const GRIP_COMMAND_M: f64 = CUBE_SIZE - 0.004;
/// A held opening below this means the fingers closed on nothing: missed (m).
pub const MISSED_BELOW_M: f64 = GRIP_COMMAND_M + 0.001;
/// Standard deviation of the start observation (m): the run starts where the cube is held.
/// Conditioning on the target alone moves the start too (the demonstrations' start and end
/// covary through the overlapping basis functions), by up to a millimetre: the approach would
/// lift the grasped cube off the table and hang its weight on the arm while the daemon waits
/// for the arm to settle at the start.
pub const START_SIGMA_M: f64 = 1e-5;
/// Height of a cube's centre resting on the table (m).
pub const CUBE_REST_Z: f64 = TABLE_TOP_Z + CUBE_SIZE / 2.0;
/// Simulated time after the release at which the cube must rest on the table (s).
pub const REST_AFTER_S: f64 = 0.5;
/// Largest distance of the cube's centre from [`CUBE_REST_Z`] that counts as resting (m).
pub const REST_Z_TOL_M: f64 = 1e-3;
/// Speed below which the cube counts as still (m/s).
pub const REST_SPEED_M_S: f64 = 1e-3;
/// Simulated time over which the cube's speed is measured (s).
pub const SPEED_WINDOW_S: f64 = 0.05;

/// The workspace box of the placing demonstrations (the whole reachable table front).
pub const PLACE_WORKSPACE: Workspace = Workspace {
    min: glam::DVec3::new(0.25, -0.55, 0.0),
    max: glam::DVec3::new(0.75, 0.35, 0.40),
};

/// Default targets: the centre and four points 6 cm inside the corners of the target area.
pub fn default_targets() -> Vec<[f64; 2]> {
    let [cx, cy] = mimic_sim::scene::TARGET_CENTER;
    vec![
        [cx, cy],
        [cx + 0.05, cy + 0.05],
        [cx - 0.05, cy - 0.05],
        [cx + 0.05, cy - 0.05],
        [cx - 0.05, cy + 0.05],
    ]
}

/// Parses `x,y;x,y;…`.
pub fn parse_targets(s: &str) -> Result<Vec<[f64; 2]>, String> {
    let mut out = Vec::new();
    for (i, part) in s
        .split(';')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .enumerate()
    {
        out.push(
            parse_xy(part).map_err(|e| format!("--targets: target {} ({part:?}): {e}", i + 1))?,
        );
    }
    if out.is_empty() {
        return Err(
            "--targets: no target given; write e.g. --targets '0.5,-0.3;0.45,-0.25'".into(),
        );
    }
    Ok(out)
}

/// Parses `x,y` (two finite numbers).
pub fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let v: Vec<&str> = s.split(',').map(str::trim).collect();
    if v.len() != 2 {
        return Err(format!("expected two numbers x,y, got {s:?}"));
    }
    let num = |t: &str| {
        t.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{t:?} is not a number"))
    };
    Ok([num(v[0])?, num(v[1])?])
}

/// One placement, as printed and in `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct TargetRow {
    /// Target x, y (m).
    pub target: [f64; 2],
    /// Cube position before the grasp (m).
    pub object_start: [f64; 3],
    /// Where the cube ended, after the gripper retreated (m).
    pub object_final: Option<[f64; 3]>,
    /// x–y distance between the final cube position and the target (m).
    pub placement_error_m: Option<f64>,
    /// The cube [`REST_AFTER_S`] after the release.
    pub rest: Option<Rest>,
    /// Placed within 2 cm and resting on the table after the release.
    pub ok: bool,
    /// RMS TCP tracking error while executing the ProMP (m).
    pub tracking_rms_m: Option<f64>,
    /// Maximum TCP tracking error (m).
    pub tracking_max_m: Option<f64>,
    /// Executed duration (s).
    pub duration_s: Option<f64>,
    /// Deadline misses.
    pub overruns: Option<u64>,
    /// Gripper opening with the cube held (m; 0.04 = the cube's width).
    pub grip_width_m: Option<f64>,
    /// Smallest gripper opening while executing (m): below the held opening only if the fingers
    /// were moved into the cube.
    pub grip_min_m: Option<f64>,
    /// How far the cube slid down between the fingers while carried (m): the change of its
    /// height above the TCP from the first to the last executing sample.
    pub slip_m: Option<f64>,
    /// With a moving target: the retargets applied while carrying (the daemon's summaries).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub retargets: Vec<String>,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// A cube's track: (simulated time s, centre m) per telemetry sample, in time order.
pub type Track = Vec<(f64, [f64; 3])>;

/// The cube after a release, from the telemetry's object position (the simulator's state).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rest {
    /// Simulated time after the release (s; [`REST_AFTER_S`] or the first sample after it).
    pub after_s: f64,
    /// Cube centre then (m).
    pub position: [f64; 3],
    /// Height of its centre above [`CUBE_REST_Z`] (m, signed).
    pub height_above_rest_m: f64,
    /// Its speed over the [`SPEED_WINDOW_S`] before (m/s).
    pub speed_m_s: f64,
    /// On the table and still: |height| ≤ [`REST_Z_TOL_M`] and speed < [`REST_SPEED_M_S`].
    pub resting: bool,
}

/// Judges a cube's track — (simulated time, centre) in time order — after a release at
/// `t_release`: where it is [`REST_AFTER_S`] later and how fast it moved over the
/// [`SPEED_WINDOW_S`] before. `None` when the track does not cover that window.
pub fn judge_rest(track: &[(f64, [f64; 3])], t_release: f64) -> Option<Rest> {
    let end = track
        .iter()
        .position(|(t, _)| *t >= t_release + REST_AFTER_S)?;
    let (t1, p1) = track[end];
    let (t0, p0) = *track[..end]
        .iter()
        .rev()
        .find(|(t, _)| *t <= t1 - SPEED_WINDOW_S)?;
    let moved =
        ((p1[0] - p0[0]).powi(2) + (p1[1] - p0[1]).powi(2) + (p1[2] - p0[2]).powi(2)).sqrt();
    let speed_m_s = moved / (t1 - t0);
    let height_above_rest_m = p1[2] - CUBE_REST_Z;
    Some(Rest {
        after_s: t1 - t_release,
        position: p1,
        height_above_rest_m,
        speed_m_s,
        resting: height_above_rest_m.abs() <= REST_Z_TOL_M && speed_m_s < REST_SPEED_M_S,
    })
}

/// The start-shift probe.
#[derive(Debug, Clone, Serialize)]
pub struct ShiftProbe {
    /// Shift of the start (m).
    pub shift: [f64; 2],
    /// The daemon refused the run before any motion.
    pub rejected: bool,
    /// Its reason (phase and limit), or the acceptance detail.
    pub reason: String,
}

/// Everything `demo place` reports.
#[derive(Debug, Serialize)]
pub struct PlaceReport {
    /// Per target.
    pub targets: Vec<TargetRow>,
    /// The start-shift probe, if requested.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_shift: Option<ShiftProbe>,
    /// The daemon that executed.
    #[serde(flatten)]
    pub daemon: DaemonReport,
    /// How the cube is held.
    pub grasp: &'static str,
    /// Figure files.
    pub figures: Vec<String>,
    /// MCAP recordings of the runs (`--record`).
    pub recordings: Vec<String>,
    /// The video of every placement (`execution.mp4`), unless `--no-video`.
    pub video: Option<String>,
    /// Skill file.
    pub skill: String,
    /// Reproduction error of the placing ProMP on its demonstrations (m).
    pub reproduction_error_m: f64,
    /// Demonstrations.
    pub demos: usize,
    /// Basis functions.
    pub basis: usize,
    /// Total wall time (s).
    pub wall_time_s: f64,
    /// Every placement succeeded (with a start-shift probe: the probe was answered).
    pub ok: bool,
}

/// Learns the placing skill: synthetic recordings → place-mode pipeline → ProMP, with the
/// demonstrated hand orientation at the start mapped onto a top-down gripper grasp.
pub fn learn_place(a: &Args, out: &Path, progress: &Progress) -> anyhow::Result<LearnedSkill> {
    let rec_dir = out.join("recordings");
    let dirs = recordings::write_set(SetKind::Place, a.demos, a.seed, &rec_dir, progress)?;
    let mut config = skill::learn_config(a.basis);
    config.prepare.place = PlaceOptions {
        mode: PlacementMode::Place,
        workspace: PLACE_WORKSPACE,
        ..PlaceOptions::default()
    };
    let mut learned = pipeline::learn_skill("place", &skill::recording_inputs(&dirs), &config)
        .context("learning place")?;
    if !a.keep_recordings {
        recordings::remove(&rec_dir)?;
    }
    // The human grasps from a low angle with the thumb on top; a parallel gripper cannot take a
    // cube off the table that way. Grasping is given (as in the paper): the start orientation
    // becomes a top-down grasp and the demonstrated world-frame rotation relative to the start
    // is kept.
    retarget_grasp(&mut learned, &tool_down())?;
    let s = LearnedSkill::save(learned, skill::skill_path(out, "place"))?;
    progress.inc(1);
    Ok(s)
}

/// Turns the tool of a 6-D skill so its mean starts at the orientation `down`, keeping the
/// demonstrated rotation relative to the start (in the world frame): every orientation is
/// right-multiplied by D = R(0)⁻¹·R_down ([`ProMp::with_tool_rotation`]). Orientation is then
/// decoupled from position: conditioning the end position on a new target must not turn the
/// tool through position–rotation covariances estimated from only ~10 demonstrations.
///
/// [`ProMp::with_tool_rotation`]: mimic_promp::ProMp::with_tool_rotation
pub fn retarget_grasp(
    learned: &mut pipeline::Learned,
    down: &UnitQuaternion<f64>,
) -> anyhow::Result<()> {
    let q_ref = learned.skill.reference_orientation();
    let p = &learned.promp;
    let (_, r0) = pose_from_task(p.mean_at(0.0).as_slice(), &q_ref);
    let d = r0.inverse() * down;
    let promp = p
        .with_tool_rotation(&d)
        .and_then(|p| p.without_cross_covariance(3))
        .context("the placing skill")?;
    learned.skill = skill::rebuilt(&learned.skill, &promp, &(q_ref * d))?;
    learned.promp = promp;
    Ok(())
}

/// The TCP position that grasps a cube centred at `cube`.
fn grasp_point(cube: [f64; 3]) -> [f64; 3] {
    [cube[0], cube[1], cube[2] - GRASP_BELOW_CENTRE_M]
}

/// Straight line above `at` (TCP position), down to it, close on the cube: returns the held
/// opening.
fn grasp(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    at: [f64; 3],
    q: &UnitQuaternion<f64>,
) -> anyhow::Result<f64> {
    motion::gripper(client, stream, OPEN_M)?;
    motion::move_to(
        client,
        &mimic_sim::pose::pose7_at([at[0], at[1], at[2] + HOVER_M], q),
    )?;
    motion::move_to(client, &mimic_sim::pose::pose7_at(at, q))?;
    motion::gripper(client, stream, GRIP_COMMAND_M)
}

/// The newest telemetry samples' object positions, (simulated time, position), from now until
/// the simulated time `until`; also returns the last sample.
fn track_object(stream: &TelemetryStream, until: f64) -> anyhow::Result<(Track, TelemetryMsg)> {
    let deadline = Instant::now() + motion::MOTION_TIMEOUT;
    let mut last = stream.latest()?;
    let mut track = vec![(last.sim_time, last.object_pos)];
    while last.sim_time < until {
        if Instant::now() >= deadline {
            anyhow::bail!("mimicd's simulated time did not reach {until:.3} s");
        }
        match stream.try_recv()? {
            Some(t) => {
                track.push((t.sim_time, t.object_pos));
                last = t;
            }
            None => std::thread::sleep(Duration::from_millis(1)),
        }
    }
    Ok((track, last))
}

/// Opens the gripper and watches the cube for [`REST_AFTER_S`]: returns the release time and
/// the cube's track.
fn release(client: &mut DaemonClient, stream: &TelemetryStream) -> anyhow::Result<(f64, Track)> {
    let t_release = stream.latest()?.sim_time;
    motion::send_when_ready(|| client.gripper(OPEN_M)).context("opening the gripper")?;
    let (track, last) = track_object(stream, t_release + REST_AFTER_S)?;
    if last.gripper_width_m < CUBE_SIZE + 0.01 {
        anyhow::bail!(
            "the gripper opened only to {:.1} mm within {REST_AFTER_S} s of the release",
            last.gripper_width_m * 1e3
        );
    }
    Ok((t_release, track))
}

/// Straight up from where the TCP is; the cube's position 0.3 s later.
fn retreat(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    q: &UnitQuaternion<f64>,
) -> anyhow::Result<[f64; 3]> {
    let p = stream.latest()?.tcp_actual;
    motion::move_to(
        client,
        &mimic_sim::pose::pose7_at([p[0], p[1], p[2] + HOVER_M], q),
    )?;
    let now = stream.latest()?.sim_time;
    Ok(track_object(stream, now + 0.3)?.1.object_pos)
}

/// The run request that places the cube held at `grasp_at` on `target`: the ProMP shifted to
/// the grasp, its start observed there and its end on the target, released just above the table.
pub fn place_request(
    s: &LearnedSkill,
    grasp_at: [f64; 3],
    target: [f64; 2],
    shift: [f64; 2],
    speed: f64,
) -> RunRequest {
    let m0 = s.learned.promp.mean_at(0.0);
    let start = [grasp_at[0] + shift[0], grasp_at[1] + shift[1], grasp_at[2]];
    let offset = [start[0] - m0[0], start[1] - m0[1], start[2] - m0[2]];
    let goal_z = CUBE_REST_Z + RELEASE_HEIGHT_M - GRASP_BELOW_CENTRE_M;
    RunRequest {
        offset: Some(offset),
        via: vec![Via {
            phase: 0.0,
            xyz: start,
            sigma_m: START_SIGMA_M,
        }],
        goal: Some(Via {
            phase: 1.0,
            xyz: [target[0] + shift[0], target[1] + shift[1], goal_z],
            sigma_m: DEFAULT_VIA_SIGMA_M,
        }),
        speed: Some(speed),
        ..RunRequest::new(s.name())
    }
}

/// The conditioned mean the daemon will execute for `req` (for Figure 6), positions in metres:
/// shifted by the offset, conditioned on the via points and the goal together, as mimicd does.
pub fn conditioned_mean(s: &LearnedSkill, req: &RunRequest) -> anyhow::Result<Vec<[f64; 3]>> {
    let p = conditioned_promp(s, req)?;
    Ok(skill::mean_positions(&p, 300, [0.0; 3]))
}

/// The skill's ProMP as the daemon executes `req`: shifted by its offset, conditioned on its via
/// points and goal.
pub fn conditioned_promp(s: &LearnedSkill, req: &RunRequest) -> anyhow::Result<ProMp> {
    let mut p = s.learned.promp.shifted(&req.offset.unwrap_or([0.0; 3]))?;
    let vias = req.via.iter().map(|v| (v.phase, v));
    let goal = req.goal.iter().map(|g| (1.0, g));
    let obs: Vec<Observation> = vias
        .chain(goal)
        .map(|(phase, v)| Observation::position(phase, &[0, 1, 2], &v.xyz, v.sigma_m * v.sigma_m))
        .collect();
    if !obs.is_empty() {
        p = p.condition(&obs)?;
    }
    Ok(p)
}

/// How far the cube slid down between the fingers over a run: its height above the TCP at the
/// first executing sample minus that at the last.
fn slip(samples: &[Sample]) -> Option<f64> {
    let held = |s: &Sample| s.object[2] - s.tcp[2];
    Some(held(samples.first()?) - held(samples.last()?))
}

/// Carries the cube held at `at` toward a target that moves until it stops at `target`: the
/// run starts toward where the target is at first and is retargeted to where it is at each of
/// [`RETARGET_PHASES`], as the run reaches it.
/// Carries the cube with `req` (placing at where a moving target that stops at `target`
/// starts) and retargets the run to it at [`RETARGET_PHASES`].
fn carry_to_moving_target(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    req: RunRequest,
    target: [f64; 2],
    row: &mut TargetRow,
    record: Option<&mut RunRecorder>,
) -> anyhow::Result<motion::Executed> {
    let mut raw = Vec::new();
    let goal_of = |xy: [f64; 2]| {
        let g = req.goal.expect("a placing request has a goal");
        Via {
            xyz: [xy[0], xy[1], g.xyz[2]],
            ..g
        }
    };
    let ack = motion::send_when_ready(|| client.run(&req)).context("running the placing skill")?;
    let mut next = 0;
    let mut refused = None;
    let (result, samples) = motion::wait_collect_with(
        client,
        Some(stream),
        ack.run_id,
        motion::MOTION_TIMEOUT,
        record.is_some().then_some(&mut raw),
        |client, samples| {
            let Some(now) = samples.last() else {
                return Ok(());
            };
            if next == RETARGET_PHASES.len() || now.phase < RETARGET_PHASES[next] {
                return Ok(());
            }
            next += 1;
            let change = ChangeRequest {
                run_id: ack.run_id,
                goal: Some(goal_of(moving_target_at(target, now.phase))),
                ..ChangeRequest::default()
            };
            match motion::send_when_ready(|| client.change(&change)) {
                Ok(a) => row.retargets.push(a.detail),
                Err(e @ ClientError::Rejected { .. }) => refused = Some(e.to_string()),
                Err(e) => return Err(e),
            }
            Ok(())
        },
    )
    .context("carrying the cube to the moving target")?;
    if let Some(why) = refused {
        anyhow::bail!("a retarget was refused: {why}");
    }
    if let Some(recorder) = record {
        // The plan changes at every retarget, so no single target path is drawn.
        recorder.write(&result, &raw, None)?;
    }
    let missed = result.ticks.saturating_sub(samples.len() as u64);
    Ok(motion::Executed {
        result,
        samples,
        missed,
    })
}

/// How the cube is carried: the speed factor, and whether the target moves meanwhile.
#[derive(Clone, Copy, Debug)]
struct Carry {
    speed: f64,
    moving: bool,
}

fn place_one(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    s: &LearnedSkill,
    target: [f64; 2],
    carry: Carry,
    row: &mut TargetRow,
    record: Option<&mut RunRecorder>,
) -> anyhow::Result<Vec<Sample>> {
    let q = tool_down();
    let obj = stream.latest()?.object_pos;
    row.object_start = obj;
    let at = grasp_point(obj);
    let held = grasp(client, stream, at, &q)?;
    row.grip_width_m = Some(held);
    if held < MISSED_BELOW_M {
        anyhow::bail!(
            "the gripper closed to {:.1} mm: it missed the cube",
            held * 1e3
        );
    }
    let ex = if carry.moving {
        let req = place_request(s, at, moving_target_at(target, 0.0), [0.0; 2], carry.speed);
        carry_to_moving_target(client, stream, req, target, row, record)?
    } else {
        let req = place_request(s, at, target, [0.0; 2], carry.speed);
        let planned = match record.is_some() {
            true => Some(conditioned_promp(s, &req)?),
            false => None,
        };
        let drawn = planned.as_ref().map(|promp| TargetPath {
            name: &req.skill,
            promp,
            offset: [0.0; 3],
        });
        motion::run_skill(client, stream, &req, record.map(|r| (r, drawn)))?
    };
    row.tracking_rms_m = Some(ex.result.tracking_rms_m);
    row.tracking_max_m = Some(ex.result.tracking_max_m);
    row.duration_s = Some(ex.result.duration_s);
    row.overruns = Some(ex.result.overruns);
    row.grip_min_m = ex
        .samples
        .iter()
        .map(|x| x.gripper_width_m)
        .reduce(f64::min);
    row.slip_m = slip(&ex.samples);
    let (t_release, track) = release(client, stream)?;
    row.rest = judge_rest(&track, t_release);
    let fin = retreat(client, stream, &q)?;
    row.object_final = Some(fin);
    let err = ((fin[0] - target[0]).powi(2) + (fin[1] - target[1]).powi(2)).sqrt();
    row.placement_error_m = Some(err);
    row.ok = err <= PLACE_OK_M && row.rest.is_some_and(|r| r.resting);
    Ok(ex.samples)
}

/// Carries the cube from wherever it is to `to` (cube centre on the table) with straight-line
/// moves and a real grasp.
pub fn carry_cube(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    to: [f64; 3],
) -> anyhow::Result<()> {
    let q = tool_down();
    grasp(client, stream, grasp_point(stream.latest()?.object_pos), &q)?;
    let at = grasp_point(to);
    let p = stream.latest()?.tcp_actual;
    motion::move_to(
        client,
        &mimic_sim::pose::pose7_at([p[0], p[1], p[2] + HOVER_M], &q),
    )?;
    motion::move_to(
        client,
        &mimic_sim::pose::pose7_at([at[0], at[1], at[2] + HOVER_M], &q),
    )?;
    motion::move_to(
        client,
        &mimic_sim::pose::pose7_at([at[0], at[1], at[2] + RELEASE_HEIGHT_M], &q),
    )?;
    release(client, stream)?;
    retreat(client, stream, &q)?;
    Ok(())
}

/// Runs `mimic demo place`.
pub fn run(a: &Args, global: &Global) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let usage = |m: String| anyhow::Error::new(Exit::new(UNAVAILABLE, m));
    report::check_counts(Some(a.demos), a.basis)?;
    if !(a.speed.is_finite() && a.speed > 0.0 && a.speed <= 4.0) {
        return Err(usage(format!(
            "--speed {}: give a factor in (0, 4]",
            a.speed
        )));
    }
    let targets = match &a.targets {
        Some(s) => parse_targets(s).map_err(usage)?,
        None => default_targets(),
    };
    let shift = a
        .start_shift
        .as_deref()
        .map(|s| parse_xy(s).map_err(|e| usage(format!("--start-shift: {e}"))))
        .transpose()?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating the output folder {}", a.out.display()))?;
    let progress = Progress::new(a.demos as u64 + 2 + targets.len() as u64 + 1, global.json);
    progress.stage("synthesising and learning the placing skill");
    let s = learn_place(a, &a.out, &progress)?;

    progress.stage("connecting to mimicd");
    // A moving target is followed while the arm moves: the retargets must keep up with the
    // motion, which a free-running clock outpaces.
    let clock = if a.moving_target { "realtime" } else { "fast" };
    let mut guard = DaemonGuard::acquire_clocked(&global.instance, "place", &a.out, clock)?;
    progress.println(guard.announcement(&global.instance));
    let mut recorder = a.record.recorder(&a.out, "place")?;
    let mut rows = Vec::new();
    let mut paths = Vec::new();
    let res = execute(
        &mut guard,
        &s,
        &Job {
            targets: &targets,
            shift,
            speed: a.speed,
            moving: a.moving_target,
        },
        &progress,
        &mut rows,
        &mut paths,
        recorder.as_mut(),
    );
    let used = guard.finish();
    let probe = res?;
    let daemon = used?;
    progress.inc(1);

    progress.stage("figures");
    let figures = figure_6(&a.out, &s, &rows, &paths, a.speed)?;
    progress.inc(1);
    // No band: each placement runs the ProMP conditioned on its target, whose spread is not
    // the learned one drawn around it.
    let runs: Vec<video::Run> = paths
        .iter()
        .enumerate()
        .map(|(i, samples)| video::Run {
            label: format!("place, target {i}"),
            samples,
            promp: None,
        })
        .collect();
    let video = video::write(&a.out, "place", &runs, &a.video, &progress)?;
    progress.finish();

    // With --start-shift the run is a feasibility probe: either answer is a valid outcome
    // (a refusal exits with code 3, like any rejected request).
    let ok = match &probe {
        Some(_) => true,
        None => !rows.is_empty() && rows.iter().all(|r| r.ok),
    };
    let rep = PlaceReport {
        targets: rows,
        start_shift: probe,
        daemon,
        grasp: "contact (friction between the finger pads and the cube; no weld)",
        figures,
        recordings: RecordRuns::files(recorder.as_ref()),
        video: video.map(|p| p.display().to_string()),
        skill: s.path.display().to_string(),
        reproduction_error_m: s.learned.metrics.reproduction_error_m,
        demos: a.demos,
        basis: a.basis,
        wall_time_s: t0.elapsed().as_secs_f64(),
        ok,
    };
    report::write_json(&a.out.join("report.json"), &rep)?;
    let failure = match &rep.start_shift {
        Some(p) if p.rejected => Some((
            REJECTED,
            format!(
                "start shifted by {:?} m: refused before motion: {}",
                p.shift, p.reason
            ),
        )),
        Some(_) => None,
        None if !ok => {
            let bad = rep.targets.iter().filter(|r| !r.ok).count();
            Some((
                FAILURE,
                format!("{bad} of {} placements failed", rep.targets.len()),
            ))
        }
        None => None,
    };
    report::emit(global, &rep, || print_human(&rep, &a.out), failure)
}

/// Figure 6 (the conditioned means to every target over the table, with the unconditioned
/// mean) and each executed path over its mean; returns the files written.
fn figure_6(
    out: &Path,
    s: &LearnedSkill,
    rows: &[TargetRow],
    paths: &[Vec<Sample>],
    speed: f64,
) -> anyhow::Result<Vec<String>> {
    let mut figures = Vec::new();
    let Some(first) = rows.first() else {
        return Ok(figures);
    };
    let means: Vec<Vec<[f64; 3]>> = rows
        .iter()
        .map(|r| {
            let req = place_request(s, grasp_point(r.object_start), r.target, [0.0; 2], speed);
            conditioned_mean(s, &req)
        })
        .collect::<anyhow::Result<_>>()?;
    let tg: Vec<[f64; 3]> = rows
        .iter()
        .map(|r| [r.target[0], r.target[1], 0.0])
        .collect();
    let at = grasp_point(first.object_start);
    let m0 = s.learned.promp.mean_at(0.0);
    let original = conditioned_mean(
        s,
        &RunRequest {
            offset: Some([at[0] - m0[0], at[1] - m0[1], at[2] - m0[2]]),
            ..RunRequest::new(s.name())
        },
    )?;
    let table = [
        mimic_sim::scene::TABLE_X_MIN,
        mimic_sim::scene::TABLE_X_MIN + mimic_sim::scene::TABLE_SIZE_X,
        -mimic_sim::scene::TABLE_SIZE_Y / 2.0,
        mimic_sim::scene::TABLE_SIZE_Y / 2.0,
    ];
    for ext in ["png", "svg"] {
        let p = out.join(format!("fig6_targets.{ext}"));
        crate::figures::targets_plot(&p, table, &means, &tg, Some(&original))
            .with_context(|| format!("drawing {}", p.display()))?;
        figures.push(p.display().to_string());
    }
    for (i, (ex, mean)) in paths.iter().zip(&means).enumerate() {
        if ex.is_empty() {
            continue;
        }
        let exec: Vec<[f64; 3]> = ex.iter().map(|x| x.tcp).collect();
        let p = out.join(format!("executed_target_{i}.png"));
        crate::figures::paths_overlay(&p, &exec, mean)
            .with_context(|| format!("drawing {}", p.display()))?;
        figures.push(p.display().to_string());
    }
    Ok(figures)
}

/// What to do on the daemon.
#[derive(Clone, Copy)]
struct Job<'a> {
    targets: &'a [[f64; 2]],
    shift: Option<[f64; 2]>,
    speed: f64,
    moving: bool,
}

/// Pushes the skill; with a start shift, only probes feasibility; otherwise places on every target.
fn execute(
    guard: &mut DaemonGuard,
    s: &LearnedSkill,
    job: &Job<'_>,
    progress: &Progress,
    rows: &mut Vec<TargetRow>,
    paths: &mut Vec<Vec<Sample>>,
    mut recorder: Option<&mut RunRecorder>,
) -> anyhow::Result<Option<ShiftProbe>> {
    let Job {
        targets,
        shift,
        speed,
        moving,
    } = *job;
    let client = &mut guard.client;
    client
        .push(&s.learned.skill)
        .with_context(|| format!("pushing {}", s.path.display()))?;
    let stream = client.subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)?;
    let home = stream.latest()?.object_pos;
    if home == [0.0; 3] {
        anyhow::bail!("mimicd reports no object position: is it running scene_place (`mimicd --scene place`)?");
    }
    if let Some(sh) = shift {
        progress.stage(format!(
            "feasibility probe with the start shifted by {sh:?} m"
        ));
        let req = place_request(s, grasp_point(home), targets[0], sh, speed);
        return match motion::send_when_ready(|| client.run(&req)) {
            Err(ClientError::Rejected { code, detail }) => Ok(Some(ShiftProbe {
                shift: sh,
                rejected: true,
                reason: format!("{}: {detail}", code.as_str()),
            })),
            Err(e) => Err(e).context("probing the shifted start"),
            Ok(ack) => {
                // Feasible: let it run (without the cube) so the arm ends at rest.
                motion::wait_collect(client, None, ack.run_id, motion::MOTION_TIMEOUT, None)?;
                Ok(Some(ShiftProbe {
                    shift: sh,
                    rejected: false,
                    reason: format!("accepted: {}", ack.detail),
                }))
            }
        };
    }
    for (i, &t) in targets.iter().enumerate() {
        progress.stage(format!(
            "placing on target {} of {} at ({:.3}, {:.3})",
            i + 1,
            targets.len(),
            t[0],
            t[1]
        ));
        let mut row = TargetRow {
            target: t,
            object_start: [0.0; 3],
            object_final: None,
            placement_error_m: None,
            rest: None,
            ok: false,
            tracking_rms_m: None,
            tracking_max_m: None,
            duration_s: None,
            overruns: None,
            grip_width_m: None,
            grip_min_m: None,
            slip_m: None,
            retargets: Vec::new(),
            error: None,
        };
        match place_one(
            client,
            &stream,
            s,
            t,
            Carry { speed, moving },
            &mut row,
            recorder.as_deref_mut(),
        ) {
            Ok(samples) => paths.push(samples),
            Err(e) => {
                row.error = Some(format!("{e:#}"));
                paths.push(Vec::new());
            }
        }
        rows.push(row);
        progress.inc(1);
        if i + 1 < targets.len() {
            carry_cube(client, &stream, home)
                .context("carrying the cube back to the table centre")?;
        }
    }
    Ok(None)
}

fn print_human(rep: &PlaceReport, out: &Path) {
    println!(
        "mimic demo place: {} demonstrations, {} basis functions, grasp: {}",
        rep.demos, rep.basis, rep.grasp
    );
    println!("{}", rep.daemon.describe());
    if let Some(p) = &rep.start_shift {
        println!(
            "start shifted by ({:.3}, {:.3}) m: {} — {}",
            p.shift[0],
            p.shift[1],
            if p.rejected {
                "refused by the feasibility check before any motion"
            } else {
                "feasible"
            },
            p.reason
        );
    }
    if !rep.targets.is_empty() {
        println!(
            "{:>16} {:>4} {:>10} {:>6} {:>8} {:>9} {:>10} {:>10} {:>8} {:>8} {:>8}",
            "target x,y m",
            "ok",
            "place err",
            "rests",
            "z-rest",
            "speed",
            "track rms",
            "track max",
            "time s",
            "grip",
            "slip"
        );
        println!(
            "{:>16} {:>4} {:>10} {:>6} {:>8} {:>9} {:>10} {:>10} {:>8} {:>8} {:>8}",
            "", "", "mm", "", "mm", "mm/s", "mm", "mm", "", "mm", "mm"
        );
        for r in &rep.targets {
            let rest = |f: fn(&Rest) -> String| r.rest.as_ref().map_or_else(|| "-".into(), f);
            println!(
                "{:>16} {:>4} {:>10} {:>6} {:>8} {:>9} {:>10} {:>10} {:>8} {:>8} {:>8}",
                format!("{:.3},{:.3}", r.target[0], r.target[1]),
                if r.ok { "yes" } else { "NO" },
                r.placement_error_m
                    .map_or_else(|| "-".into(), |e| format!("{:.1}", e * 1e3)),
                rest(|x| if x.resting { "yes" } else { "NO" }.into()),
                rest(|x| format!("{:+.2}", x.height_above_rest_m * 1e3)),
                rest(|x| format!("{:.3}", x.speed_m_s * 1e3)),
                report::mm(r.tracking_rms_m),
                report::mm(r.tracking_max_m),
                r.duration_s
                    .map_or_else(|| "-".into(), |d| format!("{d:.2}")),
                r.grip_width_m
                    .map_or_else(|| "-".into(), |w| format!("{:.1}", w * 1e3)),
                r.slip_m
                    .map_or_else(|| "-".into(), |v| format!("{:.2}", v * 1e3)),
            );
            if let Some(e) = &r.error {
                println!("    error: {e}");
            }
        }
    }
    println!("figures: {}", rep.figures.join(", "));
    if let Some(v) = &rep.video {
        println!("video: {v}");
    }
    println!("report: {}", out.join("report.json").display());
    let verdict = match (&rep.start_shift, rep.ok) {
        (Some(p), _) if p.rejected => "REFUSED before motion, as the paper reports for far shifts",
        (Some(_), _) => "the shifted start was feasible (executed without the cube)",
        (None, true) => "OK",
        (None, false) => "FAILED",
    };
    println!("{verdict} in {:.1} s", rep.wall_time_s);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_parse_and_reject() {
        assert_eq!(
            parse_targets("0.5,-0.3; 0.45,-0.25").unwrap(),
            vec![[0.5, -0.3], [0.45, -0.25]]
        );
        assert!(parse_targets("").is_err());
        assert!(parse_targets("0.5").unwrap_err().contains("target 1"));
        assert!(parse_targets("0.5,-0.3;x,1")
            .unwrap_err()
            .contains("target 2"));
        assert!(parse_xy("1,nan").is_err());
    }

    #[test]
    fn default_targets_lie_in_the_target_area() {
        for t in default_targets() {
            assert!(mimic_sim::scene::in_target(t[0], t[1]), "{t:?}");
        }
    }

    /// A cube track at 1 kHz from a release at t = 1 s: `z(t)` for its centre height.
    fn track(z: impl Fn(f64) -> f64) -> Track {
        (0..=700)
            .map(|k| {
                let t = 1.0 + k as f64 * 1e-3;
                (t, [0.5, -0.3, z(t)])
            })
            .collect()
    }

    #[test]
    fn a_cube_on_the_table_rests_and_a_floating_or_falling_one_does_not() {
        // Resting (with the 0.2 mm soft-contact sink MuJoCo shows).
        let r = judge_rest(&track(|_| CUBE_REST_Z - 2e-4), 1.0).unwrap();
        assert!(r.resting, "{r:?}");
        assert!((r.after_s - REST_AFTER_S).abs() < 1e-9);
        assert!(r.speed_m_s < 1e-12);
        // A weightless cube stays where the gripper let go: 3 mm above the table, still.
        let r = judge_rest(&track(|_| CUBE_REST_Z + RELEASE_HEIGHT_M), 1.0).unwrap();
        assert!(
            !r.resting,
            "a floating cube must not count as resting: {r:?}"
        );
        assert!((r.height_above_rest_m - RELEASE_HEIGHT_M).abs() < 1e-12);
        // At the right height but still sliding at 2 mm/s.
        let r = judge_rest(&track(|t| CUBE_REST_Z + 2e-3 * (t - 1.0) - 1e-3), 1.0).unwrap();
        assert!(!r.resting, "{r:?}");
        assert!((r.speed_m_s - 2e-3).abs() < 1e-9, "{r:?}");
        // A track that ends before the judging time cannot be judged.
        assert!(judge_rest(&track(|_| CUBE_REST_Z)[..400], 1.0).is_none());
    }

    #[test]
    fn the_placing_request_starts_at_the_grasp_and_ends_above_the_target() {
        let out = tempfile_dir("place-request");
        let args = Args {
            targets: None,
            demos: 10,
            basis: 12,
            seed: 1,
            out: out.clone(),
            start_shift: None,
            speed: 0.5,
            keep_recordings: false,
            record: RecordRuns::default(),
            video: VideoArgs::default(),
            moving_target: false,
        };
        let s = learn_place(&args, &out, &Progress::new(10, true)).unwrap();
        let at = grasp_point(mimic_sim::scene::CUBE_POSITIONS[0]);
        let req = place_request(&s, at, [0.55, -0.25], [0.0; 2], 0.5);
        let mean = conditioned_mean(&s, &req).unwrap();
        let dist =
            |a: [f64; 3], b: [f64; 3]| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt();
        // The grasped cube is not moved before the run: the start stays within 10 µm.
        assert!(
            dist(mean[0], at) < 1e-5,
            "start {:?} vs grasp {at:?}",
            mean[0]
        );
        let end = mean[mean.len() - 1];
        let goal_z = CUBE_REST_Z + RELEASE_HEIGHT_M - GRASP_BELOW_CENTRE_M;
        assert!(dist(end, [0.55, -0.25, goal_z]) < 1e-3, "end {end:?}");
        // Without the start observation the goal drags the start along.
        let goal_only = RunRequest {
            via: Vec::new(),
            ..req
        };
        let m = conditioned_mean(&s, &goal_only).unwrap();
        assert!(dist(m[0], at) > 1e-4, "start {:?} vs grasp {at:?}", m[0]);
        // The retargeted skill starts pointing down.
        let q_ref = s.learned.skill.reference_orientation();
        let (_, q0) =
            mimic_sim::pose::from_pose7(&motion::start_pose(&s.learned.promp, &q_ref, [0.0; 3]));
        assert!(q0.angle_to(&tool_down()) < 1e-9);
        let _ = std::fs::remove_dir_all(&out);
    }

    fn tempfile_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mimic-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }
}
