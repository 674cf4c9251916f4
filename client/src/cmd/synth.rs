//! `mimic synth`: synthetic RGB-D hand recordings with ground truth.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use mimic_synth::{self as synth, Noise, SetKind, SynthOptions};

use crate::exit::{Exit, UNAVAILABLE};
use crate::Global;

/// What to synthesise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Kind {
    /// A right hand holding a pen traces digits on an A4 sheet.
    Digits,
    /// A right hand carries a cube from the table centre to the target area on the right.
    Place,
}

/// Arguments of `mimic synth`.
#[derive(Debug, clap::Args)]
#[command(
    long_about = "Write synthetic demonstrations in the recording format that `mimic learn \
--format recording` reads (see learn/README.md): a virtual right hand (21 keypoints) seen by a \
320×240 depth camera above the table at 30 fps. Each recording folder holds keypoints.jsonl, \
depth/NNNNNN.png (16-bit, millimetres), camera.json, table.json, recording.json and \
ground_truth.csv (the true TCP pose and pen tip per frame, robot frame).\n\n\
Each demonstration varies speed profile, size, slant, position on the sheet and hand tilt, and \
adds keypoint noise (σ 1.5 mm), pixel and depth noise, three dropped frames and a 5-frame \
occlusion. The same seed gives the same files.\n\n\
Layout: DIR/demo_NN for `place` or with --digit; DIR/digit_D/demo_NN for all ten digits.",
    after_help = "Examples:\n  mimic synth digits --digit 3 --demos 10 --seed 1 -o synth/digit_3\n  \
mimic synth digits --demos 10 -o synth/digits\n  mimic synth place --demos 10 -o synth/place"
)]
pub struct Args {
    /// Task to synthesise.
    #[arg(value_enum)]
    pub kind: Kind,
    /// Demonstrations (per digit).
    #[arg(long, default_value_t = 10)]
    pub demos: usize,
    /// Seed of all random variations.
    #[arg(long, default_value_t = 0, value_name = "S")]
    pub seed: u64,
    /// Only this digit (0–9); default: all ten.
    #[arg(long, value_name = "D")]
    pub digit: Option<u8>,
    /// Output folder (created).
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// No noise, no dropped frames (depth is still whole millimetres).
    #[arg(long)]
    pub noise_free: bool,
    /// Also write camera-frame landmarks (`landmarks_camera`), letting readers skip the depth step.
    #[arg(long)]
    pub camera_landmarks: bool,
    /// Frames per second.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
}

/// Runs `mimic synth`.
pub fn run(args: &Args, global: &Global) -> anyhow::Result<()> {
    if args.demos == 0 || args.demos > 1000 {
        return Err(Exit::new(
            UNAVAILABLE,
            format!("--demos {}: must be in 1..=1000", args.demos),
        )
        .into());
    }
    if !(args.fps.is_finite() && (5.0..=240.0).contains(&args.fps)) {
        return Err(Exit::new(
            UNAVAILABLE,
            format!("--fps {}: must be in 5..=240", args.fps),
        )
        .into());
    }
    let kind = match (args.kind, args.digit) {
        (Kind::Digits, Some(d)) if d > 9 => {
            return Err(Exit::new(UNAVAILABLE, format!("--digit {d}: must be 0–9")).into());
        }
        (Kind::Digits, Some(d)) => SetKind::Digit(d),
        (Kind::Digits, None) => SetKind::AllDigits,
        (Kind::Place, Some(_)) => {
            return Err(
                Exit::new(UNAVAILABLE, "--digit only applies to `mimic synth digits`").into(),
            );
        }
        (Kind::Place, None) => SetKind::Place,
    };
    let opts = SynthOptions {
        seed: args.seed,
        noise: if args.noise_free {
            Noise::NONE
        } else {
            Noise::DEFAULT
        },
        fps: args.fps,
        camera_landmarks: args.camera_landmarks,
    };
    let total = if kind == SetKind::AllDigits {
        10 * args.demos
    } else {
        args.demos
    };
    let bar = ProgressBar::new(total as u64);
    if global.json || !std::io::stdout().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    } else if let Ok(style) = ProgressStyle::with_template(
        "{elapsed_precise:.dim} [{bar:30.cyan/blue}] {pos}/{len} recordings",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    let dirs = synth::write_set(kind, args.demos, &opts, &args.output, |done, _| {
        bar.set_position(done as u64)
    })
    .with_context(|| format!("writing recordings under {}", args.output.display()))?;
    bar.finish_and_clear();
    if global.json {
        let out = serde_json::json!({
            "output": args.output.display().to_string(),
            "recordings": dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>(),
            "n_recordings": dirs.len(),
            "seed": args.seed,
            "noise": opts.noise,
            "fps": args.fps,
        });
        println!("{out}");
    } else {
        println!(
            "wrote {} recording(s) under {} (seed {}, {})",
            dirs.len(),
            args.output.display(),
            args.seed,
            if args.noise_free {
                "noise-free"
            } else {
                "default noise"
            }
        );
    }
    Ok(())
}
