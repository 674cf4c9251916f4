//! `rgbd.json`: both intrinsics, the colour→depth extrinsic and the frame rate of a take whose
//! frames are files (a frame folder, or an MP4 beside a depth folder).
//!
//! ```text
//! {"format_version": 1, "fps": 30,
//!  "colour": {"fx", "fy", "cx", "cy", "width", "height"},
//!  "depth":  {"fx", "fy", "cx", "cy", "width", "height", "depth_scale"},
//!  "colour_to_depth": {"rotation": [[..],[..],[..]], "translation": [x, y, z]}}
//! ```

use std::path::{Path, PathBuf};

use glam::{DAffine3, DMat3, DVec3};
use mimic_learn::camera::Intrinsics;
use serde::Deserialize;

use crate::register::Rig;
use crate::TrackError;

/// Name of the rig file in a take's folder.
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

pub(crate) fn file_err(path: &Path, reason: impl Into<String>) -> TrackError {
    TrackError::File {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Reads and checks `dir/rgbd.json`: the rig and the frame rate.
pub fn read_rig(dir: &Path) -> Result<(Rig, f64), TrackError> {
    let rig_path = dir.join(RIG_FILE);
    let text = std::fs::read_to_string(&rig_path)
        .map_err(|e| file_err(&rig_path, format!("cannot be read: {e}")))?;
    let rf: RigFile =
        serde_json::from_str(&text).map_err(|e| file_err(&rig_path, format!("invalid: {e}")))?;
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
    let r = DMat3::from_cols_array_2d(&rf.colour_to_depth.rotation).transpose();
    let t = DVec3::from_array(rf.colour_to_depth.translation);
    let rig = checked_rig(colour, rf.depth, DAffine3::from_mat3_translation(r, t))
        .map_err(|reason| file_err(&rig_path, reason))?;
    Ok((rig, rf.fps))
}

/// Checks both intrinsics and that the extrinsic is a rigid motion; the reason names the field.
pub fn checked_rig(
    colour: Intrinsics,
    depth: Intrinsics,
    colour_to_depth: DAffine3,
) -> Result<Rig, String> {
    colour.validate().map_err(|e| format!("colour: {e}"))?;
    depth.validate().map_err(|e| format!("depth: {e}"))?;
    let r = colour_to_depth.matrix3;
    let orthonormal = (r * r.transpose() - DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .all(|v| v.abs() < 1e-6);
    if !orthonormal || (r.determinant() - 1.0).abs() > 1e-6 {
        return Err(
            "colour_to_depth.rotation is not a rotation matrix (rows, orthonormal, det 1)".into(),
        );
    }
    if !colour_to_depth.translation.is_finite() {
        return Err("colour_to_depth.translation must be finite".into());
    }
    Ok(Rig {
        colour,
        depth,
        colour_to_depth,
    })
}

/// Lists the files in `dir` with one of `extensions` (lower case), in file-name order.
pub fn list(dir: &Path, extensions: &[&str]) -> Result<Vec<PathBuf>, TrackError> {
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

/// The error when a take's colour and depth frame counts differ, naming the first frame that
/// has no partner.
pub fn check_counts(dir: &Path, colour: usize, depth: usize) -> Result<(), TrackError> {
    if colour == depth {
        return Ok(());
    }
    let first = colour.min(depth);
    Err(file_err(
        dir,
        format!(
            "{colour} colour frames but {depth} depth frames: frame {first} has no {} frame",
            if colour > depth { "depth" } else { "colour" }
        ),
    ))
}

/// Reads depth frame `i` from a 16-bit PNG and checks its size against the rig.
pub fn read_depth_png(
    path: &Path,
    i: usize,
    rig: &Rig,
) -> Result<mimic_learn::camera::DepthImage, TrackError> {
    let frame_err = |reason: String| TrackError::Frame {
        path: path.to_path_buf(),
        frame: i,
        reason,
    };
    let bytes = std::fs::read(path).map_err(|e| frame_err(format!("cannot be read: {e}")))?;
    let depth = mimic_learn::camera::DepthImage::decode_png(&bytes, path)
        .map_err(|e| frame_err(e.to_string()))?;
    let (dw, dh) = (rig.depth.width, rig.depth.height);
    if (depth.width, depth.height) != (dw, dh) {
        return Err(frame_err(format!(
            "is {}x{}, {RIG_FILE} says {dw}x{dh}",
            depth.width, depth.height
        )));
    }
    Ok(depth)
}
