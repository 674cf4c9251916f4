//! `execution.mp4`: every run of an experiment, back to back, rendered in its scene from the
//! executing-phase telemetry ([`crate::video`]).

use std::path::{Path, PathBuf};

use mimic_promp::ProMp;

use super::motion::Sample;
use super::progress::Progress;
use crate::video::{self, replay, Segment, State, VideoSettings};

/// File name of the video beside the figures.
pub const VIDEO_FILE: &str = "execution.mp4";

/// The video flags every experiment takes.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct VideoArgs {
    /// Frame size of execution.mp4, WIDTHxHEIGHT (even sides).
    #[arg(long, default_value = "1280x720", value_parser = parse_size, value_name = "WxH")]
    pub video_size: (u32, u32),
    /// Frames per second of execution.mp4.
    #[arg(long, default_value_t = video::DEFAULT_FPS)]
    pub video_fps: u32,
    /// Do not write execution.mp4.
    #[arg(long)]
    pub no_video: bool,
}

impl Default for VideoArgs {
    fn default() -> Self {
        let d = VideoSettings::default();
        VideoArgs {
            video_size: (d.width, d.height),
            video_fps: d.fps,
            no_video: false,
        }
    }
}

/// Parses `WIDTHxHEIGHT`.
pub fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("{text:?}: expected WIDTHxHEIGHT, e.g. 1280x720"))?;
    let side = |s: &str| {
        s.trim()
            .parse::<u32>()
            .map_err(|_| format!("{text:?}: {s:?} is not a number of pixels"))
    };
    Ok((side(w)?, side(h)?))
}

/// One executed run to show: its caption, its executing telemetry, and the ProMP whose ±2σ
/// band is drawn around its targets.
pub struct Run<'a> {
    /// Caption (the skill, the target).
    pub label: String,
    /// Executing-phase samples.
    pub samples: &'a [Sample],
    /// The skill's ProMP.
    pub promp: Option<&'a ProMp>,
}

/// The states of a run's samples.
pub fn states(samples: &[Sample]) -> Vec<State> {
    samples
        .iter()
        .map(|s| State {
            t: s.sim_time,
            q: s.q,
            gripper_width_m: s.gripper_width_m,
            object: Some(s.object),
            tcp: s.tcp,
            target: Some(s.target),
            phase: Some(s.phase),
        })
        .collect()
}

/// Writes `OUT/execution.mp4` of `runs` in `scene` unless `--no-video`; returns its path.
pub fn write(
    out: &Path,
    scene: &str,
    runs: &[Run<'_>],
    args: &VideoArgs,
    progress: &Progress,
) -> anyhow::Result<Option<PathBuf>> {
    if args.no_video || runs.iter().all(|r| r.samples.is_empty()) {
        return Ok(None);
    }
    progress.stage(format!("video ({VIDEO_FILE})"));
    let segments: Vec<Segment> = runs
        .iter()
        .map(|r| {
            let states = states(r.samples);
            let band = r
                .promp
                .map(|p| replay::band_of_targets(p, &states))
                .unwrap_or_default();
            Segment {
                label: r.label.clone(),
                states,
                band,
            }
        })
        .collect();
    let settings = VideoSettings {
        width: args.video_size.0,
        height: args.video_size.1,
        fps: args.video_fps,
        ..VideoSettings::default()
    };
    let path = out.join(VIDEO_FILE);
    video::render_video(scene, &segments, &settings, &path, |_, _| {})?;
    Ok(Some(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_or_name_the_bad_part() {
        assert_eq!(parse_size("320x180"), Ok((320, 180)));
        assert!(parse_size("320").unwrap_err().contains("WIDTHxHEIGHT"));
        assert!(parse_size("axb").unwrap_err().contains("\"a\""));
    }
}
