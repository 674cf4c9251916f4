//! An RGB-D frame folder: colour frames (PNG/JPEG), 16-bit depth PNGs and `rgbd.json` with both
//! intrinsics and the colour→depth extrinsic.
//!
//! ```text
//! take_01/
//!   rgbd.json        {"format_version": 1, "fps": 30,
//!                     "colour": {"fx", "fy", "cx", "cy", "width", "height"},
//!                     "depth":  {"fx", "fy", "cx", "cy", "width", "height", "depth_scale"},
//!                     "colour_to_depth": {"rotation": [[..],[..],[..]], "translation": [x, y, z]}}
//!   colour/*.png|jpg  frames in file-name order
//!   depth/*.png       the same number of depth frames, paired by file-name order
//! ```

use std::path::{Path, PathBuf};

use glam::{DAffine3, DMat3, DVec3};
use mimic_learn::camera::{DepthImage, Intrinsics};
use serde::Deserialize;

use crate::image::{read_rgb, RgbImage};
use crate::register::Rig;
use crate::TrackError;

/// Name of the rig file in a frame folder.
pub const RIG_FILE: &str = "rgbd.json";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ColourCamera {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    width: u32,
    height: u32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Extrinsic {
    rotation: [[f64; 3]; 3],
    translation: [f64; 3],
}

#[derive(Debug, Deserialize)]
struct RigFile {
    #[serde(default = "one")]
    format_version: u32,
    fps: f64,
    colour: ColourCamera,
    depth: Intrinsics,
    colour_to_depth: Extrinsic,
}

fn one() -> u32 {
    1
}

/// An opened frame folder: the rig and the paired frame files.
#[derive(Debug, Clone)]
pub struct FrameFolder {
    /// The folder.
    pub dir: PathBuf,
    /// Cameras and extrinsic.
    pub rig: Rig,
    /// Frame rate (frame i is at t = i / fps).
    pub fps: f64,
    /// Colour frames in order.
    pub colour: Vec<PathBuf>,
    /// Depth frames in order.
    pub depth: Vec<PathBuf>,
}

fn file_err(path: &Path, reason: impl Into<String>) -> TrackError {
    TrackError::File {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn list(dir: &Path, extensions: &[&str]) -> Result<Vec<PathBuf>, TrackError> {
    let entries =
        std::fs::read_dir(dir).map_err(|e| file_err(dir, format!("cannot be listed: {e}")))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry
            .map_err(|e| file_err(dir, format!("cannot be listed: {e}")))?
            .path();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if ext.is_some_and(|e| extensions.contains(&e.as_str())) {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

impl FrameFolder {
    /// Opens `dir`: reads and checks `rgbd.json`, lists and pairs the frames.
    pub fn open(dir: &Path) -> Result<FrameFolder, TrackError> {
        let rig_path = dir.join(RIG_FILE);
        let text = std::fs::read_to_string(&rig_path)
            .map_err(|e| file_err(&rig_path, format!("cannot be read: {e}")))?;
        let rf: RigFile = serde_json::from_str(&text)
            .map_err(|e| file_err(&rig_path, format!("invalid: {e}")))?;
        if rf.format_version != 1 {
            return Err(file_err(
                &rig_path,
                format!("format_version {} not supported (1)", rf.format_version),
            ));
        }
        if !(rf.fps.is_finite() && rf.fps > 0.0) {
            return Err(file_err(
                &rig_path,
                format!("fps = {}: must be a positive number", rf.fps),
            ));
        }
        let c = &rf.colour;
        let colour = Intrinsics {
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            width: c.width,
            height: c.height,
            depth_scale: 1.0,
        };
        colour
            .validate()
            .map_err(|e| file_err(&rig_path, format!("colour: {e}")))?;
        rf.depth
            .validate()
            .map_err(|e| file_err(&rig_path, format!("depth: {e}")))?;
        let r = DMat3::from_cols_array_2d(&rf.colour_to_depth.rotation).transpose();
        let orthonormal = (r * r.transpose() - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .all(|v| v.abs() < 1e-6);
        if !orthonormal || (r.determinant() - 1.0).abs() > 1e-6 {
            return Err(file_err(
                &rig_path,
                "colour_to_depth.rotation is not a rotation matrix (rows, orthonormal, det 1)",
            ));
        }
        let t = DVec3::from_array(rf.colour_to_depth.translation);
        if !t.is_finite() {
            return Err(file_err(
                &rig_path,
                "colour_to_depth.translation must be finite",
            ));
        }
        let rig = Rig {
            colour,
            depth: rf.depth,
            colour_to_depth: DAffine3::from_mat3_translation(r, t),
        };
        let colour_dir = dir.join("colour");
        let depth_dir = dir.join("depth");
        let colour_files = list(&colour_dir, &["png", "jpg", "jpeg"])?;
        let depth_files = list(&depth_dir, &["png"])?;
        if colour_files.is_empty() {
            return Err(file_err(
                &colour_dir,
                "no colour frames (PNG or JPEG): the video is empty",
            ));
        }
        if colour_files.len() != depth_files.len() {
            let first = colour_files.len().min(depth_files.len());
            return Err(file_err(
                dir,
                format!(
                    "{} colour frames but {} depth frames: frame {first} has no {} frame",
                    colour_files.len(),
                    depth_files.len(),
                    if colour_files.len() > depth_files.len() {
                        "depth"
                    } else {
                        "colour"
                    }
                ),
            ));
        }
        Ok(FrameFolder {
            dir: dir.to_path_buf(),
            rig,
            fps: rf.fps,
            colour: colour_files,
            depth: depth_files,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.colour.len()
    }

    /// Whether there are no frames (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.colour.is_empty()
    }

    /// Decodes frame `i`, checking both images against the rig's sizes.
    pub fn read(&self, i: usize) -> Result<(RgbImage, DepthImage), TrackError> {
        let frame_err = |path: &Path, reason: String| TrackError::Frame {
            path: path.to_path_buf(),
            frame: i,
            reason,
        };
        let cpath = &self.colour[i];
        let colour = read_rgb(cpath).map_err(|e| frame_err(cpath, e))?;
        let (cw, ch) = (
            self.rig.colour.width as usize,
            self.rig.colour.height as usize,
        );
        if (colour.width, colour.height) != (cw, ch) {
            return Err(frame_err(
                cpath,
                format!(
                    "is {}x{}, {RIG_FILE} says {cw}x{ch}",
                    colour.width, colour.height
                ),
            ));
        }
        let dpath = &self.depth[i];
        let bytes =
            std::fs::read(dpath).map_err(|e| frame_err(dpath, format!("cannot be read: {e}")))?;
        let depth =
            DepthImage::decode_png(&bytes, dpath).map_err(|e| frame_err(dpath, e.to_string()))?;
        let (dw, dh) = (self.rig.depth.width, self.rig.depth.height);
        if (depth.width, depth.height) != (dw, dh) {
            return Err(frame_err(
                dpath,
                format!(
                    "is {}x{}, {RIG_FILE} says {dw}x{dh}",
                    depth.width, depth.height
                ),
            ));
        }
        Ok((colour, depth))
    }
}
