//! Decor: geometry that is not part of the model, drawn into a rendered scene (the ProMP mean
//! path, its ±2σ band, the ink on the sheet, targets).

use crate::ffi;

/// A colour, red, green, blue and opacity in [0, 1].
pub type Rgba = [f32; 4];

/// One piece of decor, in world coordinates (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decor<'a> {
    /// A polyline drawn as GL lines `width_px` pixels wide (a line costs a fraction of a
    /// capsule in software GL). Points closer than [`MIN_SEGMENT_M`] to the last drawn point
    /// are merged into the next segment, so a path sampled at 1 kHz costs a geom per few
    /// millimetres, not one per sample.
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

/// Appends `decor` to the scene's geoms, as many as fit; returns how many geoms did not fit.
///
/// # Safety
/// `scn` must be a scene made by `mjv_makeScene` (its `geoms` holds `maxgeom` entries).
pub(crate) unsafe fn append(scn: &mut ffi::mjvScene, decor: &[Decor<'_>]) -> usize {
    let mut dropped = 0;
    let mut push = |scn: &mut ffi::mjvScene, init: &dyn Fn(*mut ffi::mjvGeom)| {
        if scn.ngeom < scn.maxgeom {
            // SAFETY: ngeom < maxgeom, so the slot lies inside the scene's buffer.
            let g = unsafe { scn.geoms.add(scn.ngeom as usize) };
            init(g);
            scn.ngeom += 1;
        } else {
            dropped += 1;
        }
    };
    for d in decor {
        match *d {
            Decor::Path {
                points,
                width_px,
                rgba,
            } => {
                let Some(first) = points.first() else {
                    continue;
                };
                let mut from = *first;
                for (i, p) in points.iter().enumerate().skip(1) {
                    let dist = ((p[0] - from[0]).powi(2)
                        + (p[1] - from[1]).powi(2)
                        + (p[2] - from[2]).powi(2))
                    .sqrt();
                    if dist < MIN_SEGMENT_M && i + 1 < points.len() {
                        continue;
                    }
                    let to = *p;
                    push(scn, &|g| {
                        // SAFETY: g points at a scene geom; the connector sets every field.
                        unsafe {
                            ffi::mjv_initGeom(
                                g,
                                ffi::mjtGeom__mjGEOM_LINE as i32,
                                std::ptr::null(),
                                std::ptr::null(),
                                std::ptr::null(),
                                rgba.as_ptr(),
                            );
                            ffi::mjv_makeConnector(
                                g,
                                ffi::mjtGeom__mjGEOM_LINE as i32,
                                width_px,
                                from[0],
                                from[1],
                                from[2],
                                to[0],
                                to[1],
                                to[2],
                            );
                            (*g).category = ffi::mjtCatBit__mjCAT_DECOR as i32;
                        }
                    });
                    from = to;
                }
            }
            Decor::Sphere {
                center,
                radius_m,
                rgba,
            } => {
                let size = [radius_m, radius_m, radius_m];
                push(scn, &|g| {
                    // SAFETY: g points at a scene geom; size, pos and rgba hold 3, 3 and 4
                    // values; a NULL mat is the identity.
                    unsafe {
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
                });
            }
        }
    }
    dropped
}
