//! TCP poses from MCAP files: a ROS 2 bag's `geometry_msgs/msg/PoseStamped` topic (written here
//! with the `mcap` crate and CDR encoded by hand, independently of the reader) and mimic's own
//! pose channels learn to the same skill as the same poses from pose CSVs; bad files are
//! refused with the file and the topic named.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use mimic_learn::pipeline::{learn_skill, Input, LearnConfig, Learned};
use mimic_mcap::message::{Pose, PoseInFrame, Timestamp};
use mimic_mcap::{Channel, Recording};
use nalgebra::UnitQuaternion;

const SAMPLES: usize = 150;
const DT_NS: u64 = 10_000_000;
const EPOCH_NS: u64 = 1_700_000_000_123_000_000;

/// Demonstration `d`, sample `k`: stamp (ns) and pose (position, quaternion x, y, z, w with a
/// norm a little off 1, as real recordings store them).
fn sample(d: usize, k: usize) -> (u64, [f64; 3], [f64; 4]) {
    let s = k as f64 / (SAMPLES - 1) as f64;
    let a = std::f64::consts::PI * s;
    let spread = 0.004 * d as f64;
    let p = [
        0.45 + 0.08 * a.cos() + spread,
        0.1 * a.sin() - spread,
        0.05 + 0.03 * s * (1.0 - s),
    ];
    let q = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.2 * s, 0.3 * a.sin());
    let n = 1.0 + 1e-4 * (k % 3) as f64;
    (
        EPOCH_NS + k as u64 * DT_NS + d as u64 * 7,
        p,
        [q.i * n, q.j * n, q.k * n, q.w * n],
    )
}

/// `geometry_msgs/msg/PoseStamped` in little-endian classic CDR: 4-byte encapsulation header,
/// then the fields with each 8-byte value aligned to 8 from the start of the body.
fn cdr_pose_stamped(stamp_ns: u64, frame: &str, p: [f64; 3], q: [f64; 4]) -> Vec<u8> {
    let mut body = Vec::new();
    body.extend_from_slice(&((stamp_ns / 1_000_000_000) as i32).to_le_bytes());
    body.extend_from_slice(&((stamp_ns % 1_000_000_000) as u32).to_le_bytes());
    body.extend_from_slice(&(frame.len() as u32 + 1).to_le_bytes());
    body.extend_from_slice(frame.as_bytes());
    body.push(0);
    while body.len() % 8 != 0 {
        body.push(0);
    }
    for v in p.iter().chain(&q) {
        body.extend_from_slice(&v.to_le_bytes());
    }
    let mut out = vec![0x00, 0x01, 0x00, 0x00];
    out.extend(body);
    out
}

const POSE_STAMPED_DEF: &str = "std_msgs/Header header\ngeometry_msgs/Pose pose\n";

/// A ROS 2-style bag: the demonstration on `/teleop/tcp`, plus a log topic and, with
/// `second_pose_topic`, the same poses on `/teleop/tcp_filtered`.
fn write_bag(path: &Path, d: usize, second_pose_topic: bool) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(file)
        .unwrap();
    let pose_schema = w
        .add_schema(
            "geometry_msgs/msg/PoseStamped",
            "ros2msg",
            POSE_STAMPED_DEF.as_bytes(),
        )
        .unwrap();
    let log_schema = w
        .add_schema(
            "rcl_interfaces/msg/Log",
            "ros2msg",
            b"uint8 level\nstring msg\n",
        )
        .unwrap();
    let meta = BTreeMap::new();
    let tcp = w
        .add_channel(pose_schema, "/teleop/tcp", "cdr", &meta)
        .unwrap();
    let log = w.add_channel(log_schema, "/rosout", "cdr", &meta).unwrap();
    let filtered = second_pose_topic.then(|| {
        w.add_channel(pose_schema, "/teleop/tcp_filtered", "cdr", &meta)
            .unwrap()
    });
    for k in 0..SAMPLES {
        let (t, p, q) = sample(d, k);
        let header = |channel_id, sequence| mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: t + 500,
            publish_time: t,
        };
        let data = cdr_pose_stamped(t, "base_link", p, q);
        w.write_to_known_channel(&header(tcp, k as u32), &data)
            .unwrap();
        if let Some(f) = filtered {
            w.write_to_known_channel(&header(f, k as u32), &data)
                .unwrap();
        }
        if k % 50 == 0 {
            w.write_to_known_channel(&header(log, k as u32), &[0, 1, 0, 0, 20, 0, 0, 0])
                .unwrap();
        }
    }
    w.finish().unwrap();
}

/// The same demonstration as a pose CSV, times as the MCAP reader takes them (seconds from the
/// first stamp), every value written so that it reads back exactly.
fn write_csv(path: &Path, d: usize) {
    let mut f = std::fs::File::create(path).unwrap();
    writeln!(f, "t,x,y,z,qw,qx,qy,qz").unwrap();
    let t0 = sample(d, 0).0;
    for k in 0..SAMPLES {
        let (t, p, q) = sample(d, k);
        let ts = (t - t0) as f64 / 1e9;
        writeln!(
            f,
            "{ts},{},{},{},{},{},{},{}",
            p[0], p[1], p[2], q[3], q[0], q[1], q[2]
        )
        .unwrap();
    }
}

fn learn(inputs: &[Input]) -> Learned {
    learn_skill("teleop", inputs, &LearnConfig::default()).unwrap()
}

fn assert_same_skill(a: &Learned, b: &Learned) {
    let phases: Vec<f64> = (0..50).map(|i| i as f64 / 49.0).collect();
    assert_eq!(
        a.promp.mean_trajectory(&phases),
        b.promp.mean_trajectory(&phases)
    );
    assert_eq!(
        a.promp.std_trajectory(&phases),
        b.promp.std_trajectory(&phases)
    );
    assert_eq!(a.skill.duration_s, b.skill.duration_s);
    assert_eq!(a.prepared.demos, b.prepared.demos);
}

fn csv_inputs(dir: &Path) -> Vec<Input> {
    (0..3)
        .map(|d| {
            let p = dir.join(format!("demo_{d}.csv"));
            write_csv(&p, d);
            Input::Poses(p)
        })
        .collect()
}

#[test]
fn a_ros2_pose_stamped_topic_learns_the_skill_its_poses_give_as_csv() {
    let dir = tempfile::tempdir().unwrap();
    let bags: Vec<Input> = (0..3)
        .map(|d| {
            let p = dir.path().join(format!("bag_{d}.mcap"));
            write_bag(&p, d, false);
            Input::Mcap {
                path: p,
                topic: None,
            }
        })
        .collect();
    let from_bags = learn(&bags);
    let from_csv = learn(&csv_inputs(dir.path()));
    assert_same_skill(&from_bags, &from_csv);
    assert!(from_bags.prepared.sources[0].ends_with("bag_0.mcap#/teleop/tcp"));
}

#[test]
fn with_several_pose_topics_the_topic_is_chosen_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let bags: Vec<PathBuf> = (0..3)
        .map(|d| {
            let p = dir.path().join(format!("bag_{d}.mcap"));
            write_bag(&p, d, true);
            p
        })
        .collect();
    let without = learn_skill(
        "teleop",
        &[Input::Mcap {
            path: bags[0].clone(),
            topic: None,
        }],
        &LearnConfig::default(),
    )
    .unwrap_err()
    .to_string();
    assert!(without.contains("bag_0.mcap"), "{without}");
    assert!(without.contains("several pose topics"), "{without}");
    assert!(without.contains("--topic"), "{without}");
    let chosen: Vec<Input> = bags
        .iter()
        .map(|p| Input::Mcap {
            path: p.clone(),
            topic: Some("/teleop/tcp_filtered".into()),
        })
        .collect();
    assert_same_skill(&learn(&chosen), &learn(&csv_inputs(dir.path())));
}

#[test]
fn a_mimic_recording_learns_from_its_actual_tcp() {
    let dir = tempfile::tempdir().unwrap();
    let inputs: Vec<Input> = (0..3)
        .map(|d| {
            let path = dir.path().join(format!("run_{d}.mcap"));
            let mut rec = Recording::create(&path).unwrap();
            for k in 0..SAMPLES {
                let (t, p, q) = sample(d, k);
                let pose = |shift: f64| PoseInFrame {
                    timestamp: Timestamp::from_nanos(t),
                    frame_id: "world".into(),
                    pose: Pose {
                        position: [p[0] + shift, p[1], p[2]].into(),
                        orientation: mimic_mcap::message::Quaternion {
                            x: q[0],
                            y: q[1],
                            z: q[2],
                            w: q[3],
                        },
                    },
                };
                rec.write(Channel::TcpActual, t, &pose(0.0)).unwrap();
                // The commanded pose differs: reading it instead would learn another skill.
                rec.write(Channel::TcpCommanded, t, &pose(0.01)).unwrap();
            }
            rec.finish().unwrap();
            Input::Mcap { path, topic: None }
        })
        .collect();
    assert_same_skill(&learn(&inputs), &learn(&csv_inputs(dir.path())));
}

fn error_of(path: &Path, topic: Option<&str>) -> String {
    mimic_learn::io::read_pose_mcap(path, topic)
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_mcap_files_are_refused_naming_the_file_and_the_topic() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    write_bag(&good, 0, false);

    let bytes = std::fs::read(&good).unwrap();
    let cut = dir.path().join("truncated.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let e = error_of(&cut, None);
    assert!(
        e.contains("truncated.mcap") && e.contains("not a readable MCAP file"),
        "{e}"
    );

    let e = error_of(&good, Some("/nope"));
    assert!(e.contains("good.mcap") && e.contains("\"/nope\""), "{e}");
    assert!(
        e.contains("/teleop/tcp (geometry_msgs/msg/PoseStamped)"),
        "{e}"
    );

    let e = error_of(&good, Some("/rosout"));
    assert!(
        e.contains("\"/rosout\"") && e.contains("rcl_interfaces/msg/Log"),
        "{e}"
    );

    // No pose topic at all.
    let no_poses = dir.path().join("no_poses.mcap");
    write_topic(
        &no_poses,
        ("rcl_interfaces/msg/Log", b"uint8 level\n"),
        "/rosout",
        &[vec![0, 1, 0, 0, 20]],
    );
    let e = error_of(&no_poses, None);
    assert!(
        e.contains("no_poses.mcap") && e.contains("no pose topic") && e.contains("/rosout"),
        "{e}"
    );

    // A pose topic with no message.
    let empty = dir.path().join("empty.mcap");
    write_pose_messages(&empty, &[]);
    let e = error_of(&empty, Some("/teleop/tcp"));
    assert!(
        e.contains("empty.mcap") && e.contains("\"/teleop/tcp\" holds no message"),
        "{e}"
    );

    // A message cut short, and a quaternion that is not one.
    let ok = |t| cdr_pose_stamped(t, "base", [0.5, 0.0, 0.1], [0.0, 0.0, 0.0, 1.0]);
    let cut_msg = dir.path().join("cut_message.mcap");
    write_pose_messages(&cut_msg, &[ok(1_000), ok(2_000), ok(3_000)[..30].to_vec()]);
    let e = error_of(&cut_msg, None);
    assert!(
        e.contains("cut_message.mcap")
            && e.contains("message 2")
            && e.contains("truncated at pose.position"),
        "{e}"
    );
    let bad_q = dir.path().join("bad_quaternion.mcap");
    let three = cdr_pose_stamped(2_000, "base", [0.5, 0.0, 0.1], [0.0, 0.0, 0.0, 3.0]);
    write_pose_messages(&bad_q, &[ok(1_000), three, ok(3_000)]);
    let e = error_of(&bad_q, None);
    assert!(
        e.contains("bad_quaternion.mcap")
            && e.contains("\"/teleop/tcp\", message 1")
            && e.contains("norm 3.000"),
        "{e}"
    );
    let backwards = dir.path().join("backwards.mcap");
    write_pose_messages(&backwards, &[ok(2_000), ok(1_000)]);
    let e = error_of(&backwards, None);
    assert!(
        e.contains("backwards.mcap") && e.contains("message 1") && e.contains("does not increase"),
        "{e}"
    );
}

/// An MCAP file with `messages` on one PoseStamped topic, `/teleop/tcp`.
fn write_pose_messages(path: &Path, messages: &[Vec<u8>]) {
    write_topic(
        path,
        ("geometry_msgs/msg/PoseStamped", POSE_STAMPED_DEF.as_bytes()),
        "/teleop/tcp",
        messages,
    );
}

/// An MCAP file with `messages` (CDR) on one `topic` of the ROS 2 message type `schema`
/// (name, definition); message k is logged at k ns.
fn write_topic(path: &Path, schema: (&str, &[u8]), topic: &str, messages: &[Vec<u8>]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::Writer::new(file).unwrap();
    let s = w.add_schema(schema.0, "ros2msg", schema.1).unwrap();
    let c = w.add_channel(s, topic, "cdr", &BTreeMap::new()).unwrap();
    for (k, data) in messages.iter().enumerate() {
        let h = mcap::records::MessageHeader {
            channel_id: c,
            sequence: k as u32,
            log_time: k as u64,
            publish_time: k as u64,
        };
        w.write_to_known_channel(&h, data).unwrap();
    }
    w.finish().unwrap();
}
