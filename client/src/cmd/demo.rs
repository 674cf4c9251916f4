//! `mimic demo`: the paper's experiments end to end.
//!
//! - `mimic demo digits`: synthetic hand recordings of the digits 0–9 → the full learning
//!   pipeline → one ProMP per digit → drawn on the A4 sheet by mimicd (Figures 4, 5 and 7).
//! - `mimic demo place`: placing demonstrations → a start-subtracted ProMP → grasp a cube, carry
//!   it along the ProMP conditioned on new targets, release (Figure 6).
//! - `mimic demo lasa`: a LASA handwriting shape (real human demonstrations) drawn on the sheet.
//! - `mimic demo video`: rendered RGB-D clips of a hand → `mimic track` → one skill → drawn on
//!   the sheet, the tracking checked against the hand's own joints.
//!
//! Each experiment is one module and holds only its own experiment; what they share (learning,
//! ground truth, the daemon, motions, drawing on the sheet, reports, figures) is in [`common`].
//! Each demo talks to the mimicd serving `--instance`; when none does, it starts a private
//! headless one (fast clock) and stops it at the end ([`common::daemon_guard`]).

pub mod common;
pub mod digits;
pub mod lasa;
pub mod place;
pub mod video;

use crate::Global;

/// Arguments of `mimic demo`.
#[derive(Debug, clap::Args)]
#[command(
    long_about = "Run the paper's experiments end to end: generate or read demonstrations, learn \
ProMP skills through the full pipeline, execute them on mimicd, and write a report with figures.\n\n\
If no mimicd serves --instance, a private headless one (fast clock) is started for the demo and \
stopped at the end.\n\nExit codes: 0 every skill succeeded, 1 a skill failed its acceptance check \
or a stage failed, 2 usage error or mimicd could not be started, 3 mimicd rejected a request."
)]
pub struct Args {
    #[command(subcommand)]
    pub which: Which,
}

/// The experiment to run.
#[derive(Debug, clap::Subcommand)]
pub enum Which {
    /// Learn the digits 0–9 from synthetic hand recordings and draw them on the sheet.
    Digits(digits::Args),
    /// Learn placing from synthetic demonstrations and place a cube on new targets.
    Place(place::Args),
    /// Learn a LASA handwriting shape and draw it on the sheet.
    Lasa(lasa::Args),
    /// Track rendered RGB-D clips of a hand drawing an S, learn it and draw it on the sheet.
    Video(video::Args),
}

/// Runs `mimic demo`.
pub fn run(args: &Args, global: &Global) -> anyhow::Result<()> {
    match &args.which {
        Which::Digits(a) => digits::run(a, global),
        Which::Place(a) => place::run(a, global),
        Which::Lasa(a) => lasa::run(a, global),
        Which::Video(a) => video::run(a, global),
    }
}
