//! `write_recording` end to end on frame folders made from the photographs, and every kind of
//! bad input: each error names the file and frame, and nothing is left that looks complete.

mod common;

use std::path::{Path, PathBuf};

use mimic_learn::camera::DepthOptions;
use mimic_learn::io::read_recording;
use mimic_track::input::FrameFolder;
use mimic_track::models::{HandModels, LANDMARK_MODEL, PALM_MODEL};
use mimic_track::recording::{incomplete_dir, TableSource};
use mimic_track::tracker::TrackerConfig;
use mimic_track::TrackError;

fn photos() -> Vec<PathBuf> {
    vec![common::photo("handSrc.jpg"), common::photo("handDst.jpg")]
}

fn run(
    input: &Path,
    out: &Path,
    table: &TableSource,
) -> Result<mimic_track::recording::Summary, TrackError> {
    common::track_with(&FrameFolder::open(input)?, table, out)
}

fn assert_nothing_written(out: &Path) {
    assert!(!out.exists(), "{} was written", out.display());
    assert!(
        !incomplete_dir(out).exists(),
        "{} left behind",
        incomplete_dir(out).display()
    );
}

#[test]
fn a_tracked_folder_is_a_recording_mimic_learn_reads_with_registered_pixels() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("take");
    // Depth camera 5 cm to the right; a plane at 0.5 m.
    common::frame_folder(&input, &photos(), 500, 0.05);
    let out = tmp.path().join("rec");
    let table = TableSource::ColourPixels([[100.0, 400.0], [320.0, 400.0], [320.0, 300.0]]);
    let summary = run(&input, &out, &table).unwrap();
    assert_eq!((summary.frames, summary.frames_with_hand), (2, 2));
    let rec = read_recording(&out).unwrap();
    assert_eq!(rec.frames.len(), 2);
    assert!((rec.frames[1].t - 1.0 / 30.0).abs() < 1e-12);
    // The same wrist tracked alone in colour pixels, registered by hand: at z = 0.5 m the depth
    // pixel is ((u − 319.5)·0.5/600 − 0.05)·300/0.5 + 159.5.
    let mut tracker = mimic_track::tracker::Tracker::new(TrackerConfig::default());
    let colour = mimic_track::image::read_rgb(&photos()[0]).unwrap();
    let wrist = tracker
        .update(common::models(), &colour)
        .unwrap()
        .unwrap()
        .pixels[0];
    let image = rec.frames[0].image.unwrap();
    let expect_u = ((wrist[0] as f64 - 319.5) * 0.5 / 600.0 - 0.05) * 300.0 / 0.5 + 159.5;
    let expect_v = (wrist[1] as f64 - 239.5) * 0.5 / 600.0 * 300.0 / 0.5 + 119.5;
    assert!(
        (image[0].x - expect_u).abs() < 1e-3 && (image[0].y - expect_v).abs() < 1e-3,
        "{:?} vs ({expect_u}, {expect_v})",
        image[0]
    );
    // learn's own depth stage puts the palm on the plane (skin at 0.5 m, joints 1 cm behind);
    // the pinch point lies a few cm off the palm in the world landmarks.
    let poses = rec.camera_poses(&DepthOptions::default()).unwrap();
    for pose in &poses {
        let pose = pose.as_ref().unwrap();
        assert!(
            (pose.position.z - 0.51).abs() < 0.05,
            "TCP z {}",
            pose.position.z
        );
    }
    rec.table_frame(None, &DepthOptions::default()).unwrap();
}

#[test]
fn a_corrupt_frame_names_its_file_and_frame_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("take");
    common::frame_folder(&input, &photos(), 500, 0.0);
    let bad = input.join("colour/000001.jpg");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap();
    let out = tmp.path().join("rec");
    let err = run(&input, &out, &TableSource::None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("000001.jpg") && err.contains("frame 1"),
        "{err}"
    );
    assert_nothing_written(&out);
}

#[test]
fn a_corrupt_depth_frame_names_its_file_and_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("take");
    common::frame_folder(&input, &photos(), 500, 0.0);
    std::fs::write(input.join("depth/000001.png"), b"\x89PNG\r\n\x1a\nbroken").unwrap();
    let out = tmp.path().join("rec");
    let err = run(&input, &out, &TableSource::None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("depth/000001.png") && err.contains("frame 1"),
        "{err}"
    );
    assert_nothing_written(&out);
}

#[test]
fn a_missing_depth_frame_is_a_count_mismatch_naming_the_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("take");
    common::frame_folder(&input, &photos(), 500, 0.0);
    std::fs::remove_file(input.join("depth/000001.png")).unwrap();
    let err = FrameFolder::open(&input).unwrap_err().to_string();
    assert!(
        err.contains("2 colour frames but 1 depth frames")
            && err.contains("frame 1 has no depth frame"),
        "{err}"
    );
}

#[test]
fn mismatched_counts_name_the_missing_kind() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("take");
    common::frame_folder(&input, &photos(), 500, 0.0);
    std::fs::remove_file(input.join("colour/000001.jpg")).unwrap();
    let err = FrameFolder::open(&input).unwrap_err().to_string();
    assert!(
        err.contains("1 colour frames but 2 depth frames")
            && err.contains("frame 1 has no colour frame"),
        "{err}"
    );
}

#[test]
fn an_empty_video_is_an_error_naming_the_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("take");
    common::frame_folder(&input, &[], 500, 0.0);
    let err = FrameFolder::open(&input).unwrap_err().to_string();
    assert!(err.contains("colour") && err.contains("empty"), "{err}");
}

#[test]
fn a_video_without_a_hand_is_an_error_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let grey = tmp.path().join("grey.png");
    {
        let file = std::fs::File::create(&grey).unwrap();
        let mut enc = png::Encoder::new(file, 640, 480);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()
            .unwrap()
            .write_image_data(&vec![128u8; 640 * 480 * 3])
            .unwrap();
    }
    let input = tmp.path().join("take");
    common::frame_folder(&input, &[grey.clone(), grey], 500, 0.0);
    let out = tmp.path().join("rec");
    let err = run(&input, &out, &TableSource::None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no hand found in any of its 2 frames") && err.contains("take"),
        "{err}"
    );
    assert_nothing_written(&out);
}

#[test]
fn a_wrong_frame_size_names_the_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("take");
    common::frame_folder(&input, &photos(), 500, 0.0);
    std::fs::write(
        input.join("rgbd.json"),
        common::rig_json(0.0).replace("\"width\": 640", "\"width\": 600"),
    )
    .unwrap();
    let out = tmp.path().join("rec");
    let err = run(&input, &out, &TableSource::None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("000000.jpg") && err.contains("frame 0") && err.contains("640x480"),
        "{err}"
    );
    assert_nothing_written(&out);
}

#[test]
fn missing_or_unreadable_models_name_the_file_and_the_command_that_provisions_them() {
    let tmp = tempfile::tempdir().unwrap();
    let err = HandModels::load(tmp.path()).err().unwrap().to_string();
    assert!(
        err.contains(PALM_MODEL) && err.contains("not found") && err.contains("./x models"),
        "{err}"
    );
    std::fs::write(tmp.path().join(PALM_MODEL), b"not an onnx model").unwrap();
    let err = HandModels::load(tmp.path()).err().unwrap().to_string();
    assert!(
        err.contains(PALM_MODEL) && err.contains("cannot be loaded") && err.contains("./x models"),
        "{err}"
    );
    // A real model under the wrong name loads but does not fit: still refused.
    std::fs::copy(
        mimic_track::models::default_dir().join(LANDMARK_MODEL),
        tmp.path().join(PALM_MODEL),
    )
    .unwrap();
    let err = HandModels::load(tmp.path()).err().unwrap().to_string();
    assert!(
        err.contains(PALM_MODEL) && err.contains("./x models"),
        "{err}"
    );
}

#[test]
fn an_existing_output_is_refused_and_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("take");
    common::frame_folder(&input, &photos(), 500, 0.0);
    let out = tmp.path().join("rec");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "x").unwrap();
    let err = run(&input, &out, &TableSource::None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("already exists"), "{err}");
    assert!(out.join("keep.txt").exists());
}

/// Writes `frames` colour PNGs of handSrc.jpg shifted right by `step` pixels per frame.
fn moving_clip(dir: &Path, frames: usize, step: usize) {
    let photo = mimic_track::image::read_rgb(&photos()[0]).unwrap();
    let tmp = dir.join("src");
    std::fs::create_dir_all(&tmp).unwrap();
    let mut files = Vec::new();
    for k in 0..frames {
        let shift = k * step;
        let mut data = vec![0u8; photo.data.len()];
        for v in 0..photo.height {
            for u in 0..photo.width {
                let from = (v * photo.width + u.saturating_sub(shift)) * 3;
                let to = (v * photo.width + u) * 3;
                data[to..to + 3].copy_from_slice(&photo.data[from..from + 3]);
            }
        }
        let path = tmp.join(format!("{k:03}.png"));
        let mut enc = png::Encoder::new(std::fs::File::create(&path).unwrap(), 640, 480);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header().unwrap().write_image_data(&data).unwrap();
        files.push(path);
    }
    common::frame_folder(&dir.join("take"), &files, 500, 0.0);
}

#[test]
fn a_hand_moving_across_the_image_is_tracked_into_a_path_mimic_learn_learns() {
    // 24 frames, 5 px per frame: 115 px at ~0.51 m with f = 600 px is about 98 mm along camera x.
    let tmp = tempfile::tempdir().unwrap();
    moving_clip(tmp.path(), 24, 5);
    // A table plane 20 cm behind the hand, its normal towards the camera.
    let table = tmp.path().join("table.json");
    std::fs::write(
        &table,
        r#"{"o": [0, 0.1, 0.7], "c": [0.1, 0.1, 0.7], "p": [0.1, 0.0, 0.7]}"#,
    )
    .unwrap();
    let out = tmp.path().join("rec");
    let s = run(&tmp.path().join("take"), &out, &TableSource::File(table)).unwrap();
    assert_eq!((s.frames, s.frames_with_hand), (24, 24));
    assert_eq!(
        s.palm_runs, 1,
        "the palm detector ran again: tracking lost the hand"
    );
    let rec = read_recording(&out).unwrap();
    let poses = rec.camera_poses(&DepthOptions::default()).unwrap();
    let first = poses[0].as_ref().unwrap().position;
    let last = poses[23].as_ref().unwrap().position;
    let moved = last - first;
    let expected = 115.0 * first.z / 600.0;
    println!(
        "TCP moved {:.1} mm along x (expected {:.1}), {:.1} mm along y",
        moved.x * 1e3,
        expected * 1e3,
        moved.y * 1e3
    );
    assert!(
        (moved.x - expected).abs() < 0.1 * expected,
        "moved {moved:?}, expected {expected} along x"
    );
    // Across the image the estimator sees the hand from another angle: its world landmarks
    // (and so the pinch point's offset from the palm) change by a centimetre or two.
    assert!(
        moved.y.abs() < 0.2 * expected && moved.z.abs() < 0.2 * expected,
        "{moved:?}"
    );
    // A second take, slower, and both learned as one skill by mimic-learn as it is.
    let second = tmp.path().join("second");
    moving_clip(&second, 24, 4);
    let out2 = tmp.path().join("rec2");
    run(
        &second.join("take"),
        &out2,
        &TableSource::File(tmp.path().join("table.json")),
    )
    .unwrap();
    let inputs = [
        mimic_learn::pipeline::Input::Recording(out.clone()),
        mimic_learn::pipeline::Input::Recording(out2),
    ];
    let learned =
        mimic_learn::pipeline::learn_skill("tracked", &inputs, &Default::default()).unwrap();
    assert!(learned.skill.duration_s > 0.0);
}
