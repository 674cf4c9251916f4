//! Offscreen rendering of a model's scene through MuJoCo's own renderer (`mjv_*` builds the
//! scene, `mjr_*` draws it) in a headless OpenGL context: colour images and depth in metres,
//! with decor added: spheres as scene geoms, paths drawn on the read-back image.
//!
//! ```no_run
//! use mimic_sim::render::{Renderer, RenderSettings};
//! use mimic_sim::{panda, scene_path, Data, Model};
//! let m = Model::from_xml(scene_path("digits")?)?;
//! let mut d = Data::new(&m)?;
//! d.reset_keyframe(&m, panda::HOME_KEY)?;
//! let mut r = Renderer::new(&m, RenderSettings::default())?;
//! r.render(&m, &mut d, &[], None)?;
//! let (rgb, depth) = (r.rgb(), r.depth_m()); // rows top to bottom
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! A [`Renderer`] owns its GL context, MuJoCo's scene (`mjvScene`), camera, options and
//! rendering context (`mjrContext`); it stays on the thread that made it. Making one costs
//! 150–300 ms (MuJoCo uploads the model's meshes and textures); each frame afterwards costs
//! milliseconds (see [`Quality`]).

mod context;
mod decor;
mod lines;

use std::ffi::CString;

pub use decor::{Decor, Rgba, MIN_SEGMENT_M};

use crate::{ffi, Data, Model, SimError};
use context::GlContext;

/// What can go wrong while rendering.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The GL context could not be made.
    #[error("headless OpenGL context: {step} failed: {reason}")]
    Context {
        /// The call that failed.
        step: &'static str,
        /// Why.
        reason: String,
    },
    /// MuJoCo's renderer reported an error.
    #[error("MuJoCo renderer: {0}")]
    Mujoco(String),
    /// The requested image size is unusable.
    #[error("image size {width}×{height}: {reason}")]
    Size {
        /// Requested width (pixels).
        width: u32,
        /// Requested height (pixels).
        height: u32,
        /// Why it is refused.
        reason: String,
    },
    /// A frame was asked of a model other than the one the renderer was made for.
    #[error("the renderer was made for {expected} and cannot render {found}")]
    OtherModel {
        /// The model the renderer was made for.
        expected: String,
        /// The model passed.
        found: String,
    },
    /// The simulation side failed (e.g. mismatched model and data).
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// Image quality: what MuJoCo's renderer spends per frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Quality {
    /// No shadows, no multisampling, no reflections: the speed of video replays
    /// (11 ms per 640×480 frame, 22 ms per 1280×720 in software Mesa here).
    #[default]
    Fast,
    /// Shadows (1024² map) and reflections, no multisampling (about 6× the cost of `Fast`).
    Shadows,
}

/// Image size and quality of a [`Renderer`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSettings {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// What to spend per frame.
    pub quality: Quality,
    /// Whether each frame's depth is read back too ([`Renderer::depth_m`]); a video needs only
    /// the colour.
    pub depth: bool,
}

impl Default for RenderSettings {
    /// 1280×720, [`Quality::Fast`], with depth.
    fn default() -> Self {
        RenderSettings {
            width: 1280,
            height: 720,
            quality: Quality::Fast,
            depth: true,
        }
    }
}

/// The largest image side MuJoCo's offscreen buffer is asked for (pixels).
pub const MAX_IMAGE_SIDE: u32 = 4096;

/// A free camera orbiting a point, MuJoCo's `mjCAMERA_FREE`: it sits `distance` from `lookat`,
/// looking at it from `azimuth_deg` (about world z, from +x) and `elevation_deg` (negative
/// looks down), with the world's z axis up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// The point looked at (m).
    pub lookat: [f64; 3],
    /// Distance from the camera to `lookat` (m).
    pub distance: f64,
    /// Azimuth (degrees).
    pub azimuth_deg: f64,
    /// Elevation (degrees; negative looks down).
    pub elevation_deg: f64,
}

/// Where a camera is and where it looks (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Camera position (m).
    pub position: [f64; 3],
    /// Unit viewing direction.
    pub forward: [f64; 3],
    /// Unit up direction of the image (perpendicular to `forward`).
    pub up: [f64; 3],
}

impl View {
    /// The view the scenes are recorded from: from the robot's right front and above, so the
    /// hand does not hide the sheet; the arm, the sheet and the cubes in the frame.
    pub fn scene_default() -> View {
        View {
            lookat: [0.35, 0.0, 0.3],
            distance: 1.75,
            azimuth_deg: 115.0,
            elevation_deg: -35.0,
        }
    }

    /// The camera's pose, by MuJoCo's free-camera convention (`mjv_updateCamera`).
    pub fn pose(&self) -> CameraPose {
        let (az, el) = (
            self.azimuth_deg.to_radians(),
            self.elevation_deg.to_radians(),
        );
        let forward = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        let up = [-el.sin() * az.cos(), -el.sin() * az.sin(), el.cos()];
        let position = [
            self.lookat[0] - self.distance * forward[0],
            self.lookat[1] - self.distance * forward[1],
            self.lookat[2] - self.distance * forward[2],
        ];
        CameraPose {
            position,
            forward,
            up,
        }
    }
}

/// Pinhole intrinsics of a rendered image, pixel (0, 0) at the top left: a point at camera
/// coordinates (right, down, forward) = (x, y, z) lands at (`fx`·x/z + `cx`, `fy`·y/z + `cy`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length along the image rows (pixels).
    pub fx: f64,
    /// Focal length along the image columns (pixels).
    pub fy: f64,
    /// Principal point, column (pixels).
    pub cx: f64,
    /// Principal point, row (pixels).
    pub cy: f64,
}

impl Intrinsics {
    /// The intrinsics of a `width`×`height` image with vertical field of view `fovy_deg`:
    /// square pixels, the principal point at the image's centre (MuJoCo's free camera).
    pub fn new(fovy_deg: f64, width: u32, height: u32) -> Intrinsics {
        let f = 0.5 * f64::from(height) / (0.5 * fovy_deg.to_radians()).tan();
        Intrinsics {
            fx: f,
            fy: f,
            cx: 0.5 * f64::from(width),
            cy: 0.5 * f64::from(height),
        }
    }
}

/// A pinhole camera: where world points land in a rendered image. The one projection of the
/// renderer's images: the decor paths are drawn through it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Where it is and where it looks.
    pub pose: CameraPose,
    /// Its image's intrinsics.
    pub intrinsics: Intrinsics,
}

impl Camera {
    /// The camera of `view` for a `width`×`height` image with vertical field of view
    /// `fovy_deg` (the model's `visual/global/fovy`).
    pub fn new(view: &View, fovy_deg: f64, width: u32, height: u32) -> Camera {
        Camera {
            pose: view.pose(),
            intrinsics: Intrinsics::new(fovy_deg, width, height),
        }
    }

    /// World point `p` (m) in the image: (column, row) in pixels, continuous (pixel (i, j)
    /// covers [i, i+1) × [j, j+1), rows top to bottom), and its depth along the viewing axis
    /// (m). `None` for a point at or behind the camera's plane.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 3]> {
        let CameraPose {
            position,
            forward,
            up,
        } = self.pose;
        let right = [
            forward[1] * up[2] - forward[2] * up[1],
            forward[2] * up[0] - forward[0] * up[2],
            forward[0] * up[1] - forward[1] * up[0],
        ];
        let rel = [p[0] - position[0], p[1] - position[1], p[2] - position[2]];
        let dot = |a: [f64; 3]| a[0] * rel[0] + a[1] * rel[1] + a[2] * rel[2];
        let z = dot(forward);
        if z.is_nan() || z <= 0.0 {
            return None;
        }
        let i = &self.intrinsics;
        Some([i.fx * dot(right) / z + i.cx, -i.fy * dot(up) / z + i.cy, z])
    }
}

/// Renders one model's scene offscreen. See the [module docs](self).
pub struct Renderer {
    con: Box<ffi::mjrContext>,
    scn: Box<ffi::mjvScene>,
    cam: ffi::mjvCamera,
    opt: ffi::mjvOption,
    pert: ffi::mjvPerturb,
    width: u32,
    height: u32,
    /// Identity of the model the scene was made for (path, element counts).
    model_key: (std::path::PathBuf, usize, usize),
    fovy_deg: f64,
    raw_rgb: Vec<u8>,
    raw_depth: Vec<f32>,
    rgb: Vec<u8>,
    depth: Vec<f32>,
    want_depth: bool,
    lines: lines::LineCanvas,
    dropped_decor: usize,
    /// Declared last: dropped after `Drop::drop` freed MuJoCo's GL objects in it.
    _gl: GlContext,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("model", &self.model_key.0)
            .finish()
    }
}

/// Geoms reserved in the scene for decor spheres, beyond the model's own.
pub const DECOR_CAPACITY: usize = 20_000;

fn mujoco_error() -> Result<(), RenderError> {
    match crate::error::take_error() {
        Some(message) => Err(RenderError::Mujoco(message)),
        None => Ok(()),
    }
}

impl Renderer {
    /// Makes a GL context current on this thread and MuJoCo's scene and rendering context for
    /// `m`, with an offscreen buffer of the requested size.
    pub fn new(m: &Model, settings: RenderSettings) -> Result<Renderer, RenderError> {
        let RenderSettings {
            width,
            height,
            quality,
            depth,
        } = settings;
        if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
            return Err(RenderError::Size {
                width,
                height,
                reason: format!("each side must be 1 to {MAX_IMAGE_SIDE} pixels"),
            });
        }
        crate::check_version()?;
        let gl = GlContext::new()?;

        // The offscreen buffer's size and the shadow and multisampling budgets are read from
        // the model when the context is made: set them on a copy, so the caller's model stays
        // untouched.
        // SAFETY: a NULL destination makes MuJoCo allocate the copy; it is deleted below.
        let copy = unsafe { ffi::mj_copyModel(std::ptr::null_mut(), m.raw()) };
        if copy.is_null() {
            mujoco_error()?;
            return Err(RenderError::Mujoco("mj_copyModel returned NULL".into()));
        }
        let mut con = Box::<ffi::mjrContext>::default();
        // SAFETY: `copy` is a valid model we own; `con` is initialised by mjr_defaultContext
        // before mjr_makeContext fills it, with a GL context current.
        unsafe {
            let vis = &mut (*copy).vis;
            vis.global.offwidth = width as i32;
            vis.global.offheight = height as i32;
            vis.quality.offsamples = 0;
            vis.quality.shadowsize = match quality {
                Quality::Fast => 0,
                Quality::Shadows => 1024,
            };
            ffi::mjr_defaultContext(&mut *con);
            ffi::mjr_makeContext(copy, &mut *con, ffi::mjtFontScale__mjFONTSCALE_150 as i32);
            ffi::mj_deleteModel(copy);
        }
        mujoco_error()?;
        // SAFETY: a context made above.
        unsafe { ffi::mjr_setBuffer(ffi::mjtFramebuffer__mjFB_OFFSCREEN as i32, &mut *con) };
        mujoco_error()?;
        if con.offWidth < width as i32 || con.offHeight < height as i32 {
            return Err(RenderError::Size {
                width,
                height,
                reason: format!(
                    "the GL driver gave an offscreen buffer of only {}×{}",
                    con.offWidth, con.offHeight
                ),
            });
        }

        let mut scn = Box::<ffi::mjvScene>::default();
        let mut cam = ffi::mjvCamera::default();
        let mut opt = ffi::mjvOption::default();
        let mut pert = ffi::mjvPerturb::default();
        // SAFETY: default-initialised structs filled by MuJoCo; the scene allocates its geom
        // buffer (freed in Drop).
        unsafe {
            ffi::mjv_defaultScene(&mut *scn);
            ffi::mjv_makeScene(m.raw(), &mut *scn, (m.ngeom() + DECOR_CAPACITY) as i32);
            ffi::mjv_defaultCamera(&mut cam);
            ffi::mjv_defaultOption(&mut opt);
            ffi::mjv_defaultPerturb(&mut pert);
        }
        mujoco_error()?;
        let quality_flag = u8::from(quality == Quality::Shadows);
        scn.flags[ffi::mjtRndFlag__mjRND_SHADOW as usize] = quality_flag;
        scn.flags[ffi::mjtRndFlag__mjRND_REFLECTION as usize] = quality_flag;

        let pixels = (width * height) as usize;
        let mut r = Renderer {
            con,
            scn,
            cam,
            opt,
            pert,
            width,
            height,
            model_key: (m.path().to_path_buf(), m.nbody(), m.ngeom()),
            fovy_deg: f64::from(m.m().vis.global.fovy),
            raw_rgb: vec![0; 3 * pixels],
            // Read back for the decor paths' occlusion even when the caller wants no depth.
            raw_depth: vec![0.0; pixels],
            rgb: vec![0; 3 * pixels],
            depth: vec![0.0; if depth { pixels } else { 0 }],
            want_depth: depth,
            lines: lines::LineCanvas::default(),
            dropped_decor: 0,
            _gl: gl,
        };
        r.set_view(View::scene_default());
        Ok(r)
    }

    /// Image width (pixels).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height (pixels).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Looks from `view` from the next frame on.
    pub fn set_view(&mut self, view: View) {
        self.cam.type_ = ffi::mjtCamera__mjCAMERA_FREE as i32;
        self.cam.lookat = view.lookat;
        self.cam.distance = view.distance;
        self.cam.azimuth = view.azimuth_deg;
        self.cam.elevation = view.elevation_deg;
    }

    /// The current view.
    pub fn view(&self) -> View {
        View {
            lookat: self.cam.lookat,
            distance: self.cam.distance,
            azimuth_deg: self.cam.azimuth,
            elevation_deg: self.cam.elevation,
        }
    }

    /// The pinhole intrinsics of the images: the model's vertical field of view
    /// (`visual/global/fovy`) over the image height, square pixels, centred.
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics::new(self.fovy_deg, self.width, self.height)
    }

    /// The camera of the current view and image size.
    pub fn camera(&self) -> Camera {
        Camera::new(&self.view(), self.fovy_deg, self.width, self.height)
    }

    /// Renders the scene of `d` (its `qpos`: the derived poses and lights are brought up to
    /// date here) with `decor` added, optionally with `text` in the top-left corner, and
    /// reads the image back: [`Renderer::rgb`] and [`Renderer::depth_m`].
    pub fn render(
        &mut self,
        m: &Model,
        d: &mut Data,
        decor: &[Decor<'_>],
        text: Option<&str>,
    ) -> Result<(), RenderError> {
        let key = (m.path().to_path_buf(), m.nbody(), m.ngeom());
        if key != self.model_key {
            return Err(RenderError::OtherModel {
                expected: self.model_key.0.display().to_string(),
                found: m.path().display().to_string(),
            });
        }
        d.same_model(m)?;
        let text = text
            .map(|t| CString::new(t.replace('\0', " ")))
            .transpose()
            .map_err(|e| RenderError::Mujoco(e.to_string()))?;
        let viewport = ffi::mjrRect {
            left: 0,
            bottom: 0,
            width: self.width as i32,
            height: self.height as i32,
        };
        // SAFETY: model and data match (checked); the scene, camera, options and context were
        // made for this model; the GL context is current on this thread (the renderer is not
        // Send); the pixel buffers hold width·height pixels.
        unsafe {
            // Positions and orientations of bodies, geoms and lights; without the lights the
            // frame comes out black.
            ffi::mj_kinematics(m.raw(), d.raw());
            ffi::mj_camlight(m.raw(), d.raw());
            ffi::mjv_updateScene(
                m.raw(),
                d.raw(),
                &self.opt,
                &self.pert,
                &mut self.cam,
                ffi::mjtCatBit__mjCAT_ALL as i32,
                &mut *self.scn,
            );
            // Paths are drawn on the read-back image (see `lines`); only spheres go to GL.
            self.dropped_decor = decor::append_spheres(&mut self.scn, decor);
            ffi::mjr_render(viewport, &mut *self.scn, &*self.con);
            if let Some(t) = &text {
                ffi::mjr_overlay(
                    ffi::mjtFont__mjFONT_NORMAL as i32,
                    ffi::mjtGridPos__mjGRID_TOPLEFT as i32,
                    viewport,
                    t.as_ptr(),
                    std::ptr::null(),
                    &*self.con,
                );
            }
            let depth = if self.want_depth || lines::any_path(decor) {
                self.raw_depth.as_mut_ptr()
            } else {
                std::ptr::null_mut()
            };
            ffi::mjr_readPixels(self.raw_rgb.as_mut_ptr(), depth, viewport, &*self.con);
        }
        mujoco_error()?;
        self.flip_rows();
        if lines::any_path(decor) {
            let camera = self.camera();
            let cam = &self.scn.camera[0];
            let depth = lines::WindowDepth {
                raw: &self.raw_depth,
                near_m: f64::from(cam.frustum_near),
                far_m: f64::from(cam.frustum_far),
            };
            self.lines.draw(
                &mut self.rgb,
                self.width,
                self.height,
                &camera,
                &depth,
                decor,
            );
        }
        Ok(())
    }

    /// OpenGL's rows run bottom-up; images run top-down. Depth becomes metres along the
    /// viewing axis from the window depth through the frustum's near and far planes.
    fn flip_rows(&mut self) {
        let (w, h) = (self.width as usize, self.height as usize);
        for row in 0..h {
            let src = h - 1 - row;
            self.rgb[3 * w * row..3 * w * (row + 1)]
                .copy_from_slice(&self.raw_rgb[3 * w * src..3 * w * (src + 1)]);
        }
        if !self.want_depth {
            return;
        }
        let cam = &self.scn.camera[0];
        let (near, far) = (f64::from(cam.frustum_near), f64::from(cam.frustum_far));
        for row in 0..h {
            let src = h - 1 - row;
            for col in 0..w {
                let z = f64::from(self.raw_depth[w * src + col]);
                self.depth[w * row + col] = lines::depth_m(z, near, far) as f32;
            }
        }
    }

    /// The last frame's colour: `width·height` RGB triples, rows top to bottom.
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }

    /// The last frame's depth (m, along the viewing axis), rows top to bottom; pixels showing
    /// nothing read the far plane's distance. Empty when the settings asked for no depth.
    pub fn depth_m(&self) -> &[f32] {
        &self.depth
    }

    /// The distance of the far plane (m), what [`Renderer::depth_m`] reads where nothing is.
    pub fn far_m(&self) -> f64 {
        f64::from(self.scn.camera[0].frustum_far)
    }

    /// How many decor spheres of the last frame did not fit the scene's [`DECOR_CAPACITY`].
    pub fn dropped_decor(&self) -> usize {
        self.dropped_decor
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // SAFETY: made in `new`, freed once, while the GL context (dropped after, as the last
        // field) is still current.
        unsafe {
            ffi::mjr_freeContext(&mut *self.con);
            ffi::mjv_freeScene(&mut *self.scn);
        }
    }
}
