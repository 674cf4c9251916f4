//! The 7-value pose layout of telemetry and of the wire's pose fields, as the daemon and the
//! client both read and write it: `[x, y, z, qw, qx, qy, qz]` (metres, unit quaternion, robot
//! base frame). MuJoCo's quaternions are `w, x, y, z` too ([`quat_from_wxyz`]).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// A position and orientation in the `[x, y, z, qw, qx, qy, qz]` layout.
pub fn pose7(p: &Vector3<f64>, q: &UnitQuaternion<f64>) -> [f64; 7] {
    [p.x, p.y, p.z, q.w, q.i, q.j, q.k]
}

/// The position and orientation of a `[x, y, z, qw, qx, qy, qz]` pose (the quaternion is
/// normalised).
pub fn from_pose7(v: &[f64; 7]) -> (Vector3<f64>, UnitQuaternion<f64>) {
    (
        Vector3::new(v[0], v[1], v[2]),
        quat_from_wxyz(&[v[3], v[4], v[5], v[6]]),
    )
}

/// `pose7` for a position given as an array.
pub fn pose7_at(p: [f64; 3], q: &UnitQuaternion<f64>) -> [f64; 7] {
    pose7(&Vector3::from(p), q)
}

/// The (normalised) unit quaternion of `[w, x, y, z]`.
pub fn quat_from_wxyz(q: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_round_trips() {
        let p = Vector3::new(0.5, -0.1, 0.2);
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let v = pose7(&p, &q);
        assert_eq!(v[..3], [0.5, -0.1, 0.2]);
        assert_eq!(v[3], q.w);
        let (p2, q2) = from_pose7(&v);
        assert_eq!(p2, p);
        assert!(q2.angle_to(&q) < 1e-15);
        // The quaternion part is normalised.
        let (_, q3) = from_pose7(&[0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0]);
        assert_eq!(q3, UnitQuaternion::identity());
    }
}
