//! Probabilistic Movement Primitives (ProMPs) in task space (METHOD.md §4).
//!
//! - [`Basis`]: normalised Gaussian RBFs over the phase z ∈ [0, 1], centres evenly spaced from
//!   the start to the goal, `i/(n−1)`.
//! - [`ProMp::fit`]: ridge weights per demonstration (eq. 8) → N(μ_ω, Σ_ω), Σ_y.
//! - [`ProMp::mean_at`], [`ProMp::cov_at`]: the marginal (eq. 7).
//! - [`ProMp::condition`]: via points, goals, starts (eqs. 10–12).
//! - [`ProMp::sample_weights`]: portable seeded samples.
//! - [`Evaluator`]: the allocation-free per-tick evaluator for the 1 kHz loop.
//! - [`SymmetricMatrix`]: how Σ_ω is stored (its lower triangle of aligned 8×8 tiles, the layout
//!   conditioning streams fastest).
//! - [`metrics`], [`task_space`], [`skill`]: quality figures, pose ↔ task vector, skill files.
//! - [`timing`]: the minimum-jerk time scaling shared by synthetic demonstrators and executors.
//!
//! Pure library: no I/O except [`skill::SkillFile::load`]/[`skill::SkillFile::save`], never prints.

// Numeric loops index several arrays in lockstep; explicit indices read like the equations.
#![allow(clippy::needless_range_loop)]
#![warn(missing_docs)]

mod basis;
mod error;
mod evaluator;
mod kernels;
pub mod metrics;
mod model;
pub mod skill;
mod symmetric;
pub mod task_space;
pub mod timing;

pub use basis::Basis;
pub use error::PrompError;
pub use evaluator::Evaluator;
pub use model::{
    fit_weights, Demo, FitOptions, NormalStream, Observation, ProMp, PsdCheck, Sampler,
};
pub use symmetric::SymmetricMatrix;

/// Maximum number of task dimensions (capacity of the IPC schema).
pub const MAX_DIMS: usize = 7;
/// Maximum number of basis functions per dimension.
pub const MAX_BASIS: usize = 64;
