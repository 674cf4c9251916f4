//! MCAP recordings in Foxglove's schemas.
//!
//! - [`channel`]: the channels of a mimic recording (topic, schema, encoding), one definition for
//!   the writer, the readers and the Foxglove layout in `docs/`.
//! - [`message`]: the messages, as serde types of Foxglove's JSON schemas (`schemas/`).
//! - [`writer`]: [`writer::Recording`], an MCAP file with every channel of [`channel::Channel`].
//! - [`poses`]: the TCP poses of an MCAP file, from mimic's own pose channels or a ROS 2 bag's
//!   `geometry_msgs/msg/PoseStamped` topic ([`ros2`]), so a recording can become a skill.
//!
//! JSON rather than protobuf: Foxglove opens JSON-schema channels natively, and one dependency
//! (`mcap`) writes, reads back and imports.

pub mod channel;
pub mod message;
pub mod poses;
pub mod ros2;
pub mod writer;

pub use channel::Channel;
pub use writer::Recording;

/// Nanoseconds per second (MCAP log times are nanoseconds).
pub const NANOS_PER_SECOND: u64 = 1_000_000_000;

/// The MCAP log time (ns) of a simulated time in seconds, rounded to the nanosecond: simulated
/// time advances one 1 ms timestep per tick, so consecutive ticks are exactly 1 000 000 ns apart.
pub fn log_time_ns(sim_time_s: f64) -> u64 {
    (sim_time_s.max(0.0) * NANOS_PER_SECOND as f64).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_time_is_the_simulated_time_in_nanoseconds() {
        assert_eq!(log_time_ns(0.0), 0);
        assert_eq!(log_time_ns(0.001), 1_000_000);
        // A sum of 1 ms steps, as MuJoCo accumulates time, still lands on whole milliseconds.
        let t = (0..123_456).fold(0.0, |t, _| t + 0.001);
        assert_eq!(log_time_ns(t), 123_456_000_000);
    }
}
