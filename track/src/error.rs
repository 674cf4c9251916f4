//! The one error type of the crate: every variant names the file (and frame) it is about.

use std::path::PathBuf;

/// What went wrong, naming the file and, for video input, the frame.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// A model file is missing or cannot be loaded.
    #[error("{path}: {reason}; provision the models with `./x models` (or `bash track/provision_models.sh`)")]
    Model {
        /// The model file.
        path: PathBuf,
        /// Why it could not be used.
        reason: String,
    },
    /// Running a model failed.
    #[error("{model}: inference failed: {reason}")]
    Inference {
        /// Which model.
        model: &'static str,
        /// The runtime's message.
        reason: String,
    },
    /// An image cannot be read or decoded.
    #[error("{path}: frame {frame}: {reason}")]
    Frame {
        /// The image file.
        path: PathBuf,
        /// 0-based frame index.
        frame: usize,
        /// Why.
        reason: String,
    },
    /// A file (not a frame) is missing or malformed.
    #[error("{path}: {reason}")]
    File {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}
