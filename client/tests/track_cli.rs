//! `mimic track` through the built binary: a frame folder of the two bundled photographs of a
//! left hand (data/hands/) becomes a recording; the hand choice, missing models and bad table
//! pixels give their exit codes and write nothing.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mimic_learn::camera::DepthImage;

fn mimic(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mimic"))
        .args(args)
        .output()
        .expect("run mimic")
}

/// A fresh scratch folder for one test (removed when dropped).
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        let p = std::env::temp_dir().join(format!("mimic-cli-track-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Scratch(p)
    }
    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const FRAMES_PER_PHOTO: usize = 2;

/// A 640×480 take: each photo twice, a depth plane at 0.6 m seen by a 320×240 depth camera
/// 2.5 cm to the colour camera's right.
fn take(dir: &Path) -> PathBuf {
    let take = dir.join("take");
    std::fs::create_dir_all(take.join("colour")).unwrap();
    std::fs::create_dir_all(take.join("depth")).unwrap();
    std::fs::write(
        take.join("rgbd.json"),
        r#"{"format_version": 1, "fps": 30,
 "colour": {"fx": 600, "fy": 600, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480},
 "depth": {"fx": 300, "fy": 300, "cx": 159.5, "cy": 119.5, "width": 320, "height": 240, "depth_scale": 0.001},
 "colour_to_depth": {"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [-0.025, 0, 0]}}"#,
    )
    .unwrap();
    let mut depth = DepthImage::zeros(320, 240);
    depth.data.iter_mut().for_each(|d| *d = 600);
    let png = depth.encode_png();
    let photos = Path::new(concat!(env!("MIMIC_DATA_DIR"), "/hands"));
    for (k, photo) in ["handSrc.jpg", "handDst.jpg"].iter().enumerate() {
        for j in 0..FRAMES_PER_PHOTO {
            let i = k * FRAMES_PER_PHOTO + j;
            std::fs::copy(photos.join(photo), take.join(format!("colour/{i:06}.jpg"))).unwrap();
            std::fs::write(take.join(format!("depth/{i:06}.png")), &png).unwrap();
        }
    }
    take
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_take_becomes_a_recording_with_a_json_summary() {
    let dir = Scratch::new("ok");
    let take = take(dir.path());
    let rec = dir.path().join("rec");
    let out = mimic(&[
        "track",
        take.to_str().unwrap(),
        "-o",
        rec.to_str().unwrap(),
        "--hand",
        "left",
        "--table-pixels",
        "320,460;320,240;520,300",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let summary: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("stdout is one JSON object");
    let frames = 2 * FRAMES_PER_PHOTO as u64;
    assert_eq!(summary["frames"], frames);
    assert_eq!(summary["frames_with_hand"], frames);
    assert!(summary["frames_per_second"].as_f64().unwrap() > 0.0);
    let lines = std::fs::read_to_string(rec.join("keypoints.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len() as u64, frames);
    for line in &lines {
        assert_eq!(line["hand"], "left");
        assert_eq!(line["landmarks"].as_array().unwrap().len(), 21);
        // Registered into the depth image: the hand is in the 640×480 colour image, so on the
        // plane at 0.6 m its depth pixels lie in the colour image's footprint at half the focal
        // length, shifted by the 2.5 cm baseline (300 px · 0.025 m / 0.6 m = 12.5 px). Single
        // landmarks may lie past the photo's edge (the model places the whole hand); their
        // centre does not.
        let pixels: Vec<[f64; 2]> = line["image"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
            .collect();
        assert_eq!(pixels.len(), 21);
        let (u, v) = (
            pixels.iter().map(|p| p[0]).sum::<f64>() / 21.0,
            pixels.iter().map(|p| p[1]).sum::<f64>() / 21.0,
        );
        let shift = 300.0 * 0.025 / 0.6;
        assert!(
            (-0.5 - shift..319.5 - shift).contains(&u) && (-0.5..239.5).contains(&v),
            "the hand's centre {u},{v} is outside the colour image's footprint"
        );
    }
    assert!(rec.join("table.json").is_file());
    assert!(rec.join("camera.json").is_file());
}

#[test]
fn asking_for_the_other_hand_finds_none_and_writes_nothing() {
    let dir = Scratch::new("right");
    let take = take(dir.path());
    let rec = dir.path().join("rec");
    let out = mimic(&[
        "track",
        take.to_str().unwrap(),
        "-o",
        rec.to_str().unwrap(),
        "--hand",
        "right",
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("hand"), "{}", stderr(&out));
    assert!(!rec.exists());
    assert!(!dir.path().join("rec.incomplete").exists());
}

#[test]
fn missing_models_name_the_command_that_provisions_them() {
    let dir = Scratch::new("models");
    let take = take(dir.path());
    let empty = dir.path().join("no-models");
    std::fs::create_dir_all(&empty).unwrap();
    let rec = dir.path().join("rec");
    let out = mimic(&[
        "track",
        take.to_str().unwrap(),
        "-o",
        rec.to_str().unwrap(),
        "--models",
        empty.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = stderr(&out);
    assert!(
        err.contains("./x models") && err.contains("palm_detection_full.onnx"),
        "{err}"
    );
    assert!(!rec.exists());
}

#[test]
fn bad_table_pixels_are_a_usage_error() {
    let dir = Scratch::new("table");
    let take = take(dir.path());
    let rec = dir.path().join("rec");
    let out = mimic(&[
        "track",
        take.to_str().unwrap(),
        "-o",
        rec.to_str().unwrap(),
        "--table-pixels",
        "320,460;320",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--table-pixels"), "{}", stderr(&out));
    assert!(!rec.exists());
}
