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
    frame_sized(mp4, n, W, H)
}

/// Frame `n` of `mp4`, `w`×`h`, decoded by ffmpeg to RGB.
fn frame_sized(mp4: &Path, n: usize, w: usize, h: usize) -> Vec<u8> {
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
    assert_eq!(out.stdout.len(), 3 * w * h);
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

/// --view of the plan test: close to the sheet, from the side, so the TCP's red site between
/// the fingertips and the path are in sight.
const PLAN_VIEW: [f64; 6] = [0.52, -0.02, 0.0, 0.3, 210.0, -30.0];

/// Frame size of the plan test: the mean path is 1.5 px wide there (3 px at 720 rows).
const PW: usize = 640;
const PH: usize = 360;

/// Whether some pixel within `reach` of (c, r) of a `PW`×`PH` image satisfies `pred`.
fn near(rgb: &[u8], (c, r): (usize, usize), reach: usize, pred: impl Fn(&[u8]) -> bool) -> bool {
    (r.saturating_sub(reach)..=(r + reach).min(PH - 1)).any(|rr| {
        (c.saturating_sub(reach)..=(c + reach).min(PW - 1))
            .any(|cc| pred(&rgb[3 * (PW * rr + cc)..][..3]))
    })
}

#[test]
fn a_skill_plan_becomes_a_video_of_its_duration_with_the_tcp_on_its_mean_path() {
    let dir = tempfile::tempdir().unwrap();
    let skill_path = dir.path().join("cshape.json");
    let lasa = Path::new(env!("MIMIC_DATA_DIR")).join("lasa/CShape.csv");
    let out = mimic(&[
        "learn",
        "--format",
        "lasa",
        lasa.to_str().unwrap(),
        "-o",
        skill_path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&skill_path).unwrap();
    let skill = mimic_promp::skill::SkillFile::from_json_str_named(&text, "cshape").unwrap();
    let promp = skill.to_promp().unwrap();
    let view = PLAN_VIEW.map(|v| v.to_string()).join(",");
    let render = |mp4: &Path, extra: &[&str]| {
        let mut args = vec![
            "--json",
            "render",
            skill_path.to_str().unwrap(),
            "-o",
            mp4.to_str().unwrap(),
            "--width",
            "640",
            "--height",
            "360",
            "--view",
            &view,
        ];
        args.extend_from_slice(extra);
        let out = mimic(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        json(&out)
    };

    // One frame per 1/30 s of the skill's duration, both ends; at --speed 2, of half of it.
    let mp4 = dir.path().join("plan.mp4");
    let report = render(&mp4, &[]);
    let frames = (skill.duration_s * 30.0).floor() as u64 + 1;
    assert_eq!(report["frames"], frames, "{report}");
    assert_eq!(ffprobe(&mp4)["nb_read_frames"], frames.to_string());
    let fast = dir.path().join("fast.mp4");
    let report = render(&fast, &["--speed", "2"]);
    assert_eq!(
        report["frames"],
        (skill.duration_s / 2.0 * 30.0).floor() as u64 + 1,
        "{report}"
    );

    // In the frames, the TCP's red site is where the skill's mean puts the target at the
    // frame's phase (the loop's phase clock over the run's ticks), and the mean path drawn in
    // blue passes through the targets still ahead.
    let camera = View {
        lookat: [PLAN_VIEW[0], PLAN_VIEW[1], PLAN_VIEW[2]],
        distance: PLAN_VIEW[3],
        azimuth_deg: PLAN_VIEW[4],
        elevation_deg: PLAN_VIEW[5],
    };
    let pixel = |z: f64| {
        let mean = promp.mean_at(z);
        free_camera_pixel(&camera, FOVY_DEG, PW, PH, [mean[0], mean[1], mean[2]])
    };
    let dt = 1e-3;
    let ticks = mimic_daemon::plan::tick_count(skill.duration_s, dt);
    let phase_at = |t: f64| {
        let tick = (t / dt + 1e-9).floor() as u64;
        if tick == 0 {
            0.0
        } else {
            mimic_daemon::plan::promp_phase(mimic_daemon::plan::progress(tick - 1, ticks))
        }
    };
    let red = |px: &[u8]| px[0] > 150 && px[1] < 90 && px[2] < 90;
    let blue = |px: &[u8]| px[2] > 150 && px[0] < 110 && px[2] > px[1] + 40;
    let (mut sites, mut ahead, mut ahead_blue) = (0, 0, 0);
    for n in (0..frames as usize).step_by(10) {
        let rgb = frame_sized(&mp4, n, PW, PH);
        let t = n as f64 / 30.0;
        let z = phase_at(t);
        // The fingers hide the site in some frames; where it shows, it is at the target.
        let reds: Vec<(f64, f64)> = (0..PW * PH)
            .filter(|&i| red(&rgb[3 * i..][..3]))
            .map(|i| ((i % PW) as f64 + 0.5, (i / PW) as f64 + 0.5))
            .collect();
        if !reds.is_empty() {
            sites += 1;
            let n_red = reds.len() as f64;
            let (cx, cy) = reds
                .iter()
                .fold((0.0, 0.0), |(x, y), p| (x + p.0 / n_red, y + p.1 / n_red));
            let (ex, ey) = pixel(z);
            let off = (cx - (ex as f64 + 0.5)).hypot(cy - (ey as f64 + 0.5));
            assert!(
                off < 3.0,
                "frame {n} (phase {z:.3}): the TCP's site at ({cx:.1},{cy:.1}), its target at ({ex},{ey})"
            );
        }
        for k in 1..=4 {
            let z_ahead = (z + 0.1 * f64::from(k)).min(1.0);
            if z_ahead - z > 0.05 {
                ahead += 1;
                ahead_blue += usize::from(near(&rgb, pixel(z_ahead), 2, blue));
            }
        }
    }
    let checked = frames.div_ceil(10) as usize;
    assert!(
        sites * 2 >= checked,
        "the TCP's site shows in only {sites} of {checked} frames"
    );
    assert!(
        ahead_blue * 10 >= ahead * 8,
        "the mean path at the targets ahead in only {ahead_blue} of {ahead}"
    );
}

#[test]
fn a_plan_the_daemon_would_refuse_and_plan_options_on_a_recording_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let skill_path = dir.path().join("angle.json");
    let lasa = Path::new(env!("MIMIC_DATA_DIR")).join("lasa/Angle.csv");
    let out = mimic(
        &["learn", "--format", "lasa", lasa.to_str().unwrap(), "-o"]
            .into_iter()
            .chain([skill_path.to_str().unwrap()])
            .collect::<Vec<_>>(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mp4 = dir.path().join("x.mp4");
    // A goal 2 m away leaves the workspace: refused as the daemon refuses the run, no video.
    let out = mimic(&[
        "render",
        skill_path.to_str().unwrap(),
        "-o",
        mp4.to_str().unwrap(),
        "--goal",
        "2.5,0,0.3",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("angle.json") && err.contains("the daemon would refuse the run"),
        "{err}"
    );
    assert!(!mp4.exists());

    let csv = dir.path().join("run.csv");
    write_recording(&csv);
    let out = mimic(&[
        "render",
        csv.to_str().unwrap(),
        "-o",
        mp4.to_str().unwrap(),
        "--speed",
        "2",
    ]);
    assert_ne!(out.status.code(), Some(0));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--speed") && err.contains("skill file"),
        "{err}"
    );
    assert!(!mp4.exists());
}
