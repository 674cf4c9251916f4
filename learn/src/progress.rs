//! Alignment by progress along the path: the demonstrations of a skill are put in
//! correspondence by *where* they are along their path, not by when, so that averaging them
//! keeps the shape (METHOD.md §4, temporal alignment).
//!
//! Time normalisation pairs the samples of two demonstrations that are at the same fraction of
//! their duration; when one of them is slow at the start and the other late in the middle they
//! are at different places of the drawing then, and their mean cuts every corner. Here:
//!
//! 1. **Progress.** Each demonstration is parametrised by the fraction of its path length
//!    covered (0 at its first sample, 1 at its last). Across a bridged gap the path is the
//!    bridge's guess, so the gap advances at the speed observed on either side instead.
//! 2. **Registration.** Noise lengthens a path most where it is slow, so equal progress is only
//!    roughly the same place. Each demonstration's progress is warped by a monotone piecewise-
//!    linear map ([`REGISTRATION_SEGMENTS`] pieces) so that its path, centred and scaled to unit
//!    RMS radius (demonstrations differ in position and size), comes closest to the mean of all
//!    of them; [`REGISTRATION_ROUNDS`] rounds of refining the mean and the warps. A few smooth
//!    pieces follow slow drifts of the parametrisation but cannot collapse a demonstration onto
//!    the mean the way point-to-point matching (DTW) does.
//! 3. **Timing.** The phase advances along the mean path with a density that grows with the
//!    path's curvature κ, `ds · (κ + κ₀)^p` ([`CURVATURE_EXPONENT`], [`CURVATURE_FLOOR_PER_M`]):
//!    the motion slows down in turns and runs evenly along straight stretches. The demonstrations'
//!    own speed profiles differ from each other and are not kept; this one keeps the centripetal
//!    acceleration low in tight turns (the executor follows the mean over the phase at the
//!    skill's duration) and gives the basis functions, evenly spaced in phase, more of the path
//!    where the shape has detail.
//! 4. **Resampling.** Every demonstration (all dimensions, so orientation stays with position)
//!    is sampled at the frames its warped progress assigns to the phase grid.
//! 5. **Bridged gaps.** Samples that come from a bridged gap are replaced by the other
//!    demonstrations' mean there, offset to join the demonstration's own samples on either side:
//!    a bridge cannot know a corner the hand turned while out of sight, the others saw it.
//!
//! A demonstration without path length (the tool only turns) keeps its time normalisation.

use glam::DVec3;
use nalgebra::DMatrix;

use crate::align::golden_min;

/// Pieces of each demonstration's monotone progress warp.
pub const REGISTRATION_SEGMENTS: usize = 4;
/// Rounds of refining the mean path and the warps.
pub const REGISTRATION_ROUNDS: usize = 3;
/// Coordinate-descent sweeps over a warp's inner knots per round.
const REGISTRATION_SWEEPS: usize = 3;
/// Exponent p of the curvature in the phase density `ds · (κ + κ₀)^p`.
pub const CURVATURE_EXPONENT: f64 = 0.7;
/// κ₀ of the phase density (1/m): curvature below it (radius above 5 cm) counts as straight.
pub const CURVATURE_FLOOR_PER_M: f64 = 20.0;
/// Samples on either side of the chords whose turn gives the mean path's curvature.
const CURVATURE_CHORD: usize = 3;
/// Observed steps on either side of a gap whose speed the gap's progress continues.
const GAP_SPEED_STEPS: usize = 3;

/// One cleaned demonstration as the alignment sees it.
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    /// Time stamps (s), increasing.
    pub t: &'a [f64],
    /// Samples, T×d; columns 0–2 are the position.
    pub rows: &'a DMatrix<f64>,
    /// Per sample: bridged over a gap rather than observed.
    pub bridged: &'a [bool],
}

impl Track<'_> {
    fn position(&self, k: usize) -> DVec3 {
        DVec3::new(self.rows[(k, 0)], self.rows[(k, 1)], self.rows[(k, 2)])
    }

    /// The rotation vector of sample `k` (zero without orientation columns).
    fn rotation(&self, k: usize) -> DVec3 {
        if self.rows.ncols() < 6 {
            return DVec3::ZERO;
        }
        DVec3::new(self.rows[(k, 3)], self.rows[(k, 4)], self.rows[(k, 5)])
    }

    /// Length of the step from sample `k` to `k + 1`: the distance moved, with the tool's turn
    /// counted as [`TURN_LENGTH_M`] per radian (so turning in place takes time too).
    fn step(&self, k: usize) -> f64 {
        step_length(
            self.position(k + 1) - self.position(k),
            self.rotation(k + 1) - self.rotation(k),
        )
    }
}

/// Path length a turn of the tool by one radian counts as (m): the tool's tip, 2 cm out, moves
/// that far, so a motion that turns the tool in place still takes phase (and time), instead of
/// being squeezed into an instant the arm could not follow.
pub const TURN_LENGTH_M: f64 = 0.02;

fn step_length(dp: DVec3, dr: DVec3) -> f64 {
    (dp.length_squared() + (TURN_LENGTH_M * TURN_LENGTH_M) * dr.length_squared()).sqrt()
}

/// The fraction of the path covered at each sample of `track` (0 at the first, 1 at the last,
/// non-decreasing). A run of bridged samples advances at the mean speed of the observed steps on
/// either side (a bridge through a turn the hand made unseen is shorter than the path it stands
/// for). `None` when the path has no length.
pub fn progress(track: &Track) -> Option<Vec<f64>> {
    let n = track.rows.nrows().min(track.t.len());
    if n < 2 || track.rows.ncols() < 3 {
        return None;
    }
    let bridged = |k: usize| track.bridged.get(k).copied().unwrap_or(false);
    let step = |k: usize| track.step(k);
    // Mean speed of up to GAP_SPEED_STEPS observed steps from sample `from` in direction `dir`.
    let speed_from = |from: usize, dir: isize| -> Option<f64> {
        let (mut len, mut dt, mut k) = (0.0, 0.0, from as isize);
        for _ in 0..GAP_SPEED_STEPS {
            let next = k + dir;
            if next < 0 || next as usize >= n || bridged(next as usize) {
                break;
            }
            let (a, b) = (k.min(next) as usize, k.max(next) as usize);
            len += step(a);
            dt += track.t[b] - track.t[a];
            k = next;
        }
        (dt > 0.0).then(|| len / dt)
    };
    let mut s = vec![0.0; n];
    let mut k = 1;
    while k < n {
        if !bridged(k) {
            s[k] = s[k - 1] + step(k - 1);
            k += 1;
            continue;
        }
        let a = k - 1;
        let mut b = k;
        while b < n && bridged(b) {
            b += 1;
        }
        if b == n {
            // A bridged end (not produced by gap filling, which cuts them): keep its length.
            for j in k..n {
                s[j] = s[j - 1] + step(j - 1);
            }
            break;
        }
        let span = track.t[b] - track.t[a];
        let bridge: f64 = (a..b).map(step).sum();
        let length = match (speed_from(a, -1), speed_from(b, 1)) {
            (Some(x), Some(y)) => 0.5 * (x + y) * span,
            (Some(x), None) | (None, Some(x)) => x * span,
            (None, None) => bridge,
        };
        for j in k..=b {
            let f = if span > 0.0 {
                (track.t[j] - track.t[a]) / span
            } else {
                1.0
            };
            s[j] = s[a] + length * f;
        }
        k = b + 1;
    }
    let total = s[n - 1];
    if !(total.is_finite() && total > 0.0) {
        return None;
    }
    s.iter_mut().for_each(|v| *v /= total);
    Some(s)
}

/// Linear interpolation of the samples `(xs[k], ys[k])` at `x`, with `xs` non-decreasing;
/// clamped to the first and last sample outside their range.
pub fn interp(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let n = xs.len().min(ys.len());
    if n == 0 {
        return 0.0;
    }
    if x <= xs[0] {
        return ys[0];
    }
    if x >= xs[n - 1] {
        return ys[n - 1];
    }
    let j = xs[..n].partition_point(|&v| v <= x).clamp(1, n - 1) - 1;
    let span = xs[j + 1] - xs[j];
    let u = if span > 0.0 { (x - xs[j]) / span } else { 0.0 };
    ys[j] + u * (ys[j + 1] - ys[j])
}

/// A demonstration with a path: where it is at a given progress.
struct Path<'a> {
    track: Track<'a>,
    progress: Vec<f64>,
    index: Vec<f64>,
}

impl Path<'_> {
    /// Fractional sample index at progress `sigma`.
    fn index_at(&self, sigma: f64) -> f64 {
        interp(&self.progress, &self.index, sigma)
    }

    /// Whether the samples around progress `sigma` were observed (not bridged).
    fn observed_at(&self, sigma: f64) -> bool {
        let u = self.index_at(sigma);
        let b = |k: usize| self.track.bridged.get(k).copied().unwrap_or(false);
        !(b(u.floor() as usize) || b(u.ceil() as usize))
    }

    /// Position at progress `sigma` (linear between samples).
    fn position_at(&self, sigma: f64) -> DVec3 {
        self.at(sigma, |t, k| t.position(k))
    }

    /// Rotation vector at progress `sigma` (linear between samples).
    fn rotation_at(&self, sigma: f64) -> DVec3 {
        self.at(sigma, |t, k| t.rotation(k))
    }

    fn at(&self, sigma: f64, of: impl Fn(&Track, usize) -> DVec3) -> DVec3 {
        let u = self.index_at(sigma);
        let last = self.index.len() - 1;
        let a = (u.floor() as usize).min(last.saturating_sub(1));
        let b = (a + 1).min(last);
        of(&self.track, a).lerp(of(&self.track, b), u - a as f64)
    }
}

/// A monotone piecewise-linear map of [0, 1] onto itself with knots at `i / REGISTRATION_SEGMENTS`.
#[derive(Debug, Clone, Copy)]
struct Warp([f64; REGISTRATION_SEGMENTS + 1]);

impl Warp {
    const KNOTS: [f64; REGISTRATION_SEGMENTS + 1] = {
        let mut k = [0.0; REGISTRATION_SEGMENTS + 1];
        let mut i = 0;
        while i <= REGISTRATION_SEGMENTS {
            k[i] = i as f64 / REGISTRATION_SEGMENTS as f64;
            i += 1;
        }
        k
    };
    const IDENTITY: Warp = Warp(Self::KNOTS);

    fn at(&self, u: f64) -> f64 {
        interp(&Self::KNOTS, &self.0, u)
    }
}

/// Centroid and RMS radius of `points` (radius at least 1e-12).
fn centre_and_radius(points: &[DVec3]) -> (DVec3, f64) {
    let m = points.len().max(1) as f64;
    let c = points.iter().copied().sum::<DVec3>() / m;
    let r = (points
        .iter()
        .map(|p| (*p - c).length_squared())
        .sum::<f64>()
        / m)
        .sqrt();
    (c, r.max(1e-12))
}

/// The centre c and scale r with `(s_j − c)/r` closest to `template_j` over the observed j
/// (least squares); `None` when fewer than 3 are observed or the template has no extent.
fn fit_to_template(s: &[DVec3], observed: &[bool], template: &[DVec3]) -> Option<(DVec3, f64)> {
    let idx: Vec<usize> = (0..s.len()).filter(|&j| observed[j]).collect();
    if idx.len() < 3 {
        return None;
    }
    let m = idx.len() as f64;
    let sm = idx.iter().map(|&j| s[j]).sum::<DVec3>() / m;
    let tm = idx.iter().map(|&j| template[j]).sum::<DVec3>() / m;
    let (mut num, mut den) = (0.0, 0.0);
    for &j in &idx {
        num += (s[j] - sm).dot(template[j] - tm);
        den += (template[j] - tm).length_squared();
    }
    let r = num / den;
    (den > 1e-12 && r > 1e-12).then(|| (sm - tm * r, r))
}

/// Registers every path against the mean of all (see the module docs) and returns the warps.
fn register(paths: &[&Path], u: &[f64]) -> Vec<Warp> {
    let mut warps = vec![Warp::IDENTITY; paths.len()];
    let mut template: Option<Vec<DVec3>> = None;
    for _ in 0..REGISTRATION_ROUNDS {
        let samples: Vec<Vec<DVec3>> = paths
            .iter()
            .zip(&warps)
            .map(|(p, w)| u.iter().map(|&x| p.position_at(w.at(x))).collect())
            .collect();
        let seen: Vec<Vec<bool>> = paths
            .iter()
            .zip(&warps)
            .map(|(p, w)| u.iter().map(|&x| p.observed_at(w.at(x))).collect())
            .collect();
        let frames: Vec<(DVec3, f64)> = match &template {
            None => samples.iter().map(|s| centre_and_radius(s)).collect(),
            Some(tm) => samples
                .iter()
                .zip(&seen)
                .map(|(s, o)| fit_to_template(s, o, tm).unwrap_or_else(|| centre_and_radius(s)))
                .collect(),
        };
        let mut mean = vec![DVec3::ZERO; u.len()];
        let mut count = vec![0usize; u.len()];
        for ((s, (c, r)), o) in samples.iter().zip(&frames).zip(&seen) {
            for j in 0..u.len() {
                if o[j] {
                    mean[j] += (s[j] - *c) / *r;
                    count[j] += 1;
                }
            }
        }
        for (m, c) in mean.iter_mut().zip(&count) {
            *m /= (*c).max(1) as f64;
        }
        template = Some(mean.clone());
        for (((path, warp), (c, r)), o) in
            paths.iter().zip(warps.iter_mut()).zip(&frames).zip(&seen)
        {
            // The cost of a warp is the sum of these terms over the observed grid points, in
            // grid order.
            let observed: Vec<usize> = (0..u.len()).filter(|&j| o[j]).collect();
            let term = |w: &Warp, j: usize| -> f64 {
                ((path.position_at(w.at(u[j])) - *c) / *r - mean[j]).length_squared()
            };
            for _ in 0..REGISTRATION_SWEEPS {
                for k in 1..REGISTRATION_SEGMENTS {
                    let (lo, hi) = (warp.0[k - 1], warp.0[k + 1]);
                    // Knot k moves only the terms of the two segments beside it: the others are
                    // taken once, and every cost is still the same sum in the same order.
                    let mut terms: Vec<f64> = observed.iter().map(|&j| term(warp, j)).collect();
                    let (a, b) = (Warp::KNOTS[k - 1], Warp::KNOTS[k + 1]);
                    let moved: Vec<(usize, usize)> = observed
                        .iter()
                        .enumerate()
                        .filter(|(_, &j)| (a..=b).contains(&u[j]))
                        .map(|(t, &j)| (t, j))
                        .collect();
                    let mut f = |v: f64| -> f64 {
                        let mut w = *warp;
                        w.0[k] = v;
                        for &(t, j) in &moved {
                            terms[t] = term(&w, j);
                        }
                        terms.iter().sum()
                    };
                    warp.0[k] = golden_min(&mut f, lo, hi, 1e-6);
                }
            }
        }
    }
    warps
}

/// The mean path's parameter at each phase of the grid `n` points long: the phase density along
/// the path is `ds · (κ + κ₀)^p` (see the module docs), ds counting the tool's turn `turn` as
/// [`TURN_LENGTH_M`] per radian. `mean` and `turn` are sampled at parameters `u`.
fn phase_to_path(mean: &[DVec3], turn: &[DVec3], u: &[f64], n: usize) -> Vec<f64> {
    let m = mean.len();
    let grid = |j: usize| j as f64 / (n - 1).max(1) as f64;
    if m < 3 {
        return (0..n).map(grid).collect();
    }
    // Curvature from the turn between chords of ±CURVATURE_CHORD samples: the turn between
    // neighbouring samples is dominated by the mean's residual noise, which only ever adds to
    // the angle and would slow the motion where nothing turns.
    let h = CURVATURE_CHORD.min((m - 1) / 2).max(1);
    let kappa: Vec<f64> = (0..m)
        .map(|j| {
            let j = j.clamp(h, m - 1 - h);
            let (a, b) = (mean[j] - mean[j - h], mean[j + h] - mean[j]);
            let (la, lb) = (a.length(), b.length());
            if la > 1e-12 && lb > 1e-12 {
                (a.dot(b) / (la * lb)).clamp(-1.0, 1.0).acos() / (0.5 * (la + lb))
            } else {
                0.0
            }
        })
        .collect();
    let mut cum = vec![0.0; m];
    for j in 1..m {
        let ds = step_length(mean[j] - mean[j - 1], turn[j] - turn[j - 1]);
        let k = 0.5 * (kappa[j] + kappa[j - 1]);
        cum[j] = cum[j - 1] + ds * (k + CURVATURE_FLOOR_PER_M).powf(CURVATURE_EXPONENT);
    }
    let total = cum[m - 1];
    if !(total.is_finite() && total > 0.0) {
        return (0..n).map(grid).collect();
    }
    cum.iter_mut().for_each(|c| *c /= total);
    (0..n).map(|j| interp(&cum, u, grid(j))).collect()
}

/// Rows of `track` at fractional sample index `at` (linear between samples) into row `j` of `out`.
fn sample_rows(track: &Track, at: f64, out: &mut DMatrix<f64>, j: usize) {
    let rows = track.rows.nrows();
    let at = at.clamp(0.0, (rows - 1) as f64);
    let a = (at.floor() as usize).min(rows.saturating_sub(2));
    let b = (a + 1).min(rows - 1);
    let f = at - a as f64;
    for k in 0..out.ncols().min(track.rows.ncols()) {
        out[(j, k)] = track.rows[(a, k)] + f * (track.rows[(b, k)] - track.rows[(a, k)]);
    }
}

/// Demonstrations on the common phase grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Aligned {
    /// Per demonstration, row j = its state at phase `j / (n − 1)`.
    pub rows: Vec<DMatrix<f64>>,
    /// Per demonstration, the (fractional) sample index each grid row was taken at.
    pub at: Vec<Vec<f64>>,
}

/// Aligns `tracks` by progress along their paths onto a common grid of `n` samples (see the
/// module docs).
pub fn align_by_progress(tracks: &[Track], n: usize) -> Aligned {
    let n = n.max(2);
    let paths: Vec<Option<Path>> = tracks
        .iter()
        .map(|t| {
            progress(t).map(|progress| Path {
                track: *t,
                index: (0..progress.len()).map(|k| k as f64).collect(),
                progress,
            })
        })
        .collect();
    let moving: Vec<&Path> = paths.iter().flatten().collect();
    let mut at: Vec<Option<Vec<f64>>> = vec![None; tracks.len()];
    if !moving.is_empty() {
        let u: Vec<f64> = (0..n).map(|j| j as f64 / (n - 1) as f64).collect();
        let warps = register(&moving, &u);
        let mean: Vec<DVec3> = u
            .iter()
            .map(|&x| {
                moving
                    .iter()
                    .zip(&warps)
                    .map(|(p, w)| p.position_at(w.at(x)))
                    .sum::<DVec3>()
                    / moving.len() as f64
            })
            .collect();
        let turn: Vec<DVec3> = u
            .iter()
            .map(|&x| {
                moving
                    .iter()
                    .zip(&warps)
                    .map(|(p, w)| p.rotation_at(w.at(x)))
                    .sum::<DVec3>()
                    / moving.len() as f64
            })
            .collect();
        let along = phase_to_path(&mean, &turn, &u, n);
        let mut next = warps.iter();
        for (slot, path) in at.iter_mut().zip(&paths) {
            if let (Some(p), Some(w)) = (path, path.as_ref().and_then(|_| next.next())) {
                *slot = Some(along.iter().map(|&x| p.index_at(w.at(x))).collect());
            }
        }
    }
    // A demonstration without a path keeps its time normalisation.
    let at: Vec<Vec<f64>> = tracks
        .iter()
        .zip(at)
        .map(|(track, at)| {
            at.unwrap_or_else(|| {
                let last = track.rows.nrows().min(track.t.len()) - 1;
                let (t0, t1) = (track.t[0], track.t[last]);
                let index: Vec<f64> = (0..=last).map(|k| k as f64).collect();
                (0..n)
                    .map(|j| {
                        let time = t0 + (t1 - t0) * j as f64 / (n - 1) as f64;
                        interp(&track.t[..=last], &index, time)
                    })
                    .collect()
            })
        })
        .collect();
    let mut out: Vec<DMatrix<f64>> = tracks
        .iter()
        .zip(&at)
        .map(|(track, at)| {
            let mut m = DMatrix::zeros(n, track.rows.ncols());
            for (j, &x) in at.iter().enumerate() {
                sample_rows(track, x, &mut m, j);
            }
            m
        })
        .collect();
    let observed: Vec<Vec<bool>> = tracks
        .iter()
        .zip(&at)
        .map(|(track, at)| {
            at.iter()
                .map(|&x| {
                    let b = |k: usize| track.bridged.get(k).copied().unwrap_or(false);
                    !(b(x.floor() as usize) || b(x.ceil() as usize))
                })
                .collect()
        })
        .collect();
    fill_bridged_from_others(&mut out, &observed);
    Aligned { rows: out, at }
}

/// Replaces each run of unobserved grid samples of a demonstration by the mean of the other
/// demonstrations observed there, plus an offset that goes linearly from the demonstration's
/// own offset to that mean just before the run to the one just after it.
fn fill_bridged_from_others(out: &mut [DMatrix<f64>], observed: &[Vec<bool>]) {
    let src: Vec<DMatrix<f64>> = out.to_vec();
    let n = src.first().map_or(0, |m| m.nrows());
    for i in 0..src.len() {
        let d = src[i].ncols();
        let mean_of_others = |j: usize| -> Option<Vec<f64>> {
            let others: Vec<usize> = (0..src.len())
                .filter(|&k| k != i && observed[k][j] && src[k].ncols() == d)
                .collect();
            (!others.is_empty()).then(|| {
                (0..d)
                    .map(|c| {
                        others.iter().map(|&k| src[k][(j, c)]).sum::<f64>() / others.len() as f64
                    })
                    .collect()
            })
        };
        let offset = |j: usize| -> Option<Vec<f64>> {
            let m = mean_of_others(j)?;
            Some((0..d).map(|c| src[i][(j, c)] - m[c]).collect())
        };
        let mut j = 0;
        while j < n {
            if observed[i][j] {
                j += 1;
                continue;
            }
            let start = j;
            while j < n && !observed[i][j] {
                j += 1;
            }
            let before = start.checked_sub(1).and_then(offset);
            let after = if j < n { offset(j) } else { None };
            let (from, to) = match (before, after) {
                (Some(a), Some(b)) => (a, b),
                (Some(a), None) => (a.clone(), a),
                (None, Some(b)) => (b.clone(), b),
                (None, None) => continue,
            };
            for q in start..j {
                let Some(m) = mean_of_others(q) else { continue };
                let s = (q + 1 - start) as f64 / (j - start + 1) as f64;
                for c in 0..d {
                    out[i][(q, c)] = m[c] + from[c] + s * (to[c] - from[c]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::align::normalise_time;

    fn track_rows(points: &[DVec3]) -> DMatrix<f64> {
        DMatrix::from_fn(points.len(), 3, |r, c| points[r][c])
    }

    #[test]
    fn progress_is_the_covered_fraction_and_bridges_keep_the_speed() {
        let t: Vec<f64> = (0..11).map(|k| k as f64 * 0.1).collect();
        // A straight line at 1 m/s for 0.2 s, then at 3 m/s.
        let x = |s: f64| if s <= 0.2 { s } else { 0.2 + 3.0 * (s - 0.2) };
        let rows = track_rows(
            &t.iter()
                .map(|&s| DVec3::new(x(s), 0.0, 0.0))
                .collect::<Vec<_>>(),
        );
        let bridged = vec![false; 11];
        let p = progress(&Track {
            t: &t,
            rows: &rows,
            bridged: &bridged,
        })
        .unwrap();
        // 0.2 m of 2.6 m after 0.2 s.
        assert!((p[2] - 0.2 / 2.6).abs() < 1e-12 && p[10] == 1.0, "{p:?}");
        // The same samples with a bridge that went straight back to the start and out again
        // over frames 6–8: its length is replaced by the speed around it.
        let mut rows = rows;
        for k in 6..9 {
            rows[(k, 0)] = 0.0;
        }
        let mut bridged = vec![false; 11];
        bridged[6..9].iter_mut().for_each(|b| *b = true);
        let q = progress(&Track {
            t: &t,
            rows: &rows,
            bridged: &bridged,
        })
        .unwrap();
        assert!((q[9] - p[9]).abs() < 1e-12, "{q:?} vs {p:?}");
        let still = track_rows(&[DVec3::ONE; 4]);
        assert!(progress(&Track {
            t: &t[..4],
            rows: &still,
            bridged: &[false; 4]
        })
        .is_none());
    }

    #[test]
    fn two_timings_of_one_path_align_onto_each_other() {
        // One planar curve traversed with two different speed profiles.
        let curve = |s: f64| {
            let a = std::f64::consts::TAU * s;
            DVec3::new(0.03 * a.sin(), 0.02 * (2.0 * a).sin() + 0.01 * s, 0.0)
        };
        let t: Vec<f64> = (0..80).map(|k| k as f64 / 30.0).collect();
        let span = t[79];
        let make = |warp: &dyn Fn(f64) -> f64| -> DMatrix<f64> {
            track_rows(&t.iter().map(|&s| curve(warp(s / span))).collect::<Vec<_>>())
        };
        let a = make(&|s| s * s * (3.0 - 2.0 * s));
        let b = make(&|s| s.powf(1.6));
        let bridged = vec![false; 80];
        let tracks = [
            Track {
                t: &t,
                rows: &a,
                bridged: &bridged,
            },
            Track {
                t: &t,
                rows: &b,
                bridged: &bridged,
            },
        ];
        let time = [normalise_time(&t, &a, 80), normalise_time(&t, &b, 80)];
        let aligned = align_by_progress(&tracks, 80).rows;
        let gap = |m: &[DMatrix<f64>]| (&m[0] - &m[1]).abs().max();
        assert!(gap(&time) > 0.01, "the timings differ: {}", gap(&time));
        assert!(gap(&aligned) < 5e-4, "aligned: {}", gap(&aligned));
        // The ends stay the ends.
        for m in &aligned {
            assert!((m.row(0) - a.row(0)).norm() < 1e-12);
            assert!((m.row(79) - a.row(79)).norm() < 1e-12);
        }
    }

    #[test]
    fn a_bridged_stretch_takes_the_others_shape() {
        let n = 50;
        let t: Vec<f64> = (0..n).map(|k| k as f64 / 30.0).collect();
        // Three quarters of a 3 cm circle at constant speed, shifted along x per demo.
        let c = |s: f64, dx: f64| {
            let a = 1.5 * std::f64::consts::PI * s;
            DVec3::new(dx + 0.03 * a.cos(), 0.03 * a.sin(), 0.0)
        };
        let demos: Vec<DMatrix<f64>> = (0..3)
            .map(|i| {
                track_rows(
                    &(0..n)
                        .map(|k| c(k as f64 / (n - 1) as f64, 0.01 * i as f64))
                        .collect::<Vec<_>>(),
                )
            })
            .collect();
        // Demo 0's frames 20–27 were bridged by a straight line.
        let mut cut = demos[0].clone();
        let (a, b) = (19, 28);
        for k in a + 1..b {
            let s = (k - a) as f64 / (b - a) as f64;
            for col in 0..3 {
                cut[(k, col)] = demos[0][(a, col)] + s * (demos[0][(b, col)] - demos[0][(a, col)]);
            }
        }
        let mut bridged = vec![false; n];
        bridged[a + 1..b].iter_mut().for_each(|x| *x = true);
        let none = vec![false; n];
        let tracks = [
            Track {
                t: &t,
                rows: &cut,
                bridged: &bridged,
            },
            Track {
                t: &t,
                rows: &demos[1],
                bridged: &none,
            },
            Track {
                t: &t,
                rows: &demos[2],
                bridged: &none,
            },
        ];
        let out = align_by_progress(&tracks, n).rows;
        // The three differ only by their x offsets: demo 0 aligned, moved by the offset, must
        // lie on demo 1 aligned, the bridged stretch included.
        let moved = |m: &DMatrix<f64>, dx: f64| {
            let mut m = m.clone();
            m.column_mut(0).add_scalar_mut(dx);
            m
        };
        let chord = (&moved(&cut, 0.01) - &demos[1]).abs().max();
        let after = (&moved(&out[0], 0.01) - &out[1]).abs().max();
        assert!(after < 0.1 * chord, "{after} vs {chord}");
    }
}
