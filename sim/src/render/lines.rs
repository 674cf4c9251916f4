//! Decor paths drawn on the read-back image on the CPU: each segment projected through the
//! renderer's [`Camera`], anti-aliased by the distance of a pixel's centre to the segment, and
//! hidden where the read-back depth shows the scene in front of it (the arm over the path).
//! Software GL spends about 10 µs per line geom; here a segment costs its few dozen pixels.

use super::{Camera, Decor, Rgba, MIN_SEGMENT_M};

/// Whether `decor` holds a path (then the frame's depth is read back for the occlusion test).
pub(crate) fn any_path(decor: &[Decor<'_>]) -> bool {
    decor.iter().any(|d| matches!(d, Decor::Path { .. }))
}

/// Distance along the viewing axis (m) of window depth `z` in [0, 1] through a frustum with
/// near and far planes `near_m`, `far_m` (OpenGL's perspective depth, inverted).
pub(crate) fn depth_m(z: f64, near_m: f64, far_m: f64) -> f64 {
    near_m / (1.0 - z * (1.0 - near_m / far_m))
}

/// A frame's depth buffer as GL reads it back: window depths, rows bottom to top.
pub(crate) struct WindowDepth<'a> {
    /// `width·height` window depths.
    pub raw: &'a [f32],
    /// Near plane (m).
    pub near_m: f64,
    /// Far plane (m).
    pub far_m: f64,
}

/// Slack of the occlusion test, in pixel footprints at the path's depth: the scene hides a path
/// only where it is this much nearer, so a path lying on a surface (ink on the sheet) is not
/// hidden by the surface it lies on where the surface slants away from the camera.
const OCCLUSION_SLACK_PX: f64 = 3.0;
/// Smallest slack of the occlusion test (m).
const OCCLUSION_SLACK_MIN_M: f64 = 0.003;

/// The coverage of one path being drawn: the largest coverage of any of its segments per pixel,
/// so the joints of a polyline are not blended twice.
#[derive(Debug, Default)]
pub(crate) struct LineCanvas {
    coverage: Vec<f32>,
    touched: Vec<u32>,
}

impl LineCanvas {
    /// Draws the paths of `decor`, in order, on `rgb` (`width`×`height` RGB triples, rows top to
    /// bottom) as seen by `camera`, hidden where `depth` is nearer.
    pub(crate) fn draw(
        &mut self,
        rgb: &mut [u8],
        width: u32,
        height: u32,
        camera: &Camera,
        depth: &WindowDepth<'_>,
        decor: &[Decor<'_>],
    ) {
        let (w, h) = (width as usize, height as usize);
        self.coverage.resize(w * h, 0.0);
        for d in decor {
            let Decor::Path {
                points,
                width_px,
                rgba,
            } = *d
            else {
                continue;
            };
            let half_width = 0.5 * width_px.max(0.0);
            let mut from: Option<([f64; 3], [f64; 3])> = None;
            for (i, &p) in points.iter().enumerate() {
                if let Some((world_from, _)) = from {
                    let dist = ((p[0] - world_from[0]).powi(2)
                        + (p[1] - world_from[1]).powi(2)
                        + (p[2] - world_from[2]).powi(2))
                    .sqrt();
                    if dist < MIN_SEGMENT_M && i + 1 < points.len() {
                        continue;
                    }
                }
                let Some(to) = camera.project(p) else {
                    // Behind the camera: the path resumes at its next visible point.
                    from = None;
                    continue;
                };
                if let Some((_, a)) = from {
                    self.segment(w, h, camera, depth, a, to, half_width);
                }
                from = Some((p, to));
            }
            self.composite(rgb, rgba);
        }
    }

    /// Adds the coverage of the segment between the projected points `a` and `b` (column, row,
    /// depth in m) with half width `hw` (pixels).
    #[allow(clippy::too_many_arguments)]
    fn segment(
        &mut self,
        w: usize,
        h: usize,
        camera: &Camera,
        depth: &WindowDepth<'_>,
        a: [f64; 3],
        b: [f64; 3],
        hw: f64,
    ) {
        let reach = hw + 1.0;
        let (c0, c1) = (a[0].min(b[0]) - reach, a[0].max(b[0]) + reach);
        let (r0, r1) = (a[1].min(b[1]) - reach, a[1].max(b[1]) + reach);
        if c1 < 0.0 || r1 < 0.0 || c0 >= w as f64 || r0 >= h as f64 {
            return;
        }
        // A segment spanning much more than the image (a point next to the camera plane) is
        // clipped to the image's box.
        let clamp = |v: f64, n: usize| v.clamp(0.0, (n - 1) as f64) as usize;
        let (c0, c1, r0, r1) = (clamp(c0, w), clamp(c1, w), clamp(r0, h), clamp(r1, h));
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let f = camera.intrinsics.fy;
        let surface_m = |col: usize, row: usize| {
            let z = depth.raw[w * (h - 1 - row) + col];
            depth_m(f64::from(z), depth.near_m, depth.far_m)
        };
        for row in r0..=r1 {
            for col in c0..=c1 {
                let (px, py) = (col as f64 + 0.5, row as f64 + 0.5);
                let t = if len2 > 0.0 {
                    (((px - a[0]) * dx + (py - a[1]) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (qx, qy) = (a[0] + t * dx, a[1] + t * dy);
                let dist = (px - qx).hypot(py - qy);
                let cover = (hw + 0.5 - dist).clamp(0.0, 1.0);
                if cover <= 0.0 {
                    continue;
                }
                // Depth is linear in 1/z along a projected segment.
                let z = 1.0 / ((1.0 - t) / a[2] + t / b[2]);
                let slack = (OCCLUSION_SLACK_PX * z / f).max(OCCLUSION_SLACK_MIN_M);
                // The scene behind the segment's centre line decides; the pixel itself only
                // when it is nearer by more than the line's half width of slant.
                let centre = (clamp(qx, w), clamp(qy, h));
                if surface_m(centre.0, centre.1) < z - slack
                    || surface_m(col, row) < z - slack * (1.0 + hw)
                {
                    continue;
                }
                let i = w * row + col;
                let c = &mut self.coverage[i];
                if *c == 0.0 {
                    self.touched.push(i as u32);
                }
                *c = c.max(cover as f32);
            }
        }
    }

    /// Blends the path's colour over `rgb` by its coverage and clears the coverage.
    fn composite(&mut self, rgb: &mut [u8], rgba: Rgba) {
        let alpha = rgba[3].clamp(0.0, 1.0);
        for &i in &self.touched {
            let i = i as usize;
            let a = alpha * self.coverage[i];
            self.coverage[i] = 0.0;
            for k in 0..3 {
                let old = f32::from(rgb[3 * i + k]);
                let new = 255.0 * rgba[k].clamp(0.0, 1.0);
                rgb[3 * i + k] = (old + a * (new - old)).round() as u8;
            }
        }
        self.touched.clear();
    }
}
