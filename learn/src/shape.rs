//! Shape of a path independent of its timing: arc-length resampling and the comparison of a
//! learned mean path with the demonstrated ones.
//!
//! Time normalisation and alignment decide *when* a demonstration passes a point; averaging
//! demonstrations that are out of phase shrinks and blurs the mean. A metric that pushes the
//! ground truth through the same time normalisation cannot see that. These functions look only at
//! the geometry: each path is resampled to points equally spaced along its length and centred on
//! its centroid, so neither speed nor position enters.
//!
//! - **template**: the point-wise average of the demonstrations' resampled, centred paths;
//! - **path-length ratio**: length(mean) / average length(demonstration);
//! - **shape RMS**: RMS distance between the mean's resampled, centred path and the template.

use serde::{Deserialize, Serialize};

/// Points per path of the comparison (the resolution of [`compare_shapes`]).
pub const SHAPE_POINTS: usize = 200;

/// Length of a polyline (sum of segment lengths).
pub fn path_length(path: &[[f64; 2]]) -> f64 {
    path.windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum()
}

/// `n` points equally spaced along the polyline's arc length, from its first point to its last
/// (linear interpolation within segments). A path of zero length gives `n` copies of its first
/// point; an empty path gives an empty result.
pub fn resample_by_arc_length(path: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let Some(&first) = path.first() else {
        return Vec::new();
    };
    let mut cum = Vec::with_capacity(path.len());
    cum.push(0.0);
    for w in path.windows(2) {
        let last = *cum.last().unwrap_or(&0.0);
        cum.push(last + (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
    }
    let total = *cum.last().unwrap_or(&0.0);
    if total <= 0.0 || n < 2 {
        return vec![first; n];
    }
    let mut out = Vec::with_capacity(n);
    let mut j = 0;
    for i in 0..n {
        let s = total * i as f64 / (n - 1) as f64;
        while j + 2 < cum.len() && cum[j + 1] < s {
            j += 1;
        }
        let span = cum[j + 1] - cum[j];
        let u = if span > 0.0 {
            ((s - cum[j]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (a, b) = (path[j], path[j + 1]);
        out.push([a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]);
    }
    out
}

/// The path moved so its points' centroid is at the origin.
pub fn centred(path: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let n = path.len().max(1) as f64;
    let cx = path.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = path.iter().map(|p| p[1]).sum::<f64>() / n;
    path.iter().map(|p| [p[0] - cx, p[1] - cy]).collect()
}

/// How well a mean path keeps the demonstrated size and shape (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShapeMetrics {
    /// length(mean) / average length of the demonstrations (1 = same size).
    pub path_length_ratio: f64,
    /// RMS distance of the centred, arc-length resampled mean to the template, m.
    pub shape_rms_m: f64,
    /// Length of the mean path, m.
    pub mean_length_m: f64,
    /// Average length of the demonstrated paths, m.
    pub demo_length_m: f64,
}

/// Compares `mean` with the demonstrated paths `demos` (each densely sampled, same units).
/// `None` when there is no demonstration or a path is empty.
pub fn compare_shapes(demos: &[Vec<[f64; 2]>], mean: &[[f64; 2]]) -> Option<ShapeMetrics> {
    if demos.is_empty() || mean.is_empty() || demos.iter().any(Vec::is_empty) {
        return None;
    }
    let n = SHAPE_POINTS;
    let mut template = vec![[0.0; 2]; n];
    for d in demos {
        for (t, p) in template
            .iter_mut()
            .zip(centred(&resample_by_arc_length(d, n)))
        {
            t[0] += p[0] / demos.len() as f64;
            t[1] += p[1] / demos.len() as f64;
        }
    }
    let m = centred(&resample_by_arc_length(mean, n));
    let sum_sq: f64 = m
        .iter()
        .zip(&template)
        .map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2))
        .sum();
    let demo_length_m = demos.iter().map(|d| path_length(d)).sum::<f64>() / demos.len() as f64;
    let mean_length_m = path_length(mean);
    Some(ShapeMetrics {
        path_length_ratio: mean_length_m / demo_length_m,
        shape_rms_m: (sum_sq / n as f64).sqrt(),
        mean_length_m,
        demo_length_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(r: f64, cx: f64, phase: f64, n: usize, warp: impl Fn(f64) -> f64) -> Vec<[f64; 2]> {
        (0..n)
            .map(|i| {
                let a = phase + 2.0 * std::f64::consts::PI * warp(i as f64 / (n - 1) as f64);
                [cx + r * a.cos(), r * a.sin()]
            })
            .collect()
    }

    #[test]
    fn resampling_is_uniform_in_arc_length() {
        let l = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]];
        let r = resample_by_arc_length(&l, 5);
        assert_eq!(r.len(), 5);
        for (p, want) in r
            .iter()
            .zip([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 2.0], [1.0, 3.0]])
        {
            assert!(
                (p[0] - want[0]).abs() < 1e-12 && (p[1] - want[1]).abs() < 1e-12,
                "{p:?}"
            );
        }
        assert!((path_length(&l) - 4.0).abs() < 1e-12);
        assert_eq!(
            resample_by_arc_length(&[[2.0, 3.0]; 4], 3),
            vec![[2.0, 3.0]; 3]
        );
    }

    #[test]
    fn timing_and_position_do_not_matter_but_size_and_shape_do() {
        // Demonstrations of one circle at different speeds and places: the same shape.
        let demos: Vec<Vec<[f64; 2]>> = (0..4)
            .map(|k| {
                circle(0.03, 0.01 * k as f64, 0.0, 400, |s| {
                    s.powf(1.0 + 0.3 * k as f64)
                })
            })
            .collect();
        let same = circle(0.03, 0.5, 0.0, 1000, |s| s);
        let m = compare_shapes(&demos, &same).unwrap();
        assert!((m.path_length_ratio - 1.0).abs() < 1e-3, "{m:?}");
        assert!(m.shape_rms_m < 1e-4, "{m:?}");
        // A mean shrunk to 80 % keeps its shape but not its size.
        let small = circle(0.024, 0.0, 0.0, 1000, |s| s);
        let m = compare_shapes(&demos, &small).unwrap();
        assert!((m.path_length_ratio - 0.8).abs() < 1e-3, "{m:?}");
        // The RMS of a radius error of 6 mm is 6 mm.
        assert!((m.shape_rms_m - 0.006).abs() < 1e-4, "{m:?}");
        // An ellipse of the same length is a different shape.
        let ellipse: Vec<[f64; 2]> = circle(0.03, 0.0, 0.0, 1000, |s| s)
            .into_iter()
            .map(|p| [p[0] * 1.3, p[1] * 0.7])
            .collect();
        let m = compare_shapes(&demos, &ellipse).unwrap();
        assert!(m.shape_rms_m > 0.005, "{m:?}");
        assert!(compare_shapes(&[], &ellipse).is_none());
    }
}
