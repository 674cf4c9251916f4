//! The crop of a rotated rectangle into a model's input tensor (MediaPipe `ImageToTensor` with
//! OpenCV's `warpPerspective`, bilinear): NHWC float32 in [0, 1].

use crate::image::RgbImage;
use crate::roi::Rect;

/// What a sample outside the image reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Border {
    /// Black (the palm detector's letterbox).
    Zero,
    /// The nearest edge pixel (the landmark model's crop).
    Replicate,
}

/// Fills `out` (`side × side × 3`) with the rectangle `rect` of `image`: output pixel (i, j)
/// samples the image at the rectangle point `(i/side, j/side)`, the rectangle's corners mapping
/// to the output's corners as in `cv::getPerspectiveTransform` of `cv::boxPoints`.
pub fn crop(image: &RgbImage, rect: &Rect, side: usize, border: Border, out: &mut Vec<f32>) {
    out.clear();
    out.reserve(side * side * 3);
    let (w, h) = (image.width as f32, image.height as f32);
    let (sin, cos) = rect.rotation.sin_cos();
    let (rw, rh) = (rect.width * w, rect.height * h);
    let (cx, cy) = (rect.x_center * w, rect.y_center * h);
    for j in 0..side {
        let dy = (j as f32 / side as f32 - 0.5) * rh;
        for i in 0..side {
            let dx = (i as f32 / side as f32 - 0.5) * rw;
            let x = cx + cos * dx - sin * dy;
            let y = cy + sin * dx + cos * dy;
            let px = bilinear(image, x, y, border);
            out.extend(px.map(|c| c / 255.0));
        }
    }
}

fn bilinear(image: &RgbImage, x: f32, y: f32, border: Border) -> [f32; 3] {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let mut acc = [0.0f32; 3];
    for (dy, wy) in [(0, 1.0 - fy), (1, fy)] {
        for (dx, wx) in [(0, 1.0 - fx), (1, fx)] {
            let weight = wx * wy;
            if weight == 0.0 {
                continue;
            }
            if let Some(p) = pixel(image, x0 + dx, y0 + dy, border) {
                for c in 0..3 {
                    acc[c] += weight * p[c] as f32;
                }
            }
        }
    }
    acc
}

fn pixel(image: &RgbImage, x: i64, y: i64, border: Border) -> Option<[u8; 3]> {
    let (w, h) = (image.width as i64, image.height as i64);
    let (x, y) = match border {
        Border::Zero if x < 0 || y < 0 || x >= w || y >= h => return None,
        Border::Zero => (x, y),
        Border::Replicate => (x.clamp(0, w - 1), y.clamp(0, h - 1)),
    };
    let i = (y * w + x) as usize * 3;
    Some([image.data[i], image.data[i + 1], image.data[i + 2]])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(width: usize, height: usize) -> RgbImage {
        let data = (0..height)
            .flat_map(|y| (0..width).flat_map(move |x| [x as u8, y as u8, 7]))
            .collect();
        RgbImage {
            width,
            height,
            data,
        }
    }

    #[test]
    fn an_unrotated_full_crop_samples_the_pixel_grid() {
        let img = gradient(8, 8);
        let rect = Rect {
            x_center: 0.5,
            y_center: 0.5,
            width: 1.0,
            height: 1.0,
            rotation: 0.0,
        };
        let mut out = Vec::new();
        crop(&img, &rect, 8, Border::Zero, &mut out);
        // Output (i, j) reads image (i, j): the red channel is x, green is y.
        assert!((out[(3 * 8 + 5) * 3] * 255.0 - 5.0).abs() < 1e-4);
        assert!((out[(3 * 8 + 5) * 3 + 1] * 255.0 - 3.0).abs() < 1e-4);
    }

    #[test]
    fn a_quarter_turn_reads_columns_as_rows_and_borders_differ() {
        let img = gradient(8, 8);
        let rect = Rect {
            x_center: 0.5,
            y_center: 0.5,
            width: 1.0,
            height: 1.0,
            rotation: std::f32::consts::FRAC_PI_2,
        };
        let mut out = Vec::new();
        crop(&img, &rect, 8, Border::Replicate, &mut out);
        // Output x runs along image y.
        let at = |i: usize, j: usize, c: usize| out[(j * 8 + i) * 3 + c] * 255.0;
        assert!((at(6, 4, 1) - 6.0).abs() < 1e-3, "{}", at(6, 4, 1));
        let mut zero = Vec::new();
        crop(
            &img,
            &Rect {
                width: 2.0,
                height: 2.0,
                rotation: 0.0,
                ..rect
            },
            8,
            Border::Zero,
            &mut zero,
        );
        assert_eq!(zero[2], 0.0); // outside: black
        assert!(zero[(4 * 8 + 4) * 3 + 2] > 0.0);
    }
}
