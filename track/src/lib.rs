//! mimic-track: RGB-D video → MediaPipe hand landmarks → a recording (`learn/README.md`).
//!
//! The stages follow MediaPipe Hands (`mediapipe/modules/{palm_detection,hand_landmark}`):
//! palm detection on the letterboxed frame ([`palm`], anchors in [`anchors`]), a rotated region
//! of interest ([`roi`]) warped to the landmark model's input ([`warp`]), the 21 landmarks
//! ([`landmark`]), and frame-to-frame tracking from the previous landmarks ([`tracker`]).
//! [`register`] maps colour pixels into the depth image; [`fusion`] fits the world landmarks to
//! the depth readings ([`similarity`]) and [`filter`] smooths the fused joints (One-Euro);
//! [`input`] reads RGB-D videos (frame folders, RealSense/ROS1 bags, MP4 + depth PNGs);
//! [`models`] loads the ONNX models that `./x models` provisions.

pub mod anchors;
pub mod error;
pub mod filter;
pub mod fusion;
pub mod image;
pub mod input;
pub mod landmark;
pub mod models;
pub mod palm;
pub mod recording;
pub mod register;
pub mod roi;
pub mod similarity;
pub mod tracker;
pub mod warp;

pub use error::TrackError;
