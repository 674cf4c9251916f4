//! An RGB-D frame folder: colour frames (PNG/JPEG), 16-bit depth PNGs and `rgbd.json`
//! ([`super::rig_file`]) with both intrinsics and the colour→depth extrinsic.
//!
//! ```text
//! take_01/
//!   rgbd.json         the rig and fps
//!   colour/*.png|jpg  frames in file-name order
//!   depth/*.png       the same number of depth frames, paired by file-name order
//! ```

use std::path::{Path, PathBuf};

use mimic_learn::camera::DepthImage;

use super::rig_file::{check_counts, file_err, list, read_depth_png, read_rig, RIG_FILE};
use super::{Frame, FrameSource, Frames};
use crate::image::{read_rgb, RgbImage};
use crate::register::Rig;
use crate::TrackError;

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

impl FrameFolder {
    /// Opens `dir`: reads and checks `rgbd.json`, lists and pairs the frames.
    pub fn open(dir: &Path) -> Result<FrameFolder, TrackError> {
        let (rig, fps) = read_rig(dir)?;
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
        check_counts(dir, colour_files.len(), depth_files.len())?;
        Ok(FrameFolder {
            dir: dir.to_path_buf(),
            rig,
            fps,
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
        let cpath = &self.colour[i];
        let frame_err = |reason: String| TrackError::Frame {
            path: cpath.to_path_buf(),
            frame: i,
            reason,
        };
        let colour = read_rgb(cpath).map_err(frame_err)?;
        let (cw, ch) = (
            self.rig.colour.width as usize,
            self.rig.colour.height as usize,
        );
        if (colour.width, colour.height) != (cw, ch) {
            return Err(frame_err(format!(
                "is {}x{}, {RIG_FILE} says {cw}x{ch}",
                colour.width, colour.height
            )));
        }
        let depth = read_depth_png(&self.depth[i], i, &self.rig)?;
        Ok((colour, depth))
    }
}

impl FrameSource for FrameFolder {
    fn path(&self) -> &Path {
        &self.dir
    }

    fn rig(&self) -> Rig {
        self.rig
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn len(&self) -> usize {
        self.colour.len()
    }

    fn frames(&self) -> Frames<'_> {
        Box::new((0..self.len()).map(|i| {
            let (colour, depth) = self.read(i)?;
            Ok(Frame {
                colour,
                depth,
                depth_png: Some(self.depth[i].clone()),
                t: i as f64 / self.fps,
            })
        }))
    }
}
