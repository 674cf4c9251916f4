//! The 21-point hand landmark model on a rotated ROI, and the projection of its outputs back
//! into the image (`LandmarkProjectionCalculator`, `WorldLandmarkProjectionCalculator`).

use mimic_learn::hand::Handedness;

use crate::image::RgbImage;
use crate::models::Model;
use crate::roi::Rect;
use crate::warp::{crop, Border};
use crate::TrackError;

/// Input side of the landmark model (pixels).
pub const LANDMARK_INPUT: usize = 224;
/// Default minimum presence score to accept (and keep tracking) a hand (`min_tracking_confidence`).
pub const MIN_PRESENCE: f32 = 0.5;

/// The landmark model's result for one ROI.
#[derive(Debug, Clone, PartialEq)]
pub struct HandLandmarks {
    /// 21 joints in colour-image pixels (u right, v down).
    pub pixels: [[f32; 2]; 21],
    /// 21 joints in metres in the estimator's hand frame (axes parallel to the camera's).
    pub world: [[f32; 3]; 21],
    /// Hand presence score in [0, 1].
    pub presence: f32,
    /// Probability that this is a right hand (the model's handedness on an un-mirrored image).
    pub p_right: f32,
    /// The ROI it was computed in.
    pub roi: Rect,
}

impl HandLandmarks {
    /// The more likely hand.
    pub fn handedness(&self) -> Handedness {
        if self.p_right >= 0.5 {
            Handedness::Right
        } else {
            Handedness::Left
        }
    }
}

/// Runs the landmark model on `roi` of `image`; `input` is a reusable buffer.
pub fn landmarks(
    model: &Model,
    image: &RgbImage,
    roi: &Rect,
    input: &mut Vec<f32>,
) -> Result<HandLandmarks, TrackError> {
    crop(image, roi, LANDMARK_INPUT, Border::Replicate, input);
    let outputs = model.run(input)?;
    let [screen, presence, handed, world] = match outputs.as_slice() {
        [s, p, h, w] if s.len() == 63 && p.len() == 1 && h.len() == 1 && w.len() == 63 => {
            [s, p, h, w]
        }
        _ => {
            return Err(TrackError::Inference {
                model: "hand_landmark_full",
                reason: "unexpected output shapes".into(),
            })
        }
    };
    let (w, h) = (image.width as f32, image.height as f32);
    let (sin, cos) = roi.rotation.sin_cos();
    let side = LANDMARK_INPUT as f32;
    let mut pixels = [[0.0; 2]; 21];
    let mut world_m = [[0.0; 3]; 21];
    for k in 0..21 {
        let (x, y) = roi.to_image(screen[3 * k] / side, screen[3 * k + 1] / side, w, h);
        pixels[k] = [x * w, y * h];
        let (wx, wy, wz) = (world[3 * k], world[3 * k + 1], world[3 * k + 2]);
        world_m[k] = [cos * wx - sin * wy, sin * wx + cos * wy, wz];
    }
    Ok(HandLandmarks {
        pixels,
        world: world_m,
        presence: presence[0],
        p_right: handed[0],
        roi: *roi,
    })
}
