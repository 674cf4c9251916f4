//! Replaying an execution (joint positions over simulated time) in its MuJoCo scene to an MP4,
//! with the ProMP path, its ±2σ band and the ink on the sheet drawn as decor.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use mimic_daemon::rt::objects::LooseObjects;
use mimic_promp::ProMp;
use mimic_sim::render::{Decor, Quality, RenderSettings, Renderer, Rgba, View};
use mimic_sim::{panda, scene, scene_path, Data, Model};

use super::encoder::Mp4Writer;

/// One state of the robot to show.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Simulated time (s).
    pub t: f64,
    /// Joint positions q1..q7 (rad).
    pub q: [f64; 7],
    /// Gripper opening, both fingers together (m).
    pub gripper_width_m: f64,
    /// Position of the scene's manipulated object (m), when known.
    pub object: Option<[f64; 3]>,
    /// Actual TCP position (m): where the pen inks.
    pub tcp: [f64; 3],
    /// Commanded TCP target (m), when a skill is executing.
    pub target: Option<[f64; 3]>,
    /// ProMP phase in [0, 1], when a skill is executing.
    pub phase: Option<f64>,
}

/// One stretch of continuous motion (one run): its states in time order and its decor.
#[derive(Debug, Clone, Default)]
pub struct Segment {
    /// Caption shown in the corner (e.g. the skill's name).
    pub label: String,
    /// The states, in time order.
    pub states: Vec<State>,
    /// The ProMP's ±2σ band edges, when known (see [`band_edges`]).
    pub band: Vec<Vec<[f64; 3]>>,
}

/// How a video is rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoSettings {
    /// Frame width (pixels).
    pub width: u32,
    /// Frame height (pixels).
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
    /// Render quality.
    pub quality: Quality,
    /// Camera.
    pub view: View,
}

impl Default for VideoSettings {
    /// 1280×720 at 30 fps, fast quality, the scenes' default view.
    fn default() -> Self {
        let r = RenderSettings::default();
        VideoSettings {
            width: r.width,
            height: r.height,
            fps: super::encoder::DEFAULT_FPS,
            quality: r.quality,
            view: View::scene_default(),
        }
    }
}

/// What rendering a video took.
#[derive(Debug, Clone, serde::Serialize)]
pub struct VideoReport {
    /// The file written.
    pub file: PathBuf,
    /// Frames written.
    pub frames: u64,
    /// Frame size (pixels).
    pub width: u32,
    /// Frame height (pixels).
    pub height: u32,
    /// Frames per second of the video.
    pub fps: u32,
    /// Length of the video (s).
    pub video_s: f64,
    /// Wall time to render and encode it (s), the renderer's set-up included.
    pub wall_s: f64,
    /// Frames rendered and encoded per second of wall time.
    pub frames_per_s: f64,
    /// Decor spheres that did not fit the scene (paths always fit: they are drawn on the image).
    pub dropped_decor: usize,
}

/// A scene to pose from telemetry: its model, a state, the arm and the loose objects.
pub struct Stage {
    /// The scene's model.
    pub m: Model,
    /// The state shown.
    pub d: Data,
    arm: panda::Arm,
    objects: LooseObjects,
}

impl Stage {
    /// Loads scene `scene_name` (`digits`, `place` or an MJCF path) at its `home` keyframe.
    pub fn load(scene_name: &str) -> anyhow::Result<Stage> {
        let path = scene_path(scene_name).with_context(|| format!("scene {scene_name:?}"))?;
        let m = Model::from_xml(&path)?;
        let mut d = Data::new(&m)?;
        if m.key(panda::HOME_KEY).is_ok() {
            d.reset_keyframe(&m, panda::HOME_KEY)?;
        }
        let arm = panda::Arm::new(&m)?;
        let objects = LooseObjects::new(&m, &d);
        Ok(Stage { m, d, arm, objects })
    }

    /// Puts the arm, the fingers and the tracked object where `s` says.
    pub fn show(&mut self, s: &State) {
        self.arm.set_q(&mut self.d, &panda::Vector7::from(s.q));
        let qpos = self.d.qpos_mut();
        for &a in &self.arm.finger_qpos_adr {
            qpos[a] = 0.5 * s.gripper_width_m;
        }
        if let Some(p) = s.object {
            self.objects.place_tracked(qpos, p);
        }
    }
}

/// Colours of the decor: the ProMP path, its band, the ink.
const MEAN_RGBA: Rgba = [0.1, 0.35, 0.95, 1.0];
const BAND_RGBA: Rgba = [0.55, 0.75, 1.0, 1.0];
const INK_RGBA: Rgba = [0.05, 0.05, 0.1, 1.0];
/// Height of the drawn ProMP path and band above the targets (m).
const PATH_LIFT_M: f64 = 0.001;
/// Line widths (pixels at 1280×720; scaled with the frame height).
const MEAN_WIDTH_PX: f64 = 3.0;
const BAND_WIDTH_PX: f64 = 2.0;
const INK_WIDTH_PX: f64 = 4.0;

/// Frames of a segment of `duration_s` at `fps`: one per frame period, both ends included.
pub fn frame_count(duration_s: f64, fps: u32) -> u64 {
    (duration_s.max(0.0) * f64::from(fps)).floor() as u64 + 1
}

/// The edges of the ±2σ band around a path, on the table plane: at each point, the path's
/// position offset both ways along its normal in x–y by the reach of the axis-aligned ellipse
/// with semi-axes 2σx, 2σy (the band Figure 4 draws). `sigma` holds (σx, σy) per point.
pub fn band_edges(path: &[[f64; 3]], sigma: &[[f64; 2]]) -> Vec<Vec<[f64; 3]>> {
    let n = path.len().min(sigma.len());
    let mut left = Vec::with_capacity(n);
    let mut right = Vec::with_capacity(n);
    for i in 0..n {
        let (a, b) = (path[i.saturating_sub(1)], path[(i + 1).min(n - 1)]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        if len < 1e-9 {
            continue;
        }
        let (nx, ny) = (-dy / len, dx / len);
        let reach = (2.0 * sigma[i][0] * nx).hypot(2.0 * sigma[i][1] * ny);
        let p = [path[i][0], path[i][1], path[i][2] + PATH_LIFT_M];
        left.push([p[0] + reach * nx, p[1] + reach * ny, p[2]]);
        right.push([p[0] - reach * nx, p[1] - reach * ny, p[2]]);
    }
    vec![left, right]
}

/// The band of `promp` around the targets a segment executed: σx, σy of the ProMP's marginal
/// at each state's phase, around the state's target.
pub fn band_of_targets(promp: &ProMp, states: &[State]) -> Vec<Vec<[f64; 3]>> {
    let (path, sigma): (Vec<_>, Vec<_>) = states
        .iter()
        .filter_map(|s| Some((s.target?, s.phase?)))
        .map(|(target, phase)| {
            let std = promp.std_trajectory(&[phase]);
            (target, [std[(0, 0)], std[(0, 1)]])
        })
        .unzip();
    band_edges(&path, &sigma)
}

/// Ink strokes of a segment in the digits scene: the TCP while it is within
/// [`scene::PEN_CONTACT_TOL`] of the sheet and over it, split where the pen lifts, each point
/// with its time. Drawn on the sheet's surface.
fn ink_strokes(states: &[State]) -> Vec<(Vec<f64>, Vec<[f64; 3]>)> {
    let mut strokes: Vec<(Vec<f64>, Vec<[f64; 3]>)> = Vec::new();
    let mut inking = false;
    for s in states {
        let [x, y, z] = s.tcp;
        let on = (z - scene::SHEET_TOP_Z).abs() <= scene::PEN_CONTACT_TOL && scene::on_sheet(x, y);
        if on {
            if !inking {
                strokes.push((Vec::new(), Vec::new()));
            }
            if let Some((t, p)) = strokes.last_mut() {
                t.push(s.t);
                p.push([x, y, scene::SHEET_TOP_Z]);
            }
        }
        inking = on;
    }
    strokes
}

/// Whether `name` is the drawing scene (the only one with a sheet to ink).
fn has_sheet(scene_name: &str) -> bool {
    scene_name == "digits"
}

/// Renders `segments` back to back in scene `scene_name` (`digits`, `place` or an MJCF path)
/// to the MP4 `out`; `progress(done, total)` is called after every frame.
pub fn render_video(
    scene_name: &str,
    segments: &[Segment],
    settings: &VideoSettings,
    out: &Path,
    mut progress: impl FnMut(u64, u64),
) -> anyhow::Result<VideoReport> {
    let started = Instant::now();
    let mut stage = Stage::load(scene_name)?;
    let mut renderer = Renderer::new(
        &stage.m,
        RenderSettings {
            width: settings.width,
            height: settings.height,
            quality: settings.quality,
            depth: false,
        },
    )
    .context("starting the offscreen renderer")?;
    renderer.set_view(settings.view);
    let mut writer = Mp4Writer::create(out, settings.width, settings.height, settings.fps)?;

    let spans: Vec<(f64, f64)> = segments
        .iter()
        .map(|s| match (s.states.first(), s.states.last()) {
            (Some(a), Some(b)) => (a.t, b.t),
            _ => (0.0, -1.0),
        })
        .collect();
    let total: u64 = spans
        .iter()
        .filter(|(a, b)| b >= a)
        .map(|(a, b)| frame_count(b - a, settings.fps))
        .sum();
    let mut dropped = 0;
    // Ink stays on the sheet: earlier segments' strokes are drawn in every later frame.
    let mut dried: Vec<Vec<[f64; 3]>> = Vec::new();
    let px = (f64::from(settings.height) / 720.0).max(1.0 / INK_WIDTH_PX);
    for (seg, &(t0, t1)) in segments.iter().zip(&spans) {
        if t1 < t0 {
            continue;
        }
        // Lifted clear of the ink it lies on, so neither hides the other.
        let mean: Vec<[f64; 3]> = seg
            .states
            .iter()
            .filter_map(|s| s.target)
            .map(|[x, y, z]| [x, y, z + PATH_LIFT_M])
            .collect();
        let strokes = if has_sheet(scene_name) {
            ink_strokes(&seg.states)
        } else {
            Vec::new()
        };
        for k in 0..frame_count(t1 - t0, settings.fps) {
            let t = t0 + k as f64 / f64::from(settings.fps);
            // The last state at or before the frame's time.
            let i = seg.states.partition_point(|s| s.t <= t).saturating_sub(1);
            stage.show(&seg.states[i]);
            // Drawn in order, later over earlier: the ink, then the band, the mean path on top.
            let mut decor: Vec<Decor<'_>> = Vec::with_capacity(3 + strokes.len() + dried.len());
            for points in &dried {
                decor.push(Decor::Path {
                    points,
                    width_px: INK_WIDTH_PX * px,
                    rgba: INK_RGBA,
                });
            }
            for (times, points) in &strokes {
                let n = times.partition_point(|&ti| ti <= t);
                if n > 1 {
                    decor.push(Decor::Path {
                        points: &points[..n],
                        width_px: INK_WIDTH_PX * px,
                        rgba: INK_RGBA,
                    });
                }
            }
            for edge in &seg.band {
                decor.push(Decor::Path {
                    points: edge,
                    width_px: BAND_WIDTH_PX * px,
                    rgba: BAND_RGBA,
                });
            }
            decor.push(Decor::Path {
                points: &mean,
                width_px: MEAN_WIDTH_PX * px,
                rgba: MEAN_RGBA,
            });
            let caption = format!("{}  t = {:.2} s", seg.label, t - t0);
            renderer.render(&stage.m, &mut stage.d, &decor, Some(caption.trim()))?;
            dropped = dropped.max(renderer.dropped_decor());
            writer.write(renderer.rgb())?;
            progress(writer.frames(), total);
        }
        dried.extend(strokes.into_iter().map(|(_, points)| points));
    }
    let frames = writer.finish()?;
    let wall_s = started.elapsed().as_secs_f64();
    Ok(VideoReport {
        file: out.to_path_buf(),
        frames,
        width: settings.width,
        height: settings.height,
        fps: settings.fps,
        video_s: frames as f64 / f64::from(settings.fps),
        wall_s,
        frames_per_s: frames as f64 / wall_s,
        dropped_decor: dropped,
    })
}
