//! The mimicd control daemon as a library: the real-time loop and its pipeline stages.
//!
//! Per tick: [`executor`] (state machine, target pose from the [`plan`]) → [`ik`] (damped least
//! squares) → [`limits`] → actuator targets → `mj_step` → [`telemetry`] → [`stats`].
//! [`rt`] owns the thread and the [`clock`]; [`motion`] wraps Ruckig; [`feasibility`] runs the
//! same IK over a whole plan before any motion.

pub mod clock;
pub mod condition;
pub mod config;
pub mod executor;
pub mod feasibility;
pub mod ik;
pub mod limits;
pub mod motion;
pub mod plan;
pub mod rt;
pub mod services;
pub mod stats;
pub mod store;
pub mod supervisor;
pub mod telemetry;

pub use rt::RtError;

/// 7-vector (joint space of the arm); nalgebra's named aliases stop at 6.
pub type Vector7<T> = nalgebra::SVector<T, 7>;
/// 6×7 task Jacobian.
pub type Matrix6x7<T> = nalgebra::SMatrix<T, 6, 7>;
/// 7×7 joint-space matrix.
pub type Matrix7<T> = nalgebra::SMatrix<T, 7, 7>;
