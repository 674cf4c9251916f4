//! The 6-D task space of skills: position x, y, z and a rotation vector r relative to the
//! skill's reference orientation, `R = R_ref · Exp(r)`.

use nalgebra::{UnitQuaternion, Vector3};

/// Pose from a task-space vector `y = [x, y, z, rx, ry, rz]`; missing entries count as 0
/// (a 3-D position-only vector keeps the reference orientation).
pub fn pose_from_task(
    y: &[f64],
    q_ref: &UnitQuaternion<f64>,
) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let g = |i: usize| y.get(i).copied().unwrap_or(0.0);
    let p = Vector3::new(g(0), g(1), g(2));
    let r = Vector3::new(g(3), g(4), g(5));
    (p, q_ref * UnitQuaternion::from_scaled_axis(r))
}

/// Task-space vector of a pose: `r = Log(R_refᵀ R)` (angle in [0, π]).
pub fn task_from_pose(
    p: &Vector3<f64>,
    q: &UnitQuaternion<f64>,
    q_ref: &UnitQuaternion<f64>,
) -> [f64; 6] {
    let r = (q_ref.inverse() * q).scaled_axis();
    [p.x, p.y, p.z, r.x, r.y, r.z]
}

/// Makes a sequence of rotation vectors continuous in place: each vector is replaced by the
/// equivalent one `r̂ (θ + 2πk)` closest to its predecessor, so a ProMP never sees a jump of 2π
/// where the rotation itself is smooth. Vectors with angle ≈ 0 are kept (their axis is undefined).
pub fn unwrap_rotation_vectors(r: &mut [[f64; 3]]) {
    use std::f64::consts::TAU;
    for i in 1..r.len() {
        let prev = Vector3::from(r[i - 1]);
        let cur = Vector3::from(r[i]);
        let theta = cur.norm();
        if theta < 1e-12 {
            continue;
        }
        let axis = cur / theta;
        let mut best = cur;
        let mut best_d = (cur - prev).norm();
        for k in [-2.0, -1.0, 1.0, 2.0] {
            let cand = axis * (theta + k * TAU);
            let d = (cand - prev).norm();
            if d < best_d {
                best = cand;
                best_d = d;
            }
        }
        r[i] = [best.x, best.y, best.z];
    }
}

/// Task-space rows (`[x,y,z,rx,ry,rz]`) of a pose sequence, with continuous rotation vectors.
pub fn task_trajectory(
    poses: &[(Vector3<f64>, UnitQuaternion<f64>)],
    q_ref: &UnitQuaternion<f64>,
) -> Vec<[f64; 6]> {
    let mut rows: Vec<[f64; 6]> = poses
        .iter()
        .map(|(p, q)| task_from_pose(p, q, q_ref))
        .collect();
    let mut rv: Vec<[f64; 3]> = rows.iter().map(|r| [r[3], r[4], r[5]]).collect();
    unwrap_rotation_vectors(&mut rv);
    for (row, v) in rows.iter_mut().zip(rv) {
        row[3..6].copy_from_slice(&v);
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_unwrap() {
        let q_ref = UnitQuaternion::from_euler_angles(3.0, 0.2, -1.0);
        let y = [0.1, 0.2, 0.3, 0.4, -0.5, 0.6];
        let (p, q) = pose_from_task(&y, &q_ref);
        let back = task_from_pose(&p, &q, &q_ref);
        for i in 0..6 {
            assert!((back[i] - y[i]).abs() < 1e-12);
        }
        // A rotation about z crossing π: raw vectors jump sign, unwrapped stay continuous.
        let mut rv: Vec<[f64; 3]> = (0..50)
            .map(|k| {
                let a = 2.5 + k as f64 * 0.03;
                let q = UnitQuaternion::from_scaled_axis(Vector3::z() * a);
                let s = q.scaled_axis();
                [s.x, s.y, s.z]
            })
            .collect();
        let raw_jump = rv
            .windows(2)
            .map(|w| (w[1][2] - w[0][2]).abs())
            .fold(0.0, f64::max);
        assert!(raw_jump > 6.0);
        unwrap_rotation_vectors(&mut rv);
        for (k, v) in rv.iter().enumerate() {
            assert!((v[2] - (2.5 + k as f64 * 0.03)).abs() < 1e-9, "k={k} {v:?}");
        }
    }
}
