//! A ROS1 bag (format 2.0; uncompressed, bz2 or LZ4 chunks, read with the `rosbag` crate) of
//! colour and depth `sensor_msgs/Image`s, laid out as the Intel RealSense SDK records them
//! (librealsense `src/media/ros/ros_file_format.h`, file version 3 and up):
//!
//! ```text
//! /device_0/sensor_1/Color_0/image/data               sensor_msgs/Image rgb8 | bgr8
//! /device_0/sensor_1/Color_0/info/camera_info         sensor_msgs/CameraInfo (K: fx, fy, cx, cy)
//! /device_0/sensor_1/Color_0/tf/<group>               geometry_msgs/Transform
//! /device_0/sensor_0/Depth_0/image/data               sensor_msgs/Image 16UC1 | mono16 (Z16)
//! /device_0/sensor_0/Depth_0/info/camera_info         sensor_msgs/CameraInfo
//! /device_0/sensor_0/Depth_0/tf/<group>               geometry_msgs/Transform (optional)
//! /device_0/sensor_0/option/Depth Units/value         std_msgs/Float32, metres per unit
//! ```
//!
//! The SDK writes each stream's `tf/<group>` as the extrinsic *from* its group's reference
//! stream *to* the stream (`device::get_extrinsics`: `try_fetch_extrinsics(pin_stream,
//! stream)`; `p_stream = R · p_ref + t`, the rotation as a quaternion). The reference is the
//! first stream of the group, the depth stream on D400 cameras, whose own `tf` is then the
//! identity; a missing depth `tf` is read as that identity. colour→depth is
//! `T_ref→depth · T_ref→colour⁻¹`. Without the `Depth Units` option the depth units are the
//! `float32` that librealsense 2.x appends to each depth image it records, and without that
//! 0.001 m (the SDK's default, and REP 118's millimetres for 16UC1).
//!
//! Other ROS1 bags with the same message types work with [`BagTopics`] naming the two image
//! topics; their companions are then found the same way when the image topic ends in
//! `/image/data` (the layout above), or beside it otherwise: `<namespace>/camera_info` (as
//! `image_transport` publishes it) and `<namespace>/tf/<group>` with the same meaning as above.
//!
//! Colour and depth frames are paired by their `header.stamp` (the capture time; the SDK
//! stamps both streams in one clock): each colour frame takes the nearest depth frame within
//! half a frame period. A frame without a partner is left out and listed by
//! [`FrameSource::dropped`] (and in `recording.json`); the paired frames keep their own times, so
//! a gap stays a gap.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use glam::DAffine3;
use mimic_learn::camera::Intrinsics;
use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};

use super::rig_file::checked_rig;
use super::ros1_msg::{
    decode_colour, decode_depth, parse_camera_info, parse_image, parse_transform, ImageMsg,
    Ros1Reader,
};
use super::{Frame, FrameSource, Frames};
use crate::register::Rig;
use crate::TrackError;

/// The RealSense SDK's colour image topic (device 0, colour sensor 1, stream 0).
pub const REALSENSE_COLOUR_TOPIC: &str = "/device_0/sensor_1/Color_0/image/data";
/// The RealSense SDK's depth image topic (device 0, stereo sensor 0, stream 0).
pub const REALSENSE_DEPTH_TOPIC: &str = "/device_0/sensor_0/Depth_0/image/data";
/// Depth units (metres) when the bag does not give them.
pub const DEFAULT_DEPTH_UNITS: f64 = 0.001;

const IMAGE_TYPE: &str = "sensor_msgs/Image";
const CAMERA_INFO_TYPE: &str = "sensor_msgs/CameraInfo";
const TRANSFORM_TYPE: &str = "geometry_msgs/Transform";
const FLOAT32_TYPE: &str = "std_msgs/Float32";
const STREAM_INFO_TYPE: &str = "realsense_msgs/StreamInfo";
const VERSION_LINE: &[u8] = b"#ROSBAG V2.0\n";

/// Which image topics of a bag to read (`None`: the RealSense SDK's).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BagTopics {
    /// The colour `sensor_msgs/Image` topic.
    pub colour: Option<String>,
    /// The depth `sensor_msgs/Image` topic.
    pub depth: Option<String>,
}

/// The topics one image stream's data comes from.
#[derive(Debug, Clone, PartialEq)]
struct StreamTopics {
    image: String,
    camera_info: String,
    /// Prefix of its `tf/<group>` topics.
    tf_prefix: Option<String>,
    /// Its `realsense_msgs/StreamInfo` (RealSense layout only).
    stream_info: Option<String>,
}

impl StreamTopics {
    fn of(image: &str) -> StreamTopics {
        match image.strip_suffix("/image/data") {
            Some(stream) => StreamTopics {
                image: image.to_string(),
                camera_info: format!("{stream}/info/camera_info"),
                tf_prefix: Some(format!("{stream}/tf/")),
                stream_info: Some(format!("{stream}/info")),
            },
            None => {
                let namespace = image.rsplit_once('/').map_or("", |(ns, _)| ns);
                StreamTopics {
                    image: image.to_string(),
                    camera_info: format!("{namespace}/camera_info"),
                    tf_prefix: Some(format!("{namespace}/tf/")),
                    stream_info: None,
                }
            }
        }
    }
}

/// The RealSense `Depth Units` option topic of the sensor that records `depth_image`.
fn depth_units_topic(depth_image: &str) -> Option<String> {
    let parts: Vec<&str> = depth_image.split('/').collect();
    // ["", "device_0", "sensor_0", "Depth_0", "image", "data"]
    (parts.len() == 6 && parts[1].starts_with("device_") && parts[2].starts_with("sensor_"))
        .then(|| format!("/{}/{}/option/Depth Units/value", parts[1], parts[2]))
}

/// Where an image message is (the chunk's file offset and the record's place in the chunk)
/// and what it holds.
#[derive(Debug, Clone, PartialEq)]
struct ImageRef {
    chunk_pos: u64,
    record: usize,
    stamp_ns: i128,
    /// Its index among its topic's messages (in bag order), named in errors.
    index: usize,
    width: u32,
    height: u32,
    encoding: String,
    step: u32,
    data_len: usize,
}

/// An opened bag: the rig and the paired frames, decoded when read.
pub struct RosBagInput {
    path: PathBuf,
    bag: RosBag,
    rig: Rig,
    fps: f64,
    colour: StreamTopics,
    depth: StreamTopics,
    pairs: Vec<(ImageRef, ImageRef)>,
    dropped: Vec<String>,
}

impl std::fmt::Debug for RosBagInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RosBagInput")
            .field("path", &self.path)
            .field("rig", &self.rig)
            .field("fps", &self.fps)
            .field("frames", &self.pairs.len())
            .finish()
    }
}

fn file_err(path: &Path, reason: impl Into<String>) -> TrackError {
    TrackError::File {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Reads the bag header record and checks that the index it points to is inside the file
/// (`rosbag` would index past the end of a truncated or unclosed bag).
fn check_header(path: &Path) -> Result<(), TrackError> {
    let mut file =
        std::fs::File::open(path).map_err(|e| file_err(path, format!("cannot be read: {e}")))?;
    let len = file
        .metadata()
        .map_err(|e| file_err(path, format!("cannot be read: {e}")))?
        .len();
    let mut head = vec![0u8; 4096.min(len as usize)];
    file.read_exact(&mut head)
        .map_err(|e| file_err(path, format!("cannot be read: {e}")))?;
    if !head.starts_with(VERSION_LINE) {
        return Err(file_err(
            path,
            "is not a ROS1 bag of format 2.0 (no '#ROSBAG V2.0' line)",
        ));
    }
    let mut r = Ros1Reader::new(&head[VERSION_LINE.len()..]);
    let header = r
        .bytes()
        .map_err(|_| file_err(path, "truncated in its bag header"))?;
    let header_end = VERSION_LINE.len() + 4 + header.len();
    let mut fields = Ros1Reader::new(header);
    let mut index_pos = None;
    while fields.left() > 0 {
        let field = fields
            .bytes()
            .map_err(|_| file_err(path, "corrupt bag header"))?;
        if let Some(v) = field.strip_prefix(b"index_pos=") {
            index_pos = v.try_into().ok().map(u64::from_le_bytes);
        }
    }
    let index_pos = index_pos.ok_or_else(|| file_err(path, "bag header has no index_pos"))?;
    if index_pos == 0 {
        return Err(file_err(
            path,
            "has no index: the recording was not closed (repair it with `rosbag reindex`)",
        ));
    }
    if index_pos < header_end as u64 {
        return Err(file_err(
            path,
            format!("corrupt bag header: index_pos {index_pos} lies inside the header"),
        ));
    }
    if index_pos > len {
        return Err(file_err(
            path,
            format!("is truncated: its index is at byte {index_pos} but the file has {len} bytes"),
        ));
    }
    Ok(())
}

/// Bytes per pixel of the encodings read, `None` for any other.
fn bytes_per_pixel(encoding: &str, depth: bool) -> Option<usize> {
    match (encoding, depth) {
        ("rgb8" | "bgr8", false) => Some(3),
        ("16UC1" | "mono16", true) => Some(2),
        _ => None,
    }
}

/// Checks an image message against its camera's size and the encodings read.
fn check_image(img: &ImageRef, camera: &Intrinsics, depth: bool) -> Result<(), String> {
    let Some(bpp) = bytes_per_pixel(&img.encoding, depth) else {
        return Err(format!(
            "encoding '{}' is not read (expected {})",
            img.encoding,
            if depth {
                "16UC1 or mono16"
            } else {
                "rgb8 or bgr8"
            }
        ));
    };
    if (img.width, img.height) != (camera.width, camera.height) {
        return Err(format!(
            "is {}x{}, its camera_info says {}x{}",
            img.width, img.height, camera.width, camera.height
        ));
    }
    let row = img.width as usize * bpp;
    if (img.step as usize) < row || img.data_len < img.step as usize * img.height as usize {
        return Err(format!(
            "{} data bytes with step {} do not hold {}x{} pixels of {}",
            img.data_len, img.step, img.width, img.height, img.encoding
        ));
    }
    Ok(())
}

/// What a scan of the bag found on the topics it reads.
#[derive(Default)]
struct Scan {
    colour: Vec<ImageRef>,
    depth: Vec<ImageRef>,
    colour_info: Option<Vec<u8>>,
    depth_info: Option<Vec<u8>>,
    depth_units: Option<f32>,
    /// The depth units appended to the first depth image, if any.
    image_depth_units: Option<f32>,
    colour_fps: Option<u32>,
    /// `(group, transform message)` of each stream's `tf/<group>`.
    colour_tf: Option<(String, Vec<u8>)>,
    depth_tf: Option<(String, Vec<u8>)>,
}

/// The role of a connection's messages.
#[derive(Debug, Clone, PartialEq)]
enum Role {
    ColourImage,
    DepthImage,
    ColourInfo,
    DepthInfo,
    DepthUnits,
    ColourStreamInfo,
    ColourTf(String),
    DepthTf(String),
}

impl RosBagInput {
    /// Opens a bag: finds the topics, reads the cameras, depth units and extrinsic, and pairs
    /// the colour and depth frames by time.
    pub fn open(path: &Path, topics: &BagTopics) -> Result<RosBagInput, TrackError> {
        check_header(path)?;
        let bag = RosBag::new(path).map_err(|e| file_err(path, format!("cannot be read: {e}")))?;
        let colour = StreamTopics::of(topics.colour.as_deref().unwrap_or(REALSENSE_COLOUR_TOPIC));
        let depth = StreamTopics::of(topics.depth.as_deref().unwrap_or(REALSENSE_DEPTH_TOPIC));
        let units_topic = depth_units_topic(&depth.image);

        // The index section: every connection (topic and type) and where each chunk is.
        let mut roles: BTreeMap<u32, Role> = BTreeMap::new();
        let mut topic_types: BTreeMap<String, String> = BTreeMap::new();
        let mut chunk_positions = Vec::new();
        for record in bag.index_records() {
            let record = record.map_err(|e| {
                file_err(
                    path,
                    format!("corrupt or truncated index: {e} (repair it with `rosbag reindex`)"),
                )
            })?;
            match record {
                IndexRecord::Connection(c) => {
                    let role = if c.topic == colour.image {
                        Some(Role::ColourImage)
                    } else if c.topic == depth.image {
                        Some(Role::DepthImage)
                    } else if c.topic == colour.camera_info {
                        Some(Role::ColourInfo)
                    } else if c.topic == depth.camera_info {
                        Some(Role::DepthInfo)
                    } else if Some(c.topic) == units_topic.as_deref() {
                        Some(Role::DepthUnits)
                    } else if Some(c.topic) == colour.stream_info.as_deref() {
                        Some(Role::ColourStreamInfo)
                    } else if let Some(g) = colour
                        .tf_prefix
                        .as_deref()
                        .and_then(|p| c.topic.strip_prefix(p))
                    {
                        Some(Role::ColourTf(g.to_string()))
                    } else {
                        depth
                            .tf_prefix
                            .as_deref()
                            .and_then(|p| c.topic.strip_prefix(p))
                            .map(|g| Role::DepthTf(g.to_string()))
                    };
                    let expected = match &role {
                        Some(Role::ColourImage | Role::DepthImage) => Some(IMAGE_TYPE),
                        Some(Role::ColourInfo | Role::DepthInfo) => Some(CAMERA_INFO_TYPE),
                        Some(Role::DepthUnits) => Some(FLOAT32_TYPE),
                        Some(Role::ColourStreamInfo) => Some(STREAM_INFO_TYPE),
                        Some(Role::ColourTf(_) | Role::DepthTf(_)) => Some(TRANSFORM_TYPE),
                        None => None,
                    };
                    if let (Some(role), Some(expected)) = (role, expected) {
                        if c.tp != expected {
                            return Err(file_err(
                                path,
                                format!("topic {}: type {}, expected {expected}", c.topic, c.tp),
                            ));
                        }
                        roles.insert(c.id, role);
                    }
                    topic_types.insert(c.topic.to_string(), c.tp.to_string());
                }
                IndexRecord::ChunkInfo(info) => chunk_positions.push(info.chunk_pos),
                IndexRecord::IndexData(_) => {}
            }
        }
        chunk_positions.sort_unstable();
        for (stream, what) in [(&colour, "colour"), (&depth, "depth")] {
            if !topic_types.contains_key(&stream.image) {
                return Err(file_err(
                    path,
                    format!(
                        "no {what} topic {} ({} images in the bag: {})",
                        stream.image,
                        IMAGE_TYPE,
                        image_topics(&topic_types)
                    ),
                ));
            }
        }

        // The chunks: locate every image, keep the small messages.
        let mut scan = Scan::default();
        for &pos in &chunk_positions {
            let chunk = read_chunk(&bag, pos).map_err(|e| file_err(path, e))?;
            for (record, msg) in chunk.messages().enumerate() {
                let msg =
                    msg.map_err(|e| file_err(path, format!("corrupt chunk at byte {pos}: {e}")))?;
                let MessageRecord::MessageData(m) = msg else {
                    continue;
                };
                let Some(role) = roles.get(&m.conn_id) else {
                    continue;
                };
                let corrupt =
                    |topic: &str| file_err(path, format!("topic {topic}: truncated message"));
                match role {
                    Role::ColourImage | Role::DepthImage => {
                        let is_depth = *role == Role::DepthImage;
                        let (list, topic) = if is_depth {
                            (&mut scan.depth, &depth.image)
                        } else {
                            (&mut scan.colour, &colour.image)
                        };
                        let img = parse_image(m.data).map_err(|_| TrackError::Frame {
                            path: path.to_path_buf(),
                            frame: list.len(),
                            reason: format!("topic {topic}: truncated sensor_msgs/Image"),
                        })?;
                        if is_depth && list.is_empty() {
                            scan.image_depth_units = img.depth_units;
                        }
                        list.push(ImageRef {
                            chunk_pos: pos,
                            record,
                            stamp_ns: img.stamp_ns,
                            index: list.len(),
                            width: img.width,
                            height: img.height,
                            encoding: img.encoding,
                            step: img.step,
                            data_len: img.data.len(),
                        });
                    }
                    Role::ColourInfo => {
                        scan.colour_info.get_or_insert_with(|| m.data.to_vec());
                    }
                    Role::DepthInfo => {
                        scan.depth_info.get_or_insert_with(|| m.data.to_vec());
                    }
                    Role::DepthUnits => {
                        let topic = units_topic.as_deref().unwrap_or_default();
                        let units = Ros1Reader::new(m.data).f32().map_err(|_| corrupt(topic))?;
                        scan.depth_units.get_or_insert(units);
                    }
                    Role::ColourStreamInfo => {
                        let topic = colour.stream_info.as_deref().unwrap_or_default();
                        let fps = Ros1Reader::new(m.data).u32().map_err(|_| corrupt(topic))?;
                        scan.colour_fps.get_or_insert(fps);
                    }
                    Role::ColourTf(g) => {
                        scan.colour_tf
                            .get_or_insert_with(|| (g.clone(), m.data.to_vec()));
                    }
                    Role::DepthTf(g) => {
                        scan.depth_tf
                            .get_or_insert_with(|| (g.clone(), m.data.to_vec()));
                    }
                }
            }
        }

        let depth_scale = match scan.depth_units.or(scan.image_depth_units) {
            None => DEFAULT_DEPTH_UNITS,
            // The f32's shortest decimal: the SDK's 0.001f32 is 0.001 m, not 0.0010000000475.
            Some(u) if u.is_finite() && u > 0.0 => u.to_string().parse().unwrap_or(u as f64),
            Some(u) => {
                return Err(file_err(
                    path,
                    format!(
                        "topic {}: depth units {u}: must be a positive number of metres",
                        units_topic.unwrap_or_default()
                    ),
                ))
            }
        };
        let camera = |info: &Option<Vec<u8>>, stream: &StreamTopics, scale: f64| {
            let bytes = info.as_ref().ok_or_else(|| {
                file_err(
                    path,
                    format!(
                        "no {CAMERA_INFO_TYPE} on {} (needed for the intrinsics of {})",
                        stream.camera_info, stream.image
                    ),
                )
            })?;
            parse_camera_info(bytes, scale).map_err(|_| {
                file_err(
                    path,
                    format!("topic {}: truncated {CAMERA_INFO_TYPE}", stream.camera_info),
                )
            })
        };
        let colour_camera = camera(&scan.colour_info, &colour, 1.0)?;
        let depth_camera = camera(&scan.depth_info, &depth, depth_scale)?;
        let colour_to_depth = extrinsic(path, &scan, &colour, &depth)?;
        let rig = checked_rig(colour_camera, depth_camera, colour_to_depth).map_err(|e| {
            file_err(
                path,
                format!("{} / {}: {e}", colour.camera_info, depth.camera_info),
            )
        })?;

        // Every image is checked now, so a bad frame stops the run before anything is tracked.
        for (refs, stream, cam, is_depth) in [
            (&scan.colour, &colour, &rig.colour, false),
            (&scan.depth, &depth, &rig.depth, true),
        ] {
            for r in refs.iter() {
                check_image(r, cam, is_depth).map_err(|reason| TrackError::Frame {
                    path: path.to_path_buf(),
                    frame: r.index,
                    reason: format!("topic {}: {reason}", stream.image),
                })?;
            }
        }
        if scan.colour.is_empty() {
            return Err(file_err(
                path,
                format!("no colour frames on {}: the video is empty", colour.image),
            ));
        }
        if scan.depth.is_empty() {
            return Err(file_err(
                path,
                format!("no depth frames on {}", depth.image),
            ));
        }
        let fps = match scan.colour_fps {
            Some(f) if f > 0 => f as f64,
            _ => median_rate(&scan.colour)
                .or_else(|| median_rate(&scan.depth))
                .ok_or_else(|| {
                    file_err(
                        path,
                        "one colour and one depth frame and no stream info: no frame rate to pair them by",
                    )
                })?,
        };
        let (pairs, dropped) =
            pair_by_time(&scan.colour, &scan.depth, fps, &colour.image, &depth.image);
        if pairs.is_empty() {
            return Err(file_err(
                path,
                format!(
                    "no colour frame on {} has a depth frame on {} within half a frame period ({:.1} ms): are both stamped in one clock?",
                    colour.image,
                    depth.image,
                    500.0 / fps
                ),
            ));
        }
        Ok(RosBagInput {
            path: path.to_path_buf(),
            bag,
            rig,
            fps,
            colour,
            depth,
            pairs,
            dropped,
        })
    }
}

fn image_topics(types: &BTreeMap<String, String>) -> String {
    let topics: Vec<&str> = types
        .iter()
        .filter(|(_, t)| t.as_str() == IMAGE_TYPE)
        .map(|(topic, _)| topic.as_str())
        .collect();
    if topics.is_empty() {
        "none".into()
    } else {
        topics.join(", ")
    }
}

/// colour→depth from the streams' `tf/<group>` (see the module docs).
fn extrinsic(
    path: &Path,
    scan: &Scan,
    colour: &StreamTopics,
    depth: &StreamTopics,
) -> Result<DAffine3, TrackError> {
    let parse = |(group, bytes): &(String, Vec<u8>), stream: &StreamTopics| {
        let topic = format!("{}{group}", stream.tf_prefix.as_deref().unwrap_or_default());
        parse_transform(bytes)
            .map_err(|_| file_err(path, format!("topic {topic}: truncated {TRANSFORM_TYPE}")))
    };
    let Some(colour_tf) = &scan.colour_tf else {
        return Err(file_err(
            path,
            format!(
                "no colour extrinsic: expected a {TRANSFORM_TYPE} on {}<group>",
                colour
                    .tf_prefix
                    .clone()
                    .unwrap_or_else(|| format!("{}/tf/", colour.image))
            ),
        ));
    };
    let ref_to_colour = parse(colour_tf, colour)?;
    let ref_to_depth = match &scan.depth_tf {
        Some(depth_tf) => {
            if depth_tf.0 != colour_tf.0 {
                return Err(file_err(
                    path,
                    format!(
                        "colour extrinsic is in group {} but depth's in group {}: no common reference",
                        colour_tf.0, depth_tf.0
                    ),
                ));
            }
            parse(depth_tf, depth)?
        }
        None => DAffine3::IDENTITY,
    };
    Ok(ref_to_depth * ref_to_colour.inverse())
}

/// The frame rate from the median interval of a stream's stamps.
fn median_rate(refs: &[ImageRef]) -> Option<f64> {
    let mut stamps: Vec<i128> = refs.iter().map(|r| r.stamp_ns).collect();
    stamps.sort_unstable();
    let mut gaps: Vec<i128> = stamps
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&g| g > 0)
        .collect();
    gaps.sort_unstable();
    let median = *gaps.get(gaps.len() / 2)?;
    Some(1e9 / median as f64)
}

/// Pairs each colour frame with the nearest depth frame strictly within half a period (each
/// depth frame at most once, to the nearer colour frame); returns the pairs in time order and a
/// line for each frame left out.
fn pair_by_time(
    colour: &[ImageRef],
    depth: &[ImageRef],
    fps: f64,
    colour_topic: &str,
    depth_topic: &str,
) -> (Vec<(ImageRef, ImageRef)>, Vec<String>) {
    let half_period_ns = 0.5e9 / fps;
    let mut colour: Vec<ImageRef> = colour.to_vec();
    let mut depth: Vec<ImageRef> = depth.to_vec();
    colour.sort_by_key(|r| r.stamp_ns);
    depth.sort_by_key(|r| r.stamp_ns);
    // depth index → (colour index, |dt|) of its best colour frame.
    let mut best: BTreeMap<usize, (usize, i128)> = BTreeMap::new();
    let mut nearest_gap = vec![None; colour.len()];
    let mut j = 0;
    for (i, c) in colour.iter().enumerate() {
        while j + 1 < depth.len()
            && (depth[j + 1].stamp_ns - c.stamp_ns).abs() <= (depth[j].stamp_ns - c.stamp_ns).abs()
        {
            j += 1;
        }
        let gap = (depth[j].stamp_ns - c.stamp_ns).abs();
        nearest_gap[i] = Some(gap);
        if (gap as f64) < half_period_ns && best.get(&j).is_none_or(|&(_, g)| gap < g) {
            best.insert(j, (i, gap));
        }
    }
    let mut colour_partner = vec![None; colour.len()];
    for (&j, &(i, _)) in &best {
        colour_partner[i] = Some(j);
    }
    // Times as the recording gives them: from the first paired colour frame.
    let t0 = (0..colour.len())
        .find(|&i| colour_partner[i].is_some())
        .map_or(colour[0].stamp_ns, |i| colour[i].stamp_ns);
    let secs = |r: &ImageRef| (r.stamp_ns - t0) as f64 * 1e-9;
    let mut pairs = Vec::new();
    let mut dropped = Vec::new();
    for (i, c) in colour.iter().enumerate() {
        match colour_partner[i] {
            Some(j) => pairs.push((c.clone(), depth[j].clone())),
            None => dropped.push(format!(
                "colour frame {} on {colour_topic} at {:.4} s: no depth frame within {:.1} ms (nearest {:.1} ms away)",
                c.index,
                secs(c),
                half_period_ns * 1e-6,
                nearest_gap[i].unwrap_or_default() as f64 * 1e-6
            )),
        }
    }
    for (j, d) in depth.iter().enumerate() {
        if !best.contains_key(&j) {
            dropped.push(format!(
                "depth frame {} on {depth_topic} at {:.4} s: no colour frame paired with it",
                d.index,
                secs(d)
            ));
        }
    }
    (pairs, dropped)
}

fn read_chunk(bag: &RosBag, pos: u64) -> Result<rosbag::record_types::Chunk<'_>, String> {
    let mut records = bag.chunk_records();
    records
        .seek(pos)
        .map_err(|e| format!("chunk at byte {pos}: {e}"))?;
    match records.next() {
        Some(Ok(ChunkRecord::Chunk(chunk))) => Ok(chunk),
        Some(Ok(ChunkRecord::IndexData(_))) => Err(format!(
            "byte {pos}: the index points to index data, not a chunk"
        )),
        Some(Err(e)) => Err(format!("corrupt or truncated chunk at byte {pos}: {e}")),
        None => Err(format!("no chunk at byte {pos}: the file is truncated")),
    }
}

/// The last two decompressed chunks (colour and depth of one frame may sit in two).
#[derive(Default)]
struct ChunkCache<'a> {
    chunks: Vec<(u64, rosbag::record_types::Chunk<'a>)>,
}

impl<'a> ChunkCache<'a> {
    fn message(&mut self, bag: &'a RosBag, r: &ImageRef) -> Result<&[u8], String> {
        let k = match self.chunks.iter().position(|(p, _)| *p == r.chunk_pos) {
            Some(k) => k,
            None => {
                let chunk = read_chunk(bag, r.chunk_pos)?;
                if self.chunks.len() == 2 {
                    self.chunks.remove(0);
                }
                self.chunks.push((r.chunk_pos, chunk));
                self.chunks.len() - 1
            }
        };
        let chunk = &self.chunks[k].1;
        match chunk.messages().nth(r.record) {
            Some(Ok(MessageRecord::MessageData(m))) => Ok(m.data),
            _ => Err(format!(
                "message {} of the chunk at byte {} is gone",
                r.record, r.chunk_pos
            )),
        }
    }
}

impl RosBagInput {
    /// Reads one image message and decodes it with `decode`; errors name the topic and frame.
    fn read_image<'a, T>(
        &'a self,
        cache: &mut ChunkCache<'a>,
        r: &ImageRef,
        stream: &StreamTopics,
        decode: impl FnOnce(&ImageMsg<'_>) -> T,
    ) -> Result<T, TrackError> {
        let frame_err = |reason: String| TrackError::Frame {
            path: self.path.clone(),
            frame: r.index,
            reason: format!("topic {}: {reason}", stream.image),
        };
        let data = cache.message(&self.bag, r).map_err(frame_err)?;
        let img = parse_image(data).map_err(|_| frame_err("truncated sensor_msgs/Image".into()))?;
        // The open-time checks saw this message; a changed one is refused, not misread.
        if (img.width, img.height, img.step, img.data.len())
            != (r.width, r.height, r.step, r.data_len)
            || img.encoding != r.encoding
        {
            return Err(frame_err("changed since the bag was opened".into()));
        }
        Ok(decode(&img))
    }
}

impl FrameSource for RosBagInput {
    fn path(&self) -> &Path {
        &self.path
    }

    fn rig(&self) -> Rig {
        self.rig
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn len(&self) -> usize {
        self.pairs.len()
    }

    fn frames(&self) -> Frames<'_> {
        let mut cache = ChunkCache::default();
        let t0 = self.pairs[0].0.stamp_ns;
        Box::new(self.pairs.iter().map(move |(c, d)| {
            let colour = self.read_image(&mut cache, c, &self.colour, decode_colour)?;
            let depth = self.read_image(&mut cache, d, &self.depth, decode_depth)?;
            Ok(Frame {
                colour,
                depth,
                depth_png: None,
                t: (c.stamp_ns - t0) as f64 * 1e-9,
            })
        }))
    }

    fn dropped(&self) -> Vec<String> {
        self.dropped.clone()
    }
}
