//! Depth fusion: the estimator's world landmarks (an average-sized hand in a frame with no
//! position) fitted to the keypoints the depth image sees, giving all 21 joints in the depth
//! camera's frame.
//!
//! Each keypoint with a depth reading at its registered pixel is back-projected and pushed the
//! skin-to-joint distance further along its viewing ray. The world-landmark hand is fitted to
//! those points by a robust similarity ([`crate::similarity::robust_similarity`]): the scale
//! corrects the average hand to this one, outliers (a fingertip window that reads the
//! background, a joint occluded by another finger) drop out. Each keypoint is the blend of its
//! measurement and the fitted hand by the measurement's robust weight: a joint on the fit keeps
//! its measured position, occluded and outlier keypoints come from the fitted hand, and one near
//! the outlier threshold moves smoothly between the two instead of jumping from frame to frame.

use glam::{DVec2, DVec3};
use mimic_learn::camera::{DepthImage, Intrinsics, DEFAULT_SURFACE_TO_JOINT_M};
use mimic_learn::hand::N_KEYPOINTS;

use crate::similarity::{robust_similarity, RobustOptions, Similarity};

/// Fusion settings (defaults: [`FusionConfig::default`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionConfig {
    /// Median window radius (depth pixels) of each keypoint's depth reading (r = 1 → 3×3).
    pub window_radius: usize,
    /// Skin-to-joint distance along the viewing ray (metres): the depth camera sees the skin,
    /// the estimator reports joint centres, about half a finger's thickness inside.
    pub surface_to_joint_m: f64,
    /// The robust similarity fit.
    pub fit: RobustOptions,
}

impl Default for FusionConfig {
    fn default() -> Self {
        FusionConfig {
            window_radius: 1,
            surface_to_joint_m: DEFAULT_SURFACE_TO_JOINT_M,
            fit: RobustOptions {
                // Tukey's cutoff at 4.7σ of the estimator's joint error (σ ≈ 8.5 mm): joints
                // that disagree with the average-shaped hand by a centimetre or two still count
                // (a real thumb is not the average thumb); a background reading does not.
                inlier_m: 0.04,
                // Adult hands span about 0.7–1.4× the estimator's average hand.
                scale_range: (0.6, 1.6),
                // Six joints fix a hand's scale and pose with some redundancy.
                min_inliers: 6,
                refine_rounds: 5,
            },
        }
    }
}

/// One frame's fused keypoints.
#[derive(Debug, Clone, PartialEq)]
pub struct FusedHand {
    /// 21 joints in the depth camera's frame (metres).
    pub points: [DVec3; N_KEYPOINTS],
    /// The fitted world-landmark → camera similarity.
    pub similarity: Similarity,
    /// Weight of each keypoint's measurement in its position (0: from the fit alone).
    pub measured: [f64; N_KEYPOINTS],
}

/// Fuses one frame: `world` are the estimator's world landmarks, `pixels` their registered
/// pixels in `depth` (camera `intr`). `None` when too few keypoints have a consistent depth
/// reading (the recording then keeps only the estimator's landmarks for this frame).
pub fn fuse(
    world: &[DVec3; N_KEYPOINTS],
    pixels: &[DVec2; N_KEYPOINTS],
    depth: &DepthImage,
    intr: &Intrinsics,
    config: &FusionConfig,
) -> Option<FusedHand> {
    let mut src = Vec::with_capacity(N_KEYPOINTS);
    let mut dst = Vec::with_capacity(N_KEYPOINTS);
    let mut index = Vec::with_capacity(N_KEYPOINTS);
    for k in 0..N_KEYPOINTS {
        let Some(d) = depth.median_around(pixels[k], config.window_radius) else {
            continue;
        };
        let surface = intr.back_project(pixels[k], d * intr.depth_scale);
        let joint = surface + surface.normalize() * config.surface_to_joint_m;
        src.push(world[k]);
        dst.push(joint);
        index.push(k);
    }
    let fit = robust_similarity(&src, &dst, &config.fit)?;
    let mut points = world.map(|p| fit.similarity.apply(p));
    let mut measured = [0.0; N_KEYPOINTS];
    for ((&k, joint), &w) in index.iter().zip(&dst).zip(&fit.weights) {
        points[k] = points[k].lerp(*joint, w);
        measured[k] = w;
    }
    Some(FusedHand {
        points,
        similarity: fit.similarity,
        measured,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DMat3, DQuat};
    use mimic_learn::hand::kp;

    /// A right hand, palm facing the camera, in a world-landmark-like frame (metres, origin
    /// near the hand centre): wrist, then 4 joints per digit.
    fn world_hand() -> [DVec3; N_KEYPOINTS] {
        let mut k = [DVec3::ZERO; N_KEYPOINTS];
        k[kp::WRIST] = DVec3::new(0.0, 0.05, 0.0);
        // Thumb to the side, fingers upwards (−y), spread in x.
        for j in 0..4 {
            k[1 + j] = DVec3::new(-0.03 - 0.02 * j as f64, 0.03 - 0.018 * j as f64, -0.005);
        }
        for f in 0..4 {
            let x = -0.025 + 0.018 * f as f64;
            for j in 0..4 {
                k[5 + 4 * f + j] = DVec3::new(x, -0.02 - 0.024 * j as f64, -0.004 * j as f64);
            }
        }
        k
    }

    fn camera() -> Intrinsics {
        Intrinsics {
            fx: 600.0,
            fy: 600.0,
            cx: 319.5,
            cy: 239.5,
            width: 640,
            height: 480,
            depth_scale: 0.001,
        }
    }

    /// The depth image of the true joints' skin points (a 5×5 patch each), and their pixels.
    fn render(
        joints: &[DVec3; N_KEYPOINTS],
        hidden: &[usize],
        background: &[usize],
    ) -> (DepthImage, [DVec2; N_KEYPOINTS]) {
        let intr = camera();
        let mut img = DepthImage::zeros(intr.width, intr.height);
        let mut px = [DVec2::ZERO; N_KEYPOINTS];
        for (k, j) in joints.iter().enumerate() {
            px[k] = intr.project(*j).unwrap();
            let skin = *j - j.normalize() * DEFAULT_SURFACE_TO_JOINT_M;
            let mm = if background.contains(&k) {
                1200
            } else {
                (skin.z * 1000.0).round() as u16
            };
            if hidden.contains(&k) {
                continue;
            }
            let (u, v) = (px[k].x.round() as i64, px[k].y.round() as i64);
            for dv in -2..=2 {
                for du in -2..=2 {
                    img.data[((v + dv) * intr.width as i64 + u + du) as usize] = mm;
                }
            }
        }
        (img, px)
    }

    #[test]
    fn a_keypoint_hidden_in_depth_comes_from_the_fit_and_outliers_are_replaced() {
        let world = world_hand();
        let truth = Similarity {
            scale: 1.15,
            rotation: DMat3::from_quat(DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -0.2, 0.4)),
            translation: DVec3::new(0.03, -0.01, 0.55),
        };
        let joints = world.map(|p| truth.apply(p));
        let hidden = [kp::INDEX_TIP];
        let background = [kp::THUMB_TIP, 16];
        let (depth, pixels) = render(&joints, &hidden, &background);
        let fused = fuse(&world, &pixels, &depth, &camera(), &FusionConfig::default()).unwrap();
        assert!((fused.similarity.scale - truth.scale).abs() < 0.01);
        for (k, joint) in joints.iter().enumerate() {
            let err = (fused.points[k] - *joint).length();
            // Millimetre depth quantisation bounds the error of measured and fitted joints.
            assert!(err < 1.5e-3, "keypoint {k}: {err} m");
            let from_fit = hidden.contains(&k) || background.contains(&k);
            assert_eq!(fused.measured[k] > 0.9, !from_fit, "keypoint {k}");
            assert_eq!(fused.measured[k] == 0.0, from_fit, "keypoint {k}");
        }
        // The hidden and background keypoints are exactly the fitted hand's.
        for k in hidden.iter().chain(&background) {
            assert_eq!(fused.points[*k], fused.similarity.apply(world[*k]));
        }
        // With every reading gone there is nothing to fit.
        let empty = DepthImage::zeros(640, 480);
        assert_eq!(
            fuse(&world, &pixels, &empty, &camera(), &FusionConfig::default()),
            None
        );
    }
}
