//! An MP4 (or any video ffmpeg reads) of the colour frames beside a folder of depth PNGs:
//!
//! ```text
//! take_01/
//!   rgbd.json     the rig and fps (as in a frame folder)
//!   colour.mp4    the colour video
//!   depth/*.png   one 16-bit depth frame per video frame, paired by file-name order
//! ```
//!
//! Frames are decoded by Debian's `ffmpeg` as a subprocess, raw RGB24 on a pipe, with
//! `-fps_mode passthrough` so that no frame is dropped or duplicated to fit a frame rate, and
//! read until the pipe ends so that no frame at the end is lost; `ffprobe` counts the video's
//! packets first for the colour/depth count check. Frame i is at t = i / fps (`rgbd.json`).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use super::rig_file::{check_counts, file_err, list, read_depth_png, read_rig, RIG_FILE};
use super::{Frame, FrameSource, Frames};
use crate::image::RgbImage;
use crate::register::Rig;
use crate::TrackError;

/// Name of the colour video in a take's folder.
pub const COLOUR_VIDEO: &str = "colour.mp4";

/// The ffmpeg programs (default: `ffmpeg` and `ffprobe` on the PATH).
#[derive(Debug, Clone, PartialEq)]
pub struct Ffmpeg {
    /// The decoder.
    pub ffmpeg: PathBuf,
    /// The prober.
    pub ffprobe: PathBuf,
}

impl Default for Ffmpeg {
    fn default() -> Self {
        Ffmpeg {
            ffmpeg: "ffmpeg".into(),
            ffprobe: "ffprobe".into(),
        }
    }
}

fn spawn_err(program: &Path, video: &Path, e: std::io::Error) -> TrackError {
    let reason = if e.kind() == std::io::ErrorKind::NotFound {
        format!(
            "cannot be decoded: {} not found; install Debian's ffmpeg package (apt-get install ffmpeg)",
            program.display()
        )
    } else {
        format!(
            "cannot be decoded: {} failed to start: {e}",
            program.display()
        )
    };
    file_err(video, reason)
}

/// An opened MP4 take: the rig, the video's frame size and count, the depth frames.
#[derive(Debug, Clone)]
pub struct Mp4Take {
    /// The take's folder.
    pub dir: PathBuf,
    /// The colour video.
    pub video: PathBuf,
    /// Cameras and extrinsic.
    pub rig: Rig,
    /// Frame rate (frame i is at t = i / fps).
    pub fps: f64,
    /// Video frames, as ffprobe counts the packets.
    pub frames: usize,
    /// Depth frames in order.
    pub depth: Vec<PathBuf>,
    ffmpeg: PathBuf,
}

#[derive(serde::Deserialize)]
struct Probe {
    #[serde(default)]
    streams: Vec<ProbeStream>,
}

#[derive(serde::Deserialize)]
struct ProbeStream {
    width: u32,
    height: u32,
    nb_read_packets: String,
}

impl Mp4Take {
    /// Opens `dir`: `rgbd.json`, the video's size and frame count (ffprobe), the depth frames.
    pub fn open(dir: &Path, tools: &Ffmpeg) -> Result<Mp4Take, TrackError> {
        let (rig, fps) = read_rig(dir)?;
        let video = dir.join(COLOUR_VIDEO);
        let out = Command::new(&tools.ffprobe)
            .args(["-v", "error", "-select_streams", "v:0", "-count_packets"])
            .args(["-show_entries", "stream=width,height,nb_read_packets"])
            .args(["-of", "json"])
            .arg(&video)
            .stdin(Stdio::null())
            .output()
            .map_err(|e| spawn_err(&tools.ffprobe, &video, e))?;
        if !out.status.success() {
            return Err(file_err(
                &video,
                format!(
                    "cannot be read ({}): {}",
                    tools.ffprobe.display(),
                    String::from_utf8_lossy(&out.stderr).trim()
                ),
            ));
        }
        let probe: Probe = serde_json::from_slice(&out.stdout)
            .map_err(|e| file_err(&video, format!("unexpected ffprobe output: {e}")))?;
        let stream = probe
            .streams
            .first()
            .ok_or_else(|| file_err(&video, "has no video stream"))?;
        let frames: usize = stream.nb_read_packets.parse().map_err(|_| {
            file_err(
                &video,
                format!("ffprobe counted '{}' frames", stream.nb_read_packets),
            )
        })?;
        let (cw, ch) = (rig.colour.width, rig.colour.height);
        if (stream.width, stream.height) != (cw, ch) {
            return Err(file_err(
                &video,
                format!(
                    "is {}x{}, {RIG_FILE} says {cw}x{ch}",
                    stream.width, stream.height
                ),
            ));
        }
        if frames == 0 {
            return Err(file_err(&video, "has no frames: the video is empty"));
        }
        let depth = list(&dir.join("depth"), &["png"])?;
        check_counts(dir, frames, depth.len())?;
        Ok(Mp4Take {
            dir: dir.to_path_buf(),
            video,
            rig,
            fps,
            frames,
            depth,
            ffmpeg: tools.ffmpeg.clone(),
        })
    }

    fn start_decoder(&self) -> Result<Decoder, TrackError> {
        let mut child = Command::new(&self.ffmpeg)
            .args(["-v", "error", "-nostdin", "-i"])
            .arg(&self.video)
            .args(["-map", "0:v:0", "-fps_mode", "passthrough"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "pipe:1"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| spawn_err(&self.ffmpeg, &self.video, e))?;
        let stdout = child.stdout.take();
        // Drained on its own thread so a chatty decoder never blocks on a full stderr pipe.
        let stderr = child.stderr.take().map(|mut err| {
            std::thread::spawn(move || {
                let mut text = String::new();
                let _ = err.read_to_string(&mut text);
                text
            })
        });
        Ok(Decoder {
            child,
            stdout,
            stderr,
        })
    }
}

/// A running ffmpeg; killed when dropped before the end.
struct Decoder {
    child: Child,
    stdout: Option<ChildStdout>,
    stderr: Option<std::thread::JoinHandle<String>>,
}

impl Decoder {
    /// The next frame of `len` bytes, `None` at the end of the video.
    fn next(&mut self, len: usize) -> std::io::Result<Option<Vec<u8>>> {
        let Some(out) = self.stdout.as_mut() else {
            return Ok(None);
        };
        let mut buf = vec![0u8; len];
        let mut filled = 0;
        while filled < len {
            match out.read(&mut buf[filled..])? {
                0 => break,
                n => filled += n,
            }
        }
        match filled {
            0 => Ok(None),
            n if n == len => Ok(Some(buf)),
            n => Err(std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                format!("the decoder's output ended {n} bytes into a frame of {len}"),
            )),
        }
    }

    /// Waits for ffmpeg to exit; its error output if it failed.
    fn finish(&mut self) -> Result<(), String> {
        self.stdout = None;
        let status = self.child.wait().map_err(|e| e.to_string())?;
        let stderr = self
            .stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        if status.success() {
            Ok(())
        } else {
            Err(format!("ffmpeg failed ({status}): {}", stderr.trim()))
        }
    }
}

impl Drop for Decoder {
    fn drop(&mut self) {
        if self.stdout.is_some() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl FrameSource for Mp4Take {
    fn path(&self) -> &Path {
        &self.dir
    }

    fn rig(&self) -> Rig {
        self.rig
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn len(&self) -> usize {
        self.frames
    }

    fn frames(&self) -> Frames<'_> {
        let (w, h) = (
            self.rig.colour.width as usize,
            self.rig.colour.height as usize,
        );
        let mut decoder = None;
        let mut i = 0;
        let mut done = false;
        Box::new(std::iter::from_fn(move || {
            if done {
                return None;
            }
            let frame_err = |i: usize, reason: String| TrackError::Frame {
                path: self.video.clone(),
                frame: i,
                reason,
            };
            let result = (|| {
                let dec = match &mut decoder {
                    Some(dec) => dec,
                    slot @ None => slot.insert(self.start_decoder()?),
                };
                let pixels = dec
                    .next(w * h * 3)
                    .map_err(|e| frame_err(i, e.to_string()))?;
                match pixels {
                    Some(data) if i < self.frames => {
                        let depth = read_depth_png(&self.depth[i], i, &self.rig)?;
                        let frame = Frame {
                            colour: RgbImage {
                                width: w,
                                height: h,
                                data,
                            },
                            depth,
                            depth_png: Some(self.depth[i].clone()),
                            t: i as f64 / self.fps,
                        };
                        Ok(Some(frame))
                    }
                    Some(_) => Err(frame_err(
                        i,
                        format!(
                            "the video decodes to more frames than the {} ffprobe counted (and the depth frames)",
                            self.frames
                        ),
                    )),
                    None => {
                        dec.finish().map_err(|e| frame_err(i, e))?;
                        if i < self.frames {
                            Err(frame_err(
                                i,
                                format!(
                                    "the video ended after {i} decoded frames, ffprobe counted {}",
                                    self.frames
                                ),
                            ))
                        } else {
                            Ok(None)
                        }
                    }
                }
            })();
            match result {
                Ok(Some(frame)) => {
                    i += 1;
                    Some(Ok(frame))
                }
                Ok(None) => {
                    done = true;
                    None
                }
                Err(e) => {
                    done = true;
                    Some(Err(e))
                }
            }
        }))
    }
}
