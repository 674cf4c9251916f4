//! RealSense `.bag` input (ROS1 bag v2): bags written here by a small writer of the format (one
//! chunk uncompressed, one LZ4, one bz2, in turn) from the bundled photographs and synthetic
//! depth planes, read back against the frame folder of the same frames and rig, and every kind
//! of bad bag.

mod common;

use std::path::{Path, PathBuf};

use glam::{DAffine3, DMat3, DQuat, DVec3};
use mimic_learn::io::read_recording;
use mimic_track::image::read_rgb;
use mimic_track::input::bag::{REALSENSE_COLOUR_TOPIC, REALSENSE_DEPTH_TOPIC};
use mimic_track::input::{BagTopics, FrameFolder, FrameSource, RosBagInput};

const COLOUR_INFO: &str = "/device_0/sensor_1/Color_0/info/camera_info";
const DEPTH_INFO: &str = "/device_0/sensor_0/Depth_0/info/camera_info";
const COLOUR_TF: &str = "/device_0/sensor_1/Color_0/tf/0";
const DEPTH_TF: &str = "/device_0/sensor_0/Depth_0/tf/0";
const DEPTH_UNITS: &str = "/device_0/sensor_0/option/Depth Units/value";
const PERIOD_NS: u64 = 33_333_333;
const T0_NS: u64 = 1_700_000_000_000_000_000;

/// The test rig: the depth camera 5 cm to the colour camera's right and turned 3° about y.
const BASELINE: f64 = 0.05;
const YAW_DEG: f64 = 3.0;

// ---- a ROS1 bag v2 writer ------------------------------------------------------------------

fn field(name: &str, value: &[u8]) -> Vec<u8> {
    let mut f = Vec::new();
    f.extend(((name.len() + 1 + value.len()) as u32).to_le_bytes());
    f.extend(name.as_bytes());
    f.push(b'=');
    f.extend(value);
    f
}

fn record(header: &[(&str, Vec<u8>)], data: &[u8]) -> Vec<u8> {
    let fields: Vec<u8> = header.iter().flat_map(|(n, v)| field(n, v)).collect();
    let mut r = Vec::new();
    r.extend((fields.len() as u32).to_le_bytes());
    r.extend(fields);
    r.extend((data.len() as u32).to_le_bytes());
    r.extend(data);
    r
}

fn time(ns: u64) -> Vec<u8> {
    let mut t = ((ns / 1_000_000_000) as u32).to_le_bytes().to_vec();
    t.extend(((ns % 1_000_000_000) as u32).to_le_bytes());
    t
}

#[derive(Clone, Copy)]
enum Compression {
    None,
    Lz4,
    Bz2,
}

/// One message: topic, type, time (ns) and its ROS1 serialization.
#[derive(Clone)]
struct Msg {
    topic: String,
    tp: &'static str,
    ns: u64,
    data: Vec<u8>,
}

fn connection(id: u32, topic: &str, tp: &str) -> Vec<u8> {
    let data: Vec<u8> = [
        field("topic", topic.as_bytes()),
        field("type", tp.as_bytes()),
        field("md5sum", &[b'0'; 32]),
        field("message_definition", b""),
    ]
    .concat();
    record(
        &[
            ("op", vec![0x07]),
            ("conn", id.to_le_bytes().to_vec()),
            ("topic", topic.as_bytes().to_vec()),
        ],
        &data,
    )
}

/// Writes `messages` (in order) as a bag of chunks of `per_chunk` messages, the chunks'
/// compression cycling none, LZ4, bz2.
fn write_bag(path: &Path, messages: &[Msg], per_chunk: usize) {
    let mut topics: Vec<(String, &'static str)> = Vec::new();
    for m in messages {
        if !topics.iter().any(|(t, _)| *t == m.topic) {
            topics.push((m.topic.clone(), m.tp));
        }
    }
    let conn_of = |topic: &str| topics.iter().position(|(t, _)| t == topic).unwrap() as u32;
    let header_fields = |index_pos: u64, chunks: u32| {
        vec![
            ("op", vec![0x03]),
            ("index_pos", index_pos.to_le_bytes().to_vec()),
            ("conn_count", (topics.len() as u32).to_le_bytes().to_vec()),
            ("chunk_count", chunks.to_le_bytes().to_vec()),
        ]
    };
    // The bag header record is padded to 4096 bytes, as rosbag writes it.
    let header_len = record(&header_fields(0, 0), &[]).len();
    let header_pad = vec![b' '; 4096 - header_len];
    let start = 13 + record(&header_fields(0, 0), &header_pad).len();
    let mut body = Vec::new();
    let mut chunk_infos = Vec::new();
    let mut written = vec![false; topics.len()];
    for (k, batch) in messages.chunks(per_chunk).enumerate() {
        let mut plain = Vec::new();
        let mut index: Vec<(u32, Vec<(u64, u32)>)> = Vec::new();
        for m in batch {
            let conn = conn_of(&m.topic);
            if !written[conn as usize] {
                plain.extend(connection(conn, &m.topic, m.tp));
                written[conn as usize] = true;
            }
            let offset = plain.len() as u32;
            plain.extend(record(
                &[
                    ("op", vec![0x02]),
                    ("conn", conn.to_le_bytes().to_vec()),
                    ("time", time(m.ns)),
                ],
                &m.data,
            ));
            match index.iter_mut().find(|(c, _)| *c == conn) {
                Some((_, entries)) => entries.push((m.ns, offset)),
                None => index.push((conn, vec![(m.ns, offset)])),
            }
        }
        let compression = [Compression::None, Compression::Lz4, Compression::Bz2][k % 3];
        let (name, data): (&[u8], Vec<u8>) = match compression {
            Compression::None => (b"none", plain.clone()),
            Compression::Lz4 => {
                let mut enc = lz4::EncoderBuilder::new().build(Vec::new()).unwrap();
                std::io::Write::write_all(&mut enc, &plain).unwrap();
                let (out, result) = enc.finish();
                result.unwrap();
                (b"lz4", out)
            }
            Compression::Bz2 => {
                let mut enc =
                    bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::default());
                std::io::Write::write_all(&mut enc, &plain).unwrap();
                (b"bz2", enc.finish().unwrap())
            }
        };
        let chunk_pos = (start + body.len()) as u64;
        body.extend(record(
            &[
                ("op", vec![0x05]),
                ("compression", name.to_vec()),
                ("size", (plain.len() as u32).to_le_bytes().to_vec()),
            ],
            &data,
        ));
        for (conn, entries) in &index {
            let data: Vec<u8> = entries
                .iter()
                .flat_map(|(ns, off)| [time(*ns), off.to_le_bytes().to_vec()].concat())
                .collect();
            body.extend(record(
                &[
                    ("op", vec![0x04]),
                    ("ver", 1u32.to_le_bytes().to_vec()),
                    ("conn", conn.to_le_bytes().to_vec()),
                    ("count", (entries.len() as u32).to_le_bytes().to_vec()),
                ],
                &data,
            ));
        }
        let times: Vec<u64> = batch.iter().map(|m| m.ns).collect();
        chunk_infos.push((
            chunk_pos,
            *times.iter().min().unwrap(),
            *times.iter().max().unwrap(),
            index
                .iter()
                .map(|(c, e)| (*c, e.len() as u32))
                .collect::<Vec<_>>(),
        ));
    }
    let index_pos = (start + body.len()) as u64;
    for (id, (topic, tp)) in topics.iter().enumerate() {
        body.extend(connection(id as u32, topic, tp));
    }
    for (pos, t_start, t_end, counts) in &chunk_infos {
        let data: Vec<u8> = counts
            .iter()
            .flat_map(|(c, n)| [c.to_le_bytes(), n.to_le_bytes()].concat())
            .collect();
        body.extend(record(
            &[
                ("op", vec![0x06]),
                ("ver", 1u32.to_le_bytes().to_vec()),
                ("chunk_pos", pos.to_le_bytes().to_vec()),
                ("start_time", time(*t_start)),
                ("end_time", time(*t_end)),
                ("count", (counts.len() as u32).to_le_bytes().to_vec()),
            ],
            &data,
        ));
    }
    let mut file = b"#ROSBAG V2.0\n".to_vec();
    file.extend(record(
        &header_fields(index_pos, chunk_infos.len() as u32),
        &header_pad,
    ));
    assert_eq!(file.len(), start);
    file.extend(body);
    std::fs::write(path, file).unwrap();
}

// ---- ROS1 messages -------------------------------------------------------------------------

fn ros_string(s: &str) -> Vec<u8> {
    [
        (s.len() as u32).to_le_bytes().to_vec(),
        s.as_bytes().to_vec(),
    ]
    .concat()
}

fn ros_header(ns: u64) -> Vec<u8> {
    [0u32.to_le_bytes().to_vec(), time(ns), ros_string("frame")].concat()
}

fn image(ns: u64, width: u32, height: u32, encoding: &str, step: u32, pixels: &[u8]) -> Vec<u8> {
    [
        ros_header(ns),
        height.to_le_bytes().to_vec(),
        width.to_le_bytes().to_vec(),
        ros_string(encoding),
        vec![0u8],
        step.to_le_bytes().to_vec(),
        (pixels.len() as u32).to_le_bytes().to_vec(),
        pixels.to_vec(),
    ]
    .concat()
}

fn camera_info(width: u32, height: u32, fx: f64, cx: f64, cy: f64) -> Vec<u8> {
    let f64s = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    [
        ros_header(0),
        height.to_le_bytes().to_vec(),
        width.to_le_bytes().to_vec(),
        ros_string("Brown Conrady"),
        5u32.to_le_bytes().to_vec(),
        f64s(&[0.0; 5]),
        f64s(&[fx, 0.0, cx, 0.0, fx, cy, 0.0, 0.0, 1.0]),
        f64s(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
        f64s(&[fx, 0.0, cx, 0.0, 0.0, fx, cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
        [0u32; 6].iter().flat_map(|v| v.to_le_bytes()).collect(),
        vec![0u8],
    ]
    .concat()
}

fn transform(t: DVec3, q: DQuat) -> Vec<u8> {
    [t.x, t.y, t.z, q.x, q.y, q.z, q.w]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}

fn msg(topic: &str, tp: &'static str, ns: u64, data: Vec<u8>) -> Msg {
    Msg {
        topic: topic.into(),
        tp,
        ns,
        data,
    }
}

// ---- the take ------------------------------------------------------------------------------

fn photos() -> Vec<PathBuf> {
    let (src, dst) = (common::photo("handSrc.jpg"), common::photo("handDst.jpg"));
    vec![src.clone(), dst.clone(), src, dst]
}

fn depth_mm(frame: usize) -> u16 {
    500 + 20 * frame as u16
}

fn depth_pixels(mm: u16) -> Vec<u8> {
    (0..320 * 240).flat_map(|_| mm.to_le_bytes()).collect()
}

/// The rig's rotation (colour → depth), written as rgbd.json rows from cos/sin directly.
fn rotation_rows() -> [[f64; 3]; 3] {
    let (s, c) = YAW_DEG.to_radians().sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

/// The frame folder of the take: the same frames and rig as [`realsense_messages`].
fn folder_take(dir: &Path) {
    std::fs::create_dir_all(dir.join("colour")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let r = rotation_rows();
    std::fs::write(
        dir.join("rgbd.json"),
        format!(
            r#"{{"format_version": 1, "fps": 30,
 "colour": {{"fx": 600, "fy": 600, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}},
 "depth": {{"fx": 300, "fy": 300, "cx": 159.5, "cy": 119.5, "width": 320, "height": 240, "depth_scale": 0.001}},
 "colour_to_depth": {{"rotation": {r:?}, "translation": [{}, 0, 0]}}}}"#,
            -BASELINE
        ),
    )
    .unwrap();
    for (i, photo) in photos().iter().enumerate() {
        std::fs::copy(photo, dir.join(format!("colour/{i:06}.jpg"))).unwrap();
        let mut depth = mimic_learn::camera::DepthImage::zeros(320, 240);
        depth.data.iter_mut().for_each(|d| *d = depth_mm(i));
        std::fs::write(dir.join(format!("depth/{i:06}.png")), depth.encode_png()).unwrap();
    }
}

/// The messages the RealSense SDK records for the take: static info first, then colour frames
/// (odd ones bgr8) and depth frames 4 ms after each, interleaved in time.
fn realsense_messages() -> Vec<Msg> {
    // tf is from the reference (depth) stream to each stream: depth → colour, the inverse of
    // the rig's colour → depth.
    let r = rotation_rows();
    let colour_to_depth = DAffine3::from_mat3_translation(
        DMat3::from_cols_array_2d(&r).transpose(),
        DVec3::new(-BASELINE, 0.0, 0.0),
    );
    let depth_to_colour = colour_to_depth.inverse();
    let q = DQuat::from_mat3(&depth_to_colour.matrix3);
    let mut msgs = vec![
        msg(
            COLOUR_INFO,
            "sensor_msgs/CameraInfo",
            T0_NS,
            camera_info(640, 480, 600.0, 319.5, 239.5),
        ),
        msg(
            DEPTH_INFO,
            "sensor_msgs/CameraInfo",
            T0_NS,
            camera_info(320, 240, 300.0, 159.5, 119.5),
        ),
        msg(
            DEPTH_UNITS,
            "std_msgs/Float32",
            T0_NS,
            0.001f32.to_le_bytes().to_vec(),
        ),
        msg(
            COLOUR_TF,
            "geometry_msgs/Transform",
            T0_NS,
            transform(depth_to_colour.translation, q),
        ),
        msg(
            DEPTH_TF,
            "geometry_msgs/Transform",
            T0_NS,
            transform(DVec3::ZERO, DQuat::IDENTITY),
        ),
    ];
    for (i, photo) in photos().iter().enumerate() {
        let ns = T0_NS + i as u64 * PERIOD_NS;
        let rgb = read_rgb(photo).unwrap();
        let (encoding, pixels) = if i % 2 == 1 {
            let bgr: Vec<u8> = rgb
                .data
                .chunks_exact(3)
                .flat_map(|p| [p[2], p[1], p[0]])
                .collect();
            ("bgr8", bgr)
        } else {
            ("rgb8", rgb.data)
        };
        msgs.push(msg(
            REALSENSE_COLOUR_TOPIC,
            "sensor_msgs/Image",
            ns,
            image(ns, 640, 480, encoding, 640 * 3, &pixels),
        ));
        let dns = ns + 4_000_000;
        msgs.push(msg(
            REALSENSE_DEPTH_TOPIC,
            "sensor_msgs/Image",
            dns,
            image(dns, 320, 240, "16UC1", 640, &depth_pixels(depth_mm(i))),
        ));
    }
    msgs
}

fn open_bag(path: &Path) -> Result<RosBagInput, mimic_track::TrackError> {
    RosBagInput::open(path, &BagTopics::default())
}

#[test]
fn a_realsense_bag_reads_as_the_frame_folder_of_the_same_frames_and_tracks_the_same() {
    let tmp = tempfile::tempdir().unwrap();
    let bag_path = tmp.path().join("take.bag");
    write_bag(&bag_path, &realsense_messages(), 3);
    folder_take(&tmp.path().join("take"));
    let bag = open_bag(&bag_path).unwrap();
    let folder = FrameFolder::open(&tmp.path().join("take")).unwrap();
    assert!(bag.dropped().is_empty(), "{:?}", bag.dropped());
    assert_eq!(bag.len(), 4);
    let (b, f) = (bag.rig(), FrameSource::rig(&folder));
    assert_eq!((b.colour, b.depth), (f.colour, f.depth));
    assert!(
        b.colour_to_depth.abs_diff_eq(f.colour_to_depth, 1e-12),
        "{:?} vs {:?}",
        b.colour_to_depth,
        f.colour_to_depth
    );
    assert!((bag.fps() - 30.0).abs() < 1e-3, "{}", bag.fps());
    for (i, (bf, ff)) in bag.frames().zip(folder.frames()).enumerate() {
        let (bf, ff) = (bf.unwrap(), ff.unwrap());
        assert!(bf.colour == ff.colour, "frame {i}: colour differs");
        assert!(bf.depth.data == ff.depth.data, "frame {i}: depth differs");
        assert_eq!(bf.depth.data[0], depth_mm(i));
        assert!(
            (bf.t - ff.t).abs() < 1e-6,
            "frame {i}: t {} vs {}",
            bf.t,
            ff.t
        );
    }
    assert_eq!(bag.frames().count(), 4);

    let (out_bag, out_folder) = (tmp.path().join("rec_bag"), tmp.path().join("rec_folder"));
    let s = common::track(&bag, &out_bag);
    common::track(&folder, &out_folder);
    assert_eq!((s.frames, s.frames_with_hand), (4, 4));
    let (rb, rf) = (
        read_recording(&out_bag).unwrap(),
        read_recording(&out_folder).unwrap(),
    );
    assert_eq!(rb.frames.len(), 4);
    for (i, (a, b)) in rb.frames.iter().zip(&rf.frames).enumerate() {
        assert_eq!(
            a.landmarks, b.landmarks,
            "frame {i}: world landmarks differ"
        );
        let (pa, pb) = (a.image.unwrap(), b.image.unwrap());
        for (p, q) in pa.iter().zip(pb.iter()) {
            assert!(
                (*p - *q).length() < 1e-6,
                "frame {i}: depth pixel {p:?} vs {q:?}"
            );
        }
        assert!((a.t - b.t).abs() < 1e-6);
    }
    // The depth frames written are the bag's (encoded anew), read back by mimic-learn.
    let depth =
        mimic_learn::camera::DepthImage::read_png(&mimic_learn::io::depth_path(&out_bag, 3))
            .unwrap();
    assert_eq!(depth.data[0], depth_mm(3));
}

#[test]
fn frames_are_paired_by_time_and_unpaired_ones_are_reported_not_shifted() {
    let tmp = tempfile::tempdir().unwrap();
    let mut msgs = realsense_messages();
    // The depth frame of colour frame 2 comes 20 ms after it (over half a period: nearest, but
    // no partner), and a depth frame comes a period before colour frame 0.
    let on_time = T0_NS + 2 * PERIOD_NS + 4_000_000;
    for m in msgs
        .iter_mut()
        .filter(|m| m.topic == REALSENSE_DEPTH_TOPIC && m.ns == on_time)
    {
        let late = on_time + 16_000_000;
        m.ns = late;
        m.data = image(late, 320, 240, "16UC1", 640, &depth_pixels(depth_mm(2)));
    }
    let early = T0_NS - PERIOD_NS + 4_000_000;
    msgs.insert(
        5,
        msg(
            REALSENSE_DEPTH_TOPIC,
            "sensor_msgs/Image",
            early,
            image(early, 320, 240, "16UC1", 640, &depth_pixels(1)),
        ),
    );
    let path = tmp.path().join("gaps.bag");
    write_bag(&path, &msgs, 4);
    let bag = open_bag(&path).unwrap();
    assert_eq!(bag.len(), 3);
    let dropped = bag.dropped();
    assert_eq!(dropped.len(), 3, "{dropped:?}");
    assert!(
        dropped[0]
            .starts_with("colour frame 2 on /device_0/sensor_1/Color_0/image/data at 0.0667 s")
            && dropped[0].ends_with("(nearest 20.0 ms away)"),
        "{dropped:?}"
    );
    assert!(
        dropped[1]
            .starts_with("depth frame 0 on /device_0/sensor_0/Depth_0/image/data at -0.0293 s"),
        "{dropped:?}"
    );
    assert!(
        dropped[2]
            .starts_with("depth frame 3 on /device_0/sensor_0/Depth_0/image/data at 0.0867 s"),
        "{dropped:?}"
    );
    let frames: Vec<_> = bag.frames().map(|f| f.unwrap()).collect();
    let times: Vec<f64> = frames.iter().map(|f| f.t).collect();
    for (t, want) in times.iter().zip([0.0, 1.0 / 30.0, 3.0 / 30.0]) {
        assert!((t - want).abs() < 1e-6, "{times:?}");
    }
    let depths: Vec<u16> = frames.iter().map(|f| f.depth.data[0]).collect();
    assert_eq!(depths, [depth_mm(0), depth_mm(1), depth_mm(3)]);
    // The report reaches the recording.
    let out = tmp.path().join("rec");
    let s = common::track(&bag, &out);
    assert_eq!(s.dropped, dropped);
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("recording.json")).unwrap())
            .unwrap();
    assert_eq!(meta["dropped"].as_array().unwrap().len(), 3);
    let rec = read_recording(&out).unwrap();
    assert!((rec.frames[2].t - 0.1).abs() < 1e-6, "{}", rec.frames[2].t);
}

#[test]
fn depth_units_and_topic_overrides_are_read() {
    let tmp = tempfile::tempdir().unwrap();
    let mut msgs = realsense_messages();
    for m in &mut msgs {
        if m.topic == DEPTH_UNITS {
            m.data = 0.000_25f32.to_le_bytes().to_vec();
        }
    }
    let path = tmp.path().join("units.bag");
    write_bag(&path, &msgs, 5);
    assert_eq!(open_bag(&path).unwrap().rig().depth.depth_scale, 0.000_25);
    // Without the option: the SDK's default millimetres.
    msgs.retain(|m| m.topic != DEPTH_UNITS);
    write_bag(&path, &msgs, 5);
    assert_eq!(open_bag(&path).unwrap().rig().depth.depth_scale, 0.001);
    // librealsense 2.x also appends the units to each depth image.
    let mut appended = msgs.clone();
    for m in appended
        .iter_mut()
        .filter(|m| m.topic == REALSENSE_DEPTH_TOPIC)
    {
        m.data.extend(0.000_1f32.to_le_bytes());
    }
    write_bag(&path, &appended, 5);
    let bag = open_bag(&path).unwrap();
    assert_eq!(bag.rig().depth.depth_scale, 0.000_1);
    assert_eq!(
        bag.frames().next().unwrap().unwrap().depth.data[0],
        depth_mm(0)
    );
    // A plain ROS1 layout: image topics named, camera_info and tf beside them.
    let rename = |t: &str| {
        t.replace(
            "/device_0/sensor_1/Color_0/image/data",
            "/cam/color/image_raw",
        )
        .replace(
            "/device_0/sensor_1/Color_0/info/camera_info",
            "/cam/color/camera_info",
        )
        .replace("/device_0/sensor_1/Color_0/tf/0", "/cam/color/tf/0")
        .replace(
            "/device_0/sensor_0/Depth_0/image/data",
            "/cam/depth/image_raw",
        )
        .replace(
            "/device_0/sensor_0/Depth_0/info/camera_info",
            "/cam/depth/camera_info",
        )
        .replace("/device_0/sensor_0/Depth_0/tf/0", "/cam/depth/tf/0")
    };
    for m in &mut msgs {
        m.topic = rename(&m.topic);
    }
    let plain = tmp.path().join("plain.bag");
    write_bag(&plain, &msgs, 5);
    let err = open_bag(&plain).unwrap_err().to_string();
    assert!(
        err.contains("no colour topic /device_0/sensor_1/Color_0/image/data")
            && err.contains("/cam/color/image_raw"),
        "{err}"
    );
    let topics = BagTopics {
        colour: Some("/cam/color/image_raw".into()),
        depth: Some("/cam/depth/image_raw".into()),
    };
    let bag = RosBagInput::open(&plain, &topics).unwrap();
    assert_eq!(bag.len(), 4);
    assert_eq!(bag.rig().colour.fx, 600.0);
}

fn bad_bag(edit: impl FnOnce(&mut Vec<Msg>)) -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let mut msgs = realsense_messages();
    edit(&mut msgs);
    let path = tmp.path().join("bad.bag");
    write_bag(&path, &msgs, 3);
    (tmp, path)
}

#[test]
fn a_truncated_bag_is_an_error_naming_the_file() {
    let (_tmp, path) = bad_bag(|_| {});
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = open_bag(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.bag") && err.contains("truncated"),
        "{err}"
    );
    // Cut inside the index: the chunk section is whole, the index is not.
    std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
    let err = open_bag(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.bag") && err.contains("truncated index"),
        "{err}"
    );
    std::fs::write(&path, b"#ROSBAG V2.0\n").unwrap();
    let err = open_bag(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.bag") && err.contains("truncated"),
        "{err}"
    );
}

#[test]
fn a_bag_without_the_depth_topic_names_the_topic() {
    let (_tmp, path) = bad_bag(|m| m.retain(|m| m.topic != REALSENSE_DEPTH_TOPIC));
    let err = open_bag(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.bag")
            && err.contains("no depth topic /device_0/sensor_0/Depth_0/image/data"),
        "{err}"
    );
}

#[test]
fn a_bag_without_camera_info_names_the_topic() {
    let (_tmp, path) = bad_bag(|m| m.retain(|m| m.topic != DEPTH_INFO));
    let err = open_bag(&path).unwrap_err().to_string();
    assert!(err.contains("bad.bag") && err.contains(DEPTH_INFO), "{err}");
    let (_tmp, path) = bad_bag(|m| m.retain(|m| m.topic != COLOUR_TF));
    let err = open_bag(&path).unwrap_err().to_string();
    assert!(
        err.contains("no colour extrinsic") && err.contains("/device_0/sensor_1/Color_0/tf/"),
        "{err}"
    );
}

#[test]
fn a_wrong_encoding_names_the_topic_and_frame() {
    let (_tmp, path) = bad_bag(|msgs| {
        let depth1 = T0_NS + PERIOD_NS + 4_000_000;
        for m in msgs.iter_mut().filter(|m| m.ns == depth1) {
            m.data = image(depth1, 320, 240, "mono8", 320, &[0u8; 320 * 240]);
        }
    });
    let err = open_bag(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.bag")
            && err.contains("frame 1")
            && err.contains(REALSENSE_DEPTH_TOPIC)
            && err.contains("encoding 'mono8'"),
        "{err}"
    );
    let (_tmp, path) = bad_bag(|msgs| {
        for m in msgs
            .iter_mut()
            .filter(|m| m.ns == T0_NS && m.topic == REALSENSE_COLOUR_TOPIC)
        {
            m.data = image(T0_NS, 640, 480, "yuv422", 1280, &vec![0u8; 1280 * 480]);
        }
    });
    let err = open_bag(&path).unwrap_err().to_string();
    assert!(
        err.contains("frame 0") && err.contains(REALSENSE_COLOUR_TOPIC) && err.contains("yuv422"),
        "{err}"
    );
}

#[test]
fn an_unclosed_bag_without_an_index_says_how_to_repair_it() {
    let (_tmp, path) = bad_bag(|_| {});
    let mut bytes = std::fs::read(&path).unwrap();
    // index_pos sits after "#ROSBAG V2.0\n", the header length and the op field.
    let at = bytes.windows(10).position(|w| w == b"index_pos=").unwrap() + 10;
    bytes[at..at + 8].copy_from_slice(&0u64.to_le_bytes());
    std::fs::write(&path, bytes).unwrap();
    let err = open_bag(&path).unwrap_err().to_string();
    assert!(
        err.contains("not closed") && err.contains("rosbag reindex"),
        "{err}"
    );
}
