//! Decor: geometry that is not part of the model, drawn into a rendered scene (the ProMP mean
//! path, its ±2σ band, the ink on the sheet, targets).

use crate::ffi;

/// A colour, red, green, blue and opacity in [0, 1].
pub type Rgba = [f32; 4];

/// One piece of decor, in world coordinates (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decor<'a> {
    /// A polyline `width_px` pixels wide, anti-aliased, drawn on the read-back image after the
    /// scene (GL lines cost about 10 µs each in software GL, a 10 s path hundreds of them), hidden
    /// where the depth buffer shows the scene in front of it. Paths are drawn in order, a later
    /// one over an earlier one. Points closer than [`MIN_SEGMENT_M`] to the last drawn point
    /// are merged into the next segment.
    Path {
        /// The vertices, in order.
        points: &'a [[f64; 3]],
        /// Line width (pixels).
        width_px: f64,
        /// Colour.
        rgba: Rgba,
    },
    /// A sphere.
    Sphere {
        /// Centre (m).
        center: [f64; 3],
        /// Radius (m).
        radius_m: f64,
        /// Colour.
        rgba: Rgba,
    },
}

/// Shortest segment of a drawn [`Decor::Path`] (m), except its last.
pub const MIN_SEGMENT_M: f64 = 0.002;

/// Appends the spheres of `decor` to the scene's geoms, as many as fit; returns how many did not
/// fit. Paths are not geoms: they are drawn on the read-back image (`super::lines`).
///
/// # Safety
/// `scn` must be a scene made by `mjv_makeScene` (its `geoms` holds `maxgeom` entries).
pub(crate) unsafe fn append_spheres(scn: &mut ffi::mjvScene, decor: &[Decor<'_>]) -> usize {
    let mut dropped = 0;
    for d in decor {
        let Decor::Sphere {
            center,
            radius_m,
            rgba,
        } = *d
        else {
            continue;
        };
        if scn.ngeom >= scn.maxgeom {
            dropped += 1;
            continue;
        }
        let size = [radius_m, radius_m, radius_m];
        // SAFETY: ngeom < maxgeom, so the slot lies inside the scene's buffer; size, pos and
        // rgba hold 3, 3 and 4 values; a NULL mat is the identity.
        unsafe {
            let g = scn.geoms.add(scn.ngeom as usize);
            ffi::mjv_initGeom(
                g,
                ffi::mjtGeom__mjGEOM_SPHERE as i32,
                size.as_ptr(),
                center.as_ptr(),
                std::ptr::null(),
                rgba.as_ptr(),
            );
            (*g).category = ffi::mjtCatBit__mjCAT_DECOR as i32;
        }
        scn.ngeom += 1;
    }
    dropped
}
