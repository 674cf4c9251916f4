//! RGB-D video inputs: every kind yields the same [`Frame`]s through [`FrameSource`], so
//! [`crate::recording`] writes a recording from any of them.
//!
//! [`open`] picks the kind by what the path is:
//!
//! | path | kind |
//! | --- | --- |
//! | a file ending in `.bag` | a ROS1 bag v2, Intel RealSense layout or chosen topics ([`bag`]) |
//! | a folder with `colour.mp4` | an MP4 colour video, `depth/*.png` and `rgbd.json` ([`mp4`]) |
//! | a folder with `colour/` | colour and depth image files and `rgbd.json` ([`folder`]) |

pub mod bag;
pub mod folder;
pub mod mp4;
pub mod rig_file;
mod ros1_msg;

use std::path::{Path, PathBuf};

use mimic_learn::camera::DepthImage;

pub use bag::{BagTopics, RosBagInput};
pub use folder::FrameFolder;
pub use mp4::{Ffmpeg, Mp4Take};
pub use rig_file::RIG_FILE;

use crate::image::RgbImage;
use crate::register::Rig;
use crate::TrackError;

/// One decoded RGB-D frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The colour image (its size is the rig's colour size).
    pub colour: RgbImage,
    /// The depth image (its size is the rig's depth size).
    pub depth: DepthImage,
    /// The depth PNG the frame came from, copied as it is into the recording; `None` when the
    /// depth is encoded anew.
    pub depth_png: Option<PathBuf>,
    /// Seconds since the first frame.
    pub t: f64,
}

/// The frames of a source in order; the first error ends them.
pub type Frames<'a> = Box<dyn Iterator<Item = Result<Frame, TrackError>> + Send + 'a>;

/// An opened RGB-D video: its rig, its frame count, and its frames read in order.
pub trait FrameSource: Sync {
    /// The file or folder it reads (named in errors and in `recording.json`).
    fn path(&self) -> &Path;
    /// Cameras and extrinsic.
    fn rig(&self) -> Rig;
    /// Nominal frame rate.
    fn fps(&self) -> f64;
    /// Number of frames [`FrameSource::frames`] yields.
    fn len(&self) -> usize;
    /// Whether there are no frames (never, once opened).
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Decodes the frames in order; errors name the file and frame.
    fn frames(&self) -> Frames<'_>;
    /// What the source left out while opening (e.g. frames without a partner), one line each.
    fn dropped(&self) -> Vec<String> {
        Vec::new()
    }
}

/// Opens `path` as the input kind its form names (see the module docs); `topics` applies to
/// bags only.
pub fn open(path: &Path, topics: &BagTopics) -> Result<Box<dyn FrameSource>, TrackError> {
    let is_bag = path
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("bag"));
    if path.is_file() && is_bag {
        return Ok(Box::new(RosBagInput::open(path, topics)?));
    }
    if path.is_dir() {
        if path.join(mp4::COLOUR_VIDEO).is_file() {
            return Ok(Box::new(Mp4Take::open(path, &Ffmpeg::default())?));
        }
        if path.join("colour").is_dir() {
            return Ok(Box::new(FrameFolder::open(path)?));
        }
    }
    Err(TrackError::File {
        path: path.to_path_buf(),
        reason: format!(
            "is not an input: expected a .bag file, or a folder with {} or colour/ (and depth/, {RIG_FILE})",
            mp4::COLOUR_VIDEO
        ),
    })
}
