//! Demonstrations → task-space TCP trajectories in the robot frame.
//!
//! The stages follow the paper's pipeline (METHOD.md §2–§4):
//! [`hand`] (21 keypoints → 6-DOF TCP pose), [`camera`] (pinhole back-projection, depth lookup,
//! normalised-hand-frame offset), [`frame`] (table frame from three points), [`clean`] (gap
//! bridging, smoothing, idle trimming), [`workspace`] (scaling and placement into the robot
//! workspace), [`progress`] (alignment by progress along the path, the default for recordings),
//! [`align`] (time normalisation, DTW), [`io`] (recording, pose CSV and LASA readers), [`pipeline`] (the
//! entry point that turns inputs into `mimic_promp::Demo`s and a skill file) and [`shape`]
//! (timing-free comparison of a mean path with the demonstrated ones). Synthetic recordings
//! with ground truth are written by the separate `mimic-synth` crate.
//!
//! The crate is a pure library: it reads the files it is asked to read, writes nothing, and
//! never prints.

#![warn(missing_docs)]

pub mod align;
pub mod camera;
pub mod clean;
pub mod conv;
pub mod error;
pub mod frame;
pub mod hand;
pub mod io;
pub mod pipeline;
pub mod progress;
pub mod shape;
pub mod workspace;

pub use error::LearnError;
pub use pipeline::{prepare, Input, PrepareOptions, Prepared};
