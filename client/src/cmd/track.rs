//! `mimic track`: an RGB-D video → MediaPipe hand landmarks → a recording folder.

use std::io::IsTerminal;
use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use mimic_track::input::{self, BagTopics};
use mimic_track::models::{self, HandModels};
use mimic_track::recording::{write_recording, RecordingConfig, TableSource};
use mimic_track::tracker::{HandChoice, TrackerConfig};

use crate::exit::{Exit, UNAVAILABLE};
use crate::Global;

/// Which hand to track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Hand {
    /// Only a right hand.
    Right,
    /// Only a left hand.
    Left,
    /// The best-scored hand.
    Auto,
}

/// Arguments of `mimic track`.
#[derive(Debug, clap::Args)]
#[command(
    long_about = "Track one hand through an RGB-D video with MediaPipe Hands (palm detector + \
21-point landmark model, run in Rust with tract) and write a recording that `mimic learn \
--format recording` reads (learn/README.md): keypoints.jsonl (world landmarks in metres and \
their pixels in the depth image), depth/NNNNNN.png, camera.json, table.json.\n\n\
Input, chosen by what the path is:\n\
  - an Intel RealSense .bag (ROS1 bag v2): intrinsics, depth units and the extrinsic are read \
from it; colour and depth frames are paired by time stamp, and unpaired frames are left out and \
listed (--colour-topic/--depth-topic for other ROS1 bags with sensor_msgs/Image topics);\n\
  - a folder with colour.mp4 (decoded by Debian's ffmpeg), depth/ (16-bit PNGs) and rgbd.json;\n\
  - a folder with colour/ (PNG or JPEG frames), depth/ (16-bit PNGs, paired by file-name order) \
and rgbd.json (colour and depth intrinsics, depth_scale, the colour→depth extrinsic, fps; see \
track/src/input/rig_file.rs).\n\
The colour and depth frame counts must match. The landmark pixels are registered from the colour into the depth \
image through both intrinsics and the extrinsic.\n\n\
The models are provisioned once by `./x models` into models/; nothing downloads at run time. \
Depth fusion (on by default): each frame's world landmarks are fitted to the depth readings at \
their pixels with a robust similarity transform (rotation, translation, scale), hidden or \
outlying joints are taken from the fitted hand, and the joints are One-Euro filtered; they are \
written as landmarks_camera, which `mimic learn` uses as they are (--no-fusion, --no-filter). \
Frames without the hand are written as gaps (\"hand\": null). The recording is written to \
OUT.incomplete/ and renamed to OUT when every frame is done.",
    after_help = "Examples:\n  mimic track take_01 -o rec/demo_00 --table-pixels '320,460;320,240;520,300'\n  \
mimic track take_03.bag -o rec/demo_02 --hand right --table-pixels '320,460;320,240;520,300'\n  \
mimic track take_02 -o rec/demo_01 --hand right --table table.json"
)]
pub struct Args {
    /// RGB-D video: a RealSense .bag, or a folder with colour.mp4 or colour/, and depth/ and
    /// rgbd.json.
    pub input: PathBuf,
    /// Colour sensor_msgs/Image topic of a .bag (default: RealSense's
    /// /device_0/sensor_1/Color_0/image/data).
    #[arg(long, value_name = "TOPIC")]
    pub colour_topic: Option<String>,
    /// Depth sensor_msgs/Image topic of a .bag (default: RealSense's
    /// /device_0/sensor_0/Depth_0/image/data).
    #[arg(long, value_name = "TOPIC")]
    pub depth_topic: Option<String>,
    /// Recording folder to write (must not exist).
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Which hand to track.
    #[arg(long, value_enum, default_value_t = Hand::Auto)]
    pub hand: Hand,
    /// Table points o;c;p as colour-image pixels `u,v;u,v;u,v` (read through depth frame 0).
    #[arg(long, value_name = "U,V;U,V;U,V", conflicts_with = "table")]
    pub table_pixels: Option<String>,
    /// A table.json to copy into the recording.
    #[arg(long, value_name = "FILE")]
    pub table: Option<PathBuf>,
    /// Folder of the models (default: the checkout's models/, filled by `./x models`).
    #[arg(long, value_name = "DIR")]
    pub models: Option<PathBuf>,
    /// Detect the palm in every frame instead of tracking from the previous frame.
    #[arg(long)]
    pub static_mode: bool,
    /// Write the estimator's landmarks only, without fitting them to the depth readings
    /// (`mimic learn` then places the hand by its median depth offset).
    #[arg(long)]
    pub no_fusion: bool,
    /// Leave the fused joints unfiltered (no One-Euro filter).
    #[arg(long)]
    pub no_filter: bool,
}

/// Parses `u,v;u,v;u,v`.
pub fn parse_table_pixels(s: &str) -> Result<[[f64; 2]; 3], String> {
    let points: Vec<&str> = s.split(';').map(str::trim).collect();
    let [o, c, p] = points.as_slice() else {
        return Err(format!(
            "--table-pixels '{s}': expected three points u,v;u,v;u,v"
        ));
    };
    let parse = |pt: &str| -> Result<[f64; 2], String> {
        let xy: Vec<f64> = pt
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("--table-pixels '{pt}': {e}"))?;
        match xy.as_slice() {
            [u, v] if u.is_finite() && v.is_finite() => Ok([*u, *v]),
            _ => Err(format!("--table-pixels '{pt}': expected u,v")),
        }
    };
    Ok([parse(o)?, parse(c)?, parse(p)?])
}

/// Runs `mimic track`.
pub fn run(args: &Args, global: &Global) -> anyhow::Result<()> {
    let table = match (&args.table_pixels, &args.table) {
        (Some(s), _) => {
            TableSource::ColourPixels(parse_table_pixels(s).map_err(|e| Exit::new(UNAVAILABLE, e))?)
        }
        (None, Some(path)) => TableSource::File(path.clone()),
        (None, None) => TableSource::None,
    };
    let source = input::open(
        &args.input,
        &BagTopics {
            colour: args.colour_topic.clone(),
            depth: args.depth_topic.clone(),
        },
    )?;
    let models = HandModels::load(&args.models.clone().unwrap_or_else(models::default_dir))?;
    let tracker = TrackerConfig {
        hand: match args.hand {
            Hand::Right => HandChoice::Right,
            Hand::Left => HandChoice::Left,
            Hand::Auto => HandChoice::Auto,
        },
        static_mode: args.static_mode,
        ..TrackerConfig::default()
    };
    let defaults = RecordingConfig::fused(tracker);
    let config = RecordingConfig {
        tracker,
        fusion: defaults.fusion.filter(|_| !args.no_fusion),
        filter: defaults
            .filter
            .filter(|_| !args.no_filter && !args.no_fusion),
    };
    let bar = ProgressBar::new(source.len() as u64);
    if global.json || !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    } else if let Ok(style) = ProgressStyle::with_template(
        "{elapsed_precise:.dim} [{bar:30.cyan/blue}] {pos}/{len} frames ({per_sec})",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    let summary = write_recording(
        &*source,
        &models,
        config,
        &table,
        &args.output,
        &mut |done, _| bar.set_position(done as u64),
    )?;
    bar.finish_and_clear();
    if !global.json {
        for line in &summary.dropped {
            eprintln!("left out: {line}");
        }
    }
    if global.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!(
            "wrote {}: {} frames, hand in {} ({:.1} frames/s; per frame: decode {:.1} ms, palm {:.1} ms, landmarks {:.1} ms, register+write {:.1} ms)",
            summary.output.display(),
            summary.frames,
            summary.frames_with_hand,
            summary.frames_per_second,
            summary.ms_per_frame.decode,
            summary.ms_per_frame.palm,
            summary.ms_per_frame.landmark,
            summary.ms_per_frame.register_write,
        );
        if matches!(table, TableSource::None) {
            println!(
                "no table points given: `mimic learn` needs --table, or rerun with --table-pixels"
            );
        }
    }
    Ok(())
}
