//! Typed errors of the demonstration pipeline. Every variant says where (file, line or frame)
//! and, where it helps, what to do.

use std::path::PathBuf;

/// Everything that can go wrong turning demonstrations into task-space trajectories.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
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
    #[error("table points: {0}")]
    Table(#[from] crate::frame::FrameError),
    /// An option is out of range.
    #[error("option {name}: {message}")]
    Option {
        /// The option's name (as the CLI spells it).
        name: &'static str,
        /// What is wrong and what to do.
        message: String,
    },
    /// The demonstrations as a set are unusable (too few, inconsistent).
    #[error("{0}")]
    Demos(String),
    /// The ProMP engine rejected the demonstrations or options.
    #[error("ProMP: {0}")]
    Promp(#[from] mimic_promp::PrompError),
}

impl LearnError {
    /// An I/O error for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        LearnError::Io {
            path: path.into(),
            source,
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
