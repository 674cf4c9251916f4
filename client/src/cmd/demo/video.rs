//! `mimic demo video`: from rendered RGB-D video of a hand to the robot drawing what it did.
//!
//! MuJoCo renders a capsule hand with known joints drawing an S (a few clips, each slightly
//! larger, smaller, shifted or faster: [`mimic_synth::rendered_hand`]) → `mimic track`'s
//! [`write_recording`] turns each clip into a recording → one skill learned from them through
//! the one learning path → mimicd draws it on the sheet.
//!
//! Each tracked recording is judged against the hand's own joints (centroid, shape RMS, path
//! length in the table frame, without the learner's windows); the drawing against the learned
//! mean. A figure shows the tracked landmarks over the colour frames they were found on.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use mimic_learn::io::FrameLine;
use mimic_promp::ProMp;
use mimic_synth::rendered_hand::{self, Accuracy, ClipSpec};
use mimic_track::image::read_rgb;
use mimic_track::input::FrameFolder;
use mimic_track::models::{self, HandModels};
use mimic_track::recording::{write_recording, RecordingConfig, TableSource};
use mimic_track::tracker::TrackerConfig;
use serde::Serialize;

use super::common::daemon_guard::DaemonReport;
use super::common::motion::{self, RecordRuns, Sample};
use super::common::paper_figures;
use super::common::progress::Progress;
use super::common::report::{self, DrawRow};
use super::common::sheet;
use super::common::skill::{self, LearnedSkill};
use super::common::video::{self, VideoArgs};
use crate::exit::{Exit, FAILURE, UNAVAILABLE};
use crate::figures::{self as fig, LandmarkFrame};
use crate::Global;

/// Name of the learned skill (and of its file).
pub const SKILL_NAME: &str = "rendered_s";
/// File name of the landmarks figure.
pub const LANDMARKS_FIGURE: &str = "tracked_landmarks.png";
/// Frames of the first clip shown in the landmarks figure.
const FIGURE_FRAMES: usize = 4;

/// Arguments of `mimic demo video`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Rendered clips of the hand drawing an S (at least 2).
    #[arg(long, default_value_t = 3)]
    pub demos: usize,
    /// Basis functions per dimension of the ProMP.
    #[arg(long, default_value_t = 18)]
    pub basis: usize,
    /// Seed of the clips' variations (same seed, same clips).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder: clips/, recordings/, the skill, figures and report.json.
    #[arg(short = 'o', long, default_value = "out/video")]
    pub out: PathBuf,
    /// Folder of the hand models (default: the checkout's models/, filled by `./x models`).
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Track, learn and plot only; do not execute on mimicd.
    #[arg(long)]
    pub no_run: bool,
    #[command(flatten)]
    pub record: RecordRuns,
    /// execution.mp4.
    #[command(flatten)]
    pub video: VideoArgs,
}

/// One rendered clip, tracked.
#[derive(Debug, Serialize)]
pub struct TrackedDemo {
    /// What was rendered.
    pub spec: ClipSpec,
    /// The frame folder.
    pub clip: String,
    /// The recording `mimic track` wrote.
    pub recording: String,
    /// Frames with a hand.
    pub frames_with_hand: usize,
    /// Frames fused with depth.
    pub frames_fused: usize,
    /// Tracked TCP path against the hand's own (table frame).
    pub accuracy: Accuracy,
    /// Met the tracking goal ([`Accuracy::goal_misses`]).
    pub ok: bool,
    /// How it missed the goal.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failures: Vec<String>,
}

/// One tile of the landmarks figure.
#[derive(Debug, Serialize)]
pub struct LandmarkTile {
    /// Frame index in the first clip.
    pub frame: usize,
    /// The tile's top-left corner in the figure (px).
    pub origin: [u32; 2],
    /// The tracked landmarks in figure pixels (21, MediaPipe's layout).
    pub landmarks: Vec<[f64; 2]>,
}

/// The landmarks figure and what it shows where.
#[derive(Debug, Serialize)]
pub struct LandmarksFigure {
    /// The PNG.
    pub path: String,
    /// Colour of the landmark dots.
    pub landmark_rgb: [u8; 3],
    /// The tiles.
    pub tiles: Vec<LandmarkTile>,
}

/// Everything `demo video` reports (`report.json`, and `--json` on stdout).
#[derive(Debug, Serialize)]
pub struct VideoReport {
    /// Per tracked clip.
    pub demos: Vec<TrackedDemo>,
    /// The learned skill as drawn (one row).
    pub shapes: Vec<DrawRow>,
    /// The daemon that drew it (none with `--no-run`).
    #[serde(flatten)]
    pub daemon: DaemonReport,
    /// Tracked landmarks over the colour frames.
    pub landmarks_figure: LandmarksFigure,
    /// Figure files written (the landmarks figure among them).
    pub figures: Vec<String>,
    /// MCAP recordings of the runs (`--record`).
    pub recordings: Vec<String>,
    /// The video of the drawing (`execution.mp4`), unless `--no-video` or `--no-run`.
    pub video: Option<String>,
    /// Skill file.
    pub skill: String,
    /// Basis functions per dimension.
    pub basis: usize,
    /// Seed.
    pub seed: u64,
    /// Total wall time (s).
    pub wall_time_s: f64,
    /// Every clip met the tracking goal and the skill passed.
    pub ok: bool,
}

/// Renders and tracks clip `index` into `out`, one progress unit per frame rendered and tracked.
fn render_and_track(
    a: &Args,
    index: usize,
    models: &HandModels,
    out: &Path,
    progress: &Progress,
) -> anyhow::Result<(TrackedDemo, PathBuf)> {
    let spec = ClipSpec::varied(a.seed, index);
    let clip_dir = out.join("clips").join(format!("demo_{index}"));
    std::fs::create_dir_all(&clip_dir)
        .with_context(|| format!("creating {}", clip_dir.display()))?;
    progress.stage(format!("rendering clip {}", index + 1));
    let truth = rendered_hand::write_clip(&clip_dir, &spec)
        .with_context(|| format!("rendering {}", clip_dir.display()))?;
    progress.inc(spec.frames as u64);
    progress.stage(format!("mimic track: clip {}", index + 1));
    let folder = FrameFolder::open(&truth.folder)?;
    let rec = out.join("recordings").join(format!("demo_{index}"));
    let mut last = 0;
    let summary = write_recording(
        &folder,
        models,
        RecordingConfig::fused(TrackerConfig::default()),
        &TableSource::File(truth.table.clone()),
        &rec,
        &mut |done, _| {
            progress.inc(done.saturating_sub(last) as u64);
            last = done;
        },
    )?;
    let accuracy = truth
        .recording_accuracy(&rec)
        .with_context(|| format!("reading {}", rec.display()))?;
    let failures = accuracy.goal_misses();
    Ok((
        TrackedDemo {
            spec,
            clip: truth.folder.display().to_string(),
            recording: rec.display().to_string(),
            frames_with_hand: summary.frames_with_hand,
            frames_fused: summary.frames_fused,
            accuracy,
            ok: failures.is_empty(),
            failures,
        },
        rec,
    ))
}

/// The landmark pixels the tracker wrote for each frame of recording `rec` (its
/// `keypoints.jsonl`; none where it found no hand).
fn tracked_pixels(rec: &Path) -> anyhow::Result<Vec<Option<Vec<[f64; 2]>>>> {
    let path = rec.join("keypoints.jsonl");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let line: FrameLine =
                serde_json::from_str(l).with_context(|| format!("{}:{}", path.display(), i + 1))?;
            Ok(line.hand.and(line.image))
        })
        .collect()
}

/// The landmarks figure of clip `clip` (frame folder) and its recording `rec`: a few frames
/// spread over the motion, with the landmark pixels the tracker found. Those are pixels of the
/// depth image, which the rendered rig shares with the colour camera (same intrinsics, identity
/// extrinsics), so they are the colour pixels too.
fn landmarks_figure(out: &Path, clip: &Path, rec: &Path) -> anyhow::Result<LandmarksFigure> {
    let pixels = tracked_pixels(rec)?;
    let n = pixels.len();
    let mut tiles = Vec::new();
    let mut frames = Vec::new();
    for k in 1..=FIGURE_FRAMES {
        let i = k * (n - 1) / (FIGURE_FRAMES + 1);
        let colour = clip.join(format!("colour/{i:06}.png"));
        let img = read_rgb(&colour).map_err(|e| anyhow::anyhow!("{}: {e}", colour.display()))?;
        let landmarks = pixels[i].clone();
        let origin = fig::landmark_tile_origin(frames.len(), img.width as u32);
        if let Some(l) = &landmarks {
            tiles.push(LandmarkTile {
                frame: i,
                origin,
                landmarks: l
                    .iter()
                    .map(|p| [p[0] + f64::from(origin[0]), p[1] + f64::from(origin[1])])
                    .collect(),
            });
        }
        frames.push(LandmarkFrame {
            title: format!("frame {i}"),
            width: img.width as u32,
            height: img.height as u32,
            rgb: img.data,
            landmarks,
        });
    }
    let path = out.join(LANDMARKS_FIGURE);
    fig::landmarks_over_frames(&path, &frames)
        .with_context(|| format!("drawing {}", path.display()))?;
    Ok(LandmarksFigure {
        path: path.display().to_string(),
        landmark_rgb: fig::LANDMARK_RGB,
        tiles,
    })
}

/// The executed path over the mean and the demonstrations with the mean.
fn skill_figures(
    out: &Path,
    s: &LearnedSkill,
    row: &DrawRow,
    executed: &[Sample],
) -> anyhow::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let p = out.join("fig4_demos_and_mean.png");
    fig::demos_and_mean_panels(&p, &[paper_figures::panel("rendered S", s)])
        .with_context(|| format!("drawing {}", p.display()))?;
    files.push(p);
    if !executed.is_empty() {
        let p = out.join(format!("executed_{}.png", row.skill));
        paper_figures::overlay(&p, s, executed, row.offset_m)?;
        files.push(p);
    }
    Ok(files)
}

/// `s` as a position-only skill drawn with the pen straight down (as the LASA shapes are): the
/// marginal of its ProMP over x, y, z (the position weights' block of Σ_ω and Σ_y), saved over
/// its file.
///
/// The capsule hand draws on its wall with the fingers along the wall: its TCP's z axis (the
/// thumb–index direction) lies in the drawing plane, so a pen held that way cannot draw, and
/// turning it into the sheet leaves the estimator's orientation jitter (a median 15° off the
/// hand's fixed orientation) for the arm to follow. What is drawn is the positions.
fn positions_only(mut s: LearnedSkill) -> anyhow::Result<LearnedSkill> {
    const POSITION_DIMS: usize = 3;
    let p = &s.learned.promp;
    let k = POSITION_DIMS * p.basis.n;
    let promp = ProMp::new(
        p.basis,
        POSITION_DIMS,
        p.mu_w.rows(0, k).into_owned(),
        p.sigma_w.to_dense().view((0, 0), (k, k)).into_owned(),
        p.sigma_y
            .view((0, 0), (POSITION_DIMS, POSITION_DIMS))
            .into_owned(),
    )?;
    s.learned.skill = skill::rebuilt(&s.learned.skill, &promp, &motion::tool_down())?;
    s.learned.promp = promp;
    LearnedSkill::save(s.learned, s.path)
}

/// Runs `mimic demo video`.
pub fn run(a: &Args, global: &Global) -> anyhow::Result<()> {
    let t0 = Instant::now();
    report::check_counts(Some(a.demos), a.basis)?;
    let models = HandModels::load(&a.models.clone().unwrap_or_else(models::default_dir))
        .map_err(|e| Exit::new(UNAVAILABLE, format!("hand models: {e}")))?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("creating the output folder {}", a.out.display()))?;
    let frames: u64 = (0..a.demos)
        .map(|i| ClipSpec::varied(a.seed, i).frames as u64)
        .sum();
    let progress = Progress::new(2 * frames + 3, global.json);

    let mut demos = Vec::new();
    let mut recs = Vec::new();
    for i in 0..a.demos {
        let (demo, rec) = render_and_track(a, i, &models, &a.out, &progress)?;
        demos.push(demo);
        recs.push(rec);
    }

    progress.stage("learning: tracked recordings → poses → robot frame → ProMP");
    let config = skill::learn_config(a.basis);
    let s = skill::learn(
        SKILL_NAME,
        &skill::recording_inputs(&recs),
        &config,
        skill::skill_path(&a.out, SKILL_NAME),
    )?;
    let s = positions_only(s)?;
    progress.inc(1);

    let mut row = DrawRow::new(&s, None, [0.0, 0.0, sheet::pen_down_offset(&s)]);
    let (mut daemon, mut executed) = (DaemonReport::default(), Vec::new());
    let mut recordings = Vec::new();
    if !a.no_run {
        progress.stage("drawing on the sheet");
        (executed, recordings, daemon) =
            sheet::draw_alone(&global.instance, &a.out, &a.record, &s, &mut row, &progress)?;
    }
    progress.inc(1);
    row.judge(!a.no_run);

    progress.stage("figures");
    let first_clip = a.out.join("clips/demo_0/clip");
    let landmarks = landmarks_figure(&a.out, &first_clip, &recs[0])?;
    let mut figures = vec![PathBuf::from(&landmarks.path)];
    figures.extend(skill_figures(&a.out, &s, &row, &executed)?);
    progress.inc(1);
    let run = video::Run {
        label: s.name().to_string(),
        samples: &executed,
        promp: Some(&s.learned.promp),
    };
    let video = video::write(&a.out, "digits", &[run], &a.video, &progress)?;
    progress.finish();

    let ok = row.ok && demos.iter().all(|d| d.ok);
    let rep = VideoReport {
        demos,
        shapes: vec![row],
        daemon,
        landmarks_figure: landmarks,
        figures: figures.iter().map(|p| p.display().to_string()).collect(),
        recordings,
        video: video.map(|p| p.display().to_string()),
        skill: s.path.display().to_string(),
        basis: a.basis,
        seed: a.seed,
        wall_time_s: t0.elapsed().as_secs_f64(),
        ok,
    };
    report::write_json(&a.out.join("report.json"), &rep)?;
    let failure = (!ok).then(|| {
        let mut why: Vec<String> = rep
            .demos
            .iter()
            .enumerate()
            .filter(|(_, d)| !d.ok)
            .map(|(i, d)| format!("clip {i}: {}", d.failures.join(", ")))
            .collect();
        why.extend(rep.shapes.iter().flat_map(|r| r.failures.clone()));
        (
            FAILURE,
            format!("failed its acceptance check: {}", why.join("; ")),
        )
    });
    report::emit(global, &rep, || print_human(&rep, &a.out), failure)
}

fn print_human(rep: &VideoReport, out: &Path) {
    println!(
        "mimic demo video: {} rendered clips tracked, one skill, {} basis functions",
        rep.demos.len(),
        rep.basis
    );
    for (i, d) in rep.demos.iter().enumerate() {
        let acc = &d.accuracy;
        println!(
            "  clip {i}: {} frames (hand in {}, fused {}), centroid {:.1} mm, shape RMS {:.2} mm, path ratio {:.3}{}",
            d.spec.frames,
            d.frames_with_hand,
            d.frames_fused,
            acc.centroid_mm,
            acc.shape_rms_mm,
            acc.path_ratio,
            if d.ok { "" } else { "  FAILED" }
        );
    }
    println!("{}", rep.daemon.describe());
    print!("{}", report::draw_table(&rep.shapes));
    println!("figures: {}", rep.figures.join(", "));
    if let Some(v) = &rep.video {
        println!("video: {v}");
    }
    println!("report: {}", out.join("report.json").display());
    println!(
        "{} in {:.1} s",
        if rep.ok { "OK" } else { "FAILED" },
        rep.wall_time_s
    );
}
