//! A rendered RGB-D clip of a hand with known joints: a skin-coloured right hand built from
//! capsules, moved along an S in front of a wall and rendered by MuJoCo, written as a frame
//! folder (`rgbd.json`, `colour/`, `depth/`) that `mimic track` reads, with the true TCP path.
//!
//! The truth is the hand's own joints placed by the scene, independent of any tracking: the
//! accuracy of a tracked recording is measured against it in the table frame ([`ClipTruth`]).

use std::path::{Path, PathBuf};

use glam::{DMat3, DQuat, DVec3};
use mimic_learn::camera::DepthImage;
use mimic_learn::error::LearnError;
use mimic_learn::hand::{kp, tcp_pose, Handedness, Pose, N_KEYPOINTS};
use mimic_learn::io::{TablePoint, TableSpec};
use mimic_learn::pipeline::{clean, read_input, Input, PrepareOptions};
use mimic_sim::render::{Quality, RenderSettings, Renderer, View};
use mimic_sim::{Data, Model};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Skin colour of the hand (RGBA).
const SKIN: &str = "0.87 0.66 0.53 1";
/// Frame width (px).
pub const WIDTH: u32 = 640;
/// Frame height (px).
pub const HEIGHT: u32 = 480;
/// Frames per second of a clip.
pub const FPS: f64 = 30.0;
/// Frames the hand holds still at either end of a clip.
const HOLD_FRAMES: usize = 10;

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

/// Why a clip could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    /// A file or folder could not be written.
    #[error("{path}: {reason}")]
    File {
        /// The file or folder.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// MuJoCo refused the scene or a render.
    #[error("rendered hand: {0}")]
    Sim(String),
    /// The spec cannot be rendered.
    #[error("clip spec: {0}")]
    Spec(String),
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> ClipError {
    ClipError::File {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// MJCF of a right hand: palm facing −x, fingers along +z, thumb towards +y, a forearm below.
fn hand_xml() -> String {
    let mut fingers = String::new();
    for (y, [l1, l2, l3], r) in FINGERS {
        fingers += &format!(
            r#"<body pos="0 {y} {MCP_Z}"><geom type="capsule" fromto="0 0 0 0 0 {l1}" size="{r}"/>
                 <body pos="0 0 {l1}"><geom type="capsule" fromto="0 0 0 0 0 {l2}" size="{r2}"/>
                   <body pos="0 0 {l2}"><geom type="capsule" fromto="0 0 0 0 0 {l3}" size="{r3}"/></body>
                 </body></body>"#,
            r2 = r * 0.92,
            r3 = r * 0.85,
        );
    }
    let v = |p: [f64; 3]| format!("{} {} {}", p[0], p[1], p[2]);
    format!(
        r#"<mujoco><visual><global fovy="45" offwidth="{WIDTH}" offheight="{HEIGHT}"/><headlight ambient="0.5 0.5 0.5" diffuse="0.5 0.5 0.5"/></visual>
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
pub fn hand_joints() -> [DVec3; N_KEYPOINTS] {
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

/// One clip: how many frames, and where and how large the S is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ClipSpec {
    /// Frames (at [`FPS`]); the S takes all but the still frames at either end, so fewer frames
    /// draw it faster.
    pub frames: usize,
    /// Scale of the S (1 = 7 cm tall, 4 cm wide).
    pub scale: f64,
    /// Shift of the S in the world y–z plane (m): y to the hand's left, z up.
    pub offset_m: [f64; 2],
}

impl Default for ClipSpec {
    /// The S of the tracking acceptance test: 90 frames (3 s), full size, centred.
    fn default() -> Self {
        ClipSpec {
            frames: 90,
            scale: 1.0,
            offset_m: [0.0, 0.0],
        }
    }
}

impl ClipSpec {
    /// The hand's position at phase `s` ∈ [0, 1] of the S in the world y–z plane (facing the
    /// camera), drawn top to bottom.
    pub fn s_path(&self, s: f64) -> DVec3 {
        let tau = std::f64::consts::TAU;
        DVec3::new(
            0.0,
            self.offset_m[0] - self.scale * 0.02 * (tau * s).sin(),
            0.25 + self.offset_m[1] + self.scale * 0.035 * (std::f64::consts::PI * s).cos(),
        )
    }

    /// Phase at frame `i`: still for [`HOLD_FRAMES`] at either end, smooth-step in between.
    pub fn phase(&self, i: usize) -> f64 {
        let moving = self.frames.saturating_sub(2 * HOLD_FRAMES + 1).max(1);
        let x = (i.saturating_sub(HOLD_FRAMES) as f64 / moving as f64).clamp(0.0, 1.0);
        x * x * (3.0 - 2.0 * x)
    }

    /// Demonstration `index` of a set drawn from `seed`: the default S with its size varied by
    /// up to ±10 %, shifted by up to 8 mm and drawn in 80–100 frames (the same seed and index,
    /// the same clip).
    pub fn varied(seed: u64, index: usize) -> ClipSpec {
        let mut rng =
            ChaCha8Rng::seed_from_u64(seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        ClipSpec {
            frames: rng.gen_range(80..=100),
            scale: rng.gen_range(0.9..=1.1),
            offset_m: [rng.gen_range(-0.008..=0.008), rng.gen_range(-0.008..=0.008)],
        }
    }

    fn validate(&self) -> Result<(), ClipError> {
        if self.frames < 2 * HOLD_FRAMES + 2 {
            return Err(ClipError::Spec(format!(
                "frames: {} is too few (at least {})",
                self.frames,
                2 * HOLD_FRAMES + 2
            )));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(ClipError::Spec(format!(
                "scale: {} must be > 0",
                self.scale
            )));
        }
        if !self.offset_m.iter().all(|v| v.is_finite()) {
            return Err(ClipError::Spec(format!(
                "offset_m: {:?} is not finite",
                self.offset_m
            )));
        }
        Ok(())
    }
}

/// The camera: from the hand's lower front left, 0.55 m away (a view the palm detector and the
/// landmark model find the capsule hand from).
pub fn camera_view() -> View {
    View {
        lookat: [0.0, 0.0, 0.31],
        distance: 0.55,
        azimuth_deg: 15.0,
        elevation_deg: 15.0,
    }
}

/// World → camera (x right, y down, z forward) of a free camera: rotation rows and the camera
/// position.
pub fn world_to_camera(view: &View) -> (DMat3, DVec3) {
    let pose = view.pose();
    let fwd = DVec3::from_array(pose.forward);
    let up = DVec3::from_array(pose.up);
    let right = fwd.cross(up);
    let rows = DMat3::from_cols(right, -up, fwd).transpose();
    (rows, DVec3::from_array(pose.position))
}

/// A table plane just behind the hand's plane of motion, facing the camera: origin and the
/// world → table rotation rows. Its x axis is the world's up, y the world's +y, z towards the
/// camera, so the S lies in the table's x–y plane.
pub fn table_in_world() -> (DVec3, DMat3) {
    let o = DVec3::new(0.05, 0.0, 0.25);
    let rows = DMat3::from_cols(DVec3::Z, DVec3::Y, -DVec3::X).transpose();
    (o, rows)
}

/// The capsule hand's scene and a renderer of it.
pub struct HandScene {
    model: Model,
    data: Data,
    renderer: Renderer,
}

impl HandScene {
    /// Loads the hand (its MJCF written to `dir/hand.xml`) with a colour + depth renderer of
    /// [`WIDTH`]×[`HEIGHT`].
    pub fn new(dir: &Path) -> Result<HandScene, ClipError> {
        let path = dir.join("hand.xml");
        std::fs::write(&path, hand_xml()).map_err(|e| file_err(&path, e))?;
        let model = Model::from_xml(&path).map_err(|e| ClipError::Sim(e.to_string()))?;
        let data = Data::new(&model).map_err(|e| ClipError::Sim(e.to_string()))?;
        let renderer = Renderer::new(
            &model,
            RenderSettings {
                width: WIDTH,
                height: HEIGHT,
                quality: Quality::Fast,
                depth: true,
            },
        )
        .map_err(|e| ClipError::Sim(e.to_string()))?;
        Ok(HandScene {
            model,
            data,
            renderer,
        })
    }

    /// Puts the hand's wrist at `position`, upright.
    pub fn place(&mut self, position: DVec3) {
        let q = self.data.qpos_mut();
        q[..3].copy_from_slice(&position.to_array());
        q[3..7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
    }

    /// Renders the scene from `view`; the frame is then in [`HandScene::renderer`].
    pub fn render(&mut self, view: View) -> Result<&Renderer, ClipError> {
        self.renderer.set_view(view);
        self.renderer
            .render(&self.model, &mut self.data, &[], None)
            .map_err(|e| ClipError::Sim(e.to_string()))?;
        Ok(&self.renderer)
    }

    /// The renderer (its last frame, intrinsics and depth range).
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }
}

/// Accuracy of a tracked TCP path against the truth (both in the table frame).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Accuracy {
    /// Distance between the tracked and the true path's centroids.
    pub centroid_mm: f64,
    /// The centroid offset along the table normal (towards the camera here).
    pub height_mm: f64,
    /// RMS of the x–y differences after removing each path's centroid.
    pub shape_rms_mm: f64,
    /// Tracked path length over the true one.
    pub path_ratio: f64,
    /// Median angle between tracked and true TCP orientations.
    pub orientation_deg: f64,
    /// Frames compared.
    pub frames: usize,
}

/// The tracking goal on a rendered clip: the TCP path's centroid within this distance (mm).
pub const CENTROID_GOAL_MM: f64 = 20.0;
/// The tracking goal: the path's shape within this RMS (mm).
pub const SHAPE_RMS_GOAL_MM: f64 = 4.0;
/// The tracking goal: the path's length within 10 % of the true one (jitter lengthens a path).
pub const PATH_RATIO_GOAL: std::ops::RangeInclusive<f64> = 0.9..=1.1;

impl Accuracy {
    /// How the path misses the tracking goal ([`CENTROID_GOAL_MM`], [`SHAPE_RMS_GOAL_MM`],
    /// [`PATH_RATIO_GOAL`]), one line each; empty when it meets it.
    pub fn goal_misses(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.centroid_mm.is_nan() || self.centroid_mm > CENTROID_GOAL_MM {
            out.push(format!(
                "centroid {:.1} mm > {CENTROID_GOAL_MM} mm",
                self.centroid_mm
            ));
        }
        if self.shape_rms_mm.is_nan() || self.shape_rms_mm > SHAPE_RMS_GOAL_MM {
            out.push(format!(
                "shape RMS {:.2} mm > {SHAPE_RMS_GOAL_MM} mm",
                self.shape_rms_mm
            ));
        }
        if !PATH_RATIO_GOAL.contains(&self.path_ratio) {
            out.push(format!(
                "path ratio {:.3} outside {:?}",
                self.path_ratio, PATH_RATIO_GOAL
            ));
        }
        out
    }
}

/// What a clip shows: the true TCP pose of every frame, in the world frame.
#[derive(Debug, Clone)]
pub struct ClipTruth {
    /// The clip's spec.
    pub spec: ClipSpec,
    /// TCP pose per frame (world frame).
    pub tcp_world: Vec<Pose>,
    /// The frame folder.
    pub folder: PathBuf,
    /// The table file (`TableSpec`, points in the camera frame) for `mimic track --table`.
    pub table: PathBuf,
}

impl ClipTruth {
    /// Compares a path `learned` (table frame) at times `t` with the truth at the same frames.
    pub fn accuracy(&self, t: &[f64], learned: &[Pose]) -> Accuracy {
        let (o, rows) = table_in_world();
        let rot = DQuat::from_mat3(&rows);
        let mut a = Vec::new();
        let mut b = Vec::new();
        let mut angles = Vec::new();
        for (ti, p) in t.iter().zip(learned) {
            let i = ((ti * FPS).round().max(0.0) as usize).min(self.tcp_world.len() - 1);
            let truth = self.tcp_world[i];
            a.push(p.position);
            b.push(rows * (truth.position - o));
            angles.push(p.rotation.angle_between(rot * truth.rotation).to_degrees());
        }
        let n = a.len().max(1) as f64;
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
            orientation_deg: angles.get(angles.len() / 2).copied().unwrap_or(f64::NAN),
            frames: a.len(),
        }
    }

    /// Reads the tracked recording `recording` the way `mimic learn` reads it (its table frame,
    /// the default cleaning) and compares its TCP path with the truth.
    pub fn recording_accuracy(&self, recording: &Path) -> Result<Accuracy, LearnError> {
        let opts = PrepareOptions::default();
        let raw = read_input(&Input::Recording(recording.to_path_buf()), &opts)?;
        let first = raw
            .into_iter()
            .next()
            .ok_or_else(|| LearnError::in_file(recording, "no demonstration"))?;
        let demo = clean(first, 1.0, 0.0, &opts)?;
        Ok(self.accuracy(&demo.t, &demo.poses))
    }
}

fn write_png_rgb(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), ClipError> {
    let f = std::fs::File::create(path).map_err(|e| file_err(path, e))?;
    let mut e = png::Encoder::new(std::io::BufWriter::new(f), width, height);
    e.set_color(png::ColorType::Rgb);
    e.set_depth(png::BitDepth::Eight);
    e.write_header()
        .and_then(|mut w| w.write_image_data(rgb))
        .map_err(|e| file_err(path, e))
}

/// Writes the table file of [`table_in_world`] seen from `view` to `path`.
pub fn write_table(path: &Path, view: &View) -> Result<(), ClipError> {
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
    let text = serde_json::to_string(&spec).map_err(|e| file_err(path, e))?;
    std::fs::write(path, text).map_err(|e| file_err(path, e))
}

/// Renders the S of `spec` into `dir`: the frame folder `dir/clip` (rgbd.json, colour/,
/// depth/), the table file `dir/table.json`, and the true TCP pose of every frame.
pub fn write_clip(dir: &Path, spec: &ClipSpec) -> Result<ClipTruth, ClipError> {
    spec.validate()?;
    let mut scene = HandScene::new(dir)?;
    let view = camera_view();
    scene.renderer.set_view(view);
    let intr = scene.renderer.intrinsics();
    let folder = dir.join("clip");
    for sub in ["colour", "depth"] {
        let d = folder.join(sub);
        std::fs::create_dir_all(&d).map_err(|e| file_err(&d, e))?;
    }
    let rig = format!(
        r#"{{"format_version": 1, "fps": {FPS},
 "colour": {{"fx": {fx}, "fy": {fy}, "cx": {cx}, "cy": {cy}, "width": {WIDTH}, "height": {HEIGHT}}},
 "depth": {{"fx": {fx}, "fy": {fy}, "cx": {cx}, "cy": {cy}, "width": {WIDTH}, "height": {HEIGHT}, "depth_scale": 0.001}},
 "colour_to_depth": {{"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0, 0, 0]}}}}"#,
        fx = intr.fx,
        fy = intr.fy,
        cx = intr.cx,
        cy = intr.cy,
    );
    let rig_path = folder.join("rgbd.json");
    std::fs::write(&rig_path, rig).map_err(|e| file_err(&rig_path, e))?;
    let table = dir.join("table.json");
    write_table(&table, &view)?;
    let joints = hand_joints();
    let mut tcp_world = Vec::with_capacity(spec.frames);
    for i in 0..spec.frames {
        let at = spec.s_path(spec.phase(i));
        scene.place(at);
        let r = scene.render(view)?;
        let colour = folder.join(format!("colour/{i:06}.png"));
        write_png_rgb(&colour, r.width(), r.height(), r.rgb())?;
        // Pixels that show nothing read the far plane (known only once a frame is rendered).
        let far = r.far_m();
        let mut depth = DepthImage::zeros(WIDTH, HEIGHT);
        for (o, z) in depth.data.iter_mut().zip(r.depth_m()) {
            let z = f64::from(*z);
            *o = if z < 0.99 * far {
                (z * 1000.0).round().min(65534.0) as u16
            } else {
                0
            };
        }
        let depth_path = folder.join(format!("depth/{i:06}.png"));
        std::fs::write(&depth_path, depth.encode_png()).map_err(|e| file_err(&depth_path, e))?;
        let world = joints.map(|p| p + at);
        let tcp = tcp_pose(&world, Handedness::Right)
            .map_err(|e| ClipError::Spec(format!("frame {i}: degenerate hand joints: {e:?}")))?;
        tcp_world.push(tcp);
    }
    Ok(ClipTruth {
        spec: *spec,
        tcp_world,
        folder,
        table,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varied_clips_are_reproducible_distinct_and_within_their_ranges() {
        let a: Vec<ClipSpec> = (0..5).map(|i| ClipSpec::varied(7, i)).collect();
        let b: Vec<ClipSpec> = (0..5).map(|i| ClipSpec::varied(7, i)).collect();
        assert_eq!(a, b);
        assert_ne!(a[0], a[1]);
        assert_ne!(ClipSpec::varied(7, 0), ClipSpec::varied(8, 0));
        for s in &a {
            assert!((80..=100).contains(&s.frames), "{s:?}");
            assert!((0.9..=1.1).contains(&s.scale), "{s:?}");
            assert!(s.offset_m.iter().all(|v| v.abs() <= 0.008), "{s:?}");
            assert!(s.validate().is_ok());
        }
    }

    #[test]
    fn the_s_holds_still_at_both_ends_and_spans_its_size() {
        let s = ClipSpec::default();
        assert_eq!(s.phase(0), 0.0);
        assert_eq!(s.phase(HOLD_FRAMES), 0.0);
        assert_eq!(s.phase(s.frames - 1 - HOLD_FRAMES), 1.0);
        assert_eq!(s.phase(s.frames - 1), 1.0);
        let (top, bottom) = (s.s_path(0.0), s.s_path(1.0));
        assert!(((top.z - bottom.z) - 0.07).abs() < 1e-12);
    }

    #[test]
    fn bad_specs_are_refused_naming_the_field() {
        let bad = |spec: ClipSpec, field: &str| {
            let e = spec.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{e}");
        };
        bad(
            ClipSpec {
                frames: 5,
                ..ClipSpec::default()
            },
            "frames",
        );
        bad(
            ClipSpec {
                scale: 0.0,
                ..ClipSpec::default()
            },
            "scale",
        );
        bad(
            ClipSpec {
                offset_m: [f64::NAN, 0.0],
                ..ClipSpec::default()
            },
            "offset_m",
        );
    }
}
