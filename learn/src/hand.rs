//! Hand keypoints → 6-DOF TCP pose (METHOD.md §2).
//!
//! Only four of the 21 keypoints are used: the thumb MCP `t2` (2), the thumb tip (4), the index
//! MCP `i1` (5) and the index tip (8).
//! - position `p = (t_tip + i_tip) / 2`;
//! - `z = normalize(p − (t2 + i1)/2)` (from the base joints towards the pinch point);
//! - right hand: `x = normalize((t2 − i1) × z)`; `y = z × x`.
//!
//! **Mirror rule for left hands**: a left hand is the mirror image of a right hand, so its base
//! joint vector `t2 − i1` points the other way across the hand. We use `x = normalize((i1 − t2) × z)`
//! for a left hand; `y = z × x` as before. The frame stays right-handed (det = +1) and a left hand
//! that mirrors a right hand across the tool's x–z plane yields the *same* TCP frame as that right
//! hand, so skills taught with either hand drive the robot the same way.

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// Number of keypoints in the common hand layout (MediaPipe, OpenPose, FrankMocap).
pub const N_KEYPOINTS: usize = 21;

/// Keypoint indices of the 21-point layout used by this crate.
pub mod kp {
    /// Wrist.
    pub const WRIST: usize = 0;
    /// Thumb CMC.
    pub const THUMB_CMC: usize = 1;
    /// Thumb MCP, the paper's `t2`.
    pub const THUMB_MCP: usize = 2;
    /// Thumb IP.
    pub const THUMB_IP: usize = 3;
    /// Thumb tip.
    pub const THUMB_TIP: usize = 4;
    /// Index MCP, the paper's `i1`.
    pub const INDEX_MCP: usize = 5;
    /// Index tip.
    pub const INDEX_TIP: usize = 8;
    /// Middle MCP.
    pub const MIDDLE_MCP: usize = 9;
    /// Ring MCP.
    pub const RING_MCP: usize = 13;
    /// Little MCP.
    pub const LITTLE_MCP: usize = 17;
}

/// Which hand a frame shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Handedness {
    /// A right hand.
    Right,
    /// A left hand (see the module docs for the mirror rule).
    Left,
}

/// Why a frame's keypoints give no pose. Such a frame becomes a gap, counted by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Degenerate {
    /// The pinch point coincides with the base-joint midpoint, or the two base joints coincide.
    Coincident,
    /// The base-joint vector is (nearly) parallel to the approach axis.
    Collinear,
}

impl Degenerate {
    /// Short name used in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Degenerate::Coincident => "coincident keypoints",
            Degenerate::Collinear => "collinear keypoints",
        }
    }
}

/// A rigid pose: position and orientation (the rotation maps tool axes into the parent frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position in metres.
    pub position: DVec3,
    /// Orientation; its columns (as a matrix) are the tool x, y, z axes.
    pub rotation: DQuat,
}

/// Distances below this (metres) count as coincident: far below any real hand's joint spacing.
const COINCIDENT_M: f64 = 1e-6;
/// |sin| of the angle between the base-joint vector and z below this counts as collinear (≈0.06°).
const COLLINEAR_SIN: f64 = 1e-3;

/// The TCP pose from 21 keypoints (any frame; the pose is in the same frame).
pub fn tcp_pose(k: &[DVec3; N_KEYPOINTS], hand: Handedness) -> Result<Pose, Degenerate> {
    let t2 = k[kp::THUMB_MCP];
    let i1 = k[kp::INDEX_MCP];
    let p = (k[kp::THUMB_TIP] + k[kp::INDEX_TIP]) * 0.5;
    let approach = p - (t2 + i1) * 0.5;
    let base = match hand {
        Handedness::Right => t2 - i1,
        Handedness::Left => i1 - t2,
    };
    let (la, lb) = (approach.length(), base.length());
    if la < COINCIDENT_M || lb < COINCIDENT_M || !la.is_finite() || !lb.is_finite() {
        return Err(Degenerate::Coincident);
    }
    let z = approach / la;
    let c = base.cross(z);
    if c.length() < COLLINEAR_SIN * lb {
        return Err(Degenerate::Collinear);
    }
    let x = c.normalize();
    let y = z.cross(x);
    let rotation = DQuat::from_mat3(&DMat3::from_cols(x, y, z)).normalize();
    Ok(Pose {
        position: p,
        rotation,
    })
}

/// Keypoints from a slice, checking the count (the readers use this for a clear error).
pub fn keypoints_from_slice(points: &[[f64; 3]]) -> Option<[DVec3; N_KEYPOINTS]> {
    if points.len() != N_KEYPOINTS {
        return None;
    }
    let mut out = [DVec3::ZERO; N_KEYPOINTS];
    for (o, p) in out.iter_mut().zip(points) {
        *o = DVec3::from_array(*p);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn right_hand() -> [DVec3; N_KEYPOINTS] {
        let mut k = [DVec3::ZERO; N_KEYPOINTS];
        for (i, p) in k.iter_mut().enumerate() {
            *p = DVec3::new(0.01 * i as f64, 0.003 * i as f64, -0.02);
        }
        k[kp::THUMB_MCP] = DVec3::new(0.0, 0.02, -0.05);
        k[kp::INDEX_MCP] = DVec3::new(0.0, -0.02, -0.05);
        k[kp::THUMB_TIP] = DVec3::new(0.0, 0.005, 0.0);
        k[kp::INDEX_TIP] = DVec3::new(0.0, -0.005, 0.0);
        k
    }

    #[test]
    fn axis_aligned_hand_gives_identity() {
        let pose = tcp_pose(&right_hand(), Handedness::Right).unwrap();
        assert!(pose.position.length() < 1e-15);
        assert!(pose.rotation.angle_between(DQuat::IDENTITY) < 1e-12);
    }

    #[test]
    fn mirrored_left_hand_gives_same_frame() {
        let right = right_hand();
        let mut left = right;
        for p in &mut left {
            p.y = -p.y; // mirror across the tool's x–z plane
        }
        let r = tcp_pose(&right, Handedness::Right).unwrap();
        let l = tcp_pose(&left, Handedness::Left).unwrap();
        assert!(r.rotation.angle_between(l.rotation) < 1e-12);
        assert!(DMat3::from_quat(l.rotation).determinant() > 0.999);
        // Treating the left hand as a right one flips x and y (a rotation of π about z).
        let wrong = tcp_pose(&left, Handedness::Right).unwrap();
        assert!((r.rotation.angle_between(wrong.rotation) - std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn degenerate_geometry_is_reported() {
        let mut k = right_hand();
        k[kp::INDEX_MCP] = k[kp::THUMB_MCP];
        assert_eq!(tcp_pose(&k, Handedness::Right), Err(Degenerate::Coincident));
        let mut k = right_hand();
        k[kp::THUMB_MCP] = DVec3::new(0.0, 0.0, -0.02);
        k[kp::INDEX_MCP] = DVec3::new(0.0, 0.0, -0.08);
        assert_eq!(tcp_pose(&k, Handedness::Right), Err(Degenerate::Collinear));
        let mut k = right_hand();
        k[kp::THUMB_TIP] = DVec3::new(0.0, 0.0, -0.05);
        k[kp::INDEX_TIP] = DVec3::new(0.0, 0.0, -0.05);
        assert_eq!(tcp_pose(&k, Handedness::Right), Err(Degenerate::Coincident));
    }
}
