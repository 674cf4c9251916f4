//! Rotated regions of interest, in normalised image coordinates, as MediaPipe computes them:
//! from a palm detection (`DetectionsToRectsCalculator` + `RectTransformationCalculator`) and
//! from the previous frame's landmarks (`HandLandmarksToRectCalculator`).

use std::f32::consts::PI;

/// A rotated rectangle in normalised image coordinates (x by width, y by height); `rotation`
/// in radians, positive turning image x towards image y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Centre x in [0, 1] of the image width.
    pub x_center: f32,
    /// Centre y in [0, 1] of the image height.
    pub y_center: f32,
    /// Width as a fraction of the image width.
    pub width: f32,
    /// Height as a fraction of the image height.
    pub height: f32,
    /// Rotation (radians).
    pub rotation: f32,
}

/// How a rectangle is enlarged and shifted before the landmark model sees it.
#[derive(Debug, Clone, Copy)]
pub struct Transform {
    /// Scale of both sides.
    pub scale: f32,
    /// Shift along the rectangle's own y axis, in rectangle heights.
    pub shift_y: f32,
}

/// Palm detection → hand ROI: scale 2.6, shift −0.5 (hand_landmark `palm_detection_detection_to_roi`).
pub const FROM_PALM: Transform = Transform {
    scale: 2.6,
    shift_y: -0.5,
};
/// Previous landmarks → hand ROI: scale 2.0, shift −0.1 (`hand_landmark_landmarks_to_roi`).
pub const FROM_LANDMARKS: Transform = Transform {
    scale: 2.0,
    shift_y: -0.1,
};

/// Wraps an angle into [−π, π).
pub fn normalize_radians(angle: f32) -> f32 {
    angle - 2.0 * PI * ((angle + PI) / (2.0 * PI)).floor()
}

/// The rotation that turns the vector from `(x0, y0)` to `(x1, y1)` (pixels) upright.
pub fn upright_rotation(x0: f32, y0: f32, x1: f32, y1: f32) -> f32 {
    normalize_radians(PI / 2.0 - (-(y1 - y0)).atan2(x1 - x0))
}

impl Rect {
    /// Shifts, squares (long side) and scales the rectangle (`RectTransformationCalculator`).
    pub fn transformed(self, t: Transform, image_width: f32, image_height: f32) -> Rect {
        let (w, h) = (image_width, image_height);
        let (sin, cos) = self.rotation.sin_cos();
        let x_shift = -(h * self.height * t.shift_y * sin) / w;
        let y_shift = (h * self.height * t.shift_y * cos) / h;
        let long = (self.width * w).max(self.height * h);
        Rect {
            x_center: self.x_center + x_shift,
            y_center: self.y_center + y_shift,
            width: long / w * t.scale,
            height: long / h * t.scale,
            rotation: self.rotation,
        }
    }

    /// Maps a point given in the rectangle's own normalised coordinates ([0, 1]², x along the
    /// rectangle's width) into normalised image coordinates.
    pub fn to_image(&self, x: f32, y: f32, image_width: f32, image_height: f32) -> (f32, f32) {
        let (sin, cos) = self.rotation.sin_cos();
        let (dx, dy) = (
            (x - 0.5) * self.width * image_width,
            (y - 0.5) * self.height * image_height,
        );
        (
            self.x_center + (cos * dx - sin * dy) / image_width,
            self.y_center + (sin * dx + cos * dy) / image_height,
        )
    }
}

/// The landmarks `HandLandmarksToRectCalculator` uses: wrist, thumb CMC/MCP/IP, and the first
/// two joints of each finger.
const PARTIAL: [usize; 12] = [0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18];

/// The ROI for the next frame from this frame's landmarks (normalised image coordinates),
/// before [`FROM_LANDMARKS`] is applied.
pub fn rect_from_landmarks(
    landmarks: &[[f32; 2]; 21],
    image_width: f32,
    image_height: f32,
) -> Rect {
    let (w, h) = (image_width, image_height);
    let px = |i: usize| (landmarks[i][0] * w, landmarks[i][1] * h);
    let (x0, y0) = px(0);
    // Wrist → the middle of the index/ring MCP midpoint and the middle MCP.
    let x1 = ((landmarks[5][0] + landmarks[13][0]) / 2.0 + landmarks[9][0]) / 2.0 * w;
    let y1 = ((landmarks[5][1] + landmarks[13][1]) / 2.0 + landmarks[9][1]) / 2.0 * h;
    let rotation = upright_rotation(x0, y0, x1, y1);
    let reverse = normalize_radians(-rotation);
    let (sin_r, cos_r) = reverse.sin_cos();
    let points = PARTIAL.map(px);
    let (mut min_x, mut max_x, mut min_y, mut max_y) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for &(x, y) in &points {
        min_x = min_x.min(x);
        max_x = max_x.max(x);
        min_y = min_y.min(y);
        max_y = max_y.max(y);
    }
    let (cx, cy) = ((max_x + min_x) / 2.0, (max_y + min_y) / 2.0);
    let (mut min_x, mut max_x, mut min_y, mut max_y) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
    for &(x, y) in &points {
        let (ox, oy) = (x - cx, y - cy);
        let (rx, ry) = (ox * cos_r - oy * sin_r, ox * sin_r + oy * cos_r);
        min_x = min_x.min(rx);
        max_x = max_x.max(rx);
        min_y = min_y.min(ry);
        max_y = max_y.max(ry);
    }
    let (pcx, pcy) = ((max_x + min_x) / 2.0, (max_y + min_y) / 2.0);
    let (sin, cos) = rotation.sin_cos();
    Rect {
        x_center: (pcx * cos - pcy * sin + cx) / w,
        y_center: (pcx * sin + pcy * cos + cy) / h,
        width: (max_x - min_x) / w,
        height: (max_y - min_y) / h,
        rotation,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_upward_hand_needs_no_rotation_and_a_rightward_one_a_quarter_turn() {
        // Fingers above the wrist (image y down): already upright.
        assert!(upright_rotation(100.0, 200.0, 100.0, 100.0).abs() < 1e-6);
        // Fingers to the right: the ROI turns by +90° so they point up in the crop.
        assert!((upright_rotation(100.0, 100.0, 200.0, 100.0) - PI / 2.0).abs() < 1e-6);
    }

    #[test]
    fn the_shift_moves_towards_the_fingers_and_the_rect_becomes_square() {
        let r = Rect {
            x_center: 0.5,
            y_center: 0.5,
            width: 0.1,
            height: 0.2,
            rotation: 0.0,
        };
        let t = r.transformed(FROM_PALM, 640.0, 480.0);
        assert!((t.y_center - (0.5 - 0.5 * 0.2)).abs() < 1e-6);
        assert!((t.width * 640.0 - t.height * 480.0).abs() < 1e-3);
        assert!((t.height * 480.0 - 0.2 * 480.0 * 2.6).abs() < 1e-3);
        // Turned a quarter: the shift goes along image x.
        let q = Rect {
            rotation: PI / 2.0,
            ..r
        }
        .transformed(FROM_PALM, 640.0, 480.0);
        assert!(q.x_center > 0.5 && (q.y_center - 0.5).abs() < 1e-6);
    }

    #[test]
    fn to_image_maps_the_crop_centre_and_corners() {
        let r = Rect {
            x_center: 0.5,
            y_center: 0.5,
            width: 0.25,
            height: 0.25 * 4.0 / 3.0,
            rotation: PI / 2.0,
        };
        let (x, y) = r.to_image(0.5, 0.5, 640.0, 480.0);
        assert!((x - 0.5).abs() < 1e-6 && (y - 0.5).abs() < 1e-6);
        // The crop's top (y = 0) lies at image +x after a quarter turn.
        let (x, y) = r.to_image(0.5, 0.0, 640.0, 480.0);
        assert!((x * 640.0 - (320.0 + 80.0)).abs() < 1e-3 && (y - 0.5).abs() < 1e-6);
    }
}
