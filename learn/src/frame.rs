//! The table frame {R} from three table points in the camera frame {D} (METHOD.md §3, eqs 1–2).
//!
//! `e_x = normalize(c − o)`, `e_z = normalize((c − o) × (p − o))`, `e_y = e_z × e_x`;
//! `D_R_R = [e_x | e_y | e_z]`, `R_T_D = [[R_R_D, −R_R_D·o], [0, 1]]` with `R_R_D = D_R_Rᵀ`.
//! The robot stands where the demonstrator stood, so {R} is also the robot base frame.

use glam::{DAffine3, DMat3, DQuat, DVec3};

/// Why three points give no table frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// A coordinate is NaN or infinite.
    #[error("point {0} is not finite")]
    NotFinite(&'static str),
    /// `o` and `c` coincide: no x direction.
    #[error("o and c coincide ({0:.3e} m apart); pick the table centre c away from the origin o")]
    Coincident(f64),
    /// The three points are (nearly) on one line: no table normal.
    #[error("o, c and p are collinear (angle {0:.3}°); pick p off the line through o and c")]
    Collinear(f64),
}

/// The rigid transform from camera coordinates to table (robot) coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableFrame {
    /// `R_T_D`: maps a camera-frame point to the table frame.
    pub camera_to_table: DAffine3,
}

/// Minimum angle between `c − o` and `p − o` (radians) for a usable normal (≈0.57°).
const MIN_ANGLE: f64 = 0.01;

impl TableFrame {
    /// Builds the frame from `o` (origin), `c` (table centre, sets +x) and `p` (another table
    /// point on the +y side, sets the normal's sign), all in the camera frame.
    pub fn from_points(o: DVec3, c: DVec3, p: DVec3) -> Result<TableFrame, FrameError> {
        for (name, v) in [("o", o), ("c", c), ("p", p)] {
            if !v.is_finite() {
                return Err(FrameError::NotFinite(name));
            }
        }
        let a = c - o;
        let b = p - o;
        if a.length() < 1e-6 {
            return Err(FrameError::Coincident(a.length()));
        }
        let n = a.cross(b);
        let sin = if b.length() > 0.0 {
            n.length() / (a.length() * b.length())
        } else {
            0.0
        };
        if sin < MIN_ANGLE.sin() {
            return Err(FrameError::Collinear(sin.asin().to_degrees()));
        }
        let ex = a.normalize();
        let ez = n.normalize();
        let ey = ez.cross(ex);
        let d_r_r = DMat3::from_cols(ex, ey, ez);
        let r_r_d = d_r_r.transpose();
        Ok(TableFrame {
            camera_to_table: DAffine3::from_mat3_translation(r_r_d, -(r_r_d * o)),
        })
    }

    /// A camera-frame point in the table frame.
    pub fn point(&self, p_cam: DVec3) -> DVec3 {
        self.camera_to_table.transform_point3(p_cam)
    }

    /// A camera-frame orientation in the table frame.
    pub fn rotation(&self, q_cam: DQuat) -> DQuat {
        (DQuat::from_mat3(&self.camera_to_table.matrix3) * q_cam).normalize()
    }

    /// The camera's pose in the table frame (camera axes and origin in table coordinates; the
    /// same transform as `camera_to_table`, named for readers who think in poses).
    pub fn camera_pose(&self) -> DAffine3 {
        self.camera_to_table
    }

    /// The table's pose in the camera frame (the inverse transform).
    pub fn table_pose_in_camera(&self) -> DAffine3 {
        self.camera_to_table.inverse()
    }
}
