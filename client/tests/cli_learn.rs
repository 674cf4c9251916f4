//! `mimic synth` and `mimic learn` end to end through the built binary.

use std::path::Path;
use std::process::{Command, Output};

fn mimic(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mimic"))
        .args(args)
        .output()
        .expect("run mimic")
}

fn json(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.trim())
        .unwrap_or_else(|e| panic!("stdout is not one JSON object ({e}): {text}"))
}

/// A fresh scratch folder for one test (removed when dropped).
struct Scratch(std::path::PathBuf);

impl Scratch {
    fn new(name: &str) -> Scratch {
        let p = std::env::temp_dir().join(format!("mimic-cli-learn-{}-{name}", std::process::id()));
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

const LASA: &str = concat!(env!("MIMIC_DATA_DIR"), "/lasa/Angle.csv");

#[test]
fn synth_then_learn_recordings() {
    let dir = Scratch::new("synth");
    let set = dir.path().join("d7");
    let out = mimic(&[
        "synth",
        "digits",
        "--digit",
        "7",
        "--demos",
        "3",
        "--seed",
        "2",
        "-o",
        set.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    assert_eq!(v["n_recordings"], 3);
    for i in 0..3 {
        let d = set.join(format!("demo_{i:02}"));
        for f in [
            "keypoints.jsonl",
            "camera.json",
            "table.json",
            "ground_truth.csv",
            "depth/000000.png",
        ] {
            assert!(d.join(f).exists(), "{f} missing in {}", d.display());
        }
    }
    let skill = dir.path().join("seven.json");
    let mut args = vec!["learn", "--format", "recording"];
    let demos: Vec<String> = (0..3)
        .map(|i| set.join(format!("demo_{i:02}")).display().to_string())
        .collect();
    args.extend(demos.iter().map(String::as_str));
    args.extend([
        "--basis",
        "18",
        "--align",
        "dtw",
        "-o",
        skill.to_str().unwrap(),
        "--json",
    ]);
    let out = mimic(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let v = json(&out);
    assert_eq!(v["n_demos"], 3);
    assert_eq!(v["n_basis"], 18);
    assert!(v["reproduction_error_m"].as_f64().unwrap() < 0.03);
    assert!(v["fit_error_m"].as_f64().unwrap() < 0.003);
    assert!(v["log_likelihood"].as_f64().unwrap().is_finite());
    assert_eq!(v["output"], skill.display().to_string());
    let s = mimic_promp::skill::SkillFile::load(&skill).unwrap();
    assert_eq!(s.name, "seven");
    assert_eq!(s.placement.mode, mimic_promp::skill::PlacementMode::Draw);
    assert_eq!(s.provenance.inputs.len(), 3);
    assert_eq!(s.provenance.options["prepare"]["align"], "dtw");
    // The same seed writes the same files.
    let again = dir.path().join("again");
    assert!(mimic(&[
        "synth",
        "digits",
        "--digit",
        "7",
        "--demos",
        "1",
        "--seed",
        "2",
        "-o",
        again.to_str().unwrap()
    ])
    .status
    .success());
    let a = std::fs::read(set.join("demo_00/keypoints.jsonl")).unwrap();
    let b = std::fs::read(again.join("demo_00/keypoints.jsonl")).unwrap();
    assert!(a == b, "synth is deterministic");
}

/// Every digit of a default synthetic set (all ten, 10 demos each) learns from recordings with
/// the default options: the generator's gaps stay within the default `--max-gap`.
#[test]
fn default_synth_digits_learn_with_default_options() {
    let dir = Scratch::new("digits");
    let set = dir.path().join("digits");
    let out = mimic(&[
        "synth",
        "digits",
        "--demos",
        "10",
        "-o",
        set.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for d in 0..10 {
        let skill = dir.path().join(format!("digit_{d}.json"));
        let demos: Vec<String> = (0..10)
            .map(|i| {
                set.join(format!("digit_{d}/demo_{i:02}"))
                    .display()
                    .to_string()
            })
            .collect();
        let mut args = vec!["learn", "--format", "recording"];
        args.extend(demos.iter().map(String::as_str));
        args.extend(["-o", skill.to_str().unwrap(), "--json"]);
        let out = mimic(&args);
        assert!(
            out.status.success(),
            "digit {d}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(json(&out)["n_demos"], 10, "digit {d}");
    }
}

#[test]
fn learn_lasa_human_and_json() {
    let dir = Scratch::new("lasa");
    let skill = dir.path().join("angle.json");
    let out = mimic(&[
        "learn",
        "--format",
        "lasa",
        LASA,
        "--basis",
        "12",
        "-o",
        skill.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("7 demonstrations") && text.contains("reproduction error"),
        "{text}"
    );
    let out = mimic(&[
        "learn",
        "--json",
        "--format",
        "lasa",
        LASA,
        "--basis",
        "12",
        "-o",
        skill.to_str().unwrap(),
    ]);
    let v = json(&out);
    assert_eq!(v["n_demos"], 7);
    assert!(Path::new(&skill).exists());
}

fn fails(args: &[&str], code: i32, want: &[&str]) {
    let out = mimic(args);
    assert_eq!(
        out.status.code(),
        Some(code),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    for w in want {
        assert!(err.contains(w), "{args:?}: stderr {err:?} lacks {w:?}");
    }
}

#[test]
fn bad_input_exit_codes() {
    let dir = Scratch::new("bad");
    let o = dir.path().join("x.json");
    let o = o.to_str().unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let rows: String = (0..12)
        .map(|k| format!("{},{},0,0,1,0,0,0\n", k as f64 * 0.1, k as f64 * 0.01))
        .collect();
    let one = write("one.csv", &format!("t,x,y,z,qw,qx,qy,qz\n{rows}"));
    fails(
        &["learn", "--format", "poses", &one, "-o", o],
        1,
        &["1 demonstration", "at least 2"],
    );
    let short = write(
        "short.csv",
        "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,0.1,0,0,1,0,0,0\n",
    );
    fails(
        &["learn", "--format", "poses", &short, "-o", o],
        1,
        &["short.csv", "2 rows", "at least 10"],
    );
    let nan = write(
        "nan.csv",
        "demo,t,x_mm,y_mm\n0,0,1,2\n0,0.1,inf,2\n1,0,1,2\n1,0.1,1,2\n",
    );
    fails(
        &["learn", "--format", "lasa", &nan, "-o", o],
        1,
        &["nan.csv:3", "not finite"],
    );
    let empty = write("empty.csv", "");
    fails(
        &["learn", "--format", "poses", &empty, "-o", o],
        1,
        &["empty.csv", "empty"],
    );
    let dims = write(
        "dims.csv",
        "t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n0.1,0,0,1,0,0\n",
    );
    fails(
        &["learn", "--format", "poses", &dims, "-o", o],
        1,
        &["dims.csv:3", "fields"],
    );
    fails(
        &["learn", "--format", "lasa", LASA, "--basis", "0", "-o", o],
        2,
        &["--basis: 0 outside 1..=64"],
    );
    fails(
        &["learn", "--format", "lasa", LASA, "--basis", "65", "-o", o],
        2,
        &["--basis: 65 outside"],
    );
    fails(
        &[
            "learn",
            "--format",
            "lasa",
            LASA,
            "--workspace",
            "0,1,2",
            "-o",
            o,
        ],
        2,
        &["--workspace"],
    );
    fails(
        &["learn", "--format", "lasa", LASA, "--sweep", "9:3", "-o", o],
        2,
        &["--sweep"],
    );
    fails(
        &[
            "learn",
            "--format",
            "recording",
            dir.path().join("nope").to_str().unwrap(),
            "-o",
            o,
        ],
        1,
        &["nope"],
    );
    fails(
        &["synth", "digits", "--digit", "12", "-o", o],
        2,
        &["--digit 12"],
    );
    // JSON errors go to stdout as one object with the exit code.
    let out = mimic(&["learn", "--json", "--format", "poses", &one, "-o", o]);
    assert_eq!(out.status.code(), Some(1));
    let v = json(&out);
    assert_eq!(v["exit_code"], 1);
    assert!(v["error"].as_str().unwrap().contains("at least 2"));
}

#[test]
fn sweep_reports_every_basis_count_and_plots() {
    let dir = Scratch::new("sweep");
    let skill = dir.path().join("angle.json");
    let plot = dir.path().join("fig5.png");
    let out = mimic(&[
        "learn",
        "--json",
        "--format",
        "lasa",
        LASA,
        "-o",
        skill.to_str().unwrap(),
        "--sweep",
        "4:7",
        "--plot",
        plot.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let v = json(&out);
    let rows = v["sweep"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    let fit: Vec<f64> = rows
        .iter()
        .map(|r| r["fit_error_m"].as_f64().unwrap())
        .collect();
    assert!(
        fit[3] < fit[0],
        "more basis functions fit the demos better: {fit:?}"
    );
    assert_eq!(rows[0]["n_basis"], 4);
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

/// Counts the occurrences of `what` in `text`.
fn count(text: &str, what: &str) -> usize {
    text.matches(what).count()
}

#[test]
fn output_folder_is_created_and_write_errors_say_their_cause_once() {
    let dir = Scratch::new("out");
    let skill = dir.path().join("new/sub/angle.json");
    let out = mimic(&[
        "learn",
        "--format",
        "lasa",
        LASA,
        "-o",
        skill.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(skill.exists());
    // The output is a folder: the error names it and its cause, once each.
    let folder = dir.path().join("taken.json");
    std::fs::create_dir_all(&folder).unwrap();
    let out = mimic(&[
        "learn",
        "--format",
        "lasa",
        LASA,
        "-o",
        folder.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(count(&err, "taken.json"), 1, "{err}");
    assert_eq!(count(&err, "os error"), 1, "{err}");
}

#[test]
fn collinear_table_points_are_reported_once_with_their_file() {
    let dir = Scratch::new("table");
    let set = dir.path().join("d1");
    let out = mimic(&[
        "synth",
        "digits",
        "--digit",
        "1",
        "--demos",
        "2",
        "--seed",
        "3",
        "-o",
        set.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    let table = set.join("demo_01/table.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&table).unwrap()).unwrap();
    let (o, c) = (v["o"].clone(), v["c"].clone());
    let mid: Vec<f64> = (0..3)
        .map(|k| 0.5 * (o[k].as_f64().unwrap() + c[k].as_f64().unwrap()))
        .collect();
    v["p"] = serde_json::json!(mid);
    std::fs::write(&table, v.to_string()).unwrap();
    let demos: Vec<String> = (0..2)
        .map(|i| set.join(format!("demo_{i:02}")).display().to_string())
        .collect();
    let skill = dir.path().join("one.json");
    let out = mimic(&[
        "learn",
        "--format",
        "recording",
        &demos[0],
        &demos[1],
        "-o",
        skill.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("demo_01/table.json"), "{err}");
    assert_eq!(count(&err, "collinear"), 1, "{err}");
}
