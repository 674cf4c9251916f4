//! Palm detection as MediaPipe does it: the frame letterboxed to 192×192, box decoding against
//! the SSD anchors (`TensorsToDetectionsCalculator`), weighted non-maximum suppression, and the
//! letterbox removed again.

use crate::anchors::{palm_anchors, Anchor, PALM_INPUT};
use crate::image::RgbImage;
use crate::models::Model;
use crate::roi::{upright_rotation, Rect, FROM_PALM};
use crate::warp::{crop, Border};
use crate::TrackError;

/// Values per detector output row: box (4) and 7 keypoints (x, y).
const VALUES_PER_BOX: usize = 18;
/// Scores are clipped to ±100 before the sigmoid.
const SCORE_CLIP: f32 = 100.0;
/// Default minimum palm score (`min_detection_confidence`).
pub const MIN_SCORE: f32 = 0.5;
/// Boxes overlapping the best one by more than this IoU are merged into it.
const NMS_IOU: f32 = 0.3;

/// A palm in normalised image coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Palm {
    /// Sigmoid score.
    pub score: f32,
    /// Box left, top, width, height.
    pub bbox: [f32; 4],
    /// Keypoints: 0 wrist centre, 2 middle-finger MCP, …
    pub keypoints: [[f32; 2]; 7],
}

impl Palm {
    /// The hand ROI for the landmark model: wrist → middle-finger MCP upright, scale 2.6,
    /// shift −0.5, square.
    pub fn roi(&self, image_width: f32, image_height: f32) -> Rect {
        let [x, y, w, h] = self.bbox;
        let (k0, k2) = (self.keypoints[0], self.keypoints[2]);
        let rotation = upright_rotation(
            k0[0] * image_width,
            k0[1] * image_height,
            k2[0] * image_width,
            k2[1] * image_height,
        );
        let rect = Rect {
            x_center: x + w / 2.0,
            y_center: y + h / 2.0,
            width: w,
            height: h,
            rotation,
        };
        rect.transformed(FROM_PALM, image_width, image_height)
    }
}

/// The palm detector with its anchors and buffers.
pub struct PalmDetector {
    anchors: Vec<Anchor>,
    input: Vec<f32>,
    /// Minimum score of a palm.
    pub min_score: f32,
}

impl Default for PalmDetector {
    fn default() -> Self {
        PalmDetector {
            anchors: palm_anchors(),
            input: Vec::new(),
            min_score: MIN_SCORE,
        }
    }
}

impl PalmDetector {
    /// Detects palms in `image`, best first, at most `max_palms`.
    pub fn detect(
        &mut self,
        model: &Model,
        image: &RgbImage,
        max_palms: usize,
    ) -> Result<Vec<Palm>, TrackError> {
        let (w, h) = (image.width as f32, image.height as f32);
        // Letterbox: the square around the image, padded on its short side.
        let side = w.max(h);
        let (pad_x, pad_y) = ((1.0 - w / side) / 2.0, (1.0 - h / side) / 2.0);
        let square = Rect {
            x_center: 0.5,
            y_center: 0.5,
            width: side / w,
            height: side / h,
            rotation: 0.0,
        };
        crop(image, &square, PALM_INPUT, Border::Zero, &mut self.input);
        let outputs = model.run(&self.input)?;
        let (boxes, scores) = match outputs.as_slice() {
            [b, s, ..]
                if b.len() == self.anchors.len() * VALUES_PER_BOX
                    && s.len() == self.anchors.len() =>
            {
                (b, s)
            }
            _ => {
                return Err(TrackError::Inference {
                    model: "palm_detection_full",
                    reason: "unexpected output shapes".into(),
                })
            }
        };
        let mut palms = decode(&self.anchors, boxes, scores, self.min_score);
        palms.sort_by(|a, b| b.score.total_cmp(&a.score));
        let mut palms = weighted_nms(palms, max_palms);
        for p in &mut palms {
            remove_letterbox(p, pad_x, pad_y);
        }
        Ok(palms)
    }
}

fn decode(anchors: &[Anchor], boxes: &[f32], scores: &[f32], min_score: f32) -> Vec<Palm> {
    let scale = PALM_INPUT as f32;
    let mut palms = Vec::new();
    for (i, a) in anchors.iter().enumerate() {
        let score = 1.0 / (1.0 + (-scores[i].clamp(-SCORE_CLIP, SCORE_CLIP)).exp());
        if score < min_score {
            continue;
        }
        let raw = &boxes[i * VALUES_PER_BOX..(i + 1) * VALUES_PER_BOX];
        let (cx, cy) = (raw[0] / scale + a.x, raw[1] / scale + a.y);
        let (w, h) = (raw[2] / scale, raw[3] / scale);
        let mut keypoints = [[0.0; 2]; 7];
        for (k, kp) in keypoints.iter_mut().enumerate() {
            *kp = [raw[4 + 2 * k] / scale + a.x, raw[5 + 2 * k] / scale + a.y];
        }
        palms.push(Palm {
            score,
            bbox: [cx - w / 2.0, cy - h / 2.0, w, h],
            keypoints,
        });
    }
    palms
}

fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let ix = (a[0] + a[2]).min(b[0] + b[2]) - a[0].max(b[0]);
    let iy = (a[1] + a[3]).min(b[1] + b[3]) - a[1].max(b[1]);
    if ix <= 0.0 || iy <= 0.0 {
        return 0.0;
    }
    let inter = ix * iy;
    inter / (a[2] * a[3] + b[2] * b[3] - inter)
}

/// MediaPipe's weighted NMS: each kept palm is the score-weighted mean of the boxes and
/// keypoints overlapping the best remaining one, with that one's score. `palms` sorted best first.
fn weighted_nms(mut remaining: Vec<Palm>, max_palms: usize) -> Vec<Palm> {
    let mut kept = Vec::new();
    while let Some(best) = remaining.first().copied() {
        if kept.len() >= max_palms {
            break;
        }
        let (overlapping, rest): (Vec<Palm>, Vec<Palm>) = remaining
            .into_iter()
            .partition(|p| iou(&best.bbox, &p.bbox) > NMS_IOU);
        let total: f32 = overlapping.iter().map(|p| p.score).sum();
        let mut merged = Palm {
            score: best.score,
            bbox: [0.0; 4],
            keypoints: [[0.0; 2]; 7],
        };
        for p in &overlapping {
            let wgt = p.score / total;
            for c in 0..4 {
                merged.bbox[c] += wgt * p.bbox[c];
            }
            for k in 0..7 {
                merged.keypoints[k][0] += wgt * p.keypoints[k][0];
                merged.keypoints[k][1] += wgt * p.keypoints[k][1];
            }
        }
        kept.push(merged);
        remaining = rest;
    }
    kept
}

fn remove_letterbox(p: &mut Palm, pad_x: f32, pad_y: f32) {
    let (sx, sy) = (1.0 - 2.0 * pad_x, 1.0 - 2.0 * pad_y);
    p.bbox = [
        (p.bbox[0] - pad_x) / sx,
        (p.bbox[1] - pad_y) / sy,
        p.bbox[2] / sx,
        p.bbox[3] / sy,
    ];
    for k in &mut p.keypoints {
        *k = [(k[0] - pad_x) / sx, (k[1] - pad_y) / sy];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn palm(score: f32, x: f32) -> Palm {
        Palm {
            score,
            bbox: [x, 0.1, 0.2, 0.2],
            keypoints: [[x, 0.1]; 7],
        }
    }

    #[test]
    fn weighted_nms_merges_overlaps_by_score_and_keeps_separate_palms() {
        let kept = weighted_nms(vec![palm(0.9, 0.10), palm(0.6, 0.12), palm(0.5, 0.6)], 2);
        assert_eq!(kept.len(), 2);
        assert_eq!(kept[0].score, 0.9);
        let expected = (0.9 * 0.10 + 0.6 * 0.12) / 1.5;
        assert!((kept[0].bbox[0] - expected).abs() < 1e-6);
        assert!((kept[0].keypoints[3][0] - expected).abs() < 1e-6);
        assert_eq!(kept[1].bbox[0], 0.6);
        assert_eq!(
            weighted_nms(vec![palm(0.9, 0.1), palm(0.5, 0.6)], 1).len(),
            1
        );
    }

    #[test]
    fn the_letterbox_is_removed_from_boxes_and_keypoints() {
        // 640×480 in a 640×640 square: 12.5 % black bands above and below.
        let mut p = Palm {
            score: 1.0,
            bbox: [0.0, 0.125, 1.0, 0.75],
            keypoints: [[0.5, 0.875]; 7],
        };
        remove_letterbox(&mut p, 0.0, 0.125);
        assert_eq!(p.bbox, [0.0, 0.0, 1.0, 1.0]);
        assert_eq!(p.keypoints[0], [0.5, 1.0]);
    }
}
