//! Videos of executions: the scene rendered offscreen by MuJoCo ([`mimic_sim::render`]) and
//! encoded to MP4 by Debian's `ffmpeg` ([`encoder`]); replays of recorded telemetry and of the
//! demos' runs ([`replay`]); the CSV `mimic record` writes, read back ([`record_csv`]); a
//! skill's plan as the daemon would execute it ([`plan`]).

pub mod encoder;
pub mod plan;
pub mod record_csv;
pub mod replay;

pub use encoder::{ffmpeg_available, EncodeError, Mp4Writer, DEFAULT_FPS};
pub use replay::{render_video, Segment, State, VideoReport, VideoSettings};
