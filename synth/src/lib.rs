//! Synthetic RGB-D hand recordings with ground truth, in the recording format of `learn/README.md`.
//!
//! A virtual right hand (21 keypoints with human proportions) holds a pen between thumb and index
//! tips and traces a digit (single-stroke templates, 6–8 cm tall) on an A4 sheet centred at
//! (0.5, 0, 0) on the table, or carries a cube from the table centre to the target area on the
//! right (the *placing* segment of pick-and-place, grasped from a low angle as the paper observed).
//! A virtual 320×240 depth camera above the far side of the table looks at the scene obliquely.
//! Per demonstration the generator varies the speed profile, size, slant, position and hand tilt;
//! it adds keypoint, pixel and depth noise, a few dropped frames and a short occlusion. Everything
//! is deterministic from the seed (each frame has its own stream, so rendering runs in parallel).
//!
//! World = table = robot frame: z = 0 is the table top, the robot base (and the demonstrator) at
//! the origin, facing +x. The writer's right is −y.

pub mod rendered_hand;

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use glam::{DAffine3, DMat3, DQuat, DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use mimic_learn::camera::{DepthImage, Intrinsics, DEFAULT_SURFACE_TO_JOINT_M};
use mimic_learn::error::LearnError;
use mimic_learn::hand::{kp, tcp_pose, Handedness, Pose, N_KEYPOINTS};
use mimic_learn::io::{depth_path, CameraFile, TablePoint, TableSpec};
use mimic_promp::timing::min_jerk;
use mimic_sim::scene::{CUBE_SIZE, SHEET_CENTER, SHEET_TOP_Z, TARGET_CENTER};

/// Centre of the A4 sheet (and of the table's drawing area), on the table top.
const SHEET_CENTRE: DVec3 = DVec3::new(SHEET_CENTER[0], SHEET_CENTER[1], 0.0);
/// Centre of the pick-and-place target area (robot's right), on the table top.
const TARGET_CENTRE: DVec3 = DVec3::new(TARGET_CENTER[0], TARGET_CENTER[1], 0.0);
/// Half the edge of the cube being placed.
const CUBE_HALF: f64 = CUBE_SIZE / 2.0;
/// Distance from the pinch point (TCP) to the pen tip along the TCP z-axis.
pub const PEN_TIP_OFFSET: f64 = 0.03;
/// Radius of the rendered sphere around the palm keypoints (wrist, MCPs), metres: the skin-to-joint
/// offset the pipeline assumes by default.
pub const PALM_RADIUS: f64 = DEFAULT_SURFACE_TO_JOINT_M;

/// What the virtual demonstrator does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Trace a digit on the sheet.
    Digit(u8),
    /// Carry a cube from the table centre to the target area.
    Place,
}

/// Noise and artefacts added to a recording.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    /// σ of the keypoint noise per coordinate (metres) in the normalised hand frame.
    pub keypoint_m: f64,
    /// σ of the keypoint pixel noise (pixels).
    pub pixel: f64,
    /// σ of the depth noise on the hand (metres, before quantisation).
    pub depth_m: f64,
    /// Probability that a hand pixel has no depth reading (0).
    pub depth_holes: f64,
    /// Isolated frames where the estimator loses the hand (never adjacent to the occlusion).
    pub dropped_frames: usize,
    /// Length (frames) of one occlusion; 0 = none.
    pub occlusion_frames: usize,
}

impl Noise {
    /// The default: 1.5 mm keypoint noise (≈2.6 mm in 3-D), 0.3 px, 1 mm depth noise, 2 % holes,
    /// 3 isolated dropped frames (never next to the occlusion) and a 5-frame occlusion, so the
    /// longest run without a hand is 0.2 s at 30 fps.
    pub const DEFAULT: Noise = Noise {
        keypoint_m: 0.0015,
        pixel: 0.3,
        depth_m: 0.001,
        depth_holes: 0.02,
        dropped_frames: 3,
        occlusion_frames: 5,
    };
    /// No noise, no dropped frames (depth is still quantised to millimetres).
    pub const NONE: Noise = Noise {
        keypoint_m: 0.0,
        pixel: 0.0,
        depth_m: 0.0,
        depth_holes: 0.0,
        dropped_frames: 0,
        occlusion_frames: 0,
    };
}

/// Options of the generator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SynthOptions {
    /// Seed of every random choice.
    pub seed: u64,
    /// Noise model.
    pub noise: Noise,
    /// Frames per second.
    pub fps: f64,
    /// Also write camera-frame landmarks (`landmarks_camera`), which lets readers skip depth.
    pub camera_landmarks: bool,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            seed: 0,
            noise: Noise::DEFAULT,
            fps: 30.0,
            camera_landmarks: false,
        }
    }
}

/// One generated frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthFrame {
    /// Time (s).
    pub t: f64,
    /// Whether the estimator "sees" the hand in this frame.
    pub visible: bool,
    /// True keypoints in the world frame.
    pub world: [DVec3; N_KEYPOINTS],
    /// Ground-truth TCP pose in the world (robot) frame.
    pub tcp: Pose,
    /// Pen tip (digits) or cube centre (place), world frame.
    pub tip: DVec3,
}

/// A generated demonstration (before writing).
#[derive(Debug, Clone, PartialEq)]
pub struct SynthDemo {
    /// Task.
    pub task: Task,
    /// Demo index (with the seed, picks the variations).
    pub index: usize,
    /// Frames.
    pub frames: Vec<SynthFrame>,
    /// Camera intrinsics.
    pub camera: Intrinsics,
    /// World → camera transform.
    pub world_to_camera: DAffine3,
    /// Options used.
    pub opts: SynthOptions,
}

/// Keypoints of a right hand in a pen/pinch grip, in the TCP frame (origin at the pinch point,
/// z towards the fingertips, y from index MCP towards thumb MCP, x = y × z towards the palm).
/// The four paper keypoints are placed so the §2 heuristic returns exactly this frame.
pub const HAND_TCP: [[f64; 3]; N_KEYPOINTS] = [
    [-0.020, -0.035, -0.130], // 0 wrist
    [-0.015, 0.035, -0.085],  // 1 thumb CMC
    [0.000, 0.020, -0.045],   // 2 thumb MCP (t2)
    [0.000, 0.016, -0.020],   // 3 thumb IP
    [0.000, 0.006, 0.000],    // 4 thumb tip
    [0.000, -0.020, -0.055],  // 5 index MCP (i1)
    [-0.015, -0.016, -0.030], // 6 index PIP
    [-0.010, -0.011, -0.012], // 7 index DIP
    [0.000, -0.006, 0.000],   // 8 index tip
    [-0.005, -0.040, -0.062], // 9 middle MCP
    [0.015, -0.040, -0.042],  // 10
    [0.020, -0.032, -0.024],  // 11
    [0.018, -0.022, -0.010],  // 12 middle tip
    [-0.008, -0.058, -0.064], // 13 ring MCP
    [0.015, -0.058, -0.047],  // 14
    [0.025, -0.050, -0.036],  // 15
    [0.028, -0.042, -0.030],  // 16 ring tip
    [-0.012, -0.073, -0.062], // 17 little MCP
    [0.008, -0.075, -0.052],  // 18
    [0.020, -0.070, -0.046],  // 19
    [0.026, -0.064, -0.043],  // 20 little tip
];

fn sphere_radius(k: usize) -> f64 {
    match k {
        kp::WRIST | kp::INDEX_MCP | kp::MIDDLE_MCP | kp::RING_MCP | kp::LITTLE_MCP => PALM_RADIUS,
        4 | 8 | 12 | 16 | 20 => 0.007,
        _ => 0.008,
    }
}

/// Single-stroke digit templates: control points (u right, v up, height 1) in writing order.
fn digit_points(d: u8) -> Vec<[f64; 2]> {
    match d {
        0 => (0..=26)
            .map(|i| {
                let a = PI / 2.0 + 2.0 * PI * (i as f64 / 24.0);
                [0.3 + 0.3 * a.cos(), 0.5 + 0.5 * a.sin()]
            })
            .collect(),
        1 => vec![
            [0.10, 0.78],
            [0.25, 0.90],
            [0.35, 1.0],
            [0.35, 0.66],
            [0.35, 0.33],
            [0.35, 0.0],
        ],
        2 => vec![
            [0.0, 0.75],
            [0.15, 0.95],
            [0.4, 0.98],
            [0.55, 0.8],
            [0.5, 0.55],
            [0.25, 0.3],
            [0.0, 0.0],
            [0.3, 0.0],
            [0.6, 0.0],
        ],
        3 => vec![
            [0.0, 0.9],
            [0.25, 1.0],
            [0.5, 0.88],
            [0.45, 0.62],
            [0.2, 0.52],
            [0.5, 0.4],
            [0.55, 0.15],
            [0.3, 0.0],
            [0.0, 0.08],
        ],
        4 => vec![
            [0.45, 0.0],
            [0.45, 0.5],
            [0.45, 1.0],
            [0.2, 0.6],
            [0.0, 0.35],
            [0.3, 0.35],
            [0.6, 0.35],
        ],
        5 => vec![
            [0.55, 1.0],
            [0.3, 1.0],
            [0.08, 1.0],
            [0.05, 0.75],
            [0.03, 0.55],
            [0.3, 0.6],
            [0.55, 0.45],
            [0.55, 0.15],
            [0.3, 0.0],
            [0.0, 0.1],
        ],
        6 => vec![
            [0.5, 0.95],
            [0.3, 1.0],
            [0.1, 0.8],
            [0.0, 0.4],
            [0.1, 0.08],
            [0.3, 0.0],
            [0.5, 0.1],
            [0.55, 0.3],
            [0.4, 0.48],
            [0.15, 0.45],
            [0.02, 0.3],
        ],
        7 => vec![
            [0.0, 1.0],
            [0.3, 1.0],
            [0.6, 1.0],
            [0.45, 0.65],
            [0.3, 0.3],
            [0.2, 0.0],
        ],
        8 => vec![
            [0.3, 1.0],
            [0.05, 0.85],
            [0.1, 0.65],
            [0.3, 0.52],
            [0.5, 0.38],
            [0.55, 0.15],
            [0.3, 0.0],
            [0.05, 0.15],
            [0.1, 0.38],
            [0.3, 0.52],
            [0.5, 0.65],
            [0.55, 0.85],
            [0.3, 1.0],
        ],
        _ => vec![
            [0.55, 0.8],
            [0.4, 1.0],
            [0.15, 0.95],
            [0.05, 0.78],
            [0.2, 0.6],
            [0.45, 0.62],
            [0.55, 0.8],
            [0.52, 0.4],
            [0.45, 0.0],
        ],
    }
}

/// A smooth digit stroke: Catmull-Rom through the template, resampled by arc length at `n` points.
pub fn digit_stroke(d: u8, n: usize) -> Vec<DVec2> {
    let pts: Vec<DVec2> = digit_points(d.min(9))
        .into_iter()
        .map(DVec2::from_array)
        .collect();
    let m = pts.len();
    let at = |i: isize| pts[i.clamp(0, m as isize - 1) as usize];
    let mut fine = Vec::with_capacity((m - 1) * 40 + 1);
    for i in 0..m - 1 {
        let (p0, p1, p2, p3) = (
            at(i as isize - 1),
            at(i as isize),
            at(i as isize + 1),
            at(i as isize + 2),
        );
        for k in 0..40 {
            let s = k as f64 / 40.0;
            let (s2, s3) = (s * s, s * s * s);
            fine.push(
                0.5 * (2.0 * p1
                    + (p2 - p0) * s
                    + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * s2
                    + (3.0 * p1 - p0 - 3.0 * p2 + p3) * s3),
            );
        }
    }
    fine.push(pts[m - 1]);
    let mut cum = vec![0.0];
    for w in fine.windows(2) {
        cum.push(cum[cum.len() - 1] + (w[1] - w[0]).length());
    }
    let total = cum[cum.len() - 1];
    let mut out = Vec::with_capacity(n);
    let mut j = 0;
    for i in 0..n {
        let target = total * i as f64 / (n.max(2) - 1) as f64;
        while j + 2 < cum.len() && cum[j + 1] < target {
            j += 1;
        }
        let span = cum[j + 1] - cum[j];
        let s = if span > 0.0 {
            ((target - cum[j]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(fine[j].lerp(fine[j + 1], s));
    }
    out
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller: portable, no extra dependency.
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.gen::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

fn stream(seed: u64, a: u64, b: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(a.wrapping_mul(1_000_003).wrapping_add(b));
    rng
}

/// A look-at camera pose: OpenCV axes (x right, y down, z forward).
pub fn look_at(eye: DVec3, target: DVec3) -> DAffine3 {
    let z = (target - eye).normalize();
    let x = z.cross(DVec3::Z).normalize();
    let y = z.cross(x);
    let r_wc = DMat3::from_cols(x, y, z); // camera axes in world
    DAffine3::from_mat3_translation(r_wc, eye).inverse()
}

/// The virtual camera of a task: intrinsics and world → camera transform.
pub fn camera_for(task: Task) -> (Intrinsics, DAffine3) {
    let f = 160.0 / (30.0f64).to_radians().tan(); // 60° horizontal field of view
    let intr = Intrinsics {
        fx: f,
        fy: f,
        cx: 159.5,
        cy: 119.5,
        width: 320,
        height: 240,
        depth_scale: 0.001,
    };
    let pose = match task {
        Task::Digit(_) => look_at(DVec3::new(1.05, -0.35, 0.70), DVec3::new(0.48, 0.0, 0.03)),
        Task::Place => look_at(DVec3::new(0.20, -0.90, 0.75), DVec3::new(0.5, -0.15, 0.05)),
    };
    (intr, pose)
}

/// Orientation with tool z along `z` and tool y as close as possible to `y_hint`.
fn frame_from(z: DVec3, y_hint: DVec3) -> DQuat {
    let z = z.normalize();
    let y = (y_hint - z * y_hint.dot(z)).normalize();
    let x = y.cross(z);
    DQuat::from_mat3(&DMat3::from_cols(x, y, z)).normalize()
}

/// Generates demonstration `index` of `task`.
pub fn generate(task: Task, index: usize, opts: &SynthOptions) -> SynthDemo {
    let mut rng = stream(opts.seed, 1 + index as u64, 0);
    let fps = opts.fps;
    let idle0 = rng.gen_range(0.3..0.5);
    let idle1 = rng.gen_range(0.3..0.5);
    let gamma = rng.gen_range(0.8..1.25); // speed profile: early or late peak
    let path: Box<dyn Fn(f64) -> (DVec3, DQuat, DVec3)>;
    let move_s;
    match task {
        Task::Digit(d) => {
            move_s = rng.gen_range(1.8..2.6);
            let h = rng.gen_range(0.06..0.08);
            let slant = rng.gen_range(-0.2..0.2);
            let centre = SHEET_CENTRE
                + DVec3::new(rng.gen_range(-0.02..0.02), rng.gen_range(-0.02..0.02), 0.0);
            let tilt = rng.gen_range(25.0f64..40.0).to_radians();
            let yaw = rng.gen_range(-12.0f64..12.0).to_radians();
            let roll = rng.gen_range(-10.0f64..10.0).to_radians();
            let sway = rng.gen_range(2.0f64..5.0).to_radians();
            let stroke = digit_stroke(d, 600);
            path = Box::new(move |s: f64| {
                let f = s * (stroke.len() - 1) as f64;
                let i = (f.floor() as usize).min(stroke.len() - 2);
                let uv = stroke[i].lerp(stroke[i + 1], f - i as f64);
                let (u, v) = (uv.x - 0.3 + slant * (uv.y - 0.5), uv.y - 0.5);
                // Writer's right = −y, writer's up = +x.
                let tip = DVec3::new(centre.x + v * h, centre.y - u * h, SHEET_TOP_Z);
                let a = yaw + sway * (2.0 * PI * s).sin();
                let z = DVec3::new(tilt.sin() * a.cos(), tilt.sin() * a.sin(), -tilt.cos());
                let q = DQuat::from_axis_angle(z, roll)
                    * frame_from(z, DVec3::new(-a.sin(), a.cos(), 0.0));
                let tcp = tip - z * PEN_TIP_OFFSET;
                (tcp, q, tip)
            });
        }
        Task::Place => {
            move_s = rng.gen_range(1.6..2.4);
            let start = DVec3::new(
                0.5 + rng.gen_range(-0.03..0.03),
                rng.gen_range(-0.03..0.03),
                CUBE_HALF,
            );
            let goal = TARGET_CENTRE
                + DVec3::new(
                    rng.gen_range(-0.06..0.06),
                    rng.gen_range(-0.06..0.06),
                    CUBE_HALF,
                );
            let lift = rng.gen_range(0.10..0.16);
            let pitch = rng.gen_range(20.0f64..35.0).to_radians(); // low grasp: approach nearly horizontal
            let yaw0 = rng.gen_range(-40.0f64..-20.0).to_radians();
            let dyaw = rng.gen_range(-10.0f64..10.0).to_radians();
            path = Box::new(move |s: f64| {
                let c = start.lerp(goal, s);
                let tcp = DVec3::new(c.x, c.y, c.z + lift * 4.0 * s * (1.0 - s));
                let a = yaw0 + dyaw * s;
                let z = DVec3::new(pitch.cos() * a.cos(), pitch.cos() * a.sin(), -pitch.sin());
                let q = frame_from(z, DVec3::Z);
                (tcp, q, tcp)
            });
        }
    }
    let total = idle0 + move_s + idle1;
    let n = (total * fps).round() as usize + 1;
    let mut visible = vec![true; n];
    let noise = opts.noise;
    if n > 30 {
        let dropped: Vec<usize> = (0..noise.dropped_frames)
            .map(|_| rng.gen_range(10..n - 10))
            .collect();
        let occlusion = (noise.occlusion_frames > 0).then(|| {
            let k = rng.gen_range(n / 3..(2 * n / 3).max(n / 3 + 1));
            k..(k + noise.occlusion_frames).min(n)
        });
        for mut k in dropped {
            // A dropped frame stays isolated: one touching the occlusion moves one frame further
            // out, so the longest gap is the occlusion alone (6 intervals, 0.2 s at 30 fps).
            if let Some(o) = &occlusion {
                if k + 1 == o.start {
                    k = o.start.saturating_sub(2);
                } else if k == o.end {
                    k = (o.end + 1).min(n - 1);
                }
            }
            visible[k] = false;
        }
        if let Some(o) = occlusion {
            for v in &mut visible[o] {
                *v = false;
            }
        }
    }
    let hand: Vec<DVec3> = HAND_TCP.iter().map(|p| DVec3::from_array(*p)).collect();
    let frames = (0..n)
        .map(|i| {
            let t = i as f64 / fps;
            let (s, _) = min_jerk(((t - idle0) / move_s).clamp(0.0, 1.0).powf(gamma));
            let (tcp_p, q, tip) = path(s);
            let mut world = [DVec3::ZERO; N_KEYPOINTS];
            for (w, h) in world.iter_mut().zip(&hand) {
                *w = tcp_p + q * *h;
            }
            // The ground truth is the heuristic on the true keypoints (equal to (tcp_p, q) by design).
            let tcp = tcp_pose(&world, Handedness::Right).unwrap_or(Pose {
                position: tcp_p,
                rotation: q,
            });
            SynthFrame {
                t,
                visible: visible[i],
                world,
                tcp,
                tip,
            }
        })
        .collect();
    let (camera, world_to_camera) = camera_for(task);
    SynthDemo {
        task,
        index,
        frames,
        camera,
        world_to_camera,
        opts: *opts,
    }
}

/// The table's depth image (no hand) seen by `camera` at `world_to_camera`; pixels whose ray misses
/// the table top (|x − 0.5| ≤ 0.6, |y| ≤ 0.75) read 0.
pub fn render_table(camera: &Intrinsics, world_to_camera: &DAffine3) -> DepthImage {
    let cam_to_world = world_to_camera.inverse();
    let eye = cam_to_world.translation;
    let mut img = DepthImage::zeros(camera.width, camera.height);
    for v in 0..camera.height {
        for u in 0..camera.width {
            let r_cam = camera.back_project(DVec2::new(u as f64, v as f64), 1.0);
            let r = cam_to_world.transform_vector3(r_cam);
            if r.z >= -1e-9 {
                continue;
            }
            let s = -eye.z / r.z; // r_cam.z = 1, so s is the z-depth
            let hit = eye + r * s;
            if (hit.x - 0.5).abs() <= 0.6 && hit.y.abs() <= 0.75 {
                img.data[(v * camera.width + u) as usize] =
                    (s / camera.depth_scale).round().min(65535.0) as u16;
            }
        }
    }
    img
}

/// One frame's depth image: the table plus the hand as spheres around its keypoints, with noise
/// and holes on the hand only (the rest compresses to almost nothing).
fn render_frame(
    demo: &SynthDemo,
    table: &DepthImage,
    frame: usize,
    rng: &mut ChaCha8Rng,
) -> DepthImage {
    let cam = &demo.camera;
    let mut img = table.clone();
    let f = &demo.frames[frame];
    let mut best = vec![f64::INFINITY; img.data.len()];
    for (k, w) in f.world.iter().enumerate() {
        let c = demo.world_to_camera.transform_point3(*w);
        let rad = sphere_radius(k);
        let Some(px) = cam.project(c) else { continue };
        let span = (rad * cam.fx / (c.z - rad).max(0.05)).ceil() as i64 + 1;
        for v in (px.y.round() as i64 - span)..=(px.y.round() as i64 + span) {
            for u in (px.x.round() as i64 - span)..=(px.x.round() as i64 + span) {
                if u < 0 || v < 0 || u >= cam.width as i64 || v >= cam.height as i64 {
                    continue;
                }
                let r = cam.back_project(DVec2::new(u as f64, v as f64), 1.0);
                let rn = r.normalize();
                let b = rn.dot(c);
                let disc = b * b - c.length_squared() + rad * rad;
                if disc < 0.0 {
                    continue;
                }
                let z = (b - disc.sqrt()) * rn.z;
                let i = (v as u32 * cam.width + u as u32) as usize;
                if z < best[i] {
                    best[i] = z;
                }
            }
        }
    }
    let noise = demo.opts.noise;
    for (i, z) in best.iter().enumerate() {
        if !z.is_finite() {
            continue;
        }
        if noise.depth_holes > 0.0 && rng.gen::<f64>() < noise.depth_holes {
            img.data[i] = 0;
            continue;
        }
        let zn = z + noise.depth_m * normal(rng);
        img.data[i] = (zn / cam.depth_scale).round().clamp(1.0, 65535.0) as u16;
    }
    img
}

#[derive(Serialize)]
struct FrameOut {
    t: f64,
    hand: Option<Handedness>,
    #[serde(skip_serializing_if = "Option::is_none")]
    landmarks: Option<Vec<[f64; 3]>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    image: Option<Vec<[f64; 2]>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    landmarks_camera: Option<Vec<[f64; 3]>>,
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    std::fs::write(path, bytes).map_err(|e| LearnError::io(path, e))
}

/// Writes `demo` as a recording folder at `dir` (created): keypoints.jsonl, depth/NNNNNN.png,
/// camera.json, table.json, recording.json and ground_truth.csv.
pub fn write_recording(demo: &SynthDemo, dir: &Path) -> Result<(), LearnError> {
    let depth_dir = dir.join("depth");
    std::fs::create_dir_all(&depth_dir).map_err(|e| LearnError::io(&depth_dir, e))?;
    let cam = demo.camera;
    let w2c = demo.world_to_camera;
    let noise = demo.opts.noise;
    let table = render_table(&cam, &w2c);
    let seed = demo.opts.seed;
    let idx = demo.index as u64 + 1;
    // Per-frame streams: the result does not depend on the thread schedule.
    let lines: Vec<String> = (0..demo.frames.len())
        .into_par_iter()
        .map(|i| -> Result<String, LearnError> {
            let f = &demo.frames[i];
            let mut rng = stream(seed, idx, 1 + i as u64);
            let img = render_frame(demo, &table, i, &mut rng);
            write(&depth_path(dir, i), &img.encode_png())?;
            let out = if f.visible {
                let cam_pts: Vec<DVec3> =
                    f.world.iter().map(|p| w2c.transform_point3(*p)).collect();
                let centre = [
                    kp::WRIST,
                    kp::INDEX_MCP,
                    kp::MIDDLE_MCP,
                    kp::RING_MCP,
                    kp::LITTLE_MCP,
                ]
                .iter()
                .map(|&k| cam_pts[k])
                .sum::<DVec3>()
                    / 5.0;
                let mut landmarks = Vec::with_capacity(N_KEYPOINTS);
                let mut image = Vec::with_capacity(N_KEYPOINTS);
                for p in &cam_pts {
                    let jitter = DVec3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng))
                        * noise.keypoint_m;
                    landmarks.push((*p - centre + jitter).to_array());
                    let px = cam.project(*p).unwrap_or(DVec2::ZERO)
                        + DVec2::new(normal(&mut rng), normal(&mut rng)) * noise.pixel;
                    image.push(px.to_array());
                }
                FrameOut {
                    t: f.t,
                    hand: Some(Handedness::Right),
                    landmarks: Some(landmarks),
                    image: Some(image),
                    landmarks_camera: demo
                        .opts
                        .camera_landmarks
                        .then(|| cam_pts.iter().map(|p| p.to_array()).collect()),
                }
            } else {
                FrameOut {
                    t: f.t,
                    hand: None,
                    landmarks: None,
                    image: None,
                    landmarks_camera: None,
                }
            };
            serde_json::to_string(&out)
                .map_err(|e| LearnError::in_file(dir, format!("serialising frame {i}: {e}")))
        })
        .collect::<Result<_, _>>()?;
    write(
        &dir.join("keypoints.jsonl"),
        (lines.join("\n") + "\n").as_bytes(),
    )?;
    let json = |v: &dyn erased::Ser| v.to_pretty();
    write(
        &dir.join("camera.json"),
        json(&CameraFile {
            format_version: 1,
            intrinsics: cam,
        })
        .as_bytes(),
    )?;
    let tp = |p: DVec3| TablePoint::Camera(w2c.transform_point3(p).to_array());
    let spec = TableSpec {
        format_version: 1,
        o: tp(DVec3::ZERO),
        c: tp(DVec3::new(0.5, 0.0, 0.0)),
        p: tp(DVec3::new(0.5, 0.3, 0.0)),
        depth_frame: 0,
    };
    write(&dir.join("table.json"), json(&spec).as_bytes())?;
    let meta = serde_json::json!({
        "format_version": 1,
        "source": format!("mimic synth {}", env!("CARGO_PKG_VERSION")),
        "task": demo.task,
        "demo": demo.index,
        "seed": demo.opts.seed,
        "fps": demo.opts.fps,
        "noise": demo.opts.noise,
        "frames": demo.frames.len(),
        "hand": "right",
    });
    write(&dir.join("recording.json"), json(&meta).as_bytes())?;
    let mut gt = String::from("frame,t,x,y,z,qw,qx,qy,qz,tip_x,tip_y,tip_z,visible\n");
    for (i, f) in demo.frames.iter().enumerate() {
        let (p, q, tip) = (f.tcp.position, f.tcp.rotation, f.tip);
        gt.push_str(&format!(
            "{i},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            f.t,
            p.x,
            p.y,
            p.z,
            q.w,
            q.x,
            q.y,
            q.z,
            tip.x,
            tip.y,
            tip.z,
            u8::from(f.visible)
        ));
    }
    write(&dir.join("ground_truth.csv"), gt.as_bytes())
}

mod erased {
    /// Pretty JSON of any serialisable value (writing into a String cannot fail for these types).
    pub trait Ser {
        fn to_pretty(&self) -> String;
    }
    impl<T: serde::Serialize> Ser for T {
        fn to_pretty(&self) -> String {
            serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
        }
    }
}

/// One ground-truth row of `ground_truth.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    /// Frame index.
    pub frame: usize,
    /// Time (s).
    pub t: f64,
    /// TCP pose in the table/robot frame.
    pub tcp: Pose,
    /// Pen tip (digits) or cube centre (place).
    pub tip: DVec3,
    /// Whether the hand was visible to the estimator.
    pub visible: bool,
}

/// Reads a `ground_truth.csv` written by [`write_recording`].
pub fn read_ground_truth(path: &Path) -> Result<Vec<GroundTruth>, LearnError> {
    let text = std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let v: Vec<f64> = line
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| LearnError::at_line(path, i + 1, format!("not a number: {e}")))?;
        if v.len() != 13 {
            return Err(LearnError::at_line(
                path,
                i + 1,
                format!("{} fields, expected 13", v.len()),
            ));
        }
        out.push(GroundTruth {
            frame: v[0] as usize,
            t: v[1],
            tcp: Pose {
                position: DVec3::new(v[2], v[3], v[4]),
                rotation: DQuat::from_xyzw(v[6], v[7], v[8], v[5]),
            },
            tip: DVec3::new(v[9], v[10], v[11]),
            visible: v[12] != 0.0,
        });
    }
    Ok(out)
}

/// Which demonstrations a set contains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetKind {
    /// `demos` recordings of one digit.
    Digit(u8),
    /// `demos` recordings of every digit 0–9 (subfolders `digit_D`).
    AllDigits,
    /// `demos` placing recordings.
    Place,
}

/// Generates and writes a set of recordings under `out` (`demo_NN`, or `digit_D/demo_NN` for all
/// digits), calling `progress(done, total)` after each. Returns the recording folders.
pub fn write_set(
    kind: SetKind,
    demos: usize,
    opts: &SynthOptions,
    out: &Path,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<PathBuf>, LearnError> {
    let jobs: Vec<(Task, PathBuf)> = match kind {
        SetKind::Digit(d) => (0..demos)
            .map(|i| (Task::Digit(d), out.join(format!("demo_{i:02}"))))
            .collect(),
        SetKind::Place => (0..demos)
            .map(|i| (Task::Place, out.join(format!("demo_{i:02}"))))
            .collect(),
        SetKind::AllDigits => (0..10u8)
            .flat_map(|d| {
                (0..demos).map(move |i| {
                    (
                        Task::Digit(d),
                        out.join(format!("digit_{d}")).join(format!("demo_{i:02}")),
                    )
                })
            })
            .collect(),
    };
    let total = jobs.len();
    let mut dirs = Vec::with_capacity(total);
    for (n, (task, dir)) in jobs.into_iter().enumerate() {
        let index = n % demos.max(1);
        // Each digit gets its own variations: offset the seed by the digit.
        let mut o = *opts;
        if let Task::Digit(d) = task {
            o.seed = opts.seed.wrapping_add(1000 * d as u64);
        }
        write_recording(&generate(task, index, &o), &dir)?;
        dirs.push(dir);
        progress(n + 1, total);
    }
    Ok(dirs)
}
