//! Property tests of every reader a user's files reach: recording folders (keypoints.jsonl,
//! camera.json, table.json, depth PNGs), pose CSVs, LASA CSVs and MCAP files (a ROS 2 bag's
//! PoseStamped topic in CDR). Whatever the bytes, a reader
//! returns demonstrations or an error that names the file (or the recording), never a panic; and
//! what it accepts goes through the rest of the pipeline without a panic either.
//!
//! Inputs start from valid files (a synthetic recording, a small pose and LASA CSV) and get bytes
//! replaced, inserted or deleted. `./x test` runs the default number of cases; `./x fuzz` sets
//! `PROPTEST_CASES` much higher.

use std::path::Path;
use std::sync::OnceLock;

use mimic_learn::pipeline::{self, Input, PrepareOptions};
use mimic_synth::{self as synth, SynthOptions, Task};
use proptest::prelude::*;

/// A valid synthetic recording, written once per test process.
fn template() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir");
        let demo = synth::generate(Task::Digit(1), 0, &SynthOptions::default());
        synth::write_recording(&demo, dir.path()).expect("synthetic recording");
        dir
    })
    .path()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// One edit of a byte string: (position fraction, bytes to write, bytes to delete).
type Edit = (f64, Vec<u8>, usize);

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let bytes = prop_oneof![
        prop::collection::vec(any::<u8>(), 0..8),
        Just(b"NaN".to_vec()),
        Just(b"-1e999".to_vec()),
        Just(b"null".to_vec()),
        Just(b",".to_vec()),
        Just(b"\n".to_vec()),
        Just(b"\"left\"".to_vec()),
        Just(b"[]".to_vec()),
        Just(b"0".to_vec()),
    ];
    prop::collection::vec((0.0..1.0f64, bytes, 0usize..16), 1..5)
}

fn mutate(mut b: Vec<u8>, edits: &[Edit]) -> Vec<u8> {
    for (at, ins, del) in edits {
        let i = ((b.len() as f64) * at) as usize;
        let end = (i + del).min(b.len());
        b.splice(i.min(b.len())..end, ins.iter().copied());
    }
    b
}

/// An error of a reader must say where: the path of the file or of the recording folder.
fn names_a_place(e: &str, dir: &Path) -> bool {
    e.contains(&dir.display().to_string())
}

fn learn_if_readable(inputs: &[Input]) -> Result<(), String> {
    // Any input that reads must go through the rest of the pipeline without a panic.
    let mut all = inputs.to_vec();
    all.extend_from_slice(inputs);
    match pipeline::prepare(&all, &PrepareOptions::default()) {
        Ok(p) => {
            for d in &p.demos {
                if !d.y.iter().all(|v| v.is_finite()) {
                    return Err("prepared demonstrations contain a non-finite value".into());
                }
            }
            Ok(())
        }
        Err(_) => Ok(()),
    }
}

const RECORDING_FILES: [&str; 4] = [
    "keypoints.jsonl",
    "camera.json",
    "table.json",
    "depth/000010.png",
];

/// Recording cases copy a whole folder: fewer by default, `PROPTEST_CASES` when set.
fn recording_cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(recording_cases()))]

    #[test]
    fn mutated_recordings_never_panic(file in 0..RECORDING_FILES.len(), e in edits()) {
        let work = tempfile::tempdir().unwrap();
        let dir = work.path().join("rec");
        copy_dir(template(), &dir);
        let path = dir.join(RECORDING_FILES[file]);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, mutate(bytes, &e)).unwrap();
        let input = Input::Recording(dir.clone());
        match pipeline::read_input(&input, &PrepareOptions::default()) {
            Ok(raw) => {
                prop_assert_eq!(raw.len(), 1);
                prop_assert!(learn_if_readable(&[input]).is_ok());
            }
            Err(err) => {
                let msg = err.to_string();
                prop_assert!(names_a_place(&msg, &dir), "{}", msg);
            }
        }
    }
}

proptest! {
    #[test]
    fn mutated_pose_csvs_never_panic(e in edits()) {
        let work = tempfile::tempdir().unwrap();
        let path = work.path().join("poses.csv");
        let mut text = String::from("demo,t,x,y,z,qw,qx,qy,qz\n");
        for d in 0..2 {
            for i in 0..30 {
                let s = i as f64 / 29.0;
                text += &format!("{d},{},{},{},0.01,0,1,0,0\n", s * 2.0, 0.5 + 0.05 * s, 0.02 * d as f64);
            }
        }
        std::fs::write(&path, mutate(text.into_bytes(), &e)).unwrap();
        check_csv(Input::Poses(path.clone()), &path)?;
    }

    #[test]
    fn mutated_lasa_csvs_never_panic(e in edits()) {
        let work = tempfile::tempdir().unwrap();
        let path = work.path().join("lasa.csv");
        let mut text = String::from("demo,t,x_mm,y_mm\n");
        for d in 0..2 {
            for i in 0..40 {
                let s = i as f64 / 39.0;
                text += &format!("{d},{},{},{}\n", s * 3.0, -40.0 * (1.0 - s), 10.0 * (s * 3.0).sin() + d as f64);
            }
        }
        std::fs::write(&path, mutate(text.into_bytes(), &e)).unwrap();
        check_csv(Input::Lasa(path.clone()), &path)?;
    }
}

fn check_csv(input: Input, path: &Path) -> Result<(), TestCaseError> {
    match pipeline::read_input(&input, &PrepareOptions::default()) {
        Ok(raw) => {
            prop_assert!(!raw.is_empty());
            prop_assert!(learn_if_readable(&[input]).is_ok());
        }
        Err(err) => {
            let msg = err.to_string();
            prop_assert!(names_a_place(&msg, path), "{}", msg);
        }
    }
    Ok(())
}

/// A small ROS 2-style bag, uncompressed so that edits reach the records and the CDR payloads:
/// 30 `geometry_msgs/msg/PoseStamped` messages on `/tcp` (classic little-endian CDR).
fn bag_bytes() -> Vec<u8> {
    let mut buf = std::io::Cursor::new(Vec::new());
    {
        let mut w = mcap::WriteOptions::new()
            .compression(None)
            .create(&mut buf)
            .unwrap();
        let s = w
            .add_schema(
                "geometry_msgs/msg/PoseStamped",
                "ros2msg",
                b"std_msgs/Header header\ngeometry_msgs/Pose pose\n",
            )
            .unwrap();
        let c = w
            .add_channel(s, "/tcp", "cdr", &Default::default())
            .unwrap();
        for i in 0..30u32 {
            let s = f64::from(i) / 29.0;
            let mut m = vec![0u8, 1, 0, 0];
            m.extend_from_slice(&1i32.to_le_bytes());
            m.extend_from_slice(&(i * 10_000_000).to_le_bytes());
            m.extend_from_slice(&5u32.to_le_bytes());
            m.extend_from_slice(b"base\0");
            // Doubles align to 8 from the first byte after the 4-byte encapsulation header.
            while (m.len() - 4) % 8 != 0 {
                m.push(0);
            }
            for v in [0.5 + 0.05 * s, 0.02 * s, 0.01, 1.0, 0.0, 0.0, 0.0] {
                m.extend_from_slice(&f64::to_le_bytes(v));
            }
            let h = mcap::records::MessageHeader {
                channel_id: c,
                sequence: i,
                log_time: u64::from(i),
                publish_time: 0,
            };
            w.write_to_known_channel(&h, &m).unwrap();
        }
        w.finish().unwrap();
    }
    buf.into_inner()
}

proptest! {
    #[test]
    fn mutated_mcap_files_never_panic(e in edits()) {
        let work = tempfile::tempdir().unwrap();
        let path = work.path().join("bag.mcap");
        std::fs::write(&path, mutate(bag_bytes(), &e)).unwrap();
        let input = Input::Mcap { path: path.clone(), topic: None };
        check_csv(input, &path)?;
    }
}

#[test]
fn the_unmutated_inputs_are_read() {
    let input = Input::Recording(template().to_path_buf());
    assert_eq!(
        pipeline::read_input(&input, &PrepareOptions::default())
            .unwrap()
            .len(),
        1
    );
    let work = tempfile::tempdir().unwrap();
    let bag = work.path().join("bag.mcap");
    std::fs::write(&bag, bag_bytes()).unwrap();
    let raw = pipeline::read_input(
        &Input::Mcap {
            path: bag,
            topic: None,
        },
        &PrepareOptions::default(),
    )
    .unwrap();
    assert_eq!(raw[0].poses.len(), 30);
}
