//! The TCP poses of an MCAP file: one pose channel, chosen by topic, from mimic's own
//! `foxglove.PoseInFrame` channels (JSON) or a ROS 2 bag's `geometry_msgs/msg/PoseStamped`
//! topic (CDR).

use std::collections::BTreeMap;

use crate::channel::{Channel, MESSAGE_ENCODING, POSE_IN_FRAME};
use crate::message::PoseInFrame;
use crate::ros2::{decode_pose_stamped, CDR, POSE_STAMPED};

/// One pose as stored: its time stamp and the pose in the message's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    /// The message's own time stamp (ns): `timestamp` of a `PoseInFrame`, `header.stamp` of a
    /// `PoseStamped`.
    pub stamp_ns: u64,
    /// Position (m).
    pub position: [f64; 3],
    /// Orientation (x, y, z, w), as stored (not normalised).
    pub orientation_xyzw: [f64; 4],
}

/// The poses of one topic.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicPoses {
    /// The topic read.
    pub topic: String,
    /// Its schema's name.
    pub schema: String,
    /// The poses in file order.
    pub poses: Vec<StampedPose>,
}

/// Why no poses could be read; each message says what to do. The caller names the file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PoseReadError {
    /// The bytes are not a complete, valid MCAP file.
    #[error("not a readable MCAP file ({0})")]
    Mcap(String),
    /// The topic asked for is not in the file.
    #[error("no topic {topic:?}; its topics are {available}")]
    NoSuchTopic {
        /// The topic asked for.
        topic: String,
        /// The file's topics with their schemas.
        available: String,
    },
    /// The topic exists but carries no pose schema this reader knows.
    #[error("topic {topic:?} has schema {schema:?} in {encoding:?}; expected {POSE_IN_FRAME} in json or {POSE_STAMPED} in cdr")]
    NotPoses {
        /// The topic.
        topic: String,
        /// Its schema's name.
        schema: String,
        /// Its message encoding.
        encoding: String,
    },
    /// No topic was given and the file has no pose topic, or several.
    #[error("{0}")]
    Choose(String),
    /// The topic holds no message.
    #[error("topic {0:?} holds no message")]
    Empty(String),
    /// A message could not be decoded.
    #[error("topic {topic:?}, message {index}: {message}")]
    Message {
        /// The topic.
        topic: String,
        /// 0-based index of the message on its topic.
        index: usize,
        /// What is wrong.
        message: String,
    },
}

/// A channel's topic, schema name and message encoding.
type ChannelKey = (String, String, String);

fn is_pose_channel(schema: &str, encoding: &str) -> bool {
    (schema == POSE_IN_FRAME && encoding == MESSAGE_ENCODING)
        || (schema == POSE_STAMPED && encoding == CDR)
}

/// Reads the poses of `topic` from the MCAP file `bytes`. Without a topic, the file's only pose
/// topic is read; a mimic recording has two (actual and commanded TCP), and its actual TCP
/// ([`Channel::TcpActual`]) is read.
pub fn read_poses(bytes: &[u8], topic: Option<&str>) -> Result<TopicPoses, PoseReadError> {
    let stream = || mcap::MessageStream::new(bytes).map_err(|e| PoseReadError::Mcap(e.to_string()));
    // First pass: the channels, and whether the whole file reads.
    let mut channels: BTreeMap<String, (String, String)> = BTreeMap::new();
    for m in stream()? {
        let m = m.map_err(|e| PoseReadError::Mcap(e.to_string()))?;
        let key: ChannelKey = channel_key(&m);
        channels.entry(key.0).or_insert((key.1, key.2));
    }
    if let Ok(Some(summary)) = mcap::Summary::read(bytes) {
        for c in summary.channels.values() {
            let schema = c.schema.as_ref().map_or(String::new(), |s| s.name.clone());
            channels
                .entry(c.topic.clone())
                .or_insert((schema, c.message_encoding.clone()));
        }
    }
    let listed = || {
        if channels.is_empty() {
            "none".to_string()
        } else {
            channels
                .iter()
                .map(|(t, (s, _))| format!("{t} ({s})"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let chosen = match topic {
        Some(t) => {
            let Some((schema, encoding)) = channels.get(t) else {
                return Err(PoseReadError::NoSuchTopic {
                    topic: t.to_string(),
                    available: listed(),
                });
            };
            if !is_pose_channel(schema, encoding) {
                return Err(PoseReadError::NotPoses {
                    topic: t.to_string(),
                    schema: schema.clone(),
                    encoding: encoding.clone(),
                });
            }
            t.to_string()
        }
        None => {
            let poses: Vec<&String> = channels
                .iter()
                .filter(|(_, (s, e))| is_pose_channel(s, e))
                .map(|(t, _)| t)
                .collect();
            let ours = Channel::TcpActual.topic();
            match poses.as_slice() {
                [one] => (*one).clone(),
                [] => {
                    return Err(PoseReadError::Choose(format!(
                        "no pose topic ({POSE_IN_FRAME} in json or {POSE_STAMPED} in cdr); its topics are {}",
                        listed()
                    )))
                }
                many if many.iter().any(|t| *t == ours) => ours.to_string(),
                many => {
                    return Err(PoseReadError::Choose(format!(
                        "several pose topics ({}); choose one with --topic",
                        many.iter().map(|t| t.as_str()).collect::<Vec<_>>().join(", ")
                    )))
                }
            }
        }
    };
    let (schema, _) = channels[&chosen].clone();
    let mut poses = Vec::new();
    for m in stream()? {
        let m = m.map_err(|e| PoseReadError::Mcap(e.to_string()))?;
        if m.channel.topic != chosen {
            continue;
        }
        let index = poses.len();
        let bad = |message: String| PoseReadError::Message {
            topic: chosen.clone(),
            index,
            message,
        };
        let pose = if schema == POSE_STAMPED {
            let p = decode_pose_stamped(&m.data).map_err(bad)?;
            StampedPose {
                stamp_ns: p.stamp_ns,
                position: p.position,
                orientation_xyzw: p.orientation_xyzw,
            }
        } else {
            let p: PoseInFrame = serde_json::from_slice(&m.data)
                .map_err(|e| bad(format!("not a {POSE_IN_FRAME}: {e}")))?;
            let (v, q) = (p.pose.position, p.pose.orientation);
            StampedPose {
                stamp_ns: p.timestamp.nanos(),
                position: [v.x, v.y, v.z],
                orientation_xyzw: [q.x, q.y, q.z, q.w],
            }
        };
        poses.push(pose);
    }
    if poses.is_empty() {
        return Err(PoseReadError::Empty(chosen));
    }
    Ok(TopicPoses {
        topic: chosen,
        schema,
        poses,
    })
}

fn channel_key(m: &mcap::Message<'_>) -> ChannelKey {
    let schema = m
        .channel
        .schema
        .as_ref()
        .map_or(String::new(), |s| s.name.clone());
    (
        m.channel.topic.clone(),
        schema,
        m.channel.message_encoding.clone(),
    )
}
