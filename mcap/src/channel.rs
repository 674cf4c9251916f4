//! The channels of a mimic recording: topic, schema and encoding of each.

/// Schema encoding of every channel (Foxglove's JSON schemas).
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";

/// The world frame: the robot base frame of the daemon's scene (z = 0 is the table top).
pub const WORLD_FRAME: &str = "world";
/// Frame of the actual TCP (the `tcp` site between the fingertips).
pub const TCP_FRAME: &str = "tcp";
/// Frame of the commanded TCP (the target the IK tracks).
pub const TCP_TARGET_FRAME: &str = "tcp_target";

/// A channel of a mimic recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// `foxglove.FrameTransforms`, one per tick: world → each link, the hand, the TCP and the
    /// commanded TCP (poses from the project's forward kinematics).
    Transforms,
    /// `foxglove.JointStates`, one per tick: the measured joint angles and velocities.
    JointStates,
    /// `foxglove.JointStates`, one per tick: the commanded joint angles.
    JointCommands,
    /// `foxglove.PoseInFrame`, one per tick: the actual TCP pose.
    TcpActual,
    /// `foxglove.PoseInFrame`, one per tick: the commanded TCP pose.
    TcpCommanded,
    /// `mimic.Telemetry`, one per tick: state, phase, tracking error, loop timing.
    Telemetry,
    /// `foxglove.SceneUpdate`: the ProMP's mean path and its ±2σ band.
    Target,
    /// `foxglove.Log`: the daemon's events.
    Events,
}

impl Channel {
    /// Every channel, in the order a recording adds them.
    pub const ALL: [Channel; 8] = [
        Channel::Transforms,
        Channel::JointStates,
        Channel::JointCommands,
        Channel::TcpActual,
        Channel::TcpCommanded,
        Channel::Telemetry,
        Channel::Target,
        Channel::Events,
    ];

    /// The channels with one message per telemetry tick.
    pub const PER_TICK: [Channel; 6] = [
        Channel::Transforms,
        Channel::JointStates,
        Channel::JointCommands,
        Channel::TcpActual,
        Channel::TcpCommanded,
        Channel::Telemetry,
    ];

    /// The topic.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::Transforms => "/tf",
            Channel::JointStates => "/joint_states",
            Channel::JointCommands => "/joint_commands",
            Channel::TcpActual => "/tcp/actual",
            Channel::TcpCommanded => "/tcp/commanded",
            Channel::Telemetry => "/telemetry",
            Channel::Target => "/promp",
            Channel::Events => "/events",
        }
    }

    /// The schema's name.
    pub fn schema_name(self) -> &'static str {
        match self {
            Channel::Transforms => "foxglove.FrameTransforms",
            Channel::JointStates | Channel::JointCommands => "foxglove.JointStates",
            Channel::TcpActual | Channel::TcpCommanded => POSE_IN_FRAME,
            Channel::Telemetry => "mimic.Telemetry",
            Channel::Target => "foxglove.SceneUpdate",
            Channel::Events => "foxglove.Log",
        }
    }

    /// The schema (JSON Schema text, `schemas/` of this crate).
    pub fn schema(self) -> &'static str {
        match self {
            Channel::Transforms => include_str!("../schemas/FrameTransforms.json"),
            Channel::JointStates | Channel::JointCommands => {
                include_str!("../schemas/JointStates.json")
            }
            Channel::TcpActual | Channel::TcpCommanded => {
                include_str!("../schemas/PoseInFrame.json")
            }
            Channel::Telemetry => include_str!("../schemas/Telemetry.json"),
            Channel::Target => include_str!("../schemas/SceneUpdate.json"),
            Channel::Events => include_str!("../schemas/Log.json"),
        }
    }
}

/// Name of Foxglove's pose schema, the one mimic's pose channels use.
pub const POSE_IN_FRAME: &str = "foxglove.PoseInFrame";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_schema_is_json_titled_with_its_name() {
        for c in Channel::ALL {
            let v: serde_json::Value = serde_json::from_str(c.schema()).expect("schema is JSON");
            assert_eq!(v["title"], c.schema_name(), "{c:?}");
        }
        let topics: std::collections::HashSet<_> = Channel::ALL.iter().map(|c| c.topic()).collect();
        assert_eq!(topics.len(), Channel::ALL.len(), "topics are distinct");
    }
}

#[cfg(test)]
mod layout_tests {
    use super::*;

    /// Every topic the Foxglove layout in `docs/` shows is a channel of a recording, so the
    /// layout cannot drift from the writer.
    #[test]
    fn the_foxglove_layout_shows_only_recorded_topics() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/foxglove_layout.json");
        let text = std::fs::read_to_string(path).expect("docs/foxglove_layout.json");
        let layout: serde_json::Value = serde_json::from_str(&text).expect("the layout is JSON");
        let topics: Vec<&str> = Channel::ALL.iter().map(|c| c.topic()).collect();
        let mut shown = Vec::new();
        for (id, panel) in layout["configById"].as_object().expect("panels") {
            if let Some(paths) = panel["paths"].as_array() {
                for p in paths {
                    let v = p["value"].as_str().expect("a message path");
                    shown.push(v.split('.').next().unwrap_or(v).to_string());
                }
            }
            if let Some(t) = panel["topics"].as_object() {
                shown.extend(t.keys().cloned());
            }
            if let Some(t) = panel["topicToRender"].as_str() {
                shown.push(t.to_string());
            }
            assert!(!id.is_empty());
        }
        for t in [
            Channel::Target,
            Channel::JointStates,
            Channel::Events,
            Channel::TcpActual,
        ] {
            assert!(
                shown.iter().any(|s| s == t.topic()),
                "the layout does not show {}",
                t.topic()
            );
        }
        for s in &shown {
            assert!(
                topics.contains(&s.as_str()),
                "the layout shows {s}, which is not recorded"
            );
        }
    }
}
