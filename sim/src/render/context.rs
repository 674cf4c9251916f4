//! The headless OpenGL context MuJoCo renders in: EGL on Mesa's surfaceless platform, which
//! needs neither a display server nor a GPU (Mesa renders in software when there is none).
//!
//! One GL backend per build (the `egl` feature): MuJoCo's GL loader fails when libEGL and
//! libOSMesa are both linked into one binary.

use std::marker::PhantomData;

use khronos_egl as egl;

use super::RenderError;

/// `EGL_PLATFORM_SURFACELESS_MESA`: a display with no window system behind it.
const PLATFORM_SURFACELESS_MESA: egl::Enum = 0x31DD;

/// A current OpenGL context on the thread that made it. Not `Send`: a GL context is current
/// on one thread, and MuJoCo's `mjr_*` calls use whichever context is current.
pub(crate) struct GlContext {
    display: egl::Display,
    surface: egl::Surface,
    context: egl::Context,
    _not_send: PhantomData<*const ()>,
}

fn egl_error(step: &'static str) -> impl Fn(egl::Error) -> RenderError {
    move |e| RenderError::Context {
        step,
        reason: format!("{e} (EGL error {:#x})", e.native()),
    }
}

impl GlContext {
    /// Opens the surfaceless display, picks a pbuffer-capable desktop-GL config and makes a
    /// context current on this thread.
    pub(crate) fn new() -> Result<GlContext, RenderError> {
        let api = &egl::API;
        // SAFETY: the surfaceless platform takes no native display; the attribute list is
        // terminated.
        let display = unsafe {
            api.get_platform_display(
                PLATFORM_SURFACELESS_MESA,
                egl::DEFAULT_DISPLAY,
                &[egl::ATTRIB_NONE],
            )
        }
        .map_err(egl_error(
            "eglGetPlatformDisplay(surfaceless); is Mesa's EGL installed (libegl1, libegl-mesa0)?",
        ))?;
        api.initialize(display)
            .map_err(egl_error("eglInitialize"))?;
        let config_attribs = [
            egl::SURFACE_TYPE,
            egl::PBUFFER_BIT,
            egl::RENDERABLE_TYPE,
            egl::OPENGL_BIT,
            egl::RED_SIZE,
            8,
            egl::GREEN_SIZE,
            8,
            egl::BLUE_SIZE,
            8,
            egl::DEPTH_SIZE,
            24,
            egl::NONE,
        ];
        let config = api
            .choose_first_config(display, &config_attribs)
            .map_err(egl_error("eglChooseConfig"))?
            .ok_or_else(|| RenderError::Context {
                step: "eglChooseConfig",
                reason: "no pbuffer config with 8-bit RGB and a 24-bit depth buffer".into(),
            })?;
        // MuJoCo draws into its own offscreen framebuffer; the pbuffer only makes the context
        // current.
        let surface = api
            .create_pbuffer_surface(display, config, &[egl::WIDTH, 1, egl::HEIGHT, 1, egl::NONE])
            .map_err(egl_error("eglCreatePbufferSurface"))?;
        api.bind_api(egl::OPENGL_API)
            .map_err(egl_error("eglBindAPI(OpenGL)"))?;
        let context = api
            .create_context(display, config, None, &[egl::NONE])
            .map_err(egl_error("eglCreateContext"))?;
        api.make_current(display, Some(surface), Some(surface), Some(context))
            .map_err(egl_error("eglMakeCurrent"))?;
        Ok(GlContext {
            display,
            surface,
            context,
            _not_send: PhantomData,
        })
    }
}

impl Drop for GlContext {
    fn drop(&mut self) {
        let api = &egl::API;
        // Errors while tearing down leave nothing to recover.
        let _ = api.make_current(self.display, None, None, None);
        let _ = api.destroy_context(self.display, self.context);
        let _ = api.destroy_surface(self.display, self.surface);
    }
}
