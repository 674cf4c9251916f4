//! Readers: the recording folder format (see `learn/README.md`), the pose CSV, TCP poses from
//! an MCAP file (mimic's recordings, ROS 2 bags) and the LASA CSV. Every error names the file
//! and the line, frame or topic.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{DQuat, DVec2, DVec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::{hand_offset, window_rows, DepthImage, DepthOptions, Intrinsics, Reading};
use crate::error::LearnError;
use crate::frame::TableFrame;
use crate::hand::{tcp_pose, Degenerate, Handedness, Pose, N_KEYPOINTS};

/// How far below the table plane a camera may come out before the table points are taken to be
/// wrong (m): a camera at table height, looking across it, reads a few millimetres either way.
const MIN_CAMERA_HEIGHT_M: f64 = 0.02;

/// Newest recording format version this reader understands.
pub const RECORDING_FORMAT_VERSION: u32 = 1;

/// Why a frame has no pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GapReason {
    /// The estimator found no hand (`"hand": null`).
    NoHand,
    /// No depth reading around any reference keypoint's pixel.
    NoDepth,
    /// The depth around the reference keypoints reads the image's largest value (saturated).
    SaturatedDepth,
    /// The four keypoints give no frame.
    Degenerate(Degenerate),
}

impl GapReason {
    /// Short description for reports and errors.
    pub fn describe(self) -> &'static str {
        match self {
            GapReason::NoHand => "no hand detected",
            GapReason::NoDepth => "no depth reading (0) at the reference keypoints' pixels",
            GapReason::SaturatedDepth => {
                "depth saturated at the reference keypoints' pixels (they read the PNG's largest \
                 value, 255 in an 8-bit image: the hand is beyond what the encoding holds); store \
                 depth as 16-bit PNGs, or give camera.json a depth_scale that reaches the scene"
            }
            GapReason::Degenerate(d) => d.as_str(),
        }
    }
}

/// One demonstration as read: time stamps and per-frame TCP poses in the table/robot frame
/// (`None` = gap, with its reason in `gaps`).
#[derive(Debug, Clone, PartialEq)]
pub struct RawDemo {
    /// Where it came from (path, or `path#demo` for multi-demo CSVs).
    pub source: String,
    /// The file or folder (for error messages).
    pub path: PathBuf,
    /// Time stamps (seconds), strictly increasing.
    pub t: Vec<f64>,
    /// Poses per frame.
    pub poses: Vec<Option<Pose>>,
    /// Frames without a pose and why.
    pub gaps: Vec<(usize, GapReason)>,
    /// Whether the samples are the frames of a recording (else the rows of a CSV file).
    pub recording: bool,
}

// ---------------------------------------------------------------------------------------------
// Recording folder

/// One line of `keypoints.jsonl`, as read and as written (by `mimic track`). Unknown fields are
/// ignored (room for future estimators); absent optional fields are not written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameLine {
    /// Time stamp (seconds).
    pub t: f64,
    /// The tracked hand; `None` writes `"hand": null` (a gap).
    pub hand: Option<Handedness>,
    /// 21 landmarks in the estimator's normalised hand frame (metres).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmarks: Option<Vec<[f64; 3]>>,
    /// 21 landmark pixels in the depth image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<Vec<[f64; 2]>>,
    /// 21 landmarks already in the camera frame (metres).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub landmarks_camera: Option<Vec<[f64; 3]>>,
}

/// One frame of a recording, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// 0-based frame index (order in `keypoints.jsonl`; names `depth/NNNNNN.png`).
    pub index: usize,
    /// 1-based line in `keypoints.jsonl`.
    pub line: usize,
    /// Time stamp (seconds).
    pub t: f64,
    /// The detected hand, if any.
    pub hand: Option<Handedness>,
    /// Landmarks in the estimator's normalised hand frame (metres).
    pub landmarks: Option<[DVec3; N_KEYPOINTS]>,
    /// Landmark pixels.
    pub image: Option<[DVec2; N_KEYPOINTS]>,
    /// Landmarks already in the camera frame (skips the depth step).
    pub landmarks_camera: Option<[DVec3; N_KEYPOINTS]>,
}

/// A table point in `table.json`: camera-frame metres, or a pixel back-projected through depth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TablePoint {
    /// `[x, y, z]` in the camera frame (metres).
    Camera([f64; 3]),
    /// `{"pixel": [u, v]}`; its depth is read from `depth_frame`'s image.
    Pixel {
        /// Pixel (u, v).
        pixel: [f64; 2],
    },
}

/// `table.json`: the three table points o (origin of the robot frame, at the demonstrator's edge),
/// c (table centre, +x) and p (another table point on the +y side).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableSpec {
    /// Format version (optional, default 1).
    #[serde(default = "one")]
    pub format_version: u32,
    /// Origin.
    pub o: TablePoint,
    /// Table centre.
    pub c: TablePoint,
    /// Third point.
    pub p: TablePoint,
    /// Frame whose depth image back-projects pixel points (default 0).
    #[serde(default)]
    pub depth_frame: usize,
}

fn one() -> u32 {
    1
}

/// `camera.json`: intrinsics plus an optional version (unknown fields ignored).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraFile {
    /// Format version (optional, default 1).
    #[serde(default = "one")]
    pub format_version: u32,
    /// The intrinsics.
    #[serde(flatten)]
    pub intrinsics: Intrinsics,
}

/// A parsed recording folder (keypoints, camera, table; depth images are read on demand).
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The folder.
    pub dir: PathBuf,
    /// Frames in order.
    pub frames: Vec<FrameRecord>,
    /// `camera.json`, when present (required unless every hand frame has `landmarks_camera`).
    pub camera: Option<Intrinsics>,
    /// `table.json`, when present (else the caller must supply one).
    pub table: Option<TableSpec>,
}

fn read_text(path: &Path) -> Result<String, LearnError> {
    std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, LearnError> {
    let text = read_text(path)?;
    serde_json::from_str(&text)
        .map_err(|e| LearnError::at_line(path, e.line(), format!("invalid JSON: {e}")))
}

/// Reads a `table.json`.
pub fn read_table(path: &Path) -> Result<TableSpec, LearnError> {
    let t: TableSpec = read_json(path)?;
    check_version(path, t.format_version)?;
    Ok(t)
}

fn check_version(path: &Path, v: u32) -> Result<(), LearnError> {
    if v == 0 || v > RECORDING_FORMAT_VERSION {
        return Err(LearnError::in_file(
            path,
            format!("format_version {v} not supported (this mimic reads 1..={RECORDING_FORMAT_VERSION}); upgrade mimic"),
        ));
    }
    Ok(())
}

fn finite_points<const D: usize>(
    path: &Path,
    line: usize,
    field: &str,
    pts: &[[f64; D]],
) -> Result<(), LearnError> {
    if pts.len() != N_KEYPOINTS {
        return Err(LearnError::at_line(
            path,
            line,
            format!(
                "\"{field}\" has {} points; expected {N_KEYPOINTS} (the 21-keypoint hand layout: wrist, 4 per finger)",
                pts.len()
            ),
        ));
    }
    for (k, p) in pts.iter().enumerate() {
        if let Some(v) = p.iter().find(|v| !v.is_finite()) {
            return Err(LearnError::at_line(
                path,
                line,
                format!("\"{field}\"[{k}] has a non-finite value {v}"),
            ));
        }
    }
    Ok(())
}

/// Reads and validates a recording folder's `keypoints.jsonl`, `camera.json` and `table.json`.
pub fn read_recording(dir: &Path) -> Result<Recording, LearnError> {
    if !dir.is_dir() {
        return Err(LearnError::in_file(dir, "not a folder; a recording is a folder with keypoints.jsonl, camera.json, table.json and depth/"));
    }
    let kp_path = dir.join("keypoints.jsonl");
    let text = read_text(&kp_path)?;
    let mut frames = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let f: FrameLine = serde_json::from_str(raw)
            .map_err(|e| LearnError::at_line(&kp_path, line, format!("invalid frame JSON: {e}")))?;
        if !f.t.is_finite() {
            return Err(LearnError::at_line(
                &kp_path,
                line,
                format!("\"t\" = {} is not finite", f.t),
            ));
        }
        if f.t <= last_t {
            return Err(LearnError::at_line(
                &kp_path,
                line,
                format!("\"t\" = {} does not increase (previous frame {last_t}); frames must be in time order", f.t),
            ));
        }
        last_t = f.t;
        let mut rec = FrameRecord {
            index: frames.len(),
            line,
            t: f.t,
            hand: f.hand,
            landmarks: None,
            image: None,
            landmarks_camera: None,
        };
        if f.hand.is_some() {
            if let Some(lc) = &f.landmarks_camera {
                finite_points(&kp_path, line, "landmarks_camera", lc)?;
                rec.landmarks_camera = crate::hand::keypoints_from_slice(lc);
            } else {
                let (Some(l), Some(im)) = (&f.landmarks, &f.image) else {
                    return Err(LearnError::at_line(
                        &kp_path,
                        line,
                        "a frame with a hand needs \"landmarks\" and \"image\" (or \"landmarks_camera\")",
                    ));
                };
                finite_points(&kp_path, line, "landmarks", l)?;
                finite_points(&kp_path, line, "image", im)?;
                rec.landmarks = crate::hand::keypoints_from_slice(l);
                let mut px = [DVec2::ZERO; N_KEYPOINTS];
                for (o, p) in px.iter_mut().zip(im) {
                    *o = DVec2::from_array(*p);
                }
                rec.image = Some(px);
            }
        }
        frames.push(rec);
    }
    if frames.is_empty() {
        return Err(LearnError::in_file(
            &kp_path,
            "no frames (the file is empty)",
        ));
    }
    let cam_path = dir.join("camera.json");
    let camera = if cam_path.exists() {
        let c: CameraFile = read_json(&cam_path)?;
        check_version(&cam_path, c.format_version)?;
        c.intrinsics
            .validate()
            .map_err(|m| LearnError::in_file(&cam_path, m))?;
        Some(c.intrinsics)
    } else {
        None
    };
    let table_path = dir.join("table.json");
    let table = if table_path.exists() {
        Some(read_table(&table_path)?)
    } else {
        None
    };
    Ok(Recording {
        dir: dir.to_path_buf(),
        frames,
        camera,
        table,
    })
}

/// Path of frame `index`'s depth image.
pub fn depth_path(dir: &Path, index: usize) -> PathBuf {
    dir.join("depth").join(format!("{index:06}.png"))
}

impl Recording {
    fn camera_or_err(&self) -> Result<&Intrinsics, LearnError> {
        self.camera.as_ref().ok_or_else(|| {
            LearnError::in_file(
                self.dir.join("camera.json"),
                "missing; needed to back-project keypoints through the depth images",
            )
        })
    }

    /// The table frame from `table` (or the recording's own `table.json`).
    pub fn table_frame(
        &self,
        table: Option<&TableSpec>,
        depth: &DepthOptions,
    ) -> Result<TableFrame, LearnError> {
        let spec = table.or(self.table.as_ref()).ok_or_else(|| {
            LearnError::in_file(
                self.dir.join("table.json"),
                "missing; give the three table points o, c, p (or pass --table FILE)",
            )
        })?;
        let mut img: Option<DepthImage> = None;
        let mut resolve = |pt: &TablePoint, name: &str| -> Result<DVec3, LearnError> {
            match pt {
                TablePoint::Camera(p) => Ok(DVec3::from_array(*p)),
                TablePoint::Pixel { pixel } => {
                    let cam = self.camera_or_err()?;
                    let path = depth_path(&self.dir, spec.depth_frame);
                    if img.is_none() {
                        img = Some(DepthImage::read_png(&path)?);
                    }
                    let px = DVec2::from_array(*pixel);
                    let reading = img.as_ref().map_or(Reading::Missing, |i| {
                        i.reading_around(px, depth.window_radius)
                    });
                    match reading {
                        Reading::Depth(d) => Ok(cam.back_project(px, d * cam.depth_scale)),
                        Reading::Saturated => Err(LearnError::in_file(
                            &path,
                            format!(
                                "table point {name}: the depth around pixel {pixel:?} is saturated (the \
                                 PNG's largest value); store depth as 16-bit PNGs"
                            ),
                        )),
                        Reading::Missing => Err(LearnError::in_file(
                            &path,
                            format!("table point {name}: no depth reading around pixel {pixel:?}"),
                        )),
                    }
                }
            }
        };
        let o = resolve(&spec.o, "o")?;
        let c = resolve(&spec.c, "c")?;
        let p = resolve(&spec.p, "p")?;
        // Where the points came from, for messages: the recording's table.json, or the recording
        // they were given for (--table).
        let source = if table.is_some() {
            self.dir.clone()
        } else {
            self.dir.join("table.json")
        };
        let frame = TableFrame::from_points(o, c, p).map_err(|error| LearnError::Table {
            path: source.clone(),
            error,
        })?;
        // The camera looks at the table from above it: below, the normal o, c, p define points
        // down (p on the wrong side of the line o→c) and every pose would come out mirrored.
        let camera_height = frame.point(DVec3::ZERO).z;
        if camera_height < -MIN_CAMERA_HEIGHT_M {
            return Err(LearnError::in_file(
                &source,
                format!(
                    "the camera comes out {:.2} m below the table plane of o, c, p: the table's \
                     normal points down. Check that p lies on the +y side, to the left of the line \
                     from o to c seen from above (o at the demonstrator's edge, c the table centre)",
                    -camera_height
                ),
            ));
        }
        Ok(frame)
    }

    /// Per-frame TCP poses in the camera frame (depth images decoded in parallel); `Err` for a
    /// broken recording (missing/corrupt depth file), `Ok` with gaps for frames without a pose.
    pub fn camera_poses(
        &self,
        depth: &DepthOptions,
    ) -> Result<Vec<Result<Pose, GapReason>>, LearnError> {
        depth.validate().map_err(|e| e.within("depth"))?;
        let needs_depth = self
            .frames
            .iter()
            .any(|f| f.hand.is_some() && f.landmarks_camera.is_none());
        let cam = if needs_depth {
            Some(*self.camera_or_err()?)
        } else {
            None
        };
        self.frames
            .par_iter()
            .map(|f| -> Result<Result<Pose, GapReason>, LearnError> {
                let Some(hand) = f.hand else {
                    return Ok(Err(GapReason::NoHand));
                };
                let joints = if let Some(lc) = f.landmarks_camera {
                    lc
                } else {
                    let (Some(l), Some(im), Some(cam)) = (f.landmarks, f.image, cam.as_ref())
                    else {
                        return Ok(Err(GapReason::NoHand));
                    };
                    let path = depth_path(&self.dir, f.index);
                    let bytes = std::fs::read(&path).map_err(|e| {
                        LearnError::at_frame(
                            &path,
                            f.index,
                            format!("depth image for this frame cannot be read: {e}"),
                        )
                    })?;
                    // Only the rows the reference keypoints' windows read are kept.
                    let rows = window_rows(
                        depth.reference_keypoints.iter().map(|&k| im[k]),
                        depth.window_radius,
                    );
                    let img = DepthImage::decode_png_rows(&bytes, &path, rows)?;
                    if img.width != cam.width || img.height != cam.height {
                        return Err(LearnError::at_frame(
                            &path,
                            f.index,
                            format!(
                                "depth image is {}x{}, camera.json says {}x{}",
                                img.width, img.height, cam.width, cam.height
                            ),
                        ));
                    }
                    let off = match hand_offset(&l, &im, &img, cam, depth) {
                        Ok(off) => off,
                        Err(Reading::Saturated) => return Ok(Err(GapReason::SaturatedDepth)),
                        Err(_) => return Ok(Err(GapReason::NoDepth)),
                    };
                    l.map(|p| p + off)
                };
                Ok(tcp_pose(&joints, hand).map_err(GapReason::Degenerate))
            })
            .collect()
    }

    /// The recording as a [`RawDemo`] in the table frame.
    pub fn to_raw_demo(
        &self,
        table: Option<&TableSpec>,
        depth: &DepthOptions,
    ) -> Result<RawDemo, LearnError> {
        let frame = self.table_frame(table, depth)?;
        let poses = self.camera_poses(depth)?;
        if !self.frames.iter().any(|f| f.hand.is_some()) {
            return Err(LearnError::in_file(
                self.dir.join("keypoints.jsonl"),
                format!(
                    "no frame shows a hand ({} frames, all \"hand\": null); nothing to learn from",
                    self.frames.len()
                ),
            ));
        }
        let mut gaps = Vec::new();
        let poses = poses
            .into_iter()
            .enumerate()
            .map(|(i, r)| match r {
                Ok(p) => Some(Pose {
                    position: frame.point(p.position),
                    rotation: frame.rotation(p.rotation),
                }),
                Err(g) => {
                    gaps.push((i, g));
                    None
                }
            })
            .collect();
        Ok(RawDemo {
            source: self.dir.display().to_string(),
            path: self.dir.clone(),
            t: self.frames.iter().map(|f| f.t).collect(),
            poses,
            gaps,
            recording: true,
        })
    }
}

// ---------------------------------------------------------------------------------------------
// CSV readers

/// A CSV file's columns and rows; the fields borrow the file's text.
struct Csv<'a> {
    cols: HashMap<String, usize>,
    rows: Vec<(usize, Vec<&'a str>)>,
}

fn read_csv<'a>(path: &Path, text: &'a str, required: &[&str]) -> Result<Csv<'a>, LearnError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let Some((hline, header)) = lines.next() else {
        return Err(LearnError::in_file(
            path,
            format!("empty file; expected a header line {}", required.join(",")),
        ));
    };
    let cols: HashMap<String, usize> = header
        .split(',')
        .enumerate()
        .map(|(i, c)| (c.trim().to_ascii_lowercase(), i))
        .collect();
    for r in required {
        if !cols.contains_key(*r) {
            return Err(LearnError::at_line(
                path,
                hline + 1,
                format!(
                    "header lacks column \"{r}\"; expected columns {}",
                    required.join(",")
                ),
            ));
        }
    }
    let ncols = header.split(',').count();
    let mut rows = Vec::new();
    for (i, l) in lines {
        let fields: Vec<&str> = l.split(',').map(str::trim).collect();
        if fields.len() != ncols {
            return Err(LearnError::at_line(
                path,
                i + 1,
                format!("{} fields, the header has {ncols}", fields.len()),
            ));
        }
        rows.push((i + 1, fields));
    }
    if rows.is_empty() {
        return Err(LearnError::in_file(path, "no data rows after the header"));
    }
    Ok(Csv { cols, rows })
}

impl Csv<'_> {
    fn num(&self, path: &Path, line: usize, fields: &[&str], col: &str) -> Result<f64, LearnError> {
        let s = fields[self.cols[col]];
        let v: f64 = s.parse().map_err(|_| {
            LearnError::at_line(
                path,
                line,
                format!("column \"{col}\": \"{s}\" is not a number"),
            )
        })?;
        if !v.is_finite() {
            return Err(LearnError::at_line(
                path,
                line,
                format!("column \"{col}\": {s} is not finite"),
            ));
        }
        Ok(v)
    }

    /// Rows grouped by the `demo` column (first-appearance order), or one group.
    fn groups(&self) -> Vec<(String, Vec<usize>)> {
        let mut out: Vec<(String, Vec<usize>)> = Vec::new();
        let col = self.cols.get("demo").copied();
        for (r, (_, f)) in self.rows.iter().enumerate() {
            let key = col.map_or("", |c| f[c]);
            match out.iter_mut().find(|(k, _)| k == key) {
                Some((_, v)) => v.push(r),
                None => out.push((key.to_string(), vec![r])),
            }
        }
        out
    }
}

fn demo_from_rows(
    path: &Path,
    key: &str,
    mut rows: Vec<(usize, f64, Pose)>,
) -> Result<RawDemo, LearnError> {
    for w in rows.windows(2) {
        if w[1].1 <= w[0].1 {
            return Err(LearnError::at_line(
                path,
                w[1].0,
                format!(
                    "t = {} does not increase (previous row {}); sort by time and drop duplicates",
                    w[1].1, w[0].1
                ),
            ));
        }
    }
    if rows.len() < 2 {
        return Err(LearnError::in_file(
            path,
            format!(
                "demo {key:?}: only {} row(s); a demonstration needs ≥ 2",
                rows.len()
            ),
        ));
    }
    let source = if key.is_empty() {
        path.display().to_string()
    } else {
        format!("{}#{key}", path.display())
    };
    let t = rows.iter().map(|r| r.1).collect();
    let poses = rows.drain(..).map(|r| Some(r.2)).collect();
    Ok(RawDemo {
        source,
        path: path.to_path_buf(),
        t,
        poses,
        gaps: Vec::new(),
        recording: false,
    })
}

/// Reads a pose CSV (`t,x,y,z,qw,qx,qy,qz`, metres and unit quaternions in the robot frame; an
/// optional `demo` column holds several demonstrations in one file).
pub fn read_pose_csv(path: &Path) -> Result<Vec<RawDemo>, LearnError> {
    let cols = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"];
    let text = read_text(path)?;
    let csv = read_csv(path, &text, &cols)?;
    let mut demos = Vec::new();
    for (key, idx) in csv.groups() {
        let mut rows = Vec::with_capacity(idx.len());
        for r in idx {
            let (line, f) = &csv.rows[r];
            let mut v = [0.0; 8];
            for (o, c) in v.iter_mut().zip(cols) {
                *o = csv.num(path, *line, f, c)?;
            }
            let rotation = unit_rotation(DQuat::from_xyzw(v[5], v[6], v[7], v[4]))
                .map_err(|m| LearnError::at_line(path, *line, m))?;
            rows.push((
                *line,
                v[0],
                Pose {
                    position: DVec3::new(v[1], v[2], v[3]),
                    rotation,
                },
            ));
        }
        demos.push(demo_from_rows(path, &key, rows)?);
    }
    Ok(demos)
}

/// The rotation of a stored quaternion: one that is a unit quaternion up to rounding (norm in
/// 0.5–1.5), normalised; anything else is refused, as a sign of a wrong column order or unit.
fn unit_rotation(q: DQuat) -> Result<DQuat, String> {
    let n = q.length();
    if !(0.5..=1.5).contains(&n) {
        return Err(format!(
            "quaternion (qw,qx,qy,qz) has norm {n:.3}; expected a unit quaternion"
        ));
    }
    Ok(q / n)
}

/// Reads the TCP poses of one topic of an MCAP file as one demonstration (robot frame, metres):
/// mimic's own `foxglove.PoseInFrame` channels (`mimic record -o run.mcap`; by default its
/// actual TCP, `/tcp/actual`) or a ROS 2 bag's `geometry_msgs/msg/PoseStamped` topic (CDR).
/// Without `topic` the file's only pose topic is read. Time stamps are the messages' own, in
/// seconds from the first; they must increase.
pub fn read_pose_mcap(path: &Path, topic: Option<&str>) -> Result<Vec<RawDemo>, LearnError> {
    let bytes = std::fs::read(path).map_err(|error| LearnError::Io {
        path: path.to_path_buf(),
        error,
    })?;
    let read = mimic_mcap::poses::read_poses(&bytes, topic)
        .map_err(|e| LearnError::in_file(path, e.to_string()))?;
    let at = |index: usize, message: String| {
        LearnError::in_file(
            path,
            format!("topic {:?}, message {index}: {message}", read.topic),
        )
    };
    let t0 = read.poses[0].stamp_ns;
    let (mut t, mut poses) = (Vec::new(), Vec::new());
    for (k, p) in read.poses.iter().enumerate() {
        if k > 0 && p.stamp_ns <= read.poses[k - 1].stamp_ns {
            return Err(at(
                k,
                format!(
                    "time stamp {} ns does not increase (previous message {} ns)",
                    p.stamp_ns,
                    read.poses[k - 1].stamp_ns
                ),
            ));
        }
        if p.position
            .iter()
            .chain(&p.orientation_xyzw)
            .any(|v| !v.is_finite())
        {
            return Err(at(k, "the pose is not finite".into()));
        }
        let [x, y, z, w] = p.orientation_xyzw;
        let rotation = unit_rotation(DQuat::from_xyzw(x, y, z, w)).map_err(|m| at(k, m))?;
        t.push((p.stamp_ns - t0) as f64 / mimic_mcap::NANOS_PER_SECOND as f64);
        poses.push(Some(Pose {
            position: DVec3::from_array(p.position),
            rotation,
        }));
    }
    if poses.len() < 2 {
        return Err(LearnError::in_file(
            path,
            format!(
                "topic {:?}: only {} pose(s); a demonstration needs ≥ 2",
                read.topic,
                poses.len()
            ),
        ));
    }
    Ok(vec![RawDemo {
        source: format!("{}#{}", path.display(), read.topic),
        path: path.to_path_buf(),
        t,
        poses,
        gaps: Vec::new(),
        recording: false,
    }])
}

/// The tool pointing straight down: a rotation of π about x (tool z = −world z, fingers closing
/// along world y), the arm's home orientation in both scenes. The one definition; the client and
/// the tests convert it.
pub const TOOL_DOWN: DQuat = DQuat::from_xyzw(1.0, 0.0, 0.0, 0.0);

/// Reads a LASA handwriting CSV (`demo,t,x_mm,y_mm`): millimetres → metres, z = 0, tool down.
pub fn read_lasa_csv(path: &Path) -> Result<Vec<RawDemo>, LearnError> {
    let text = read_text(path)?;
    let csv = read_csv(path, &text, &["demo", "t", "x_mm", "y_mm"])?;
    let mut demos = Vec::new();
    for (key, idx) in csv.groups() {
        let mut rows = Vec::with_capacity(idx.len());
        for r in idx {
            let (line, f) = &csv.rows[r];
            let t = csv.num(path, *line, f, "t")?;
            let x = csv.num(path, *line, f, "x_mm")? * 1e-3;
            let y = csv.num(path, *line, f, "y_mm")? * 1e-3;
            rows.push((
                *line,
                t,
                Pose {
                    position: DVec3::new(x, y, 0.0),
                    rotation: TOOL_DOWN,
                },
            ));
        }
        demos.push(demo_from_rows(path, &key, rows)?);
    }
    Ok(demos)
}
