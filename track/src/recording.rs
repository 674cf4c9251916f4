//! A tracked RGB-D video ([`crate::input`]) written as a recording (`learn/README.md`): keypoints.jsonl with the
//! world landmarks and their depth-image pixels, depth/NNNNNN.png, camera.json, table.json.
//!
//! Each frame's joints are fused with its depth image ([`crate::fusion`]) and One-Euro filtered
//! ([`crate::filter`]); the result is written as `landmarks_camera`, which `mimic learn` takes
//! as the joints in the camera frame. The estimator's own `landmarks` and `image` stay in the
//! line; a frame the fusion cannot fit has only those, and `mimic learn` places it by its depth
//! offset.
//!
//! Everything is written into `<out>.incomplete/` and renamed to `<out>` only when every frame
//! is done, so a failed run never leaves something that looks like a complete recording.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use glam::{DVec2, DVec3};
use mimic_learn::camera::DepthImage;
use mimic_learn::hand::N_KEYPOINTS;
use mimic_learn::io::{depth_path, read_table, CameraFile, FrameLine, TablePoint, TableSpec};

use crate::filter::{KeypointFilter, OneEuroConfig};
use crate::fusion::{fuse, FusionConfig};
use crate::image::RgbImage;
use crate::input::{Frame, FrameSource};
use crate::models::HandModels;
use crate::register::Rig;
use crate::tracker::{StageTimes, Tracker, TrackerConfig};
use crate::TrackError;

/// Where the table points come from.
#[derive(Debug, Clone, PartialEq)]
pub enum TableSource {
    /// Three colour-image pixels (o, c, p), registered into depth frame 0.
    ColourPixels([[f64; 2]; 3]),
    /// An existing `table.json` (copied after it is checked).
    File(PathBuf),
    /// No table: `mimic learn` then needs `--table`.
    None,
}

/// How an RGB-D video becomes a recording. The default is [`RecordingConfig::fused`] with the
/// default tracker.
#[derive(Debug, Clone, Copy)]
pub struct RecordingConfig {
    /// Hand tracking.
    pub tracker: TrackerConfig,
    /// Depth fusion; `None` writes the estimator's landmarks only (placed by `mimic learn`'s
    /// depth offset).
    pub fusion: Option<FusionConfig>,
    /// One-Euro filter over the fused joints; `None` leaves them unfiltered.
    pub filter: Option<OneEuroConfig>,
}

impl RecordingConfig {
    /// Fusion and filtering at their defaults.
    pub fn fused(tracker: TrackerConfig) -> Self {
        RecordingConfig {
            tracker,
            fusion: Some(FusionConfig::default()),
            filter: Some(OneEuroConfig::default()),
        }
    }
}

impl Default for RecordingConfig {
    fn default() -> Self {
        RecordingConfig::fused(TrackerConfig::default())
    }
}

impl From<TrackerConfig> for RecordingConfig {
    fn from(tracker: TrackerConfig) -> Self {
        RecordingConfig::fused(tracker)
    }
}

/// What a run did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// The recording folder.
    pub output: PathBuf,
    /// Frames read.
    pub frames: usize,
    /// Frames with a hand.
    pub frames_with_hand: usize,
    /// Frames with a hand whose joints were fused with depth.
    pub frames_fused: usize,
    /// Median scale of the fitted hand relative to the estimator's average hand (0 without
    /// fused frames).
    pub hand_scale: f64,
    /// Frames per second over the whole run (decoding to writing).
    pub frames_per_second: f64,
    /// Milliseconds per frame of each stage.
    pub ms_per_frame: StageMs,
    /// Palm detector runs (first frame and re-detections).
    pub palm_runs: usize,
    /// Landmark model runs.
    pub landmark_runs: usize,
    /// What the input left out (frames without a partner), one line each.
    pub dropped: Vec<String>,
}

/// Per-stage time per frame (ms). Decoding and the depth work run on their own thread,
/// overlapping tracking.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct StageMs {
    /// Decoding colour and depth images, writing the depth frame and seeing the depth from the
    /// colour camera (its own thread).
    pub decode: f64,
    /// Palm detection, averaged over all frames.
    pub palm: f64,
    /// Landmark model, averaged over all frames.
    pub landmark: f64,
    /// Registering the landmark pixels into the depth image and writing the keypoints.
    pub register_write: f64,
}

fn io_err(path: &Path, e: std::io::Error) -> TrackError {
    TrackError::File {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// The sibling folder a run writes into before it is complete.
pub fn incomplete_dir(out: &Path) -> PathBuf {
    let mut name = out
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_else(|| "recording".into());
    name.push(".incomplete");
    out.with_file_name(name)
}

/// Tracks every frame of `source` and writes the recording to `out` (which must not exist).
/// `progress(done, total)` is called after each frame.
pub fn write_recording(
    source: &dyn FrameSource,
    models: &HandModels,
    config: impl Into<RecordingConfig>,
    table: &TableSource,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Summary, TrackError> {
    let config = config.into();
    if let Some(filter) = &config.filter {
        filter.validate().map_err(|reason| TrackError::File {
            path: out.to_path_buf(),
            reason: format!("One-Euro filter: {reason}"),
        })?;
    }
    if out.exists() {
        return Err(TrackError::File {
            path: out.to_path_buf(),
            reason: "already exists; remove it or choose another -o".into(),
        });
    }
    let table_spec = match table {
        TableSource::File(path) => Some(read_table(path).map_err(|e| TrackError::File {
            path: path.clone(),
            reason: e.to_string(),
        })?),
        _ => None,
    };
    let work = incomplete_dir(out);
    if work.exists() {
        std::fs::remove_dir_all(&work).map_err(|e| io_err(&work, e))?;
    }
    let result = write_into(
        source, models, config, table, table_spec, &work, out, progress,
    );
    match result {
        Ok(summary) => {
            std::fs::rename(&work, out).map_err(|e| io_err(out, e))?;
            Ok(summary)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&work);
            Err(e)
        }
    }
}

/// A frame as the tracking thread receives it: decoded, its depth already in the recording,
/// and its depth seen from the colour camera ([`crate::register::Rig::depth_in_colour`]).
struct Prepared {
    colour: RgbImage,
    depth: DepthImage,
    z_colour: Vec<f32>,
    t: f64,
}

type Decoded = Result<Prepared, TrackError>;

#[allow(clippy::too_many_arguments)]
fn write_into(
    source: &dyn FrameSource,
    models: &HandModels,
    config: RecordingConfig,
    table: &TableSource,
    table_spec: Option<TableSpec>,
    work: &Path,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Summary, TrackError> {
    let start = Instant::now();
    let depth_dir = work.join("depth");
    std::fs::create_dir_all(&depth_dir).map_err(|e| io_err(&depth_dir, e))?;
    let n = source.len();
    let rig = source.rig();
    let mut tracker = Tracker::new(config.tracker);
    let mut filter = config.filter.map(KeypointFilter::<N_KEYPOINTS>::new);
    let mut scales = Vec::new();
    let mut lines = Vec::with_capacity(n);
    let mut with_hand = 0;
    let mut register_write = Duration::ZERO;
    let mut table_pixels = None;
    let decode_time = std::thread::scope(|scope| -> Result<Duration, TrackError> {
        // Tracking is sequential (each ROI comes from the last frame's landmarks), so everything
        // that does not need the landmarks runs beside it on its own thread: decoding, writing
        // the depth frame into the recording, and seeing the depth from the colour camera.
        let (tx, rx) = mpsc::sync_channel::<Decoded>(4);
        let decoder = scope.spawn(move || {
            let mut spent = Duration::ZERO;
            let mut frames = source.frames();
            for i in 0.. {
                let t0 = Instant::now();
                let Some(frame) = frames.next() else { break };
                let prepared = frame.and_then(|frame| prepare(frame, &rig, work, i));
                spent += t0.elapsed();
                let failed = prepared.is_err();
                if tx.send(prepared).is_err() || failed {
                    break;
                }
            }
            spent
        });
        for i in 0..n {
            let Prepared {
                colour,
                depth,
                z_colour: z,
                t,
            } = rx.recv().map_err(|_| TrackError::Frame {
                path: source.path().to_path_buf(),
                frame: i,
                reason: format!("the input ended after {i} of {n} frames"),
            })??;
            let hand = tracker.update(models, &colour)?;
            let t0 = Instant::now();
            if i == 0 {
                if let TableSource::ColourPixels(px) = table {
                    let colour_px = px.map(|p| [p[0] as f32, p[1] as f32]);
                    table_pixels = Some(rig.colour_to_depth_pixels(&colour_px, &z));
                }
            }
            let line = match hand {
                Some(found) => {
                    with_hand += 1;
                    let image = rig.colour_to_depth_pixels(&found.pixels, &z);
                    let world = found
                        .world
                        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                    let fused = config.fusion.and_then(|fusion| {
                        let mut pixels = [DVec2::NAN; N_KEYPOINTS];
                        for (p, q) in pixels.iter_mut().zip(&image) {
                            *p = DVec2::from_array(*q);
                        }
                        fuse(&world, &pixels, &depth, &rig.depth, &fusion)
                    });
                    if let Some(f) = &fused {
                        scales.push(f.similarity.scale);
                    }
                    let camera = match (fused, filter.as_mut()) {
                        (Some(f), Some(filter)) => Some(filter.update(t, &f.points)),
                        (Some(f), None) => Some(f.points),
                        (None, filter) => {
                            if let Some(filter) = filter {
                                filter.gap();
                            }
                            None
                        }
                    };
                    FrameLine {
                        t,
                        hand: Some(found.handedness()),
                        landmarks: Some(world.iter().map(|p| p.to_array()).collect()),
                        image: Some(image),
                        landmarks_camera: camera.map(|c| c.iter().map(|p| p.to_array()).collect()),
                    }
                }
                None => {
                    if let Some(filter) = filter.as_mut() {
                        filter.gap();
                    }
                    FrameLine {
                        t,
                        hand: None,
                        landmarks: None,
                        image: None,
                        landmarks_camera: None,
                    }
                }
            };
            lines.push(serde_json::to_string(&line).map_err(|e| TrackError::File {
                path: work.to_path_buf(),
                reason: e.to_string(),
            })?);
            register_write += t0.elapsed();
            progress(i + 1, n);
        }
        drop(rx);
        Ok(decoder.join().unwrap_or_default())
    })?;
    if with_hand == 0 {
        return Err(TrackError::File {
            path: source.path().to_path_buf(),
            reason: format!("no hand found in any of its {n} frames (nothing written)"),
        });
    }
    let frames_fused = scales.len();
    scales.sort_by(f64::total_cmp);
    let hand_scale = scales.get(frames_fused / 2).copied().unwrap_or(0.0);
    let write = |name: &str, text: String| -> Result<(), TrackError> {
        let path = work.join(name);
        std::fs::write(&path, text).map_err(|e| io_err(&path, e))
    };
    write("keypoints.jsonl", lines.join("\n") + "\n")?;
    let camera = CameraFile {
        format_version: 1,
        intrinsics: rig.depth,
    };
    write("camera.json", to_json(&camera))?;
    let spec = match (table_pixels, table_spec) {
        (Some(px), _) => Some(TableSpec {
            format_version: 1,
            o: TablePoint::Pixel { pixel: px[0] },
            c: TablePoint::Pixel { pixel: px[1] },
            p: TablePoint::Pixel { pixel: px[2] },
            depth_frame: 0,
        }),
        (None, spec) => spec,
    };
    if let Some(spec) = spec {
        write("table.json", to_json(&spec))?;
    }
    let dropped = source.dropped();
    write(
        "recording.json",
        to_json(&serde_json::json!({
            "source": source.path().display().to_string(),
            "estimator": "MediaPipe Hands 0.10.14 (palm_detection_full, hand_landmark_full), mimic-track",
            "fps": source.fps(),
            "frames": n,
            "frames_with_hand": with_hand,
            "dropped": dropped,
            "frames_fused": frames_fused,
            "hand_scale": hand_scale,
            "fusion": config.fusion.is_some(),
            "one_euro": config.filter.map(|f| serde_json::json!({
                "min_cutoff_hz": f.min_cutoff_hz, "beta": f.beta, "d_cutoff_hz": f.d_cutoff_hz,
            })),
        })),
    )?;
    let times: StageTimes = tracker.times;
    let per = |d: Duration| d.as_secs_f64() * 1e3 / n as f64;
    Ok(Summary {
        output: out.to_path_buf(),
        frames: n,
        frames_with_hand: with_hand,
        frames_fused,
        hand_scale,
        frames_per_second: n as f64 / start.elapsed().as_secs_f64(),
        ms_per_frame: StageMs {
            decode: per(decode_time),
            palm: per(times.palm),
            landmark: per(times.landmark),
            register_write: per(register_write),
        },
        palm_runs: times.palm_runs,
        landmark_runs: times.landmark_runs,
        dropped,
    })
}

/// The tracking-independent work on frame `i`: its depth PNG into the recording (copied when the
/// input has one), and the depth seen from the colour camera.
fn prepare(frame: Frame, rig: &Rig, work: &Path, i: usize) -> Result<Prepared, TrackError> {
    let target = depth_path(work, i);
    match &frame.depth_png {
        Some(png) => std::fs::copy(png, &target).map(|_| ()),
        None => std::fs::write(&target, frame.depth.encode_png()),
    }
    .map_err(|e| io_err(&target, e))?;
    Ok(Prepared {
        z_colour: rig.depth_in_colour(&frame.depth),
        depth: frame.depth,
        colour: frame.colour,
        t: frame.t,
    })
}

fn to_json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).unwrap_or_default() + "\n"
}
