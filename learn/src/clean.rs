//! Cleaning one demonstration (recordings): bridging gaps, smoothing, cutting idle ends.
//!
//! Each step keeps the shape of the motion: a gap is bridged along the motion on either side
//! (not by a chord, which cuts corners), the smoother is a local quadratic fit (a Gaussian
//! average over frames pulls fast curves inwards and truncated kernels drag the ends), and idle
//! trimming keeps the slow start and end of the motion and the pose the hand rested in.

use glam::{DQuat, DVec3};

use crate::hand::Pose;

/// A run of frames without a pose that is too long to bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct LongGap {
    /// First frame without a pose.
    pub first: usize,
    /// Last frame without a pose.
    pub last: usize,
    /// The bridge's span: time between the observed frames on either side (seconds). For k
    /// missing frames at a steady rate this is k + 1 frame intervals (7 frames at 30 fps:
    /// 0.267 s).
    pub duration_s: f64,
}

impl LongGap {
    /// Number of frames without a pose.
    pub fn frames(&self) -> usize {
        self.last + 1 - self.first
    }
}

/// What [`fill_gaps`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Filled {
    /// First kept frame (leading frames without a pose are cut).
    pub first: usize,
    /// One past the last kept frame (trailing frames without a pose are cut).
    pub end: usize,
    /// Interior frames filled by interpolation.
    pub interpolated: usize,
}

/// Observed frames on each side of a gap whose motion its bridge continues.
const EDGE_FRAMES: usize = 4;

/// Cuts leading/trailing frames without a pose and bridges interior gaps whose span (the time
/// between the observed frames on either side) is at most `max_gap_s`: the position follows a
/// cubic Hermite curve that leaves and enters the gap with the velocity of the observed frames
/// around it (a straight-line fit to up to [`EDGE_FRAMES`] of them), the orientation a slerp.
/// `Ok(None)` when no frame has a pose; `Err` names the first gap that is too long.
pub fn fill_gaps(
    t: &[f64],
    poses: &mut [Option<Pose>],
    max_gap_s: f64,
) -> Result<Option<Filled>, LongGap> {
    let Some(first) = poses.iter().position(Option::is_some) else {
        return Ok(None);
    };
    let end = poses
        .iter()
        .rposition(Option::is_some)
        .map_or(first + 1, |l| l + 1);
    let mut interpolated = 0;
    let mut i = first;
    while i < end {
        if poses[i].is_some() {
            i += 1;
            continue;
        }
        let a = i - 1; // observed: the run starts after an observed frame
        let mut b = i;
        while poses[b].is_none() {
            b += 1; // terminates: frame end-1 is observed
        }
        let span = t[b] - t[a];
        if span > max_gap_s {
            return Err(LongGap {
                first: i,
                last: b - 1,
                duration_s: span,
            });
        }
        let (Some(pa), Some(pb)) = (poses[a], poses[b]) else {
            break;
        };
        let chord = if span > 0.0 {
            (pb.position - pa.position) / span
        } else {
            DVec3::ZERO
        };
        let va = edge_velocity(t, poses, a, -1).unwrap_or(chord);
        let vb = edge_velocity(t, poses, b, 1).unwrap_or(chord);
        for k in i..b {
            let s = if span > 0.0 {
                (t[k] - t[a]) / span
            } else {
                0.5
            };
            poses[k] = Some(Pose {
                position: hermite(pa.position, va * span, pb.position, vb * span, s),
                rotation: pa.rotation.slerp(pb.rotation, s).normalize(),
            });
            interpolated += 1;
        }
        i = b;
    }
    Ok(Some(Filled {
        first,
        end,
        interpolated,
    }))
}

/// The velocity at observed frame `at` from a straight-line fit to it and the contiguous observed
/// frames on side `dir` (−1 before, +1 after), at most [`EDGE_FRAMES`] in all; `None` when `at`
/// has no observed neighbour on that side.
fn edge_velocity(t: &[f64], poses: &[Option<Pose>], at: usize, dir: isize) -> Option<DVec3> {
    let mut frames = [(0.0, DVec3::ZERO); EDGE_FRAMES];
    let mut m = 0;
    let mut k = at as isize;
    while m < EDGE_FRAMES && k >= 0 && (k as usize) < poses.len() {
        let Some(p) = poses[k as usize] else { break };
        frames[m] = (t[k as usize], p.position);
        m += 1;
        k += dir;
    }
    if m < 2 {
        return None;
    }
    let frames = &frames[..m];
    let tm = frames.iter().map(|f| f.0).sum::<f64>() / m as f64;
    let pm = frames.iter().map(|f| f.1).sum::<DVec3>() / m as f64;
    let (mut num, mut den) = (DVec3::ZERO, 0.0);
    for (tk, pk) in frames {
        num += (*pk - pm) * (tk - tm);
        den += (tk - tm) * (tk - tm);
    }
    (den > 0.0).then(|| num / den)
}

/// Cubic Hermite curve from `p0` (tangent `m0`) to `p1` (tangent `m1`) at `s ∈ [0, 1]`.
fn hermite(p0: DVec3, m0: DVec3, p1: DVec3, m1: DVec3, s: f64) -> DVec3 {
    let (s2, s3) = (s * s, s * s * s);
    p0 * (2.0 * s3 - 3.0 * s2 + 1.0)
        + m0 * (s3 - 2.0 * s2 + s)
        + p1 * (-2.0 * s3 + 3.0 * s2)
        + m1 * (s3 - s2)
}

/// Smoothing over frames by a local quadratic fit with Gaussian weights (σ in frames, window
/// ±⌈3σ⌉ frames, one-sided at the ends). Noise is averaged out while any quadratic motion passes
/// unchanged: curves are not pulled inwards, and the first and last frames are not dragged
/// towards their neighbours (near an end the fit extrapolates the motion instead). Quaternions
/// are sign-aligned with the centre frame, combined with the same weights and renormalised.
/// σ ≤ 0 (or NaN) leaves the poses as they are.
pub fn smooth(poses: &mut [Pose], sigma_frames: f64) {
    if sigma_frames.is_nan() || sigma_frames <= 0.0 || poses.len() < 3 {
        return;
    }
    let half = (3.0 * sigma_frames).ceil() as isize;
    let src = poses.to_vec();
    let n = src.len() as isize;
    let mut w = Vec::with_capacity(2 * half as usize + 1);
    for (i, out) in poses.iter_mut().enumerate() {
        let i = i as isize;
        let (lo, hi) = ((-half).max(-i), half.min(n - 1 - i));
        local_quadratic_weights(sigma_frames, lo, hi, &mut w);
        let qc = src[i as usize].rotation;
        let (mut p, mut q) = (DVec3::ZERO, DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0));
        for (k, wk) in (lo..=hi).zip(&w) {
            let s = src[(i + k) as usize];
            p += s.position * *wk;
            let qs = if s.rotation.dot(qc) < 0.0 {
                -s.rotation
            } else {
                s.rotation
            };
            q += qs * *wk;
        }
        *out = Pose {
            position: p,
            rotation: if q.length() > 1e-6 { q.normalize() } else { qc },
        };
    }
}

/// The weights `w[k − lo]` (k = `lo..=hi`, lo ≤ 0 ≤ hi) that evaluate at offset 0 the
/// least-squares quadratic through the frames at offsets k, each weighted by
/// `exp(−k²/(2σ²))`; a linear (or constant) fit when the window has too few frames.
fn local_quadratic_weights(sigma: f64, lo: isize, hi: isize, out: &mut Vec<f64>) {
    out.clear();
    let g = |k: isize| (-0.5 * (k as f64 / sigma).powi(2)).exp();
    let terms = ((hi - lo) as usize).min(2) + 1;
    // Normal equations M v = e₀, M = Σ g_k x_k x_kᵀ with x_k = (1, k, k²)[..terms]; the estimate
    // at 0 is Σ g_k (v · x_k) y_k.
    let mut m = [[0.0f64; 3]; 3];
    for k in lo..=hi {
        let x = [1.0, k as f64, (k * k) as f64];
        let gk = g(k);
        for r in 0..terms {
            for c in 0..terms {
                m[r][c] += gk * x[r] * x[c];
            }
        }
    }
    let v = solve_for_first_unit(m, terms);
    for k in lo..=hi {
        let x = [1.0, k as f64, (k * k) as f64];
        out.push(g(k) * (0..terms).map(|r| v[r] * x[r]).sum::<f64>());
    }
}

/// Solves `m[..n][..n] v = (1, 0, 0)` (n ≤ 3) by Gaussian elimination with partial pivoting; a
/// singular system gives the weighted mean's solution (v = e₀ / m₀₀).
fn solve_for_first_unit(mut m: [[f64; 3]; 3], n: usize) -> [f64; 3] {
    let mut b = [1.0, 0.0, 0.0];
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&x, &y| m[x][col].abs().total_cmp(&m[y][col].abs()))
            .unwrap_or(col);
        if m[piv][col].abs() < 1e-12 {
            return [1.0 / m[0][0].max(f64::MIN_POSITIVE), 0.0, 0.0];
        }
        m.swap(col, piv);
        b.swap(col, piv);
        let pivot = m[col];
        for r in col + 1..n {
            let f = m[r][col] / pivot[col];
            for (x, p) in m[r][col..n].iter_mut().zip(&pivot[col..n]) {
                *x -= f * p;
            }
            b[r] -= f * b[col];
        }
    }
    let mut v = [0.0; 3];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|c| m[r][c] * v[c]).sum();
        v[r] = (b[r] - s) / m[r][r];
    }
    v
}

/// The range `[start, end)` of frames outside the idle segments at the start and end.
///
/// The speed of a frame is its displacement over ±`window_s` (near an end the window is shifted
/// inwards rather than cut, so the estimate is no noisier there). The motion is found where the
/// speed reaches `speed_threshold` m/s, well above a still hand's jitter; it began earlier, when
/// the speed started to rise, so the range reaches back (and forward) while the speed keeps
/// falling: the slow start and end of the motion stay in. A threshold ≤ 0, or a demonstration
/// that never moves that fast, keeps every frame.
pub fn active_range(t: &[f64], p: &[DVec3], speed_threshold: f64, window_s: f64) -> (usize, usize) {
    let n = p.len().min(t.len());
    if speed_threshold.is_nan() || speed_threshold <= 0.0 || n < 3 {
        return (0, n);
    }
    let speed = |i: usize| {
        let (mut a, mut b) = (i, i);
        while a > 0 && t[i] - t[a] < window_s {
            a -= 1;
        }
        while b + 1 < n && t[b] - t[i] < window_s {
            b += 1;
        }
        while b + 1 < n && t[b] - t[a] < 2.0 * window_s {
            b += 1;
        }
        while a > 0 && t[b] - t[a] < 2.0 * window_s {
            a -= 1;
        }
        let dt = t[b] - t[a];
        if dt > 0.0 {
            (p[b] - p[a]).length() / dt
        } else {
            0.0
        }
    };
    let Some(mut first) = (0..n).find(|&i| speed(i) >= speed_threshold) else {
        return (0, n);
    };
    let mut last = (first..n)
        .rev()
        .find(|&i| speed(i) >= speed_threshold)
        .unwrap_or(first);
    while first > 0 && speed(first - 1) < speed(first) {
        first -= 1;
    }
    while last + 1 < n && speed(last + 1) < speed(last) {
        last += 1;
    }
    (first, (last + 1).max(first + 2).min(n))
}

/// Idle frames averaged into the pose the hand rested in ([`keep_rest_poses`]).
pub const REST_FRAMES: usize = 3;

/// After idle trimming to `range`: the idle frame next to each cut end becomes the mean pose of
/// the (up to [`REST_FRAMES`]) idle frames there, and joins the range. The demonstration then
/// starts and ends where the hand rested, which the first and last moving frames are a few
/// millimetres short of. Ends that were not cut stay as they are. Returns the widened range.
pub fn keep_rest_poses(poses: &mut [Pose], range: (usize, usize)) -> (usize, usize) {
    let (mut a, mut b) = range;
    if a > 0 {
        poses[a - 1] = mean_pose(&poses[a.saturating_sub(REST_FRAMES)..a]);
        a -= 1;
    }
    if b < poses.len() {
        poses[b] = mean_pose(&poses[b..(b + REST_FRAMES).min(poses.len())]);
        b += 1;
    }
    (a, b)
}

/// The mean position and sign-aligned, renormalised mean orientation of `poses` (non-empty).
fn mean_pose(poses: &[Pose]) -> Pose {
    let m = poses.len().max(1) as f64;
    let q0 = poses.first().map_or(DQuat::IDENTITY, |p| p.rotation);
    let mut q = DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0);
    for p in poses {
        q += if p.rotation.dot(q0) < 0.0 {
            -p.rotation
        } else {
            p.rotation
        };
    }
    Pose {
        position: poses.iter().map(|p| p.position).sum::<DVec3>() / m,
        rotation: if q.length() > 1e-12 {
            q.normalize()
        } else {
            q0
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: DVec3) -> Pose {
        Pose {
            position: x,
            rotation: DQuat::IDENTITY,
        }
    }

    #[test]
    fn gaps_are_bridged_or_reported() {
        let t: Vec<f64> = (0..10).map(|i| i as f64 * 0.1).collect();
        let pose = |x: f64| Some(at(DVec3::new(x, 0.0, 0.0)));
        let mut p: Vec<Option<Pose>> = (0..10).map(|i| pose(i as f64)).collect();
        p[0] = None;
        p[4] = None;
        p[5] = None;
        p[9] = None;
        let f = fill_gaps(&t, &mut p, 0.35).unwrap().unwrap();
        assert_eq!((f.first, f.end, f.interpolated), (1, 9, 2));
        assert!((p[4].unwrap().position.x - 4.0).abs() < 1e-12);
        let mut q: Vec<Option<Pose>> = (0..10).map(|i| pose(i as f64)).collect();
        q[3..7].iter_mut().for_each(|x| *x = None);
        let e = fill_gaps(&t, &mut q, 0.35).unwrap_err();
        assert_eq!((e.first, e.last, e.frames()), (3, 6, 4));
        // 4 missing frames: the bridge spans 5 frame intervals, from frame 2 to frame 7.
        assert!((e.duration_s - 0.5).abs() < 1e-12, "{}", e.duration_s);
        let mut none: Vec<Option<Pose>> = vec![None; 4];
        assert_eq!(fill_gaps(&t[..4], &mut none, 1.0), Ok(None));
    }

    #[test]
    fn a_bridge_follows_a_curve_instead_of_its_chord() {
        // A circle of radius 2 cm at 1 rad per 0.1 s; 5 frames missing (a fifth of the circle).
        let t: Vec<f64> = (0..30).map(|i| i as f64 * 0.033).collect();
        let c = |s: f64| DVec3::new(0.02 * (10.0 * s).cos(), 0.02 * (10.0 * s).sin(), 0.0);
        let mut p: Vec<Option<Pose>> = t.iter().map(|&s| Some(at(c(s)))).collect();
        p[12..17].iter_mut().for_each(|x| *x = None);
        fill_gaps(&t, &mut p, 0.25).unwrap().unwrap();
        let worst = (12..17)
            .map(|k| (p[k].unwrap().position - c(t[k])).length())
            .fold(0.0, f64::max);
        // The chord between frames 11 and 17 misses the arc by up to 2.1 mm.
        let sagitta = 0.02 * (1.0 - (10.0 * 0.099f64).cos());
        assert!(sagitta > 0.002, "{sagitta}");
        assert!(worst < 0.2 * sagitta, "{worst} vs chord {sagitta}");
    }

    #[test]
    fn smoothing_keeps_quadratics_and_the_ends() {
        // Any quadratic motion passes unchanged, the first and last frames included.
        let f = |k: f64| DVec3::new(0.01 * k, -0.002 * k * k, 0.3 + 0.0005 * k * k);
        let mut p: Vec<Pose> = (0..25).map(|k| at(f(k as f64))).collect();
        smooth(&mut p, 1.5);
        for (k, q) in p.iter().enumerate() {
            assert!(
                (q.position - f(k as f64)).length() < 1e-12,
                "frame {k}: {}",
                (q.position - f(k as f64)).length()
            );
        }
        // Noise is averaged out: alternating ±1 mm falls to well under half.
        let mut z: Vec<Pose> = (0..40)
            .map(|k| at(DVec3::new(0.0, 0.0, if k % 2 == 0 { 1e-3 } else { -1e-3 })))
            .collect();
        smooth(&mut z, 1.5);
        assert!(z[5..35].iter().all(|q| q.position.z.abs() < 0.3e-3));
    }

    #[test]
    fn idle_segments_are_trimmed_and_the_rest_kept() {
        let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
        let x = |s: f64| {
            if s < 0.3 {
                0.0
            } else if s < 0.7 {
                (s - 0.3) * 0.5
            } else {
                0.2
            }
        };
        let p: Vec<DVec3> = t.iter().map(|&s| DVec3::new(x(s), 0.0, 0.0)).collect();
        // Moving from frame 30 to 70; the speed (over ±2 frames) rises from frame 28 on and is
        // back to zero from frame 73.
        let (a, b) = active_range(&t, &p, 0.1, 0.02);
        assert!((27..=30).contains(&a), "{a}");
        assert!((71..=74).contains(&b), "{b}");
        let mut poses: Vec<Pose> = p.iter().map(|q| at(*q)).collect();
        let (a2, b2) = keep_rest_poses(&mut poses, (a, b));
        assert_eq!((a2, b2), (a - 1, b + 1));
        assert_eq!(poses[a2].position.x, 0.0);
        assert!((poses[b2 - 1].position.x - 0.2).abs() < 1e-12);
        // Nothing cut, nothing added.
        assert_eq!(keep_rest_poses(&mut poses, (0, 100)), (0, 100));
    }

    #[test]
    fn a_slow_start_is_kept() {
        // Minimum-jerk reach over 1 s after 0.4 s at rest: the threshold is crossed late, the
        // range reaches back to where the speed began to rise.
        let t: Vec<f64> = (0..60).map(|i| i as f64 / 30.0).collect();
        let x = |s: f64| 0.15 * mimic_promp::timing::min_jerk(((s - 0.4) / 1.0).clamp(0.0, 1.0)).0;
        let p: Vec<DVec3> = t.iter().map(|&s| DVec3::new(x(s), 0.0, 0.0)).collect();
        let (a, b) = active_range(&t, &p, 0.025, 0.15);
        let lost = x(t[a]) + (0.15 - x(t[b - 1]));
        assert!(lost < 0.001, "{lost} m of the reach cut ({a}, {b})");
    }
}
