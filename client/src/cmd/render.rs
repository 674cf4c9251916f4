//! `mimic render`: a recorded run replayed in its MuJoCo scene to an MP4, or a skill's plan
//! rendered as the daemon would execute it.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mimic_promp::skill::SkillFile;
use mimic_sim::render::{Quality, View};

use crate::cmd::control::{numbers, parse_goal, parse_via, print_json, usage};
use crate::cmd::demo::common::progress::Progress;
use crate::ipc::RunRequest;
use crate::video::{self, plan, record_csv, replay, Segment, VideoSettings};
use crate::Global;

/// `mimic render`.
#[derive(Debug, clap::Args)]
#[command(
    long_about = "Replay a run recorded by `mimic record` (CSV) in its MuJoCo scene and write it \
to an MP4 video (H.264, through Debian's ffmpeg): the arm from the recorded joint positions and \
gripper opening, the ProMP target path it followed (blue) and, in the digits scene, the ink the \
pen left on the sheet. With --skill, the skill's ±2σ band (light blue) is drawn around the path.\n\n\
Given a skill file (.json, as `mimic push` takes) instead, render its plan: what the daemon \
would execute for `mimic run` of it (the same checks, conditioning on --goal/--via, duration \
and IK dry run as mimicd with its default configuration, from the arm at home), with the mean \
path and the ±2σ band, without a daemon.\n\n\
Rendering is offscreen (EGL, no display needed).",
    after_help = "Examples:\n  mimic record -o run.csv --seconds 5 & mimic run digit_3 --wait\n  \
mimic render run.csv -o run.mp4\n  mimic render run.csv --skill digit3.json --width 640 --height 360 --json\n  \
mimic render digit3.json -o plan.mp4 --speed 1.5 --goal 0.55,0.05,0.0002"
)]
pub struct RenderArgs {
    /// The recording (CSV written by `mimic record`), or a skill file (.json) to render the
    /// plan of.
    pub recording: PathBuf,
    /// Output MP4 file.
    #[arg(short, long, default_value = "run.mp4")]
    pub output: PathBuf,
    /// Scene the run was recorded in: `digits`, `place` or an MJCF file (as `mimicd --scene`).
    #[arg(long, default_value = mimic_daemon::config::DEFAULT_SCENE)]
    pub scene: String,
    /// Skill file of the recorded run: its ±2σ band is drawn around the executed path.
    #[arg(long)]
    pub skill: Option<PathBuf>,
    /// Frame width in pixels (even).
    #[arg(long, default_value_t = VideoSettings::default().width)]
    pub width: u32,
    /// Frame height in pixels (even).
    #[arg(long, default_value_t = VideoSettings::default().height)]
    pub height: u32,
    /// Frames per second.
    #[arg(long, default_value_t = video::DEFAULT_FPS)]
    pub fps: u32,
    /// Render with shadows and reflections (about 5× slower per frame).
    #[arg(long)]
    pub shadows: bool,
    /// Camera: lookat x,y,z, distance, azimuth, elevation (m, m, degrees).
    #[arg(long, allow_hyphen_values = true, value_name = "X,Y,Z,DIST,AZ,EL")]
    pub view: Option<String>,
    /// A skill's plan: its execution time in seconds (as `mimic run --duration`).
    #[arg(long, conflicts_with = "speed", value_parser = crate::cmd::control::motion_duration,
        allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// A skill's plan: speed factor on its own duration (as `mimic run --speed`).
    #[arg(long, value_parser = crate::cmd::control::speed_factor, allow_negative_numbers = true)]
    pub speed: Option<f64>,
    /// A skill's plan: via point PHASE:x,y,z[:sigma_m] (as `mimic run --via`). Repeatable.
    #[arg(long, value_name = "PHASE:x,y,z[:SIGMA]", allow_hyphen_values = true)]
    pub via: Vec<String>,
    /// A skill's plan: goal position at phase 1, x,y,z[:sigma_m] (as `mimic run --goal`).
    #[arg(long, value_name = "x,y,z[:SIGMA]", allow_hyphen_values = true)]
    pub goal: Option<String>,
}

/// Whether `path` names a skill file (its plan is rendered) rather than a recording.
fn is_skill_file(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
}

/// The run request of a skill's plan from the options `mimic run` shares.
fn run_request(a: &RenderArgs) -> anyhow::Result<RunRequest> {
    let mut req = RunRequest::new("");
    req.duration_s = a.duration;
    req.speed = a.speed;
    for v in &a.via {
        req.via.push(parse_via(v)?);
    }
    req.goal = a.goal.as_deref().map(parse_goal).transpose()?;
    Ok(req)
}

/// Reads and parses the skill file `path`.
fn read_skill(path: &Path) -> anyhow::Result<SkillFile> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading skill file {}", path.display()))?;
    Ok(SkillFile::from_json_str_named(
        &text,
        &path.display().to_string(),
    )?)
}

/// Parses `--view`.
pub(crate) fn parse_view(text: Option<&str>) -> anyhow::Result<View> {
    let Some(text) = text else {
        return Ok(View::scene_default());
    };
    let v = numbers(text, "--view", &[6])?;
    if v[3] <= 0.0 {
        anyhow::bail!("--view: distance {} must be > 0", v[3]);
    }
    Ok(View {
        lookat: [v[0], v[1], v[2]],
        distance: v[3],
        azimuth_deg: v[4],
        elevation_deg: v[5],
    })
}

/// Runs `mimic render`.
pub fn run(a: &RenderArgs, global: &Global) -> anyhow::Result<()> {
    let view = parse_view(a.view.as_deref())?;
    let plan_options =
        a.duration.is_some() || a.speed.is_some() || !a.via.is_empty() || a.goal.is_some();
    let (states, band) = if is_skill_file(&a.recording) {
        if a.skill.is_some() {
            return Err(usage(
                "--skill applies to a recording; the plan of a skill file draws its own band",
            ));
        }
        let skill = read_skill(&a.recording)?;
        let motion = plan::plan_motion(&a.scene, &skill, &run_request(a)?)
            .with_context(|| format!("planning {}", a.recording.display()))?;
        if !global.json {
            eprintln!("{}", motion.detail);
        }
        (motion.states, motion.band)
    } else {
        if plan_options {
            return Err(usage(
                "--duration, --speed, --via and --goal apply to a skill file's plan, not to a recording",
            ));
        }
        let states = record_csv::read(&a.recording)?;
        let band = match &a.skill {
            Some(path) => {
                let promp = read_skill(path)?.to_promp()?;
                replay::band_of_targets(&promp, &states)
            }
            None => Vec::new(),
        };
        (states, band)
    };
    let label = a
        .recording
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let settings = VideoSettings {
        width: a.width,
        height: a.height,
        fps: a.fps,
        quality: if a.shadows {
            Quality::Shadows
        } else {
            Quality::Fast
        },
        view,
    };
    let progress = Progress::new(0, global.json);
    progress.stage(format!("rendering {}", a.output.display()));
    let report = video::render_video(
        &a.scene,
        &[Segment {
            label,
            states,
            band,
        }],
        &settings,
        &a.output,
        |done, total| {
            progress.set_total(total);
            progress.inc(1);
            let _ = done;
        },
    )?;
    progress.finish();
    if global.json {
        print_json(&serde_json::to_value(&report)?);
    } else {
        println!(
            "wrote {} ({} frames, {}×{} at {} fps, {:.2} s of video) in {:.2} s: {:.1} frames/s",
            report.file.display(),
            report.frames,
            report.width,
            report.height,
            report.fps,
            report.video_s,
            report.wall_s,
            report.frames_per_s
        );
    }
    Ok(())
}
