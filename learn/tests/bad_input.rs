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
    check(
        "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,0,0,0,1,0,0,0\n",
        &["at least 2"],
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
