//! What every experiment of `mimic demo` uses, in the order an experiment runs:
//!
//! - [`recordings`]: synthetic RGB-D hand recordings written in parallel;
//! - [`skill`]: learning through `mimic_learn::pipeline::learn_skill` (the one learning path,
//!   the same call `mimic learn` makes) and evaluating the learned mean;
//! - [`truth`]: the generator's ground truth mapped into the robot frame — the reference the
//!   results are checked against, independent of the pipeline's windows and timing;
//! - [`daemon_guard`]: the mimicd that executes (an existing one, or a private headless one);
//! - [`motion`]: moves and runs on mimicd with their telemetry;
//! - [`sheet`]: drawing a skill on the A4 sheet and measuring what was drawn;
//! - [`report`]: per-skill rows, acceptance thresholds, the Figure 5 sweep, `report.json`;
//! - [`paper_figures`]: the paper's figures assembled from an experiment's data;
//! - [`progress`]: the stage progress bar;
//! - [`video`]: `execution.mp4`, every run of the experiment rendered in its scene.
//!
//! The experiments themselves (`digits`, `place`, `lasa`, `video`) import from here and never from each
//! other.

pub mod daemon_guard;
pub mod motion;
pub mod paper_figures;
pub mod progress;
pub mod recordings;
pub mod report;
pub mod sheet;
pub mod skill;
pub mod truth;
pub mod video;
