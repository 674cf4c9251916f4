//! Colour → depth registration: a landmark pixel in the colour image becomes the pixel in the
//! depth image that sees the same surface point, through both intrinsics and the extrinsic.
//!
//! The depth image is first splatted into the colour camera (each valid reading back-projected,
//! moved by the inverse extrinsic, projected; the nearest surface wins), so a colour pixel's depth
//! is a window median there; that point, moved into the depth camera, gives the depth pixel.

use glam::{DAffine3, DVec2, DVec3};
use mimic_learn::camera::{DepthImage, Intrinsics};

/// Window radius (colour pixels) of the depth lookup around a landmark in the splatted image.
const LOOKUP_RADIUS: i64 = 3;

/// The two cameras of an RGB-D sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rig {
    /// Colour camera (its `depth_scale` is unused).
    pub colour: Intrinsics,
    /// Depth camera, with the depth encoding.
    pub depth: Intrinsics,
    /// Maps colour-camera points to depth-camera points (`p_d = T · p_c`).
    pub colour_to_depth: DAffine3,
}

impl Rig {
    /// The colour-camera z (metres, 0 = none) of every colour pixel seen by the depth image.
    pub fn depth_in_colour(&self, depth: &DepthImage) -> Vec<f32> {
        let (cw, ch) = (self.colour.width as usize, self.colour.height as usize);
        let mut z = vec![0f32; cw * ch];
        let depth_to_colour = self.colour_to_depth.inverse();
        for v in 0..depth.height {
            for u in 0..depth.width {
                let raw = depth.get(u as i64, v as i64);
                if raw == 0 || raw == depth.saturated {
                    continue;
                }
                let p_d = self.depth.back_project(
                    DVec2::new(u as f64, v as f64),
                    raw as f64 * self.depth.depth_scale,
                );
                let p_c = depth_to_colour.transform_point3(p_d);
                let Some(px) = self.colour.project(p_c) else {
                    continue;
                };
                let (cu, cv) = (px.x.round() as i64, px.y.round() as i64);
                if cu < 0 || cv < 0 || cu >= cw as i64 || cv >= ch as i64 {
                    continue;
                }
                let slot = &mut z[cv as usize * cw + cu as usize];
                if *slot == 0.0 || (p_c.z as f32) < *slot {
                    *slot = p_c.z as f32;
                }
            }
        }
        z
    }

    /// Maps colour pixels to depth pixels. `z_colour` comes from [`Rig::depth_in_colour`]. A pixel
    /// with no depth near it takes the median depth of the pixels that have one (the hand is
    /// small against its distance); with none at all, the mapping of a point at 1 m is used
    /// (the recording then reads no depth there, and `mimic learn` makes it a gap).
    pub fn colour_to_depth_pixels(&self, pixels: &[[f32; 2]], z_colour: &[f32]) -> Vec<[f64; 2]> {
        let depths: Vec<Option<f64>> = pixels.iter().map(|p| self.lookup(z_colour, p)).collect();
        let mut known: Vec<f64> = depths.iter().flatten().copied().collect();
        known.sort_by(f64::total_cmp);
        let fallback = known.get(known.len() / 2).copied().unwrap_or(1.0);
        pixels
            .iter()
            .zip(depths)
            .map(|(p, d)| {
                let p_c = self
                    .colour
                    .back_project(DVec2::new(p[0] as f64, p[1] as f64), d.unwrap_or(fallback));
                let p_d: DVec3 = self.colour_to_depth.transform_point3(p_c);
                self.depth
                    .project(p_d)
                    .map_or([f64::NAN; 2], |q| q.to_array())
            })
            .collect()
    }

    fn lookup(&self, z: &[f32], p: &[f32; 2]) -> Option<f64> {
        let (w, h) = (self.colour.width as i64, self.colour.height as i64);
        let (u0, v0) = (p[0].round() as i64, p[1].round() as i64);
        let mut found = Vec::new();
        for v in (v0 - LOOKUP_RADIUS).max(0)..=(v0 + LOOKUP_RADIUS).min(h - 1) {
            for u in (u0 - LOOKUP_RADIUS).max(0)..=(u0 + LOOKUP_RADIUS).min(w - 1) {
                let d = z[(v * w + u) as usize];
                if d > 0.0 {
                    found.push(d as f64);
                }
            }
        }
        found.sort_by(f64::total_cmp);
        found.get(found.len() / 2).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    fn cam(f: f64, w: u32, h: u32) -> Intrinsics {
        Intrinsics {
            fx: f,
            fy: f,
            cx: (w as f64 - 1.0) / 2.0,
            cy: (h as f64 - 1.0) / 2.0,
            width: w,
            height: h,
            depth_scale: 0.001,
        }
    }

    #[test]
    fn a_plane_maps_through_both_intrinsics_and_the_extrinsic() {
        // Depth camera 2.5 cm to the colour camera's right, lower resolution, plane at 0.6 m.
        let rig = Rig {
            colour: cam(600.0, 640, 480),
            depth: cam(300.0, 320, 240),
            colour_to_depth: DAffine3::from_mat3_translation(
                DMat3::IDENTITY,
                DVec3::new(-0.025, 0.0, 0.0),
            ),
        };
        let mut depth = DepthImage::zeros(320, 240);
        depth.data.iter_mut().for_each(|d| *d = 600);
        let z = rig.depth_in_colour(&depth);
        let pixels = [[320.0f32, 240.0], [100.0, 50.0]];
        let mapped = rig.colour_to_depth_pixels(&pixels, &z);
        for (p, m) in pixels.iter().zip(&mapped) {
            // Independent: the point on the plane seen by the colour pixel, shifted, projected.
            let x = (p[0] as f64 - 319.5) * 0.6 / 600.0 - 0.025;
            let y = (p[1] as f64 - 239.5) * 0.6 / 600.0;
            let expect = [300.0 * x / 0.6 + 159.5, 300.0 * y / 0.6 + 119.5];
            assert!(
                (m[0] - expect[0]).abs() < 1e-6 && (m[1] - expect[1]).abs() < 1e-6,
                "{m:?} vs {expect:?}"
            );
        }
    }
}
