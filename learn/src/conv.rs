//! Conversions between glam (rigid transforms in this crate) and nalgebra (ProMP engine).

use glam::{DQuat, DVec3};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// glam vector → nalgebra vector.
pub fn vec_to_na(v: DVec3) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// nalgebra vector → glam vector.
pub fn vec_from_na(v: &Vector3<f64>) -> DVec3 {
    DVec3::new(v.x, v.y, v.z)
}

/// glam quaternion → nalgebra unit quaternion (renormalised, so tiny drift is harmless).
pub fn quat_to_na(q: DQuat) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z))
}

/// nalgebra unit quaternion → glam quaternion.
pub fn quat_from_na(q: &UnitQuaternion<f64>) -> DQuat {
    DQuat::from_xyzw(q.i, q.j, q.k, q.w)
}

/// A quaternion as `[w, x, y, z]` (the order used in files).
pub fn quat_wxyz(q: DQuat) -> [f64; 4] {
    [q.w, q.x, q.y, q.z]
}

/// Angle in radians between two orientations (0..=π), insensitive to the quaternion sign.
pub fn angle_between(a: DQuat, b: DQuat) -> f64 {
    // atan2 of the relative rotation's vector part keeps full precision near zero (acos does not).
    let r = a.inverse() * b;
    2.0 * DVec3::new(r.x, r.y, r.z).length().atan2(r.w.abs())
}
