//! Pinhole camera: back-projection, robust depth lookup and the per-frame offset that moves
//! the estimator's normalised hand frame into the camera frame (METHOD.md §2).
//!
//! Camera frame convention (OpenCV): x right, y down, z forward along the optical axis; a depth
//! image stores z (not the range along the ray) in units of `depth_scale` metres; 0 = no reading.

use std::ops::Range;
use std::path::Path;

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use crate::error::{InvalidOption, LearnError};
use crate::hand::{kp, N_KEYPOINTS};

/// Pinhole intrinsics and depth encoding of a recording (`camera.json`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length in pixels along u.
    pub fx: f64,
    /// Focal length in pixels along v.
    pub fy: f64,
    /// Principal point u (pixels).
    pub cx: f64,
    /// Principal point v (pixels).
    pub cy: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Metres per depth unit (0.001 for millimetre PNGs).
    pub depth_scale: f64,
}

impl Intrinsics {
    /// Checks that every number is usable; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("fx", self.fx),
            ("fy", self.fy),
            ("depth_scale", self.depth_scale),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v}: must be a positive finite number"));
            }
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(format!("{name} = {v}: must be finite"));
            }
        }
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "image size {}x{}: must be non-zero",
                self.width, self.height
            ));
        }
        Ok(())
    }

    /// The camera-frame point at pixel (u, v) whose z equals `depth_m`.
    pub fn back_project(&self, pixel: DVec2, depth_m: f64) -> DVec3 {
        DVec3::new(
            (pixel.x - self.cx) * depth_m / self.fx,
            (pixel.y - self.cy) * depth_m / self.fy,
            depth_m,
        )
    }

    /// The pixel of a camera-frame point, or `None` behind the camera.
    pub fn project(&self, p: DVec3) -> Option<DVec2> {
        (p.z > 1e-9)
            .then(|| DVec2::new(self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Unit viewing ray through pixel (u, v).
    pub fn ray(&self, pixel: DVec2) -> DVec3 {
        self.back_project(pixel, 1.0).normalize()
    }
}

/// A depth image (row-major, `data[v * width + u]`), 16-bit or widened from 8-bit.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Depth units per pixel; 0 = no reading.
    pub data: Vec<u16>,
    /// The largest value the image's encoding holds (255 for an 8-bit PNG, 65535 for 16-bit): a
    /// reading there is saturated (the depth was at or beyond what the encoding can store), not
    /// a measurement.
    pub saturated: u16,
}

/// What a depth image reads around a pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reading {
    /// The median of the valid readings (depth units).
    Depth(f64),
    /// Every reading in the window is saturated.
    Saturated,
    /// No reading in the window (zeros, or outside the image).
    Missing,
}

/// Largest median window radius (a (2r+1)² window must fit the stack buffer).
pub const MAX_WINDOW_RADIUS: usize = 4;

impl DepthImage {
    /// A 16-bit image filled with zeros (no readings).
    pub fn zeros(width: u32, height: u32) -> Self {
        DepthImage {
            width,
            height,
            data: vec![0; width as usize * height as usize],
            saturated: u16::MAX,
        }
    }

    /// The reading at integer pixel (u, v), 0 outside the image.
    pub fn get(&self, u: i64, v: i64) -> u16 {
        if u < 0 || v < 0 || u >= self.width as i64 || v >= self.height as i64 {
            return 0;
        }
        self.data[v as usize * self.width as usize + u as usize]
    }

    /// Median of the valid readings in the (2r+1)² window around the pixel nearest to `pixel`
    /// (a robust statistic: holes and a few flying pixels at the hand's edge do not move it).
    /// Zeros are holes and saturated readings are not measurements; both are left out.
    pub fn reading_around(&self, pixel: DVec2, radius: usize) -> Reading {
        let Some((u0, v0)) = window_centre(pixel) else {
            return Reading::Missing;
        };
        let r = radius.min(MAX_WINDOW_RADIUS) as i64;
        let mut buf = [0u16; (2 * MAX_WINDOW_RADIUS + 1) * (2 * MAX_WINDOW_RADIUS + 1)];
        let (mut n, mut saturated) = (0, 0);
        for v in v0 - r..=v0 + r {
            for u in u0 - r..=u0 + r {
                let d = self.get(u, v);
                if d >= self.saturated {
                    saturated += 1;
                } else if d != 0 {
                    buf[n] = d;
                    n += 1;
                }
            }
        }
        if n == 0 {
            return if saturated > 0 {
                Reading::Saturated
            } else {
                Reading::Missing
            };
        }
        let s = &mut buf[..n];
        s.sort_unstable();
        Reading::Depth(if n % 2 == 1 {
            s[n / 2] as f64
        } else {
            0.5 * (s[n / 2 - 1] as f64 + s[n / 2] as f64)
        })
    }

    /// The depth of [`DepthImage::reading_around`], `None` without a valid reading.
    pub fn median_around(&self, pixel: DVec2, radius: usize) -> Option<f64> {
        match self.reading_around(pixel, radius) {
            Reading::Depth(d) => Some(d),
            Reading::Saturated | Reading::Missing => None,
        }
    }

    /// Decodes a 16-bit grayscale PNG (8-bit grayscale is accepted and widened; its saturated
    /// value stays 255).
    pub fn decode_png(bytes: &[u8], path: &Path) -> Result<Self, LearnError> {
        Self::decode_png_rows(bytes, path, 0..u32::MAX)
    }

    /// [`DepthImage::decode_png`] keeping only the image rows `rows` (see [`window_rows`]): the
    /// others read as no reading (0). A non-interlaced image is decoded only up to the last kept
    /// row, so damage past it goes unnoticed: nothing is read there.
    pub fn decode_png_rows(
        bytes: &[u8],
        path: &Path,
        rows: Range<u32>,
    ) -> Result<Self, LearnError> {
        let corrupt =
            |e: png::DecodingError| LearnError::in_file(path, format!("PNG data corrupt: {e}"));
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder
            .read_info()
            .map_err(|e| LearnError::in_file(path, format!("not a readable PNG: {e}")))?;
        let (saturated, bytes_per_pixel) = match reader.output_color_type() {
            (png::ColorType::Grayscale, png::BitDepth::Sixteen) => (u16::MAX, 2),
            (png::ColorType::Grayscale, png::BitDepth::Eight) => (u8::MAX as u16, 1),
            (c, b) => {
                return Err(LearnError::in_file(
                    path,
                    format!(
                    "depth PNG is {c:?} {b:?}; expected 16-bit grayscale (depth units per pixel)"
                ),
                ))
            }
        };
        let info = reader.info();
        let (w, h, interlaced) = (info.width, info.height, info.interlaced);
        let mut data = vec![0u16; w as usize * h as usize];
        let mut keep = |v: usize, line: &[u8]| {
            if rows.contains(&(v as u32)) {
                let out = &mut data[v * w as usize..(v + 1) * w as usize];
                if bytes_per_pixel == 2 {
                    for (o, c) in out.iter_mut().zip(line.chunks_exact(2)) {
                        *o = u16::from_be_bytes([c[0], c[1]]);
                    }
                } else {
                    for (o, &b) in out.iter_mut().zip(line) {
                        *o = b as u16;
                    }
                }
            }
        };
        if interlaced {
            // Adam7 delivers its passes row by row; the whole frame is assembled first.
            let mut buf = vec![0u8; reader.output_buffer_size()];
            let frame = reader.next_frame(&mut buf).map_err(corrupt)?;
            for (v, line) in buf[..frame.buffer_size()]
                .chunks_exact(frame.line_size)
                .enumerate()
            {
                keep(v, line);
            }
        } else {
            // Rows come in order: decoding stops after the last one kept.
            let end = rows.end.min(h) as usize;
            let mut v = 0;
            while v < end {
                let Some(row) = reader.next_row().map_err(corrupt)? else {
                    break;
                };
                keep(v, row.data());
                v += 1;
            }
        }
        Ok(DepthImage {
            width: w,
            height: h,
            data,
            saturated,
        })
    }

    /// Reads and decodes a depth PNG.
    pub fn read_png(path: &Path) -> Result<Self, LearnError> {
        let bytes = std::fs::read(path).map_err(|e| LearnError::io(path, e))?;
        Self::decode_png(&bytes, path)
    }

    /// Encodes as a 16-bit grayscale PNG (fast compression: depth frames are many and small).
    pub fn encode_png(&self) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Sixteen);
            enc.set_compression(png::Compression::Fast);
            enc.set_filter(png::FilterType::Sub); // 2 KB per 320×240 table frame (Up: 56 KB)
                                                  // Writing into a Vec cannot fail for a consistent header and buffer.
            let bytes: Vec<u8> = self.data.iter().flat_map(|d| d.to_be_bytes()).collect();
            if let Ok(mut w) = enc.write_header() {
                let _ = w.write_image_data(&bytes);
            }
        }
        out
    }
}

/// The integer pixel a window of [`DepthImage::reading_around`] is centred on; `None` for a
/// far-off pixel (bad input), which reads nothing (the bound also keeps the window arithmetic
/// in range).
fn window_centre(pixel: DVec2) -> Option<(i64, i64)> {
    (pixel.x.abs() < 1e7 && pixel.y.abs() < 1e7)
        .then(|| (pixel.x.round() as i64, pixel.y.round() as i64))
}

/// The image rows that [`DepthImage::reading_around`] reads for windows of `radius` around
/// `pixels` (empty for none): what [`DepthImage::decode_png_rows`] must keep for them.
pub fn window_rows(pixels: impl IntoIterator<Item = DVec2>, radius: usize) -> Range<u32> {
    let r = radius.min(MAX_WINDOW_RADIUS) as i64;
    let (mut lo, mut hi) = (i64::MAX, i64::MIN);
    for (_, v0) in pixels.into_iter().filter_map(window_centre) {
        lo = lo.min(v0 - r);
        hi = hi.max(v0 + r + 1);
    }
    if lo >= hi {
        return 0..0;
    }
    let clamp = |v: i64| v.clamp(0, u32::MAX as i64) as u32;
    clamp(lo)..clamp(hi)
}

/// How the depth image places the normalised hand frame in the camera frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthOptions {
    /// Reference keypoints. Each is back-projected; the per-axis median of their offsets is used,
    /// so one occluded or mis-detected keypoint does not move the hand. Default: the wrist and
    /// the four finger MCPs (palm points, rarely hidden).
    pub reference_keypoints: Vec<usize>,
    /// Median window radius in pixels (r = 1 → 3×3).
    pub window_radius: usize,
    /// Distance from the visible skin to the joint centre along the viewing ray (metres): a depth
    /// camera sees the surface, the estimator reports joint centres inside the hand.
    pub surface_to_joint_m: f64,
}

/// Default distance from the visible skin to the joint centre along the viewing ray (metres).
pub const DEFAULT_SURFACE_TO_JOINT_M: f64 = 0.010;
/// Upper bound (exclusive) of the skin-to-joint distance (metres).
pub const MAX_SURFACE_TO_JOINT_M: f64 = 0.05;

impl Default for DepthOptions {
    fn default() -> Self {
        DepthOptions {
            reference_keypoints: vec![
                kp::WRIST,
                kp::INDEX_MCP,
                kp::MIDDLE_MCP,
                kp::RING_MCP,
                kp::LITTLE_MCP,
            ],
            window_radius: 1,
            surface_to_joint_m: DEFAULT_SURFACE_TO_JOINT_M,
        }
    }
}

impl DepthOptions {
    /// Checks the options, naming the first bad field.
    pub fn validate(&self) -> Result<(), InvalidOption> {
        if self.reference_keypoints.is_empty() {
            return Err(InvalidOption::new(
                "reference_keypoints",
                "empty; give at least one keypoint index",
            ));
        }
        if let Some(&k) = self.reference_keypoints.iter().find(|&&k| k >= N_KEYPOINTS) {
            return Err(InvalidOption::new(
                "reference_keypoints",
                format!("{k} outside 0..{N_KEYPOINTS}"),
            ));
        }
        if self.window_radius > MAX_WINDOW_RADIUS {
            return Err(InvalidOption::new(
                "window_radius",
                format!("{} pixels, above {MAX_WINDOW_RADIUS}", self.window_radius),
            ));
        }
        if !(self.surface_to_joint_m.is_finite()
            && (0.0..MAX_SURFACE_TO_JOINT_M).contains(&self.surface_to_joint_m))
        {
            return Err(InvalidOption::new(
                "surface_to_joint_m",
                format!(
                    "{} m outside [0, {MAX_SURFACE_TO_JOINT_M}) m (a joint lies at most a few \
                     centimetres under the skin)",
                    self.surface_to_joint_m
                ),
            ));
        }
        Ok(())
    }
}

/// The translation that moves normalised-frame `landmarks` into the camera frame, from the depth
/// readings at the reference keypoints' pixels. `Err` says why no keypoint had a reading:
/// [`Reading::Saturated`] when some read saturated, else [`Reading::Missing`].
pub fn hand_offset(
    landmarks: &[DVec3; N_KEYPOINTS],
    image: &[DVec2; N_KEYPOINTS],
    depth: &DepthImage,
    intr: &Intrinsics,
    opts: &DepthOptions,
) -> Result<DVec3, Reading> {
    let mut offsets = [DVec3::ZERO; N_KEYPOINTS];
    let mut n = 0;
    let mut why = Reading::Missing;
    for &k in &opts.reference_keypoints {
        let d = match depth.reading_around(image[k], opts.window_radius) {
            Reading::Depth(d) => d,
            other => {
                if other == Reading::Saturated {
                    why = Reading::Saturated;
                }
                continue;
            }
        };
        let surface = intr.back_project(image[k], d * intr.depth_scale);
        let joint = surface + surface.normalize() * opts.surface_to_joint_m;
        offsets[n] = joint - landmarks[k];
        n += 1;
    }
    if n == 0 {
        return Err(why);
    }
    Ok(median_vec(&mut offsets[..n]))
}

/// Per-axis median (mean of the middle two for an even count); no allocation.
fn median_vec(v: &mut [DVec3]) -> DVec3 {
    let mut out = DVec3::ZERO;
    let n = v.len();
    for axis in 0..3 {
        let mut a = [0.0f64; N_KEYPOINTS];
        for (i, p) in v.iter().enumerate() {
            a[i] = p[axis];
        }
        let s = &mut a[..n];
        s.sort_unstable_by(f64::total_cmp);
        out[axis] = if n % 2 == 1 {
            s[n / 2]
        } else {
            0.5 * (s[n / 2 - 1] + s[n / 2])
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intr() -> Intrinsics {
        Intrinsics {
            fx: 300.0,
            fy: 310.0,
            cx: 160.0,
            cy: 120.0,
            width: 320,
            height: 240,
            depth_scale: 0.001,
        }
    }

    #[test]
    fn project_back_project_round_trip() {
        let c = intr();
        let p = DVec3::new(0.1, -0.05, 0.8);
        let px = c.project(p).unwrap();
        let q = c.back_project(px, p.z);
        assert!((p - q).length() < 1e-14);
    }

    #[test]
    fn median_ignores_zeros_and_outliers() {
        let mut img = DepthImage::zeros(10, 10);
        for (i, v) in [
            (4, 500),
            (5, 502),
            (6, 501),
            (14, 60000),
            (15, 0),
            (16, 503),
        ] {
            img.data[i + 40] = v;
        }
        // The 3×3 window around (5, 4) holds 500, 502, 501, 60000, 503 and zeros.
        let m = img.median_around(DVec2::new(5.2, 4.4), 1).unwrap();
        assert_eq!(m, 502.0);
        assert_eq!(
            DepthImage::zeros(4, 4).median_around(DVec2::new(1.0, 1.0), 1),
            None
        );
    }

    #[test]
    fn png_round_trip() {
        let mut img = DepthImage::zeros(7, 3);
        for (i, d) in img.data.iter_mut().enumerate() {
            *d = (i * 3000) as u16;
        }
        let bytes = img.encode_png();
        let back = DepthImage::decode_png(&bytes, Path::new("x.png")).unwrap();
        assert_eq!(back, img);
        assert!(DepthImage::decode_png(b"nope", Path::new("x.png")).is_err());
    }

    #[test]
    fn decoding_only_the_window_rows_reads_what_the_whole_image_reads() {
        // A 16-bit image with texture everywhere, holes and saturated pixels.
        let (w, h) = (64u32, 48u32);
        let mut img = DepthImage::zeros(w, h);
        for (i, d) in img.data.iter_mut().enumerate() {
            *d = match i % 23 {
                0 => 0,
                1 => u16::MAX,
                k => 600 + (i * 37 % 401) as u16 + k as u16,
            };
        }
        let bytes = img.encode_png();
        let path = Path::new("x.png");
        assert_eq!(DepthImage::decode_png(&bytes, path).unwrap(), img);
        let radius = 2;
        for pixels in [
            vec![
                DVec2::new(10.4, 20.6),
                DVec2::new(30.0, 22.49),
                DVec2::new(50.2, 17.5),
            ],
            vec![DVec2::new(0.0, 0.0), DVec2::new(63.0, 1.2)],
            vec![DVec2::new(5.0, 47.0), DVec2::new(-3.0, 46.6)],
            vec![DVec2::new(5.0, 1e9), DVec2::new(12.0, 30.0)],
        ] {
            let rows = window_rows(pixels.iter().copied(), radius);
            let part = DepthImage::decode_png_rows(&bytes, path, rows.clone()).unwrap();
            for v in 0..h {
                let line = (v * w) as usize..((v + 1) * w) as usize;
                if rows.contains(&v) {
                    assert_eq!(part.data[line.clone()], img.data[line], "row {v}");
                } else {
                    assert!(part.data[line].iter().all(|&d| d == 0), "row {v}");
                }
            }
            for &p in &pixels {
                assert_eq!(
                    part.reading_around(p, radius),
                    img.reading_around(p, radius),
                    "{p}"
                );
            }
            // The rows are the windows' own: one fewer on either side loses a reading.
            if rows.end > rows.start + 1 && rows.start > 0 {
                let short =
                    DepthImage::decode_png_rows(&bytes, path, rows.start + 1..rows.end).unwrap();
                assert!(pixels
                    .iter()
                    .any(|&p| short.reading_around(p, radius) != img.reading_around(p, radius)));
            }
        }
        assert_eq!(window_rows([], 1), 0..0);
        assert!(DepthImage::decode_png_rows(b"nope", path, 0..1).is_err());
    }
}
