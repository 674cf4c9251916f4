//! MP4 encoding through Debian's `ffmpeg` (package `ffmpeg`), fed raw RGB frames on a pipe.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread::JoinHandle;

/// What the encoder was given or met.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    /// `ffmpeg` is not installed.
    #[error("`ffmpeg` was not found on PATH: install Debian's ffmpeg package (`apt-get install ffmpeg`, or `./x setup`)")]
    NoFfmpeg,
    /// The frame size cannot be encoded.
    #[error(
        "video size {width}×{height}: H.264 in yuv420p needs even sides of at least 16 pixels"
    )]
    Size {
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
    },
    /// The frame rate is unusable.
    #[error("frame rate {0}: must be 1 to 240 frames per second")]
    Fps(u32),
    /// A frame of the wrong size.
    #[error("frame of {got} bytes, expected {expected} ({width}×{height} RGB)")]
    Frame {
        /// Bytes given.
        got: usize,
        /// Bytes expected.
        expected: usize,
        /// Width (pixels).
        width: u32,
        /// Height (pixels).
        height: u32,
    },
    /// Starting or feeding ffmpeg failed.
    #[error("ffmpeg writing {path}: {reason}")]
    Ffmpeg {
        /// The output file.
        path: PathBuf,
        /// What happened (ffmpeg's own message when it printed one).
        reason: String,
    },
}

/// Frames per second of `mimic render` and of the demos' videos.
pub const DEFAULT_FPS: u32 = 30;

/// Frames queued for the pipe to ffmpeg: rendering goes on while ffmpeg reads the ones before
/// (ffmpeg reads a frame only when it is done converting the last one).
const QUEUED_FRAMES: usize = 2;

/// An MP4 file being written by an `ffmpeg` child process (H.264, yuv420p). Frames go to the
/// pipe from a thread of their own, so the caller renders the next frame meanwhile.
pub struct Mp4Writer {
    child: Child,
    /// Frames to the pipe thread; `None` once closed.
    frames_out: Option<SyncSender<Vec<u8>>>,
    /// Emptied frame buffers back from it, for reuse.
    spare: Receiver<Vec<u8>>,
    /// The pipe thread: the write error that stopped it, if any.
    pipe: Option<JoinHandle<Result<(), std::io::Error>>>,
    stderr: Option<std::thread::JoinHandle<String>>,
    path: PathBuf,
    width: u32,
    height: u32,
    frames: u64,
}

/// Whether `ffmpeg` can be started.
pub fn ffmpeg_available() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

impl Mp4Writer {
    /// Starts `ffmpeg` writing `path` (replaced if it exists) from `width`×`height` RGB frames
    /// (rows top to bottom) at `fps`.
    pub fn create(
        path: &Path,
        width: u32,
        height: u32,
        fps: u32,
    ) -> Result<Mp4Writer, EncodeError> {
        if !width.is_multiple_of(2) || !height.is_multiple_of(2) || width < 16 || height < 16 {
            return Err(EncodeError::Size { width, height });
        }
        if !(1..=240).contains(&fps) {
            return Err(EncodeError::Fps(fps));
        }
        if !ffmpeg_available() {
            return Err(EncodeError::NoFfmpeg);
        }
        let fail = |reason: String| EncodeError::Ffmpeg {
            path: path.to_path_buf(),
            reason,
        };
        let mut child = Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-nostdin", "-y"])
            .args(["-f", "rawvideo", "-pixel_format", "rgb24"])
            .args(["-video_size", &format!("{width}x{height}")])
            .args(["-framerate", &fps.to_string(), "-i", "-"])
            .args(["-c:v", "libx264", "-preset", "veryfast", "-crf", "23"])
            .args(["-pix_fmt", "yuv420p", "-movflags", "+faststart"])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| fail(format!("starting ffmpeg: {e}")))?;
        let Some(stdin) = child.stdin.take() else {
            return Err(fail("ffmpeg's standard input is not a pipe".into()));
        };
        let (frames_out, frames_in) = sync_channel::<Vec<u8>>(QUEUED_FRAMES);
        let (spare_out, spare) = sync_channel::<Vec<u8>>(QUEUED_FRAMES + 2);
        let pipe = std::thread::spawn(move || feed(stdin, &frames_in, &spare_out));
        // Drained on its own thread so a chatty ffmpeg never blocks on a full pipe.
        let stderr = child.stderr.take().map(|mut err| {
            std::thread::spawn(move || {
                let mut text = String::new();
                let _ = err.read_to_string(&mut text);
                text
            })
        });
        Ok(Mp4Writer {
            child,
            frames_out: Some(frames_out),
            spare,
            pipe: Some(pipe),
            stderr,
            path: path.to_path_buf(),
            width,
            height,
            frames: 0,
        })
    }

    /// Appends one frame: `width·height` RGB triples, rows top to bottom.
    pub fn write(&mut self, rgb: &[u8]) -> Result<(), EncodeError> {
        let expected = 3 * (self.width * self.height) as usize;
        if rgb.len() != expected {
            return Err(EncodeError::Frame {
                got: rgb.len(),
                expected,
                width: self.width,
                height: self.height,
            });
        }
        let Some(out) = self.frames_out.as_ref() else {
            return Err(self.failure("the pipe is closed".into()));
        };
        let mut frame = self.spare.try_recv().unwrap_or_default();
        frame.clear();
        frame.extend_from_slice(rgb);
        if out.send(frame).is_err() {
            // The pipe thread stopped on a write error: ffmpeg quit, its own message says why.
            let e = self.close_pipe();
            let _ = self.child.wait();
            let msg = self.stderr_text();
            return Err(self.failure(if msg.is_empty() { e } else { msg }));
        }
        self.frames += 1;
        Ok(())
    }

    /// Closes the pipe (after the queued frames) and waits for its thread; what stopped it
    /// early, if anything.
    fn close_pipe(&mut self) -> String {
        self.frames_out = None;
        match self.pipe.take().map(JoinHandle::join) {
            Some(Ok(Err(e))) => e.to_string(),
            Some(Err(_)) => "the pipe thread panicked".into(),
            _ => String::new(),
        }
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Closes the pipe and waits for ffmpeg to finish the file; returns the frames written.
    pub fn finish(mut self) -> Result<u64, EncodeError> {
        let pipe_error = self.close_pipe();
        let status = self
            .child
            .wait()
            .map_err(|e| self.failure(format!("waiting for ffmpeg: {e}")))?;
        let msg = self.stderr_text();
        if !status.success() {
            return Err(self.failure(format!("ffmpeg exited with {status}: {msg}")));
        }
        if !pipe_error.is_empty() {
            return Err(self.failure(pipe_error));
        }
        Ok(self.frames)
    }

    fn stderr_text(&mut self) -> String {
        self.stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default()
            .trim()
            .to_string()
    }

    fn failure(&self, reason: String) -> EncodeError {
        EncodeError::Ffmpeg {
            path: self.path.clone(),
            reason,
        }
    }
}

impl Drop for Mp4Writer {
    fn drop(&mut self) {
        // A writer dropped without `finish` (an error elsewhere) still reaps its child.
        self.close_pipe();
        let _ = self.child.wait();
    }
}

/// The pipe thread: writes each frame to ffmpeg and hands its buffer back; ends when the writer
/// closes the channel (closing ffmpeg's input) or on the first write error.
fn feed(
    mut stdin: ChildStdin,
    frames: &Receiver<Vec<u8>>,
    spare: &SyncSender<Vec<u8>>,
) -> Result<(), std::io::Error> {
    for frame in frames {
        stdin.write_all(&frame)?;
        // A full return channel only means the writer has spares enough.
        let _ = spare.try_send(frame);
    }
    Ok(())
}
