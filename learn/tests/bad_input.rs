//! Broken inputs give clear errors naming the file and the line or frame, never a panic.

use std::path::Path;

use mimic_learn::pipeline::{prepare, Input, PrepareOptions};
use mimic_synth::{self as synth, Noise, SynthOptions, Task};

fn recording(dir: &Path, index: usize) {
    let opts = SynthOptions {
        seed: 5,
        noise: Noise::NONE,
        ..Default::default()
    };
    synth::write_recording(&synth::generate(Task::Digit(1), index, &opts), dir).unwrap();
}

fn set() -> (tempfile::TempDir, Vec<Input>) {
    let root = tempfile::tempdir().unwrap();
    let inputs = (0..2)
        .map(|i| {
            let d = root.path().join(format!("demo_{i}"));
            recording(&d, i);
            Input::Recording(d)
        })
        .collect();
    (root, inputs)
}

fn err_of(inputs: &[Input]) -> String {
    format!(
        "{}",
        prepare(inputs, &PrepareOptions::default()).expect_err("must fail")
    )
}

fn edit_lines(path: &Path, f: impl Fn(usize, &mut serde_json::Value)) {
    let text = std::fs::read_to_string(path).unwrap();
    let out: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            f(i + 1, &mut v);
            v.to_string()
        })
        .collect();
    std::fs::write(path, out.join("\n")).unwrap();
}

#[test]
fn good_set_prepares() {
    let (_root, inputs) = set();
    let p = prepare(&inputs, &PrepareOptions::default()).unwrap();
    assert_eq!(p.demos.len(), 2);
}

#[test]
fn missing_depth_file_names_file_and_frame() {
    let (_root, inputs) = set();
    std::fs::remove_file(inputs[1].path().join("depth/000017.png")).unwrap();
    let e = err_of(&inputs);
    assert!(e.contains("000017.png") && e.contains("frame 17"), "{e}");
}

#[test]
fn zero_depth_at_the_keypoints() {
    let (_root, inputs) = set();
    let zero = |i: usize| {
        let p = inputs[0].path().join(format!("depth/{i:06}.png"));
        let img = mimic_learn::camera::DepthImage::read_png(&p).unwrap();
        let z = mimic_learn::camera::DepthImage::zeros(img.width, img.height);
        std::fs::write(&p, z.encode_png()).unwrap();
    };
    // One frame without depth is a gap, interpolated and counted.
    zero(30);
    let p = prepare(&inputs, &PrepareOptions::default()).unwrap();
    assert!(
        p.reports[0].gaps.values().sum::<usize>() == 1,
        "{:?}",
        p.reports[0].gaps
    );
    // A long run is an error naming the first frame and its depth file.
    (31..45).for_each(zero);
    let e = err_of(&inputs);
    assert!(
        e.contains("frame 30") && e.contains("000030.png") && e.contains("depth"),
        "{e}"
    );
}

#[test]
fn nan_landmark_names_line() {
    let (_root, inputs) = set();
    let kp = inputs[0].path().join("keypoints.jsonl");
    let text = std::fs::read_to_string(&kp).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[4] = lines[4].replacen("\"landmarks\":[[", "\"landmarks\":[[NaN,", 1);
    std::fs::write(&kp, lines.join("\n")).unwrap();
    let e = err_of(&inputs);
    assert!(e.contains("keypoints.jsonl:5"), "{e}");
}

#[test]
fn twenty_point_hand_names_line() {
    let (_root, inputs) = set();
    edit_lines(&inputs[0].path().join("keypoints.jsonl"), |line, v| {
        if line == 7 {
            v["landmarks"].as_array_mut().unwrap().pop();
        }
    });
    let e = err_of(&inputs);
    assert!(
        e.contains("keypoints.jsonl:7") && e.contains("20 points"),
        "{e}"
    );
}

#[test]
fn collinear_table_points() {
    let (_root, inputs) = set();
    let tp = inputs[1].path().join("table.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&tp).unwrap()).unwrap();
    let o: Vec<f64> = serde_json::from_value(v["o"].clone()).unwrap();
    let c: Vec<f64> = serde_json::from_value(v["c"].clone()).unwrap();
    v["p"] = serde_json::json!([2.0 * c[0] - o[0], 2.0 * c[1] - o[1], 2.0 * c[2] - o[2]]);
    std::fs::write(&tp, v.to_string()).unwrap();
    let e = err_of(&inputs);
    assert!(e.contains("collinear"), "{e}");
}

#[test]
fn recording_without_any_hand() {
    let (_root, inputs) = set();
    edit_lines(&inputs[0].path().join("keypoints.jsonl"), |_, v| {
        *v = serde_json::json!({ "t": v["t"], "hand": null });
    });
    let e = err_of(&inputs);
    assert!(
        e.contains("keypoints.jsonl") && e.contains("no frame shows a hand"),
        "{e}"
    );
}

#[test]
fn csv_errors_name_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("poses.csv");
    let check = |text: &str, want: &[&str]| {
        std::fs::write(&p, text).unwrap();
        let e = format!(
            "{}",
            prepare(&[Input::Poses(p.clone())], &PrepareOptions::default()).unwrap_err()
        );
        for w in want {
            assert!(e.contains(w), "{e} lacks {w}");
        }
    };
    check("", &["poses.csv", "empty"]);
    check("t,x,y,z,qw,qx,qy,qz\n", &["no data rows"]);
    check(
        "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n0.1,NaN,0,0,1,0,0,0\n",
        &["poses.csv:3", "not finite"],
    );
    check(
        "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n0.1,0,0,1,0,0,0\n",
        &["poses.csv:3", "7 fields"],
    );
    check(
        "t,x,y,qw,qx,qy,qz\n0,0,0,1,0,0,0\n",
        &["poses.csv:1", "\"z\""],
    );
    let rows = |n: usize| -> String {
        (0..n)
            .map(|k| format!("{},{},0,0.1,1,0,0,0\n", k as f64 * 0.1, k as f64 * 0.01))
            .collect()
    };
    check(
        &format!("t,x,y,z,qw,qx,qy,qz\n{}", rows(12)),
        &["1 demonstration", "at least 2"],
    );
    check(
        "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,0,0,0,0,0,0,0\n",
        &["poses.csv:3", "quaternion"],
    );
    let l = dir.path().join("lasa.csv");
    std::fs::write(&l, "demo,t,x_mm,y_mm\n0,0,1,2\n0,0.1,abc,2\n").unwrap();
    let e = format!(
        "{}",
        prepare(&[Input::Lasa(l)], &PrepareOptions::default()).unwrap_err()
    );
    assert!(e.contains("lasa.csv:3") && e.contains("abc"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// Inputs that used to be accepted silently and gave wrong skills. These use the independent
// generator of `fixture` (a helix drawn in front of an oblique 640×480 camera).

mod fixture;

use fixture::{Camera, Noise as FixtureNoise};
use mimic_learn::pipeline::{learn_skill, LearnConfig, SAMPLES_RANGE};

const FRAMES: usize = 75;

/// `count` helix recordings under a fresh folder.
fn helices(count: usize) -> (tempfile::TempDir, Vec<Input>) {
    let root = tempfile::tempdir().unwrap();
    let cam = Camera::oblique();
    let inputs = (0..count)
        .map(|i| {
            let d = root.path().join(format!("helix_{i}"));
            fixture::write_recording(
                &d,
                &fixture::helix,
                FRAMES,
                30.0,
                &cam,
                FixtureNoise::SMALL,
                i as u64,
            );
            Input::Recording(d)
        })
        .collect();
    (root, inputs)
}

#[test]
fn saturated_depth_is_refused_with_the_recording_and_frame() {
    let (_root, inputs) = helices(3);
    // The depth images of one recording stored as 8-bit millimetres: everything beyond 0.255 m,
    // the hand and the table, reads 255.
    let cam = Camera::oblique();
    let dir = inputs[1].path();
    for k in 0..FRAMES {
        let path = dir.join(format!("depth/{k:06}.png"));
        let img = mimic_learn::camera::DepthImage::read_png(&path).unwrap();
        let metres: Vec<f64> = img
            .data
            .iter()
            .map(|&d| d as f64 * cam.depth_scale)
            .collect();
        fixture::write_png8(&path, &cam, &metres);
    }
    let e = err_of(&inputs);
    assert!(
        e.contains("helix_1") && e.contains("frame 0") && e.contains("saturated"),
        "{e}"
    );
    assert!(e.contains("helix_1/depth/000000.png"), "{e}");
}

#[test]
fn a_demonstration_shorter_than_the_minimum_is_refused() {
    let (_root, inputs) = helices(3);
    let keep_frames = |dir: &Path, n: usize| {
        let kp = dir.join("keypoints.jsonl");
        let text = std::fs::read_to_string(&kp).unwrap();
        let lines: Vec<&str> = text.lines().take(n).collect();
        std::fs::write(&kp, lines.join("\n") + "\n").unwrap();
    };
    // Three frames among normal demonstrations would be stretched over the whole skill.
    keep_frames(inputs[2].path(), 3);
    let e = err_of(&inputs);
    assert!(
        e.contains("helix_2") && e.contains("3 frames") && e.contains("at least 10"),
        "{e}"
    );
    // Two three-frame demonstrations would make a 0.07 s skill.
    keep_frames(inputs[0].path(), 3);
    let e = format!(
        "{}",
        learn_skill("short", &inputs[..1], &LearnConfig::default()).unwrap_err()
    );
    assert!(e.contains("helix_0") && e.contains("at least 10"), "{e}");
}

#[test]
fn table_point_p_on_the_minus_y_side_is_refused() {
    let (_root, inputs) = helices(2);
    // p on the −y side flips the table normal: the camera would land below the table and every
    // pose would come out mirrored.
    fixture::write_table(
        inputs[0].path(),
        &Camera::oblique(),
        glam::DVec3::new(0.5, -0.3, 0.0),
    );
    let e = err_of(&inputs);
    assert!(
        e.contains("helix_0/table.json") && e.contains("below the table") && e.contains("+y"),
        "{e}"
    );
}

#[test]
fn a_hand_below_the_table_plane_is_refused() {
    let (_root, inputs) = helices(2);
    // Table points 20 cm above the real table (say, on a box): the hand, 6–10 cm above the
    // table, is below that plane.
    let cam = Camera::oblique();
    let lift = glam::DVec3::new(0.0, 0.0, 0.2);
    let c = |x: glam::DVec3| cam.in_camera(x + lift).to_array();
    let table = serde_json::json!({
        "o": c(glam::DVec3::ZERO), "c": c(glam::DVec3::new(0.5, 0.0, 0.0)),
        "p": c(glam::DVec3::new(0.5, 0.3, 0.0)),
    });
    std::fs::write(inputs[1].path().join("table.json"), table.to_string()).unwrap();
    let e = err_of(&inputs);
    assert!(
        e.contains("helix_1") && e.contains("frame 0") && e.contains("below the table plane"),
        "{e}"
    );
    assert!(e.contains("table.json"), "says what to check: {e}");
}

#[test]
fn collinear_table_points_name_the_file_once() {
    let (_root, inputs) = helices(2);
    let cam = Camera::oblique();
    fixture::write_table(inputs[1].path(), &cam, glam::DVec3::new(0.25, 0.0, 0.0));
    let err = prepare(&inputs, &PrepareOptions::default()).unwrap_err();
    let e = err.to_string();
    assert!(
        e.contains("helix_1/table.json") && e.contains("collinear"),
        "{e}"
    );
    // The message is complete; nothing hands it out again as a cause, which a printed error
    // chain would repeat.
    assert!(std::error::Error::source(&err).is_none(), "{e}");
}

#[test]
fn a_gap_reports_its_frames_and_the_span_it_bridges() {
    let (_root, inputs) = helices(2);
    // 7 missing frames at 30 fps: the observed frames around them are 8 intervals apart.
    edit_lines(&inputs[0].path().join("keypoints.jsonl"), |line, v| {
        if (31..=37).contains(&line) {
            *v = serde_json::json!({ "t": v["t"], "hand": null });
        }
    });
    let e = err_of(&inputs);
    assert!(
        e.contains("frames 30–36 (7 frames)")
            && e.contains("29 and 37")
            && e.contains("0.267 s apart"),
        "{e}"
    );
}

#[test]
fn resampling_uses_the_median_length_and_explicit_counts_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("poses.csv");
    let mut text = String::from("demo,t,x,y,z,qw,qx,qy,qz\n");
    for (demo, rows) in [(0, 30), (1, 60)] {
        for k in 0..rows {
            let s = k as f64 / (rows - 1) as f64;
            text += &format!(
                "{demo},{},{},{},0.05,1,0,0,0\n",
                s * 2.0,
                0.1 * s,
                0.05 * s * s
            );
        }
    }
    std::fs::write(&csv, text).unwrap();
    let inputs = [Input::Poses(csv)];
    // The median of 30 and 60 samples, not the longest.
    let p = prepare(&inputs, &PrepareOptions::default()).unwrap();
    assert_eq!(p.demos[0].len(), 45);
    // A count outside the documented range is refused, not quietly clamped.
    for samples in [SAMPLES_RANGE.start() - 1, SAMPLES_RANGE.end() + 1] {
        let opts = PrepareOptions {
            samples: Some(samples),
            ..PrepareOptions::default()
        };
        let e = prepare(&inputs, &opts).unwrap_err().to_string();
        assert!(
            e.contains("samples") && e.contains(&samples.to_string()),
            "{e}"
        );
    }
}
