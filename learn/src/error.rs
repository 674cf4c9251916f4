//! Typed errors of the demonstration pipeline. Every variant says where (file, line or frame)
//! and, where it helps, what to do. Each message is complete in itself: no variant also hands
//! out its cause as `source()`, so an error chain printed in full says everything once.

use std::path::PathBuf;

/// Everything that can go wrong turning demonstrations into task-space trajectories.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A file could not be read or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error (part of the message).
        error: std::io::Error,
    },
    /// A text file has a bad line.
    #[error("{}:{line}: {message}", path.display())]
    AtLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong and what to do.
        message: String,
    },
    /// A recording has a bad frame.
    #[error("{}: frame {frame}: {message}", path.display())]
    AtFrame {
        /// The recording folder (or the file inside it).
        path: PathBuf,
        /// 0-based frame index.
        frame: usize,
        /// What is wrong and what to do.
        message: String,
    },
    /// A file is wrong as a whole (empty, missing field, inconsistent).
    #[error("{}: {message}", path.display())]
    InFile {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong and what to do.
        message: String,
    },
    /// The three table points do not define a plane.
    #[error("{}: table points: {error}", path.display())]
    Table {
        /// Where the points came from (`table.json`, or the recording they were given for).
        path: PathBuf,
        /// Why they give no table frame (part of the message).
        error: crate::frame::FrameError,
    },
    /// An option is out of range.
    #[error("option {0}")]
    Option(InvalidOption),
    /// The demonstrations as a set are unusable (too few, inconsistent).
    #[error("{0}")]
    Demos(String),
    /// The ProMP engine rejected the demonstrations or options.
    #[error("ProMP: {0}")]
    Promp(#[from] mimic_promp::PrompError),
}

/// An option outside its valid range: which one, and why. The single statement of each option's
/// rule ([`crate::pipeline::LearnConfig::validate`] and the `validate` of its parts); the CLI maps
/// `field` to its flag.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct InvalidOption {
    /// The option's field, as a path into [`crate::pipeline::LearnConfig`] (e.g. `prepare.samples`,
    /// `prepare.place.z_clearance`, `fit.n_basis`).
    pub field: String,
    /// What is wrong with the value.
    pub reason: String,
}

impl InvalidOption {
    /// `field` is wrong because of `reason`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        InvalidOption {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The same problem, one level further out: `prefix.field`.
    pub fn within(self, prefix: &str) -> Self {
        InvalidOption {
            field: format!("{prefix}.{}", self.field),
            reason: self.reason,
        }
    }
}

impl From<InvalidOption> for LearnError {
    fn from(e: InvalidOption) -> Self {
        LearnError::Option(e)
    }
}

impl LearnError {
    /// An I/O error for `path`.
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        LearnError::Io {
            path: path.into(),
            error,
        }
    }
    /// A bad line in `path`.
    pub fn at_line(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        LearnError::AtLine {
            path: path.into(),
            line,
            message: message.into(),
        }
    }
    /// A bad frame in the recording at `path`.
    pub fn at_frame(path: impl Into<PathBuf>, frame: usize, message: impl Into<String>) -> Self {
        LearnError::AtFrame {
            path: path.into(),
            frame,
            message: message.into(),
        }
    }
    /// A file that is wrong as a whole.
    pub fn in_file(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        LearnError::InFile {
            path: path.into(),
            message: message.into(),
        }
    }
}
