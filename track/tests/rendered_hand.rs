//! The acceptance test of `mimic track`: a skin-coloured hand built from capsules, with known
//! joints, rendered as RGB-D by MuJoCo while it draws an S, written as a frame folder, tracked,
//! and learned by `mimic learn`'s reader; the TCP path is compared with the hand's own.

mod common;

use std::fmt::Write as _;
use std::path::Path;

use glam::{DMat3, DQuat, DVec3};
use mimic_learn::camera::DepthImage;
use mimic_learn::hand::{kp, tcp_pose, Handedness, Pose, N_KEYPOINTS};
use mimic_learn::io::{TablePoint, TableSpec};
use mimic_learn::pipeline::{clean, read_input, Input, PrepareOptions};
use mimic_sim::render::{Quality, RenderSettings, Renderer, View};
use mimic_sim::{Data, Model};
use mimic_track::image::RgbImage;
use mimic_track::input::FrameFolder;
use mimic_track::recording::{write_recording, RecordingConfig, TableSource};
use mimic_track::tracker::{Tracker, TrackerConfig};

const SKIN: &str = "0.87 0.66 0.53 1";
const W: u32 = 640;
const H: u32 = 480;
const FPS: f64 = 30.0;

/// Fingers (index..little): MCP y offset in the hand frame, phalanx lengths, radius (m).
const FINGERS: [(f64, [f64; 3], f64); 4] = [
    (0.030, [0.045, 0.026, 0.022], 0.0098),
    (0.010, [0.050, 0.030, 0.023], 0.0090),
    (-0.010, [0.046, 0.028, 0.022], 0.0082),
    (-0.029, [0.036, 0.021, 0.020], 0.0074),
];
/// Height of the finger MCPs above the wrist (hand frame z, m).
const MCP_Z: f64 = 0.088;
/// Thumb: CMC position and the three segment vectors (CMC→MCP, MCP→IP, IP→tip), radius.
const THUMB_CMC: [f64; 3] = [0.0, 0.035, 0.02];
const THUMB: [[f64; 3]; 3] = [
    [-0.005, 0.02, 0.03],
    [-0.006, 0.01, 0.03],
    [-0.005, 0.005, 0.025],
];
const THUMB_R: f64 = 0.0095;

/// MJCF of a right hand: palm facing −x, fingers along +z, thumb towards +y, a forearm below.
fn hand_xml() -> String {
    let mut fingers = String::new();
    for (y, [l1, l2, l3], r) in FINGERS {
        write!(
            fingers,
            r#"<body pos="0 {y} {MCP_Z}"><geom type="capsule" fromto="0 0 0 0 0 {l1}" size="{r}"/>
                 <body pos="0 0 {l1}"><geom type="capsule" fromto="0 0 0 0 0 {l2}" size="{r2}"/>
                   <body pos="0 0 {l2}"><geom type="capsule" fromto="0 0 0 0 0 {l3}" size="{r3}"/></body>
                 </body></body>"#,
            r2 = r * 0.92,
            r3 = r * 0.85,
        )
        .unwrap();
    }
    let v = |p: [f64; 3]| format!("{} {} {}", p[0], p[1], p[2]);
    format!(
        r#"<mujoco><visual><global fovy="45" offwidth="{W}" offheight="{H}"/><headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5"/></visual>
<asset><material name="skin" rgba="{SKIN}" specular="0.1"/></asset>
<default><geom material="skin"/></default>
<worldbody>
  <light pos="-0.6 0.3 1.2" dir="1 -0.3 -1" diffuse="0.6 0.6 0.6"/>
  <geom type="box" pos="0.35 0 0.3" size="0.01 1 1" rgba="0.35 0.4 0.45 1" material=""/>
  <body name="hand" pos="0 0 0.25">
    <freejoint/>
    <geom type="ellipsoid" pos="0 0 0.05" size="0.016 0.047 0.052"/>
    <geom type="box" pos="0 0 0.06" size="0.013 0.04 0.03"/>
    <geom type="capsule" fromto="0 0 0 0 0 -0.25" size="0.028"/>
    {fingers}
    <body pos="{cmc}"><geom type="capsule" fromto="0 0 0 {a}" size="{THUMB_R}"/>
      <body pos="{a}"><geom type="capsule" fromto="0 0 0 {b}" size="{r2}"/>
        <body pos="{b}"><geom type="capsule" fromto="0 0 0 {c}" size="{r3}"/></body>
      </body>
    </body>
  </body>
</worldbody></mujoco>"#,
        cmc = v(THUMB_CMC),
        a = v(THUMB[0]),
        b = v(THUMB[1]),
        c = v(THUMB[2]),
        r2 = THUMB_R * 0.93,
        r3 = THUMB_R * 0.88,
    )
}

/// The hand's 21 joints in its own frame (MediaPipe's layout); a tip is the end of its capsule's
/// axis (the centre of the fingertip's rounded end).
fn hand_joints() -> [DVec3; N_KEYPOINTS] {
    let mut k = [DVec3::ZERO; N_KEYPOINTS];
    let mut p = DVec3::from_array(THUMB_CMC);
    k[kp::THUMB_CMC] = p;
    for (j, seg) in THUMB.iter().enumerate() {
        p += DVec3::from_array(*seg);
        k[kp::THUMB_CMC + 1 + j] = p;
    }
    for (f, (y, lengths, _)) in FINGERS.iter().enumerate() {
        let mut p = DVec3::new(0.0, *y, MCP_Z);
        k[kp::INDEX_MCP + 4 * f] = p;
        for (j, l) in lengths.iter().enumerate() {
            p.z += l;
            k[kp::INDEX_MCP + 4 * f + 1 + j] = p;
        }
    }
    k
}

/// The hand's position at phase `s` ∈ [0, 1] of an S 7 cm tall and 4 cm wide in the world y–z
/// plane (facing the camera), drawn top to bottom.
fn s_path(s: f64) -> DVec3 {
    let tau = std::f64::consts::TAU;
    DVec3::new(
        0.0,
        -0.02 * (tau * s).sin(),
        0.25 + 0.035 * (std::f64::consts::PI * s).cos(),
    )
}

/// Phase at frame `i` of `n`: still for 10 frames at either end, smooth-step in between.
fn phase(i: usize, n: usize) -> f64 {
    let hold = 10;
    let x = (i.saturating_sub(hold) as f64 / (n - 2 * hold - 1) as f64).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// The camera: from the hand's lower front left, 0.55 m away (a view the detector finds in
/// every frame, see `capsule_hand_detection_by_view`).
fn camera_view() -> View {
    View {
        lookat: [0.0, 0.0, 0.31],
        distance: 0.55,
        azimuth_deg: 15.0,
        elevation_deg: 15.0,
    }
}

fn renderer(m: &Model) -> Renderer {
    Renderer::new(
        m,
        RenderSettings {
            width: W,
            height: H,
            quality: Quality::Fast,
            depth: true,
        },
    )
    .unwrap()
}

fn rgb(r: &Renderer) -> RgbImage {
    RgbImage {
        width: r.width() as usize,
        height: r.height() as usize,
        data: r.rgb().to_vec(),
    }
}

fn load_hand(dir: &Path) -> (Model, Data) {
    let path = dir.join("hand.xml");
    std::fs::write(&path, hand_xml()).unwrap();
    let m = Model::from_xml(&path).unwrap();
    let d = Data::new(&m).unwrap();
    (m, d)
}

fn set_hand(d: &mut Data, position: DVec3) {
    let q = d.qpos_mut();
    q[..3].copy_from_slice(&position.to_array());
    q[3..7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
}

/// World → camera (x right, y down, z forward) of a free camera.
fn world_to_camera(view: &View) -> (DMat3, DVec3) {
    let pose = view.pose();
    let fwd = DVec3::from_array(pose.forward);
    let up = DVec3::from_array(pose.up);
    let right = fwd.cross(up);
    let rows = DMat3::from_cols(right, -up, fwd).transpose();
    (rows, DVec3::from_array(pose.position))
}

fn write_png_rgb(path: &Path, img: &RgbImage) {
    let f = std::fs::File::create(path).unwrap();
    let mut e = png::Encoder::new(f, img.width as u32, img.height as u32);
    e.set_color(png::ColorType::Rgb);
    e.set_depth(png::BitDepth::Eight);
    e.write_header()
        .unwrap()
        .write_image_data(&img.data)
        .unwrap();
}

/// Renders the S as a frame folder (rgbd.json, colour/, depth/) and returns the true TCP poses
/// in the world frame, one per frame.
fn render_clip(dir: &Path, frames: usize) -> Vec<Pose> {
    let (m, mut d) = load_hand(dir);
    let mut r = renderer(&m);
    let view = camera_view();
    r.set_view(view);
    let intr = r.intrinsics();
    let folder = dir.join("clip");
    std::fs::create_dir_all(folder.join("colour")).unwrap();
    std::fs::create_dir_all(folder.join("depth")).unwrap();
    let rig = format!(
        r#"{{"format_version": 1, "fps": {FPS},
 "colour": {{"fx": {fx}, "fy": {fy}, "cx": {cx}, "cy": {cy}, "width": {W}, "height": {H}}},
 "depth": {{"fx": {fx}, "fy": {fy}, "cx": {cx}, "cy": {cy}, "width": {W}, "height": {H}, "depth_scale": 0.001}},
 "colour_to_depth": {{"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0, 0, 0]}}}}"#,
        fx = intr.fx,
        fy = intr.fy,
        cx = intr.cx,
        cy = intr.cy,
    );
    std::fs::write(folder.join("rgbd.json"), rig).unwrap();
    let joints = hand_joints();
    let mut truth = Vec::with_capacity(frames);
    for i in 0..frames {
        let at = s_path(phase(i, frames));
        set_hand(&mut d, at);
        r.render(&m, &mut d, &[], None).unwrap();
        write_png_rgb(&folder.join(format!("colour/{i:06}.png")), &rgb(&r));
        // Pixels that show nothing read the far plane (known only once a frame is rendered).
        let far = r.far_m();
        let mut depth = DepthImage::zeros(W, H);
        for (o, z) in depth.data.iter_mut().zip(r.depth_m()) {
            let z = f64::from(*z);
            *o = if z < 0.99 * far {
                (z * 1000.0).round().min(65534.0) as u16
            } else {
                0
            };
        }
        std::fs::write(folder.join(format!("depth/{i:06}.png")), depth.encode_png()).unwrap();
        let world = joints.map(|p| p + at);
        truth.push(tcp_pose(&world, Handedness::Right).unwrap());
    }
    truth
}

/// A table plane just behind the hand's plane of motion, facing the camera: its x axis is the
/// world's up, y the world's +y, z towards the camera, so the S lies in the table's x–y plane.
fn table_in_world() -> (DVec3, DMat3) {
    let o = DVec3::new(0.05, 0.0, 0.25);
    let rows = DMat3::from_cols(DVec3::Z, DVec3::Y, -DVec3::X).transpose();
    (o, rows)
}

fn write_table(path: &Path, view: &View) {
    let (o, rows) = table_in_world();
    let (cam_rows, cam_pos) = world_to_camera(view);
    let x = rows.row(0);
    let y = rows.row(1);
    let cam = |p: DVec3| TablePoint::Camera((cam_rows * (p - cam_pos)).to_array());
    let spec = TableSpec {
        format_version: 1,
        o: cam(o),
        c: cam(o + 0.3 * x),
        p: cam(o + 0.3 * y),
        depth_frame: 0,
    };
    std::fs::write(path, serde_json::to_string(&spec).unwrap()).unwrap();
}

/// Accuracy of a learned TCP path against the truth (both in the table frame).
#[derive(Debug)]
#[allow(dead_code)] // height_mm and frames are read through Debug, in the printed report
struct Accuracy {
    /// Distance between the learned and the true path's centroids.
    centroid_mm: f64,
    /// The centroid offset along the table normal (towards the camera here).
    height_mm: f64,
    /// RMS of the x–y differences after removing each path's centroid.
    shape_rms_mm: f64,
    /// Learned path length over the true one.
    path_ratio: f64,
    /// Median angle between learned and true TCP orientations.
    orientation_deg: f64,
    /// Frames compared.
    frames: usize,
}

fn compare(t: &[f64], learned: &[Pose], truth_world: &[Pose]) -> Accuracy {
    let (o, rows) = table_in_world();
    let rot = DQuat::from_mat3(&rows);
    let mut a = Vec::new();
    let mut b = Vec::new();
    let mut angles = Vec::new();
    for (ti, p) in t.iter().zip(learned) {
        let i = (ti * FPS).round() as usize;
        let truth = truth_world[i];
        a.push(p.position);
        b.push(rows * (truth.position - o));
        angles.push(p.rotation.angle_between(rot * truth.rotation).to_degrees());
    }
    let n = a.len() as f64;
    let ca = a.iter().copied().sum::<DVec3>() / n;
    let cb = b.iter().copied().sum::<DVec3>() / n;
    let shape = (a
        .iter()
        .zip(&b)
        .map(|(p, q)| ((*p - ca) - (*q - cb)).truncate().length_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    let length = |v: &[DVec3]| v.windows(2).map(|w| (w[1] - w[0]).length()).sum::<f64>();
    angles.sort_by(f64::total_cmp);
    Accuracy {
        centroid_mm: (ca - cb).length() * 1e3,
        height_mm: (ca.z - cb.z) * 1e3,
        shape_rms_mm: shape * 1e3,
        path_ratio: length(&a) / length(&b),
        orientation_deg: angles[angles.len() / 2],
        frames: a.len(),
    }
}

fn learned_path(recording: &Path) -> (Vec<f64>, Vec<Pose>) {
    let opts = PrepareOptions::default();
    let mut raw = read_input(&Input::Recording(recording.to_path_buf()), &opts).unwrap();
    let demo = clean(raw.remove(0), 1.0, 0.0, &opts).unwrap();
    (demo.t, demo.poses)
}

#[test]
fn a_rendered_hand_drawing_an_s_is_tracked_and_learned_within_the_accuracy_goal() {
    let dir = tempfile::tempdir().unwrap();
    let frames = 90;
    let truth = render_clip(dir.path(), frames);
    let table = dir.path().join("table.json");
    write_table(&table, &camera_view());
    let folder = FrameFolder::open(&dir.path().join("clip")).unwrap();
    let models = common::models();
    let tracker = TrackerConfig::default();
    let runs = [
        (
            "estimator only",
            RecordingConfig {
                tracker,
                fusion: None,
                filter: None,
            },
        ),
        (
            "fused, unfiltered",
            RecordingConfig {
                filter: None,
                ..RecordingConfig::fused(tracker)
            },
        ),
        ("fused + One-Euro", RecordingConfig::fused(tracker)),
    ];
    let mut results = Vec::new();
    for (name, config) in runs {
        let out = dir.path().join(name.replace([' ', ',', '+'], "_"));
        let summary = write_recording(
            &folder,
            models,
            config,
            &TableSource::File(table.clone()),
            &out,
            &mut |_, _| {},
        )
        .unwrap();
        let (t, poses) = learned_path(&out);
        let acc = compare(&t, &poses, &truth);
        println!(
            "{name}: {}/{} frames with a hand, {} fused, hand scale {:.3}; {acc:?}",
            summary.frames_with_hand, summary.frames, summary.frames_fused, summary.hand_scale
        );
        results.push((name, summary, acc));
    }
    let (_, summary, acc) = &results[2];
    assert_eq!(summary.frames_with_hand, frames);
    assert_eq!(summary.frames_fused, frames);
    // The goal: the TCP path's centroid within 2 cm, its shape within 4 mm RMS, its length
    // within 10 % (jitter lengthens a path).
    assert!(acc.centroid_mm <= 20.0, "{acc:?}");
    assert!(acc.shape_rms_mm <= 4.0, "{acc:?}");
    assert!((0.9..=1.1).contains(&acc.path_ratio), "{acc:?}");
    assert!(acc.orientation_deg < 20.0, "{acc:?}");
    // The estimator's landmarks alone, placed by one depth offset, jitter far more.
    let (_, _, alone) = &results[0];
    assert!(alone.path_ratio > 1.3, "{alone:?}");
}

/// How often the palm detector and landmark model find the capsule hand, by camera direction.
#[test]
fn capsule_hand_detection_by_view() {
    let dir = tempfile::tempdir().unwrap();
    let (m, mut d) = load_hand(dir.path());
    set_hand(&mut d, s_path(0.0));
    let mut r = renderer(&m);
    let models = common::models();
    let (mut found, mut total) = (0, 0);
    let mut chosen = None;
    for az in [-30.0, -15.0, 0.0, 15.0, 30.0] {
        for el in [-30.0, -15.0, 0.0, 15.0, 30.0] {
            let view = View {
                azimuth_deg: az,
                elevation_deg: el,
                ..camera_view()
            };
            r.set_view(view);
            r.render(&m, &mut d, &[], None).unwrap();
            let mut t = Tracker::new(TrackerConfig {
                static_mode: true,
                ..TrackerConfig::default()
            });
            let hand = t.update(models, &rgb(&r)).unwrap();
            total += 1;
            if let Some(h) = &hand {
                found += 1;
                println!(
                    "az {az} el {el}: presence {:.2} p_right {:.2}",
                    h.presence, h.p_right
                );
            } else {
                println!("az {az} el {el}: none");
            }
            if view == camera_view() {
                chosen = hand;
            }
        }
    }
    println!("detected in {found} of {total} views");
    let chosen = chosen.expect("the clip's view finds the hand");
    assert_eq!(chosen.handedness(), Handedness::Right);
    assert!(found * 4 >= total * 3, "{found} of {total}");
}
