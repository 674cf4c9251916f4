//! `mimic demo place`: the paper's pick-and-place experiment (Figure 6).
//!
//! Ten synthetic placing demonstrations (keypoints + depth) → the pipeline in place mode (start
//! subtracted) → a 12-basis ProMP. In `scene_place`, per target: straight line above the cube and
//! down, close the gripper (a real contact grasp: friction between the finger pads and the cube,
//! no weld), execute the ProMP shifted to the cube and conditioned at its end (phase 1) on the
//! target, open, retreat; then measure where the cube came to rest. Between targets the cube is
//! carried back to the table centre with straight-line moves.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use mimic_learn::workspace::{PlaceOptions, PlacementMode, Workspace};
use mimic_promp::{Observation, SymmetricMatrix};
use mimic_shm_schema::TelemetryMsg;
use mimic_synth::{self as synth, SynthOptions, Task};
use nalgebra::{Quaternion, UnitQuaternion};
use rayon::prelude::*;
use serde::Serialize;

use super::daemon_guard::{DaemonGuard, DaemonKind};
use super::digits::{learn_recordings, recording_config, LearnedSkill};
use super::draw::{self, Sample};
use super::progress::Progress;
use super::report;
use crate::exit::{Exit, FAILURE, REJECTED, UNAVAILABLE};
use crate::ipc::{
    ClientError, DaemonClient, RunRequest, TelemetryStream, Via, DEFAULT_VIA_SIGMA_M,
};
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

/// Tool pointing straight down, fingers closing along the world y axis.
pub fn tool_down() -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(0.0, 1.0, 0.0, 0.0))
}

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
    /// Where the cube came to rest (m).
    pub object_final: Option<[f64; 3]>,
    /// x–y distance between the final cube position and the target (m).
    pub placement_error_m: Option<f64>,
    /// Placed within 2 cm.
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
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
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
    /// `"private"` or `"existing"`.
    pub daemon: DaemonKind,
    /// Instance used.
    pub instance: String,
    /// Exit code of the private daemon after SIGTERM.
    pub daemon_exit_code: Option<i32>,
    /// How the cube is held.
    pub grasp: &'static str,
    /// Figure files.
    pub figures: Vec<String>,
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
    /// Every placement succeeded (and the start-shift probe, if any, was refused).
    pub ok: bool,
}

/// Learns the placing skill: synthetic recordings → place-mode pipeline → ProMP, with the
/// demonstrated hand orientation at the start mapped onto a top-down gripper grasp.
pub fn learn_place(a: &Args, out: &Path, progress: &Progress) -> anyhow::Result<LearnedSkill> {
    let rec_dir = out.join("recordings");
    let dirs: Vec<PathBuf> = (0..a.demos)
        .into_par_iter()
        .map(|i| -> anyhow::Result<PathBuf> {
            let dir = rec_dir.join(format!("demo_{i:02}"));
            if dir.exists() {
                std::fs::remove_dir_all(&dir)
                    .with_context(|| format!("clearing {}", dir.display()))?;
            }
            let opts = SynthOptions {
                seed: a.seed,
                ..SynthOptions::default()
            };
            synth::write_recording(&synth::generate(Task::Place, i, &opts), &dir)
                .with_context(|| format!("writing the synthetic recording {}", dir.display()))?;
            progress.inc(1);
            Ok(dir)
        })
        .collect::<anyhow::Result<_>>()?;
    let mut config = recording_config(a.basis);
    config.prepare.place = PlaceOptions {
        mode: PlacementMode::Place,
        workspace: PLACE_WORKSPACE,
        ..PlaceOptions::default()
    };
    let (mut learned, truth) = learn_recordings("place", &dirs, &config, false)?;
    if !a.keep_recordings {
        std::fs::remove_dir_all(&rec_dir)
            .with_context(|| format!("removing {}", rec_dir.display()))?;
    }
    // The human grasps from a low angle with the thumb on top; a parallel gripper cannot take a
    // cube off the table that way. Grasping is given (as in the paper): the start orientation
    // becomes a top-down grasp and the demonstrated world-frame rotation relative to the start
    // is kept: R'(z) = R(z)·D with D = R(0)⁻¹·R_down.
    retarget_grasp(&mut learned, tool_down())?;
    let skill = LearnedSkill::save("place".into(), learned, truth, out.join("place.json"))?;
    progress.inc(1);
    Ok(skill)
}

/// Right-multiplies every orientation of a 6-D skill by the constant D = R(0)⁻¹·R_down, so its
/// mean starts at `down` and keeps the demonstrated rotation relative to the start (in the world
/// frame). With `R = R_ref·Exp(r)`: `R·D = (R_ref·D)·Exp(D⁻¹ r)`, so the reference becomes R_ref·D
/// and the rotation-vector dimensions are rotated by D⁻¹ — a linear map of the weights, applied
/// to μ_ω, Σ_ω and Σ_y exactly.
pub fn retarget_grasp(
    learned: &mut mimic_learn::pipeline::Learned,
    down: UnitQuaternion<f64>,
) -> anyhow::Result<()> {
    let q_ref = learned.skill.reference_orientation();
    let q_new = retarget_promp(&mut learned.promp, &q_ref, down)?;
    let p = &learned.promp;
    let skill = mimic_promp::skill::SkillFile::from_promp(
        &learned.skill.name,
        p,
        learned.skill.duration_s,
        &q_new,
        learned.skill.placement.clone(),
        learned.skill.provenance.clone(),
    );
    skill.validate().context("the retargeted placing skill")?;
    learned.skill = skill;
    Ok(())
}

/// [`retarget_grasp`] on a ProMP with reference `q_ref`; returns the new reference orientation.
pub fn retarget_promp(
    p: &mut mimic_promp::ProMp,
    q_ref: &UnitQuaternion<f64>,
    down: UnitQuaternion<f64>,
) -> anyhow::Result<UnitQuaternion<f64>> {
    if p.dims != 6 {
        anyhow::bail!(
            "the placing skill has {} dims; expected 6 (x, y, z, rx, ry, rz)",
            p.dims
        );
    }
    let q_ref = *q_ref;
    let start = draw::start_pose(p, &q_ref, [0.0; 3]);
    let r0 =
        UnitQuaternion::from_quaternion(Quaternion::new(start[3], start[4], start[5], start[6]));
    let d = r0.inverse() * down;
    let m = d.inverse().to_rotation_matrix().into_inner();
    let n = p.basis.n;
    let mut t = nalgebra::DMatrix::<f64>::identity(6 * n, 6 * n);
    for a in 0..3 {
        for b in 0..3 {
            for i in 0..n {
                t[((3 + a) * n + i, (3 + b) * n + i)] = m[(a, b)];
            }
        }
    }
    p.mu_w = &t * &p.mu_w;
    let mut sigma_w = &t * p.sigma_w.to_dense() * t.transpose();
    let mut ty = nalgebra::DMatrix::<f64>::identity(6, 6);
    ty.view_mut((3, 3), (3, 3)).copy_from(&m);
    p.sigma_y = &ty * &p.sigma_y * ty.transpose();
    // Orientation is not coupled to where the object goes: conditioning the end position on a
    // new target must not turn the tool through spurious position–rotation covariances (estimated
    // from only ~10 demonstrations).
    for r in 0..6 * n {
        for c in 0..6 * n {
            if (r < 3 * n) != (c < 3 * n) {
                sigma_w[(r, c)] = 0.0;
            }
        }
    }
    for r in 0..6 {
        for c in 0..6 {
            if (r < 3) != (c < 3) {
                p.sigma_y[(r, c)] = 0.0;
            }
        }
    }
    // Symmetric to the last bit, as the skill file's validation requires (the stored Σ_ω keeps
    // the lower triangle of the average).
    for mat in [&mut sigma_w, &mut p.sigma_y] {
        let s = (&*mat + mat.transpose()) * 0.5;
        *mat = s;
    }
    p.sigma_w = SymmetricMatrix::from_lower(&sigma_w)?;
    Ok(q_ref * d)
}

/// The newest telemetry sample (drains the buffer; waits up to 1 s for one).
pub fn latest(stream: &TelemetryStream) -> anyhow::Result<TelemetryMsg> {
    let mut last = None;
    while let Some(t) = stream.try_recv()? {
        last = Some(t);
    }
    match last {
        Some(t) => Ok(t),
        None => stream
            .recv_timeout(Duration::from_secs(1))?
            .context("mimicd publishes no telemetry"),
    }
}

/// Waits until the fingers stop moving (opening unchanged by 0.05 mm over 0.1 s of simulated time).
fn wait_gripper(stream: &TelemetryStream) -> anyhow::Result<f64> {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut anchor = latest(stream)?;
    loop {
        let t = latest(stream)?;
        if (t.gripper_width_m - anchor.gripper_width_m).abs() > 5e-5 {
            anchor = t;
        } else if t.sim_time - anchor.sim_time >= 0.1 {
            return Ok(t.gripper_width_m);
        }
        if Instant::now() >= deadline {
            anyhow::bail!("the gripper did not come to rest within 20 s");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Waits `seconds` of simulated time (the cube settling after release).
fn wait_sim(stream: &TelemetryStream, seconds: f64) -> anyhow::Result<TelemetryMsg> {
    let t0 = latest(stream)?.sim_time;
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let t = latest(stream)?;
        if t.sim_time - t0 >= seconds || Instant::now() >= deadline {
            return Ok(t);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn gripper(client: &mut DaemonClient, stream: &TelemetryStream, width: f64) -> anyhow::Result<f64> {
    draw::send_when_ready(|| client.gripper(width))
        .with_context(|| format!("gripper to {width} m"))?;
    wait_gripper(stream)
}

fn pose(p: [f64; 3], q: &UnitQuaternion<f64>) -> [f64; 7] {
    [p[0], p[1], p[2], q.w, q.i, q.j, q.k]
}

/// Straight line above `at` (TCP position), down to it, close: returns the held opening.
fn grasp(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    at: [f64; 3],
    q: &UnitQuaternion<f64>,
) -> anyhow::Result<f64> {
    gripper(client, stream, OPEN_M)?;
    draw::move_to(client, &pose([at[0], at[1], at[2] + HOVER_M], q))?;
    draw::move_to(client, &pose(at, q))?;
    gripper(client, stream, 0.0)
}

/// Open, then straight up.
fn release(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    q: &UnitQuaternion<f64>,
) -> anyhow::Result<()> {
    gripper(client, stream, OPEN_M)?;
    let p = latest(stream)?.tcp_actual;
    draw::move_to(client, &pose([p[0], p[1], p[2] + HOVER_M], q))?;
    Ok(())
}

/// The run request that places the cube held at `grasp_at` on `target`.
pub fn place_request(
    s: &LearnedSkill,
    grasp_at: [f64; 3],
    target: [f64; 2],
    shift: [f64; 2],
    speed: f64,
) -> RunRequest {
    let m0 = s.learned.promp.mean_at(0.0);
    let offset = [
        grasp_at[0] - m0[0] + shift[0],
        grasp_at[1] - m0[1] + shift[1],
        grasp_at[2] - m0[2],
    ];
    let goal_z = mimic_sim::scene::CUBE_SIZE / 2.0 + RELEASE_HEIGHT_M - GRASP_BELOW_CENTRE_M;
    RunRequest {
        offset: Some(offset),
        goal: Some(Via {
            phase: 1.0,
            xyz: [target[0] + shift[0], target[1] + shift[1], goal_z],
            sigma_m: DEFAULT_VIA_SIGMA_M,
        }),
        speed: Some(speed),
        ..RunRequest::new(&s.name)
    }
}

/// The conditioned mean the daemon will execute for `req` (for Figure 6), positions in metres.
pub fn conditioned_mean(s: &LearnedSkill, req: &RunRequest) -> anyhow::Result<Vec<[f64; 3]>> {
    let off = req.offset.unwrap_or([0.0; 3]);
    let mut p = s.learned.promp.shifted(&off)?;
    if let Some(g) = req.goal {
        p = p.condition(&[Observation::position(
            1.0,
            &[0, 1, 2],
            &g.xyz,
            g.sigma_m * g.sigma_m,
        )])?;
    }
    let m = p.mean_trajectory(&draw::phases(300));
    Ok((0..m.nrows())
        .map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]])
        .collect())
}

fn place_one(
    client: &mut DaemonClient,
    stream: &TelemetryStream,
    s: &LearnedSkill,
    target: [f64; 2],
    speed: f64,
    row: &mut TargetRow,
) -> anyhow::Result<Vec<Sample>> {
    let q = tool_down();
    let obj = latest(stream)?.object_pos;
    row.object_start = obj;
    let at = [obj[0], obj[1], obj[2] - GRASP_BELOW_CENTRE_M];
    row.grip_width_m = Some(grasp(client, stream, at, &q)?);
    if row.grip_width_m.is_some_and(|w| w < 0.03) {
        anyhow::bail!(
            "the gripper closed to {:.1} mm: it missed the cube",
            row.grip_width_m.unwrap_or(0.0) * 1e3
        );
    }
    let req = place_request(s, at, target, [0.0; 2], speed);
    let ex = draw::run_skill(client, stream, &req)?;
    row.tracking_rms_m = Some(ex.result.tracking_rms_m);
    row.tracking_max_m = Some(ex.result.tracking_max_m);
    row.duration_s = Some(ex.result.duration_s);
    row.overruns = Some(ex.result.overruns);
    release(client, stream, &q)?;
    let fin = wait_sim(stream, 0.3)?.object_pos;
    row.object_final = Some(fin);
    let err = ((fin[0] - target[0]).powi(2) + (fin[1] - target[1]).powi(2)).sqrt();
    row.placement_error_m = Some(err);
    row.ok = err <= PLACE_OK_M;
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
    let obj = latest(stream)?.object_pos;
    grasp(
        client,
        stream,
        [obj[0], obj[1], obj[2] - GRASP_BELOW_CENTRE_M],
        &q,
    )?;
    let at = [to[0], to[1], to[2] - GRASP_BELOW_CENTRE_M];
    let p = latest(stream)?.tcp_actual;
    draw::move_to(client, &pose([p[0], p[1], p[2] + HOVER_M], &q))?;
    draw::move_to(client, &pose([at[0], at[1], at[2] + HOVER_M], &q))?;
    draw::move_to(client, &pose([at[0], at[1], at[2] + RELEASE_HEIGHT_M], &q))?;
    release(client, stream, &q)?;
    wait_sim(stream, 0.3)?;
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
    let mut guard = DaemonGuard::acquire(&global.instance, "place", &a.out)?;
    progress.println(match guard.kind {
        DaemonKind::Existing => format!("using the mimicd serving instance {:?}", guard.instance),
        DaemonKind::Private => format!(
            "no mimicd served {:?}: started a private headless one ({:?}, fast clock)",
            global.instance, guard.instance
        ),
    });
    let kind = guard.kind;
    let instance = guard.instance.clone();
    let mut rows = Vec::new();
    let mut paths = Vec::new();
    let res = execute(
        &mut guard,
        &s,
        &Job {
            targets: &targets,
            shift,
            speed: a.speed,
        },
        &progress,
        &mut rows,
        &mut paths,
    );
    let stop = guard.shutdown();
    let probe = res?;
    let daemon_exit_code = stop?;
    progress.inc(1);

    progress.stage("figures");
    let mut figures = Vec::new();
    let means: Vec<Vec<[f64; 3]>> = rows
        .iter()
        .map(|r| {
            let at = [
                r.object_start[0],
                r.object_start[1],
                r.object_start[2] - GRASP_BELOW_CENTRE_M,
            ];
            conditioned_mean(&s, &place_request(&s, at, r.target, [0.0; 2], a.speed))
        })
        .collect::<anyhow::Result<_>>()?;
    if !means.is_empty() {
        let tg: Vec<[f64; 3]> = rows
            .iter()
            .map(|r| [r.target[0], r.target[1], 0.0])
            .collect();
        let at = rows.first().map_or([0.5, 0.0, 0.012], |r| {
            [
                r.object_start[0],
                r.object_start[1],
                r.object_start[2] - GRASP_BELOW_CENTRE_M,
            ]
        });
        let m0 = s.learned.promp.mean_at(0.0);
        let original = conditioned_mean(
            &s,
            &RunRequest {
                offset: Some([at[0] - m0[0], at[1] - m0[1], at[2] - m0[2]]),
                ..RunRequest::new("place")
            },
        )?;
        let table = [
            mimic_sim::scene::TABLE_X_MIN,
            mimic_sim::scene::TABLE_X_MIN + mimic_sim::scene::TABLE_SIZE_X,
            -mimic_sim::scene::TABLE_SIZE_Y / 2.0,
            mimic_sim::scene::TABLE_SIZE_Y / 2.0,
        ];
        for ext in ["png", "svg"] {
            let p = a.out.join(format!("fig6_targets.{ext}"));
            crate::figures::targets_plot(&p, table, &means, &tg, Some(&original))
                .with_context(|| format!("drawing {}", p.display()))?;
            figures.push(p.display().to_string());
        }
        for (i, (r, ex)) in rows.iter().zip(&paths).enumerate() {
            if ex.is_empty() {
                continue;
            }
            let exec: Vec<[f64; 3]> = ex.iter().map(|x| x.tcp).collect();
            let p = a.out.join(format!("executed_target_{i}.png"));
            crate::figures::paths_overlay(&p, &exec, &means[i])
                .with_context(|| format!("drawing {}", p.display()))?;
            figures.push(p.display().to_string());
            let _ = r;
        }
    }
    progress.inc(1);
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
        daemon: kind,
        instance,
        daemon_exit_code,
        grasp: "contact (friction between the finger pads and the cube; no weld)",
        figures,
        skill: s.path.display().to_string(),
        reproduction_error_m: s.learned.metrics.reproduction_error_m,
        demos: a.demos,
        basis: a.basis,
        wall_time_s: t0.elapsed().as_secs_f64(),
        ok,
    };
    super::report::write_json(&a.out.join("report.json"), &rep)?;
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
    super::report::emit(global, &rep, || print_human(&rep, &a.out), failure)
}

/// What to do on the daemon.
#[derive(Clone, Copy)]
struct Job<'a> {
    targets: &'a [[f64; 2]],
    shift: Option<[f64; 2]>,
    speed: f64,
}

/// Pushes the skill; with a start shift, only probes feasibility; otherwise places on every target.
fn execute(
    guard: &mut DaemonGuard,
    s: &LearnedSkill,
    job: &Job<'_>,
    progress: &Progress,
    rows: &mut Vec<TargetRow>,
    paths: &mut Vec<Vec<Sample>>,
) -> anyhow::Result<Option<ShiftProbe>> {
    let Job {
        targets,
        shift,
        speed,
    } = *job;
    let client = &mut guard.client;
    client
        .push(&s.learned.skill)
        .with_context(|| format!("pushing {}", s.path.display()))?;
    let stream = client.subscribe_telemetry(mimic_shm_schema::qos::TELEMETRY_BUFFER)?;
    let home = latest(&stream)?.object_pos;
    if home == [0.0; 3] {
        anyhow::bail!("mimicd reports no object position: is it running scene_place (`mimicd --scene place`)?");
    }
    if let Some(sh) = shift {
        progress.stage(format!(
            "feasibility probe with the start shifted by {sh:?} m"
        ));
        let at = [home[0], home[1], home[2] - GRASP_BELOW_CENTRE_M];
        let req = place_request(s, at, targets[0], sh, speed);
        return match draw::send_when_ready(|| client.run(&req)) {
            Err(ClientError::Rejected { code, detail }) => Ok(Some(ShiftProbe {
                shift: sh,
                rejected: true,
                reason: format!("{}: {detail}", code.as_str()),
            })),
            Err(e) => Err(e).context("probing the shifted start"),
            Ok(ack) => {
                // Feasible: let it run (without the cube) so the arm ends at rest.
                let r = draw::wait_collect(client, None, ack.run_id, draw::MOTION_TIMEOUT)?;
                let _ = r;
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
            ok: false,
            tracking_rms_m: None,
            tracking_max_m: None,
            duration_s: None,
            overruns: None,
            grip_width_m: None,
            error: None,
        };
        match place_one(client, &stream, s, t, speed, &mut row) {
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
    match rep.daemon {
        DaemonKind::Private => println!(
            "daemon: private headless mimicd {:?} (fast clock), stopped with exit code {}",
            rep.instance,
            rep.daemon_exit_code
                .map_or_else(|| "?".into(), |c| c.to_string())
        ),
        DaemonKind::Existing => println!("daemon: existing mimicd {:?}", rep.instance),
    }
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
            "{:>16} {:>4} {:>12} {:>10} {:>10} {:>8} {:>9}",
            "target x,y m", "ok", "place err", "track rms", "track max", "time s", "grip mm"
        );
        for r in &rep.targets {
            println!(
                "{:>16} {:>4} {:>12} {:>10} {:>10} {:>8} {:>9}",
                format!("{:.3},{:.3}", r.target[0], r.target[1]),
                if r.ok { "yes" } else { "NO" },
                r.placement_error_m
                    .map_or_else(|| "-".into(), |e| format!("{:.1} mm", e * 1e3)),
                super::report::mm(r.tracking_rms_m),
                super::report::mm(r.tracking_max_m),
                r.duration_s
                    .map_or_else(|| "-".into(), |d| format!("{d:.2}")),
                r.grip_width_m
                    .map_or_else(|| "-".into(), |w| format!("{:.1}", w * 1e3)),
            );
            if let Some(e) = &r.error {
                println!("    error: {e}");
            }
        }
    }
    println!("figures: {}", rep.figures.join(", "));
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

    #[test]
    fn retargeting_starts_down_and_keeps_the_relative_rotation() {
        use mimic_promp::{Demo, ProMp};
        // Three demos turning about world z by up to 0.3 rad from a tilted start.
        let q_ref = UnitQuaternion::from_euler_angles(0.4, -0.3, 1.0);
        let demos: Vec<Demo> = (0..3)
            .map(|k| {
                let y = nalgebra::DMatrix::from_fn(50, 6, |r, c| {
                    let s = r as f64 / 49.0;
                    let rot =
                        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3 * s + 0.01 * k as f64)
                            * q_ref;
                    let v = mimic_promp::task_space::task_from_pose(
                        &nalgebra::Vector3::new(s, 0.0, 0.0),
                        &rot,
                        &q_ref,
                    );
                    v[c]
                });
                Demo::uniform(y).unwrap()
            })
            .collect();
        let mut p = ProMp::fit(
            &demos,
            &mimic_promp::FitOptions {
                n_basis: 8,
                ..mimic_promp::FitOptions::default()
            },
        )
        .unwrap();
        let before = p.clone();
        let q_new = retarget_promp(&mut p, &q_ref, tool_down()).unwrap();
        let pose = |p: &mimic_promp::ProMp, q: &UnitQuaternion<f64>, z: f64| {
            let w = draw::pose_at(p, q, [0.0; 3], z);
            UnitQuaternion::from_quaternion(Quaternion::new(w[3], w[4], w[5], w[6]))
        };
        assert!(pose(&p, &q_new, 0.0).angle_to(&tool_down()) < 1e-9);
        for z in [0.3, 0.7, 1.0] {
            let rel_before = pose(&before, &q_ref, z) * pose(&before, &q_ref, 0.0).inverse();
            let rel_after = pose(&p, &q_new, z) * pose(&p, &q_new, 0.0).inverse();
            assert!(rel_before.angle_to(&rel_after) < 1e-9, "phase {z}");
            // Positions are untouched.
            assert!((before.mean_at(z).rows(0, 3) - p.mean_at(z).rows(0, 3)).norm() < 1e-12);
        }
    }

    #[test]
    fn tool_down_points_the_tool_at_the_table() {
        let z = tool_down() * nalgebra::Vector3::z();
        assert!((z - nalgebra::Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }
}
