//! Alignment in time: time normalisation onto a common phase grid and band-limited dynamic time
//! warping against a reference (METHOD.md §4, "temporal alignment"). Alignment by progress along
//! the path, the default for recordings, is in [`crate::progress`].

use nalgebra::DMatrix;

/// Resamples rows `y` (T×d, times `t`, increasing) at `n` uniformly spaced times from `t[0]` to
/// `t[T-1]` (linear interpolation): the time normalisation onto a common phase grid.
pub fn normalise_time(t: &[f64], y: &DMatrix<f64>, n: usize) -> DMatrix<f64> {
    let rows = y.nrows().min(t.len());
    let d = y.ncols();
    let mut out = DMatrix::zeros(n, d);
    if rows == 0 || n == 0 {
        return out;
    }
    let (t0, t1) = (t[0], t[rows - 1]);
    let mut j = 0;
    for i in 0..n {
        let ti = if n > 1 {
            t0 + (t1 - t0) * i as f64 / (n - 1) as f64
        } else {
            t0
        };
        while j + 2 < rows && t[j + 1] < ti {
            j += 1;
        }
        let (a, b) = if rows > 1 { (j, j + 1) } else { (0, 0) };
        let span = t[b] - t[a];
        let s = if span > 0.0 {
            ((ti - t[a]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        for k in 0..d {
            out[(i, k)] = y[(a, k)] + s * (y[(b, k)] - y[(a, k)]);
        }
    }
    out
}

/// Catmull-Rom interpolation of the rows of `y` at fractional row index `tau`; ghost rows at the
/// ends are quadratic extrapolations, so the spline reproduces quadratics everywhere.
pub fn catmull_rom(y: &DMatrix<f64>, tau: f64, out: &mut [f64]) {
    let n = y.nrows();
    let d = y.ncols().min(out.len());
    if n == 0 {
        return;
    }
    if n == 1 {
        (0..d).for_each(|k| out[k] = y[(0, k)]);
        return;
    }
    let tau = tau.clamp(0.0, (n - 1) as f64);
    let i = (tau.floor() as usize).min(n - 2);
    let s = tau - i as f64;
    let row = |r: isize, k: usize| -> f64 {
        if r < 0 {
            if n >= 3 {
                3.0 * y[(0, k)] - 3.0 * y[(1, k)] + y[(2, k)]
            } else {
                2.0 * y[(0, k)] - y[(1, k)]
            }
        } else if r as usize >= n {
            let m = n - 1;
            if n >= 3 {
                3.0 * y[(m, k)] - 3.0 * y[(m - 1, k)] + y[(m - 2, k)]
            } else {
                2.0 * y[(m, k)] - y[(m - 1, k)]
            }
        } else {
            y[(r as usize, k)]
        }
    };
    let (s2, s3) = (s * s, s * s * s);
    for (k, o) in out.iter_mut().enumerate().take(d) {
        let (p0, p1, p2, p3) = (
            row(i as isize - 1, k),
            row(i as isize, k),
            row(i as isize + 1, k),
            row(i as isize + 2, k),
        );
        *o = 0.5
            * (2.0 * p1
                + (-p0 + p2) * s
                + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * s2
                + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * s3);
    }
}

/// Options of [`dtw_align`].
#[derive(Debug, Clone, PartialEq)]
pub struct DtwOptions {
    /// Sakoe–Chiba band half-width as a fraction of the length (cost and memory O(N·band)).
    pub band_fraction: f64,
    /// Per-dimension weights of the squared distance (e.g. small for rotation-vector dims).
    pub weights: Vec<f64>,
}

impl DtwOptions {
    /// Band 10 %, unit weights for `dims` dimensions.
    pub fn new(dims: usize) -> Self {
        DtwOptions {
            band_fraction: 0.1,
            weights: vec![1.0; dims],
        }
    }
}

/// The band-limited DTW warping path between two N-row sequences (pairs (i, j), from (0, 0) to
/// (N−1, N−1)). `Err` when lengths differ or a sequence is empty.
pub fn dtw_path(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    opts: &DtwOptions,
) -> Result<Vec<(usize, usize)>, String> {
    let n = a.nrows();
    if n == 0 || b.nrows() != n || a.ncols() != b.ncols() {
        return Err(format!(
            "DTW needs two non-empty sequences of equal shape (got {}×{} and {}×{}); time-normalise first",
            a.nrows(),
            a.ncols(),
            b.nrows(),
            b.ncols()
        ));
    }
    let band = ((opts.band_fraction * n as f64).ceil() as usize).clamp(1, n);
    let width = 2 * band + 1;
    let w = |k: usize| opts.weights.get(k).copied().unwrap_or(1.0);
    let cost = |i: usize, j: usize| {
        (0..a.ncols())
            .map(|k| w(k) * (a[(i, k)] - b[(j, k)]).powi(2))
            .sum::<f64>()
    };
    let mut acc = vec![f64::INFINITY; n * width];
    let idx = |i: usize, j: usize| -> Option<usize> {
        let off = j as isize - i as isize + band as isize;
        (off >= 0 && (off as usize) < width && j < n).then(|| i * width + off as usize)
    };
    let get = |acc: &[f64], i: isize, j: isize| -> f64 {
        if i < 0 || j < 0 {
            return f64::INFINITY;
        }
        idx(i as usize, j as usize).map_or(f64::INFINITY, |x| acc[x])
    };
    for i in 0..n {
        let lo = i.saturating_sub(band);
        let hi = (i + band).min(n - 1);
        for j in lo..=hi {
            let c = cost(i, j);
            let best = if i == 0 && j == 0 {
                0.0
            } else {
                let (ii, jj) = (i as isize, j as isize);
                get(&acc, ii - 1, jj - 1)
                    .min(get(&acc, ii - 1, jj))
                    .min(get(&acc, ii, jj - 1))
            };
            if let Some(x) = idx(i, j) {
                acc[x] = c + best;
            }
        }
    }
    let (mut i, mut j) = (n - 1, n - 1);
    let mut path = vec![(i, j)];
    while i > 0 || j > 0 {
        let (ii, jj) = (i as isize, j as isize);
        let diag = get(&acc, ii - 1, jj - 1);
        let up = get(&acc, ii - 1, jj);
        let left = get(&acc, ii, jj - 1);
        if diag <= up && diag <= left {
            i -= 1;
            j -= 1;
        } else if up <= left {
            i -= 1;
        } else {
            j -= 1;
        }
        path.push((i, j));
    }
    path.reverse();
    Ok(path)
}

/// Aligns `demo` to `reference` (both N×d, time-normalised): the demo resampled at the warp of
/// [`dtw_warp`]. Row i of the result is the demo's state matching reference row i.
pub fn dtw_align(
    reference: &DMatrix<f64>,
    demo: &DMatrix<f64>,
    opts: &DtwOptions,
) -> Result<DMatrix<f64>, String> {
    let taus = dtw_warp(reference, demo, opts)?;
    let d = demo.ncols();
    let mut buf = vec![0.0; d];
    let mut out = DMatrix::zeros(taus.len(), d);
    for (i, &tau) in taus.iter().enumerate() {
        catmull_rom(demo, tau, &mut buf);
        for k in 0..d {
            out[(i, k)] = buf[k];
        }
    }
    Ok(out)
}

/// The warp of [`dtw_align`]: for each reference row, the fractional demo row matching it. DTW
/// gives a coarse warp, then each match is refined to sub-sample precision (closest point on the
/// demo's Catmull-Rom curve within ±2 samples, kept monotone); the ends match the ends.
pub fn dtw_warp(
    reference: &DMatrix<f64>,
    demo: &DMatrix<f64>,
    opts: &DtwOptions,
) -> Result<Vec<f64>, String> {
    let path = dtw_path(reference, demo, opts)?;
    let n = reference.nrows();
    let d = reference.ncols();
    let (mut sum, mut cnt) = (vec![0.0; n], vec![0usize; n]);
    for &(i, j) in &path {
        sum[i] += j as f64;
        cnt[i] += 1;
    }
    let w = |k: usize| opts.weights.get(k).copied().unwrap_or(1.0);
    let mut buf = vec![0.0; d];
    let mut taus = Vec::with_capacity(n);
    let mut prev = 0.0f64;
    for i in 0..n {
        let coarse = sum[i] / cnt[i].max(1) as f64;
        let tau = if i == 0 || i + 1 == n {
            coarse // DTW's boundary conditions: ends match ends
        } else {
            let lo = (coarse - 2.0).max(prev).max(0.0);
            let hi = (coarse + 2.0).min((n - 1) as f64).max(lo);
            let mut f = |tau: f64| {
                catmull_rom(demo, tau, &mut buf);
                (0..d)
                    .map(|k| w(k) * (reference[(i, k)] - buf[k]).powi(2))
                    .sum::<f64>()
            };
            golden_min(&mut f, lo, hi, 1e-12)
        };
        prev = tau;
        taus.push(tau);
    }
    Ok(taus)
}

/// Golden-section search for a minimum of `f` on `[lo, hi]`, until the bracket is narrower than
/// `tol` (at most 80 steps).
pub(crate) fn golden_min(
    f: &mut impl FnMut(f64) -> f64,
    mut lo: f64,
    mut hi: f64,
    tol: f64,
) -> f64 {
    const G: f64 = 0.618_033_988_749_894_9;
    let mut c = hi - G * (hi - lo);
    let mut d = lo + G * (hi - lo);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..80 {
        if hi - lo < tol {
            break;
        }
        if fc < fd {
            hi = d;
            d = c;
            fd = fc;
            c = hi - G * (hi - lo);
            fc = f(c);
        } else {
            lo = c;
            c = d;
            fc = fd;
            d = lo + G * (hi - lo);
            fd = f(d);
        }
    }
    let mid = 0.5 * (lo + hi);
    // The bracket ends may beat the interior (a monotone stretch).
    [(f(mid), mid), (f(lo), lo), (f(hi), hi)]
        .into_iter()
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map_or(mid, |x| x.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catmull_rom_reproduces_quadratics() {
        let y = DMatrix::from_fn(6, 1, |i, _| (i as f64).powi(2) - 3.0 * i as f64);
        let mut o = [0.0];
        for tau in [0.0, 0.3, 1.7, 4.5, 5.0] {
            catmull_rom(&y, tau, &mut o);
            assert!(
                (o[0] - (tau * tau - 3.0 * tau)).abs() < 1e-12,
                "tau {tau}: {}",
                o[0]
            );
        }
    }
}
