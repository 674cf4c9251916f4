//! `mimic render` end to end: a recording in `mimic record`'s format replayed by the real binary
//! to an MP4 through ffmpeg, checked with ffprobe and with frames decoded by ffmpeg against
//! where the simulator's forward kinematics puts the hand, projected through a pinhole camera
//! built here from the view's parameters.

mod demo_common;

use std::path::Path;
use std::process::{Command, Stdio};

use demo_common::{bin, free_camera_pixel, json, mimic};
use mimic_client::cmd::record::csv_header;
use mimic_sim::render::View;
use mimic_sim::{kinematics, panda, scene_path, Data, Model};

const W: usize = 320;
const H: usize = 180;
/// --view of the test: lookat x,y,z, distance, azimuth, elevation.
const VIEW: [f64; 6] = [0.4, 0.0, 0.22, 1.55, 150.0, -30.0];
const FOVY_DEG: f64 = 45.0;

/// A recording of 1 s: joint 1 swings from 0 to 0.8 rad, the rest at home.
fn write_recording(path: &Path) -> (Vec<f64>, Vec<f64>) {
    let cols: Vec<String> = csv_header().split(',').map(String::from).collect();
    let at = |name: &str| cols.iter().position(|c| c == name).expect("column");
    let mut text = csv_header();
    text.push('\n');
    let q = |t: f64| {
        let mut q = panda::HOME_Q;
        q[0] = 0.8 * t;
        q
    };
    for k in 0..=1000 {
        let t = k as f64 * 1e-3;
        let mut f = vec!["0".to_string(); cols.len()];
        f[at("tick")] = k.to_string();
        f[at("sim_time")] = t.to_string();
        f[at("state")] = "idle".into();
        for (i, v) in q(t).iter().enumerate() {
            f[at(&format!("q{}", i + 1))] = v.to_string();
        }
        f[at("gripper_width_m")] = "0.08".into();
        text.push_str(&f.join(","));
        text.push('\n');
    }
    std::fs::write(path, text).expect("writing the recording");
    (q(0.0).to_vec(), q(1.0).to_vec())
}

/// Where the centre of the hand's box appears (column, row) with the arm at `q`.
fn hand_pixel(q: &[f64]) -> (usize, usize) {
    let m = Model::from_xml(scene_path("digits").unwrap()).unwrap();
    let mut d = Data::new(&m).unwrap();
    d.reset_keyframe(&m, panda::HOME_KEY).unwrap();
    let arm = panda::Arm::new(&m).unwrap();
    arm.set_q(&mut d, &panda::Vector7::from_column_slice(q));
    kinematics(&m, &mut d);
    let p = d.geom_pos(m.geom("hand_body").unwrap());
    let view = View {
        lookat: [VIEW[0], VIEW[1], VIEW[2]],
        distance: VIEW[3],
        azimuth_deg: VIEW[4],
        elevation_deg: VIEW[5],
    };
    free_camera_pixel(&view, FOVY_DEG, W, H, [p.x, p.y, p.z])
}

/// Frame `n` of `mp4`, decoded by ffmpeg to RGB.
fn frame(mp4: &Path, n: usize) -> Vec<u8> {
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(mp4)
        .args(["-vf", &format!("select=eq(n\\,{n})"), "-frames:v", "1"])
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .stdin(Stdio::null())
        .output()
        .expect("running ffmpeg");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.stdout.len(), 3 * W * H);
    out.stdout
}

fn ffprobe(mp4: &Path) -> serde_json::Value {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args([
            "-show_entries",
            "stream=width,height,nb_read_frames,r_frame_rate,codec_name",
        ])
        .args(["-of", "json"])
        .arg(mp4)
        .output()
        .expect("running ffprobe");
    assert!(out.status.success());
    serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()["streams"][0].clone()
}

/// Mean absolute difference of two frames over a 5×5 window at (c, r).
fn window_difference(a: &[u8], b: &[u8], (c, r): (usize, usize)) -> f64 {
    let mut sum = 0.0;
    let mut n = 0.0;
    for rr in r.saturating_sub(2)..(r + 3).min(H) {
        for cc in c.saturating_sub(2)..(c + 3).min(W) {
            for k in 0..3 {
                let i = 3 * (W * rr + cc) + k;
                sum += (f64::from(a[i]) - f64::from(b[i])).abs();
                n += 1.0;
            }
        }
    }
    sum / n
}

#[test]
fn a_recording_becomes_an_mp4_of_the_arm_where_kinematics_puts_it() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("run.csv");
    let mp4 = dir.path().join("run.mp4");
    let (q0, q1) = write_recording(&csv);
    let view = VIEW.map(|v| v.to_string()).join(",");
    let out = mimic(&[
        "--json",
        "render",
        csv.to_str().unwrap(),
        "-o",
        mp4.to_str().unwrap(),
        "--width",
        &W.to_string(),
        "--height",
        &H.to_string(),
        "--view",
        &view,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = json(&out);
    // 1 s at 30 fps, both ends: 31 frames.
    assert_eq!(report["frames"], 31, "{report}");
    let probe = ffprobe(&mp4);
    assert_eq!(probe["codec_name"], "h264", "{probe}");
    assert_eq!(probe["width"], W as u64);
    assert_eq!(probe["height"], H as u64);
    assert_eq!(probe["nb_read_frames"], "31", "{probe}");
    assert_eq!(probe["r_frame_rate"], "30/1");

    // The hand leaves the pixel it covered in the first frame and covers the one kinematics
    // gives for the last; a table pixel far from the arm stays as it was.
    let (first, last) = (frame(&mp4, 0), frame(&mp4, 30));
    let (p0, p1) = (hand_pixel(&q0), hand_pixel(&q1));
    assert!(
        p0.0.abs_diff(p1.0) + p0.1.abs_diff(p1.1) > 15,
        "{p0:?} {p1:?}"
    );
    assert!(
        window_difference(&first, &last, p0) > 25.0,
        "hand still at {p0:?}"
    );
    assert!(
        window_difference(&first, &last, p1) > 25.0,
        "hand not at {p1:?}"
    );
    assert!(window_difference(&first, &last, (W / 8, H * 7 / 8)) < 6.0);
}

#[test]
fn bad_recordings_and_a_missing_ffmpeg_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("bad.csv");
    std::fs::write(&csv, format!("{}\n1,2,3\n", csv_header())).unwrap();
    let out = mimic(&["render", csv.to_str().unwrap(), "-o", "/dev/null"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.csv") && err.contains("line 2"), "{err}");

    let good = dir.path().join("good.csv");
    write_recording(&good);
    let out = Command::new(bin("mimic"))
        .args(["render", good.to_str().unwrap(), "-o"])
        .arg(dir.path().join("x.mp4"))
        .env("PATH", dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("apt-get install ffmpeg"), "{err}");
}
