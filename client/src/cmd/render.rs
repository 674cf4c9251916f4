//! `mimic render`: a recorded run replayed in its MuJoCo scene to an MP4.

use std::path::PathBuf;

use anyhow::Context;
use mimic_promp::skill::SkillFile;
use mimic_sim::render::{Quality, View};

use crate::cmd::control::{numbers, print_json};
use crate::cmd::demo::common::progress::Progress;
use crate::video::{self, record_csv, replay, Segment, VideoSettings};
use crate::Global;

/// `mimic render`.
#[derive(Debug, clap::Args)]
#[command(
    long_about = "Replay a run recorded by `mimic record` (CSV) in its MuJoCo scene and write it \
to an MP4 video (H.264, through Debian's ffmpeg): the arm from the recorded joint positions and \
gripper opening, the ProMP target path it followed (blue) and, in the digits scene, the ink the \
pen left on the sheet. With --skill, the skill's ±2σ band (light blue) is drawn around the path.\n\n\
Rendering is offscreen (EGL, no display needed).",
    after_help = "Examples:\n  mimic record -o run.csv --seconds 5 & mimic run digit_3 --wait\n  \
mimic render run.csv -o run.mp4\n  mimic render run.csv --skill digit3.json --width 640 --height 360 --json"
)]
pub struct RenderArgs {
    /// The recording (CSV written by `mimic record`).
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
    let states = record_csv::read(&a.recording)?;
    let band = match &a.skill {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading skill file {}", path.display()))?;
            let skill = SkillFile::from_json_str_named(&text, &path.display().to_string())?;
            let promp = skill.to_promp()?;
            replay::band_of_targets(&promp, &states)
        }
        None => Vec::new(),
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
