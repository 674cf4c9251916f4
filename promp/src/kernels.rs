//! Dense kernels of the conditioning update.
//!
//! Every element has one fixed expression: a chain of fused multiply-adds in a fixed order.
//! IEEE 754 specifies a fused multiply-add exactly, so every [`Path`] gives the same bits on every
//! machine: AVX-512, AVX2 with FMA, and the portable code (where `f64::mul_add` is the hardware
//! instruction, or the correctly rounded software routine on CPUs without FMA — slow, but the
//! same result). The fastest path the CPU supports is chosen at run time.

use std::mem::MaybeUninit;

use crate::symmetric::{padded, tile_count, TILE};
use crate::{MAX_BASIS, MAX_DIMS};

/// How a kernel is executed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Path {
    /// 512-bit vectors, explicit tiles (x86-64 with AVX-512F).
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// The portable code compiled for AVX2 + FMA (x86-64).
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
    /// The portable code for the build target.
    Portable,
}

impl Path {
    /// The fastest path this CPU supports.
    pub(crate) fn best() -> Path {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") {
                return Path::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return Path::Avx2Fma;
            }
        }
        Path::Portable
    }

    /// Every path this CPU supports (for the tests that compare them).
    #[cfg(test)]
    pub(crate) fn available() -> Vec<Path> {
        let mut v = vec![Path::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                v.push(Path::Avx2Fma);
            }
            if std::is_x86_feature_detected!("avx512f") {
                v.push(Path::Avx512);
            }
        }
        v
    }
}

/// Runs `portable::$f(args)` on `path`: the AVX2 path is the same code compiled with AVX2 + FMA.
macro_rules! dispatch {
    ($path:expr, $f:ident ( $($arg:expr),* )) => {
        match $path {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Path::Avx512` is only produced when the CPU supports AVX-512F; the callers
            // checked the slice lengths the kernel relies on.
            Path::Avx512 => unsafe { avx512::$f($($arg),*) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Path::Avx2Fma` is only produced when the CPU supports AVX2 and FMA.
            Path::Avx2Fma => unsafe { avx2::$f($($arg),*) },
            Path::Portable => portable::$f($($arg),*),
        }
    };
}

/// `sig − Cᵀ C` for the d×d symmetric `sig`, stored in [`crate::symmetric`]'s tiles (`sig` and
/// `out` are their flat storage), where `ct` holds m columns `c_k` of length ld = 8⌈d/8⌉
/// (`Cᵀ = [c_0 … c_{m−1}]`, column-major), entries past d zero. The result is written to `out`,
/// same layout.
///
/// Every stored entry (i, j) — padding and the upper halves of diagonal tiles included — is
/// `x ← sig[i,j]`, then `x ← fma(−c_k[j], c_k[i], x)` for k = 0, 1, …, m−1. The product
/// `c_k[j]·c_k[i]` does not depend on the order of its factors, so a diagonal tile that was an
/// exact mirror stays one, and padding stays +0 (for finite C).
/// Every value of `out` is written (it may arrive uninitialised). Returns whether every
/// diagonal entry of the result is finite (a NaN or ∞ anywhere in `ct` reaches the diagonal),
/// so callers need not read the result again to check it; `None`, with nothing written, if the
/// sizes do not fit.
pub(crate) fn minus_gram_tiles(
    out: &mut [MaybeUninit<f64>],
    sig: &[f64],
    ct: &[f64],
    d: usize,
    m: usize,
) -> Option<bool> {
    minus_gram_tiles_on(Path::best(), out, sig, ct, d, m)
}

/// [`minus_gram_tiles`] on a given path.
pub(crate) fn minus_gram_tiles_on(
    path: Path,
    out: &mut [MaybeUninit<f64>],
    sig: &[f64],
    ct: &[f64],
    d: usize,
    m: usize,
) -> Option<bool> {
    let len = tile_count(d) * TILE * TILE;
    if sig.len() != len || out.len() != len || ct.len() < padded(d) * m {
        return None;
    }
    Some(dispatch!(path, minus_gram_tiles(out, sig, ct, d, m)))
}

/// `bt_r = Σ h̃_r` (column r of `Σ_ω Hᵀ`, `bt[r·ld..(r+1)·ld]` with ld = 8⌈d/8⌉, entries past d
/// zero) for every row r = `(dimension, h)` of H, where `h̃_r` holds `h` in entries
/// `dimension·n..dimension·n + n` and zeros elsewhere, and the d×d symmetric Σ is stored in
/// [`crate::symmetric`]'s tiles (`sig`, flat).
///
/// Per row, with lo = dimension·n, hi = lo + n and the tile rows and columns of 8 entries (T
/// the tile of Σ at tile row I, tile column J ≤ I; entries past d are 0): `y ← 0`, then for
/// J = 0, 1, …:
/// - if tile column J overlaps lo..hi, for I = J, J+1, …: for each row i of tile row I,
///   `y[i] ← fma(h̃[j], T[i,j], y[i])` for the tile's columns j in order (the direct part: T's
///   own columns, the diagonal tile in full);
/// - for the tile rows I > J that overlap lo..hi, in order: `p[j][i] ← fma(T[i,j], h̃[i], p[j][i])`
///   from p = 0 (8 lanes i per column j), then `y[j] ← y[j] + (((p0 + p1) + (p2 + p3)) +
///   ((p4 + p5) + (p6 + p7)))` over the lanes of p[j] (the mirror part: Σ's upper triangle
///   read through the lower one).
///
/// Does nothing if the sizes do not fit (d above `MAX_DIMS · MAX_BASIS` included).
pub(crate) fn symmetric_rows(
    bt: &mut [f64],
    sig: &[f64],
    d: usize,
    n: usize,
    rows: &[(usize, &[f64])],
) {
    symmetric_rows_on(Path::best(), bt, sig, d, n, rows);
}

/// [`symmetric_rows`] on a given path.
pub(crate) fn symmetric_rows_on(
    path: Path,
    bt: &mut [f64],
    sig: &[f64],
    d: usize,
    n: usize,
    rows: &[(usize, &[f64])],
) {
    let fits = |(dim, h): &(usize, &[f64])| h.len() == n && (dim + 1) * n <= d;
    if n == 0
        || d > MAX_DIMS * MAX_BASIS
        || !rows.iter().all(fits)
        || bt.len() < rows.len() * padded(d)
        || sig.len() != tile_count(d) * TILE * TILE
    {
        return;
    }
    dispatch!(path, symmetric_rows(bt, sig, d, n, rows));
}

/// Forward substitution on the m columns of length d in `ct` (column-major, `ct_j` at
/// `ct[j·d..]`) with the lower-triangular m×m factor `l` (column-major): afterwards
/// `ct ← ct L⁻ᵀ`. Per element: `x ← ct_j[i]`, `x ← fma(−l[j,k], ct_k[i], x)` for k = 0..j−1, then
/// `x ← x · (1 / l[j,j])`.
pub(crate) fn solve_lower_rows(ct: &mut [f64], d: usize, l: &[f64], m: usize) {
    solve_lower_rows_on(Path::best(), ct, d, l, m);
}

/// [`solve_lower_rows`] on a given path.
pub(crate) fn solve_lower_rows_on(path: Path, ct: &mut [f64], d: usize, l: &[f64], m: usize) {
    if ct.len() < d * m || l.len() < m * m {
        return;
    }
    dispatch!(path, solve_lower_rows(ct, d, l, m));
}

/// `y = x + Σ_k v[k] · cols_k` where `cols` holds `v.len()` columns, `cols_k` starting at
/// `cols[k·ld]` (column-major, `ld ≥ y.len()`). Per element: `y ← x`, then
/// `y ← fma(v[k], cols_k[i], y)` for k = 0, 1, …. True if every result is finite (false, and
/// `y` unspecified, if the sizes do not fit).
pub(crate) fn add_columns(y: &mut [f64], x: &[f64], cols: &[f64], ld: usize, v: &[f64]) -> bool {
    add_columns_on(Path::best(), y, x, cols, ld, v)
}

/// [`add_columns`] on a given path.
pub(crate) fn add_columns_on(
    path: Path,
    y: &mut [f64],
    x: &[f64],
    cols: &[f64],
    ld: usize,
    v: &[f64],
) -> bool {
    if x.len() != y.len() || ld < y.len() || cols.len() < ld * v.len() {
        return false;
    }
    dispatch!(path, add_columns(y, x, cols, ld, v))
}

/// The innovation terms of conditioning on the m rows `(dimension, h)` of H, given
/// `bt = Σ_ω Hᵀ` (m columns, `bt_r` at `bt[r·ld..]`, ld ≥ d = `mu.len()`): for r ≥ r2,
/// `s[r2·m + r] += dot(bt_r[b..b + n], h)`
/// where (dimension, h) = `rows[r2]`, b = dimension · n (the lower triangle of the column-major
/// m×m `s` gains H Σ_ω Hᵀ), and `resid[r2] −= dot(h, mu[b..b + n])`, each dot product in the
/// order of [`dot_on`].
pub(crate) fn innovation(
    s: &mut [f64],
    resid: &mut [f64],
    bt: &[f64],
    ld: usize,
    mu: &[f64],
    n: usize,
    rows: &[(usize, &[f64])],
) {
    let m = rows.len();
    let d = mu.len();
    let fits = rows
        .iter()
        .all(|(dim, h)| h.len() == n && (dim + 1) * n <= d);
    if !fits || s.len() < m * m || resid.len() < m || ld < d || bt.len() < ld * m {
        return;
    }
    dispatch!(Path::best(), innovation(s, resid, bt, ld, mu, n, rows));
}

/// `Σ a[i] b[i]` over the common length, in the order of an 8-lane vector loop: lane l holds
/// `a[l]·b[l]`, then `fma(a[i], b[i], ·)` for i = l + 8, l + 16, … (zeros past the end, as
/// masked lanes are), and the lanes are added as `((x0 + x1) + (x2 + x3)) + ((x4 + x5) +
/// (x6 + x7))`. Used inside [`innovation`]; this entry point is for the tests.
#[cfg(test)]
pub(crate) fn dot_on(path: Path, a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    dispatch!(path, dot(&a[..n], &b[..n]))
}

/// The reference code of every kernel; also compiled for AVX2 + FMA by [`avx2`].
mod portable {
    use std::mem::MaybeUninit;

    use crate::symmetric::{padded, tile_rows, TILE};
    use crate::{MAX_BASIS, MAX_DIMS};

    /// True if every diagonal entry is finite.
    #[inline(always)]
    pub(super) fn minus_gram_tiles(
        out: &mut [MaybeUninit<f64>],
        sig: &[f64],
        ct: &[f64],
        d: usize,
        m: usize,
    ) -> bool {
        let (b, ld) = (tile_rows(d), padded(d));
        let mut finite = true;
        let mut t = 0;
        for tj in 0..b {
            for ti in tj..b {
                let (o, s) = (&mut out[t * 64..][..64], &sig[t * 64..][..64]);
                for jj in 0..TILE {
                    let j = tj * TILE + jj;
                    for ii in 0..TILE {
                        let i = ti * TILE + ii;
                        let mut x = s[jj * TILE + ii];
                        for k in 0..m {
                            x = (-ct[k * ld + j]).mul_add(ct[k * ld + i], x);
                        }
                        o[jj * TILE + ii] = MaybeUninit::new(x);
                        if i == j && i < d {
                            finite &= x.is_finite();
                        }
                    }
                }
                t += 1;
            }
        }
        finite
    }

    #[inline(always)]
    pub(super) fn symmetric_rows(
        bt: &mut [f64],
        sig: &[f64],
        d: usize,
        n: usize,
        rows: &[(usize, &[f64])],
    ) {
        let (b, ld) = (tile_rows(d), padded(d));
        // h̃ of the row, zeros outside its block: read straight from memory, so the tile loops
        // below have no branch and vectorise.
        let mut coef = [0.0f64; padded(MAX_DIMS * MAX_BASIS)];
        let coef = &mut coef[..ld];
        for (r, &(dim, h)) in rows.iter().enumerate() {
            let (lo, hi) = (dim * n, dim * n + n);
            coef.fill(0.0);
            coef[lo..hi].copy_from_slice(h);
            let y = &mut bt[r * ld..(r + 1) * ld];
            y.fill(0.0);
            // First tile of tile column J.
            let mut first = 0;
            for tj in 0..b {
                let j0 = tj * TILE;
                let tile = |ti: usize| &sig[(first + ti - tj) * 64..][..64];
                if j0 < hi && lo < j0 + TILE {
                    let cj = &coef[j0..j0 + TILE];
                    for ti in tj..b {
                        let t = tile(ti);
                        let yi = &mut y[ti * TILE..(ti + 1) * TILE];
                        // Per entry y[i] the chain runs over the tile's columns jj in order.
                        for (jj, &c) in cj.iter().enumerate() {
                            for (x, &tv) in yi.iter_mut().zip(&t[jj * TILE..(jj + 1) * TILE]) {
                                *x = c.mul_add(tv, *x);
                            }
                        }
                    }
                }
                let (from, to) = ((tj + 1).max(lo / TILE), b.min(hi.div_ceil(TILE)));
                if from < to {
                    let mut p = [[0.0f64; TILE]; TILE];
                    for ti in from..to {
                        let t = tile(ti);
                        let ci = &coef[ti * TILE..(ti + 1) * TILE];
                        for (jj, pj) in p.iter_mut().enumerate() {
                            for (ii, x) in pj.iter_mut().enumerate() {
                                *x = t[jj * TILE + ii].mul_add(ci[ii], *x);
                            }
                        }
                    }
                    for (jj, q) in p.iter().enumerate() {
                        let sum = ((q[0] + q[1]) + (q[2] + q[3])) + ((q[4] + q[5]) + (q[6] + q[7]));
                        y[j0 + jj] += sum;
                    }
                }
                first += b - tj;
            }
        }
    }

    #[inline(always)]
    pub(super) fn solve_lower_rows(ct: &mut [f64], d: usize, l: &[f64], m: usize) {
        for j in 0..m {
            let (done, rest) = ct.split_at_mut(j * d);
            let cj = &mut rest[..d];
            for k in 0..j {
                axpy(cj, -l[k * m + j], &done[k * d..(k + 1) * d]);
            }
            let inv = 1.0 / l[j * m + j];
            for x in cj.iter_mut() {
                *x *= inv;
            }
        }
    }

    #[inline(always)]
    pub(super) fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
        for (y, x) in y.iter_mut().zip(x) {
            *y = a.mul_add(*x, *y);
        }
    }

    #[inline(always)]
    pub(super) fn add_columns(
        y: &mut [f64],
        x: &[f64],
        cols: &[f64],
        ld: usize,
        v: &[f64],
    ) -> bool {
        y.copy_from_slice(x);
        let d = y.len();
        for (k, &a) in v.iter().enumerate() {
            axpy(y, a, &cols[k * ld..k * ld + d]);
        }
        y.iter().all(|x| x.is_finite())
    }

    #[inline(always)]
    pub(super) fn innovation(
        s: &mut [f64],
        resid: &mut [f64],
        bt: &[f64],
        ld: usize,
        mu: &[f64],
        n: usize,
        rows: &[(usize, &[f64])],
    ) {
        innovation_with(s, resid, bt, ld, mu, n, rows, dot);
    }

    /// [`super::innovation`]'s loops around the dot product `dot` of a path (inlined into that
    /// path's code: a call per dot product would cost more than the product).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn innovation_with(
        s: &mut [f64],
        resid: &mut [f64],
        bt: &[f64],
        ld: usize,
        mu: &[f64],
        n: usize,
        rows: &[(usize, &[f64])],
        dot: impl Fn(&[f64], &[f64]) -> f64,
    ) {
        let m = rows.len();
        for (r2, &(dim, h)) in rows.iter().enumerate() {
            let b = dim * n;
            for r in r2..m {
                s[r2 * m + r] += dot(&bt[r * ld + b..r * ld + b + n], h);
            }
            resid[r2] -= dot(h, &mu[b..b + n]);
        }
    }

    /// `a` and `b` of the same length.
    #[inline(always)]
    pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len();
        let at = |i: usize| if i < n { (a[i], b[i]) } else { (0.0, 0.0) };
        let x: [f64; 8] = std::array::from_fn(|l| {
            let (p, q) = at(l);
            let mut acc = p * q;
            let mut i = l + 8;
            while i < n.div_ceil(8) * 8 {
                let (p, q) = at(i);
                acc = p.mul_add(q, acc);
                i += 8;
            }
            acc
        });
        ((x[0] + x[1]) + (x[2] + x[3])) + ((x[4] + x[5]) + (x[6] + x[7]))
    }
}

/// [`portable`] compiled with AVX2 + FMA, so `mul_add` becomes the vector instruction.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn minus_gram_tiles(
        out: &mut [std::mem::MaybeUninit<f64>],
        sig: &[f64],
        ct: &[f64],
        d: usize,
        m: usize,
    ) -> bool {
        super::portable::minus_gram_tiles(out, sig, ct, d, m)
    }

    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn symmetric_rows(
        bt: &mut [f64],
        sig: &[f64],
        d: usize,
        n: usize,
        rows: &[(usize, &[f64])],
    ) {
        super::portable::symmetric_rows(bt, sig, d, n, rows);
    }

    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn solve_lower_rows(ct: &mut [f64], d: usize, l: &[f64], m: usize) {
        super::portable::solve_lower_rows(ct, d, l, m);
    }

    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn add_columns(
        y: &mut [f64],
        x: &[f64],
        cols: &[f64],
        ld: usize,
        v: &[f64],
    ) -> bool {
        super::portable::add_columns(y, x, cols, ld, v)
    }

    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[cfg(test)]
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn dot(a: &[f64], b: &[f64]) -> f64 {
        super::portable::dot(a, b)
    }

    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn innovation(
        s: &mut [f64],
        resid: &mut [f64],
        bt: &[f64],
        ld: usize,
        mu: &[f64],
        n: usize,
        rows: &[(usize, &[f64])],
    ) {
        super::portable::innovation(s, resid, bt, ld, mu, n, rows);
    }
}

/// Explicit AVX-512 code of the kernels.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use crate::symmetric::{padded, tile_rows};

    /// Lanes per vector.
    const L: usize = 8;

    /// Mask of the first `n ≤ 8` lanes.
    #[inline(always)]
    fn lanes(n: usize) -> __mmask8 {
        if n >= L {
            0xff
        } else {
            ((1u32 << n) - 1) as __mmask8
        }
    }

    /// Tile column by tile column: the diagonal tile, then the tiles below two at a time (each
    /// broadcast coefficient feeds two multiply-adds), each kept in registers while all m terms
    /// are applied and stored once. With the tiles aligned, every load and store of the matrix
    /// is one whole cache line. True if every diagonal entry is finite.
    ///
    /// # Safety
    /// The CPU must support AVX-512F; the sizes checked by [`super::minus_gram_tiles`].
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn minus_gram_tiles(
        out: &mut [std::mem::MaybeUninit<f64>],
        sig: &[f64],
        ct: &[f64],
        d: usize,
        m: usize,
    ) -> bool {
        let (b, ld) = (tile_rows(d), padded(d));
        let (o, s, c) = (out.as_mut_ptr().cast::<f64>(), sig.as_ptr(), ct.as_ptr());
        let mut finite = true;
        let mut t = 0;
        for tj in 0..b {
            let j0 = tj * L;
            let diagonal = update_tiles::<1>(o, s, c, ld, m, t, j0, j0);
            // The diagonal tile's diagonal: entry (jj, jj) is lane jj of column jj.
            let mut entries = _mm512_setzero_pd();
            for (jj, column) in diagonal.iter().enumerate().take(d - j0) {
                entries = _mm512_mask_mov_pd(entries, 1 << jj, *column);
            }
            finite &= all_finite(entries);
            t += 1;
            let mut ti = tj + 1;
            while ti + 1 < b {
                update_tiles::<2>(o, s, c, ld, m, t, ti * L, j0);
                t += 2;
                ti += 2;
            }
            if ti < b {
                update_tiles::<1>(o, s, c, ld, m, t, ti * L, j0);
                t += 1;
            }
        }
        finite
    }

    /// `N` consecutive tiles from tile number `t` (rows i0.., i0 + 8.., columns j0..j0 + 8) of
    /// [`minus_gram_tiles`]. Returns the first tile.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn update_tiles<const N: usize>(
        o: *mut f64,
        s: *const f64,
        c: *const f64,
        ld: usize,
        m: usize,
        t: usize,
        i0: usize,
        j0: usize,
    ) -> [__m512d; L] {
        let (o, s) = (o.add(t * L * L), s.add(t * L * L));
        let mut acc: [[__m512d; L]; N] = std::array::from_fn(|q| {
            std::array::from_fn(|jj| _mm512_loadu_pd(s.add((q * L + jj) * L)))
        });
        for k in 0..m {
            let ck = c.add(k * ld);
            let p: [__m512d; N] = std::array::from_fn(|q| _mm512_loadu_pd(ck.add(i0 + q * L)));
            for jj in 0..L {
                let a = _mm512_set1_pd(*ck.add(j0 + jj));
                for q in 0..N {
                    acc[q][jj] = _mm512_fnmadd_pd(a, p[q], acc[q][jj]);
                }
            }
        }
        for q in 0..N {
            for jj in 0..L {
                _mm512_storeu_pd(o.add((q * L + jj) * L), acc[q][jj]);
            }
        }
        acc[0]
    }

    /// Tile column by tile column, every row's work on it while the column is in L1: the
    /// direct part with the 8 coefficients broadcast, the mirror part as 8 lane-wise products
    /// summed over the tile rows and reduced once at the end. The rows are independent, so the
    /// loop order does not change a result. (Grouping the rows of one dimension so that each
    /// tile load serves several rows measured no faster with three via points and 15 % slower
    /// with one.)
    ///
    /// # Safety
    /// The CPU must support AVX-512F; the sizes checked by [`super::symmetric_rows`].
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn symmetric_rows(
        bt: &mut [f64],
        sig: &[f64],
        d: usize,
        n: usize,
        rows: &[(usize, &[f64])],
    ) {
        let (b, ld) = (tile_rows(d), padded(d));
        bt[..rows.len() * ld].fill(0.0);
        let s = sig.as_ptr();
        let mut first = 0;
        for tj in 0..b {
            let j0 = tj * L;
            let tile = |ti: usize| s.add((first + ti - tj) * L * L);
            for (r, &(dim, h)) in rows.iter().enumerate() {
                let (lo, hi) = (dim * n, dim * n + n);
                let hp = h.as_ptr();
                let y = bt.as_mut_ptr().add(r * ld);
                if j0 < hi && lo < j0 + L {
                    let coef = |j: usize| {
                        if (lo..hi).contains(&j) {
                            *hp.add(j - lo)
                        } else {
                            0.0
                        }
                    };
                    let a: [__m512d; L] = std::array::from_fn(|jj| _mm512_set1_pd(coef(j0 + jj)));
                    for ti in tj..b {
                        let (t, yi) = (tile(ti), y.add(ti * L));
                        let mut x = _mm512_loadu_pd(yi);
                        for jj in 0..L {
                            x = _mm512_fmadd_pd(a[jj], _mm512_loadu_pd(t.add(jj * L)), x);
                        }
                        _mm512_storeu_pd(yi, x);
                    }
                }
                let (from, to) = ((tj + 1).max(lo / L), b.min(hi.div_ceil(L)));
                if from < to {
                    let mut p = [_mm512_setzero_pd(); L];
                    for ti in from..to {
                        let t = tile(ti);
                        // h̃ over the tile's rows: lanes outside lo..hi are masked off (not read).
                        let i0 = ti * L;
                        let inside = lanes(hi.min(i0 + L) - i0) & !lanes(lo.saturating_sub(i0));
                        let hv =
                            _mm512_maskz_loadu_pd(inside, hp.wrapping_add(i0).wrapping_sub(lo));
                        for jj in 0..L {
                            p[jj] = _mm512_fmadd_pd(_mm512_loadu_pd(t.add(jj * L)), hv, p[jj]);
                        }
                    }
                    let yj = y.add(j0);
                    _mm512_storeu_pd(yj, _mm512_add_pd(_mm512_loadu_pd(yj), lane_sums(&p)));
                }
            }
            first += b - tj;
        }
    }

    /// Lane jj: the sum of `v[jj]`'s lanes as `((x0 + x1) + (x2 + x3)) + ((x4 + x5) + (x6 + x7))`.
    #[inline(always)]
    unsafe fn lane_sums(v: &[__m512d; L]) -> __m512d {
        // Neighbouring lanes of two vectors at once: [v0₀₁, v1₀₁, v0₂₃, v1₂₃, …].
        let pair = |a: __m512d, b: __m512d| {
            _mm512_add_pd(_mm512_unpacklo_pd(a, b), _mm512_unpackhi_pd(a, b))
        };
        let (s01, s23) = (pair(v[0], v[1]), pair(v[2], v[3]));
        let (s45, s67) = (pair(v[4], v[5]), pair(v[6], v[7]));
        // 128-bit lanes (0, 2) + (1, 3): [v0₀₋₃, v1₀₋₃, v0₄₋₇, v1₄₋₇, v2₀₋₃, v3₀₋₃, v2₄₋₇, v3₄₋₇].
        let quad = |a: __m512d, b: __m512d| {
            _mm512_add_pd(
                _mm512_shuffle_f64x2::<0x88>(a, b),
                _mm512_shuffle_f64x2::<0xdd>(a, b),
            )
        };
        let (u0, u1) = (quad(s01, s23), quad(s45, s67));
        // The same again puts each vector's two halves in one lane pair, in order v0 … v7.
        quad(u0, u1)
    }

    /// True if every lane is finite: x − x is 0 for finite x, NaN for ±∞ and NaN.
    #[inline(always)]
    unsafe fn all_finite(v: __m512d) -> bool {
        _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(_mm512_sub_pd(v, v), _mm512_setzero_pd()) == 0xff
    }

    /// Eight rows at a time, through every column, in registers (one pass over `y`).
    ///
    /// # Safety
    /// The CPU must support AVX-512F; the sizes checked by [`super::add_columns`].
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn add_columns(
        y: &mut [f64],
        x: &[f64],
        cols: &[f64],
        ld: usize,
        v: &[f64],
    ) -> bool {
        let d = y.len();
        let (py, px, pc) = (y.as_mut_ptr(), x.as_ptr(), cols.as_ptr());
        let mut finite = true;
        let mut i = 0;
        while i < d {
            let mask = lanes(d - i);
            let mut acc = _mm512_maskz_loadu_pd(mask, px.add(i));
            for (k, &a) in v.iter().enumerate() {
                let c = _mm512_maskz_loadu_pd(mask, pc.add(k * ld + i));
                acc = _mm512_fmadd_pd(_mm512_set1_pd(a), c, acc);
            }
            _mm512_mask_storeu_pd(py.add(i), mask, acc);
            // Masked-off lanes hold 0.
            finite &= all_finite(acc);
            i += L;
        }
        finite
    }

    /// # Safety
    /// The CPU must support AVX-512F; the sizes checked by [`super::innovation`].
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn innovation(
        s: &mut [f64],
        resid: &mut [f64],
        bt: &[f64],
        ld: usize,
        mu: &[f64],
        n: usize,
        rows: &[(usize, &[f64])],
    ) {
        // SAFETY (of the calls): this function requires AVX-512F, as `dot` does.
        let dot = |a: &[f64], b: &[f64]| unsafe { dot(a, b) };
        super::portable::innovation_with(s, resid, bt, ld, mu, n, rows, dot);
    }

    /// # Safety
    /// The CPU must support AVX-512F; `a` and `b` of the same length.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn dot(a: &[f64], b: &[f64]) -> f64 {
        let n = a.len();
        let (pa, pb) = (a.as_ptr(), b.as_ptr());
        let mask = lanes(n);
        let mut acc = _mm512_mul_pd(
            _mm512_maskz_loadu_pd(mask, pa),
            _mm512_maskz_loadu_pd(mask, pb),
        );
        let mut i = L;
        while i < n {
            let mask = lanes(n - i);
            let p = _mm512_maskz_loadu_pd(mask, pa.add(i));
            acc = _mm512_fmadd_pd(p, _mm512_maskz_loadu_pd(mask, pb.add(i)), acc);
            i += L;
        }
        // Neighbouring lanes, then neighbouring pairs, then the two halves.
        let pairs = _mm512_add_pd(acc, _mm512_permute_pd::<0x55>(acc));
        let quads = _mm512_add_pd(pairs, _mm512_permutex_pd::<0x4e>(pairs));
        let halves = _mm256_add_pd(
            _mm512_castpd512_pd256(quads),
            _mm512_extractf64x4_pd::<1>(quads),
        );
        _mm256_cvtsd_f64(halves)
    }

    /// Four 8-row chunks at a time through all m columns (they stay in L1; four independent
    /// dependency chains keep the multiply-add units busy).
    ///
    /// # Safety
    /// The CPU must support AVX-512F; `ct.len() ≥ d·m`, `l.len() ≥ m²`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn solve_lower_rows(ct: &mut [f64], d: usize, l: &[f64], m: usize) {
        const V: usize = 4;
        let c = ct.as_mut_ptr();
        let l = l.as_ptr();
        let mut i = 0;
        while i < d {
            let masks: [__mmask8; V] = std::array::from_fn(|v| lanes(d.saturating_sub(i + v * L)));
            for j in 0..m {
                let cj = c.add(j * d + i);
                let mut x: [__m512d; V] =
                    std::array::from_fn(|v| _mm512_maskz_loadu_pd(masks[v], cj.add(v * L)));
                for k in 0..j {
                    let lk = _mm512_set1_pd(*l.add(k * m + j));
                    let ck = c.add(k * d + i);
                    for v in 0..V {
                        let p = _mm512_maskz_loadu_pd(masks[v], ck.add(v * L));
                        x[v] = _mm512_fnmadd_pd(lk, p, x[v]);
                    }
                }
                let inv = _mm512_set1_pd(1.0 / *l.add(j * m + j));
                for v in 0..V {
                    _mm512_mask_storeu_pd(cj.add(v * L), masks[v], _mm512_mul_pd(x[v], inv));
                }
            }
            i += V * L;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SymmetricMatrix;
    use nalgebra::DMatrix;

    fn symmetric(d: usize) -> Vec<f64> {
        let mut a = vec![0.0; d * d];
        for j in 0..d {
            for i in 0..d {
                a[j * d + i] = 1.0 / (1.0 + (i as f64 - j as f64).abs()) + 0.01 * (i * j) as f64;
            }
        }
        a
    }

    /// The tiled storage of the dense column-major d×d `a`.
    fn tiles(a: &[f64], d: usize) -> Vec<f64> {
        let m = DMatrix::from_column_slice(d, d, a);
        SymmetricMatrix::from_lower(&m).unwrap().as_slice().to_vec()
    }

    fn columns(d: usize, m: usize) -> Vec<f64> {
        (0..d * m)
            .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.1 + (i as f64).sin() * 1e-3)
            .collect()
    }

    /// `columns(d, m)` laid out with the tiles' padded column length, zero padding.
    fn padded_columns(d: usize, m: usize) -> Vec<f64> {
        let (c, ld) = (columns(d, m), padded(d));
        let mut out = vec![0.0; ld * m];
        for k in 0..m {
            out[k * ld..k * ld + d].copy_from_slice(&c[k * d..(k + 1) * d]);
        }
        out
    }

    /// [`minus_gram_tiles_on`] into an output full of NaN (none of it may survive).
    fn minus_gram_path(
        path: Path,
        sig: &[f64],
        ct: &[f64],
        d: usize,
        m: usize,
    ) -> (Vec<f64>, Option<bool>) {
        let mut out = vec![MaybeUninit::new(f64::NAN); tile_count(d) * 64];
        let finite = minus_gram_tiles_on(path, &mut out, sig, ct, d, m);
        // SAFETY: every value was initialised (NaN, or the kernel's result).
        (
            out.iter().map(|x| unsafe { x.assume_init() }).collect(),
            finite,
        )
    }

    fn same_bits(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    #[test]
    fn gram_update_matches_naive_keeps_the_layout_and_is_path_independent() {
        // Sizes around the tile width and the sizes conditioning uses.
        for d in [1, 2, 7, 8, 9, 15, 16, 17, 31, 54, 108] {
            let a = symmetric(d);
            let sig = tiles(&a, d);
            let ct = padded_columns(d, 19);
            let ld = padded(d);
            for m in [0, 1, 2, 3, 4, 5, 6, 7, 18, 19] {
                let (got, finite) = minus_gram_path(Path::Portable, &sig, &ct, d, m);
                assert_eq!(finite, Some(true), "d={d} m={m}");
                let got_matrix = SymmetricMatrix::from_storage(d, &got);
                got_matrix.assert_layout(&format!("d={d} m={m}"));
                for j in 0..d {
                    for i in j..d {
                        let mut naive = a[j * d + i];
                        for k in 0..m {
                            naive -= ct[k * ld + j] * ct[k * ld + i];
                        }
                        let g = got_matrix.get(i, j);
                        assert!((g - naive).abs() < 1e-12, "d={d} m={m} ({i},{j})");
                    }
                }
                for path in Path::available() {
                    let (other, finite) = minus_gram_path(path, &sig, &ct, d, m);
                    assert_eq!(finite, Some(true), "d={d} m={m} {path:?}");
                    assert!(same_bits(&got, &other), "d={d} m={m} {path:?}");
                }
            }
        }
    }

    #[test]
    fn gram_update_reports_non_finite_diagonal_entries_and_refuses_wrong_sizes() {
        // A NaN or ∞ in any column of C reaches the diagonal; huge finite entries overflow it.
        for d in [1, 7, 8, 9, 17, 108] {
            let sig = tiles(&symmetric(d), d);
            let ld = padded(d);
            for (bad, value) in [(0, f64::NAN), (d / 2, f64::INFINITY), (d - 1, 1e200)] {
                let mut ct = padded_columns(d, 3);
                ct[ld + bad] = value;
                for path in Path::available() {
                    assert_eq!(
                        minus_gram_path(path, &sig, &ct, d, 3).1,
                        Some(false),
                        "d={d} {path:?}"
                    );
                }
            }
            let ct = padded_columns(d, 3);
            let mut short = vec![MaybeUninit::new(0.0); tile_count(d) * 64 - 1];
            assert_eq!(minus_gram_tiles(&mut short, &sig, &ct, d, 3), None);
            let (_, finite) = minus_gram_path(Path::best(), &sig, &ct[..ld * 3 - 1], d, 3);
            assert_eq!(finite, None, "d={d}");
        }
    }

    #[test]
    fn symmetric_rows_match_the_dense_product_and_are_path_independent() {
        for (dims, n) in [(1, 1), (1, 7), (2, 4), (3, 9), (2, 17), (6, 18), (7, 12)] {
            let d = dims * n;
            let (a, ld) = (symmetric(d), padded(d));
            let sig = tiles(&a, d);
            let hs: Vec<Vec<f64>> = (0..4)
                .map(|g| {
                    (0..n)
                        .map(|i| ((g * n + i) % 7) as f64 * 0.1 - 0.25)
                        .collect()
                })
                .collect();
            // Every dimension once, then the first and last again with other coefficients.
            let mut rows: Vec<(usize, &[f64])> =
                (0..dims).map(|k| (k, hs[k % 2].as_slice())).collect();
            rows.push((0, &hs[2]));
            rows.push((dims - 1, &hs[3]));
            let mut reference = vec![f64::NAN; ld * rows.len()];
            symmetric_rows_on(Path::Portable, &mut reference, &sig, d, n, &rows);
            for (r, &(dim, h)) in rows.iter().enumerate() {
                for i in 0..ld {
                    let got = reference[r * ld + i];
                    if i >= d {
                        assert_eq!(got.to_bits(), 0, "padding d={d} r={r} i={i}");
                        continue;
                    }
                    let e: f64 = (0..n).map(|c| a[(dim * n + c) * d + i] * h[c]).sum();
                    assert!((got - e).abs() < 1e-12, "d={d} r={r} i={i}: {got} vs {e}");
                }
            }
            for path in Path::available() {
                let mut got = vec![7.0; ld * rows.len() + 1];
                symmetric_rows_on(path, &mut got, &sig, d, n, &rows);
                assert_eq!(got[ld * rows.len()], 7.0, "wrote past the rows");
                assert!(
                    same_bits(&got[..ld * rows.len()], &reference),
                    "d={d} {path:?}"
                );
            }
        }
    }

    #[test]
    fn forward_substitution_solves_and_is_path_independent() {
        let m = 7;
        // A well-conditioned lower-triangular factor, column-major.
        let mut l = vec![0.0; m * m];
        for c in 0..m {
            for r in c..m {
                l[c * m + r] = if r == c {
                    1.5 + 0.1 * r as f64
                } else {
                    0.3 - 0.05 * (r + c) as f64
                };
            }
        }
        for d in [1, 8, 13, 108] {
            let b = columns(d, m);
            let mut got = b.clone();
            solve_lower_rows(&mut got, d, &l, m);
            // got · Lᵀ must give back b: b_j = Σ_k≤j l[j,k] got_k.
            for j in 0..m {
                for i in 0..d {
                    let e: f64 = (0..=j).map(|k| l[k * m + j] * got[k * d + i]).sum();
                    assert!((e - b[j * d + i]).abs() < 1e-12, "d={d}");
                }
            }
            for path in Path::available() {
                let mut other = b.clone();
                solve_lower_rows_on(path, &mut other, d, &l, m);
                assert!(same_bits(&got, &other), "d={d} {path:?}");
            }
        }
    }

    #[test]
    fn column_sums_are_exact_and_path_independent() {
        for d in [0, 1, 7, 8, 9, 108] {
            let x: Vec<f64> = (0..d).map(|i| (i as f64 * 0.3).sin()).collect();
            let cols = columns(d, 6);
            let v = [-0.7, 0.2, 1.5, -3.0, 0.01, 2.5];
            let mut reference = vec![0.0; d];
            assert!(add_columns(&mut reference, &x, &cols, d, &v));
            for i in 0..d {
                let mut y = x[i];
                for (k, &a) in v.iter().enumerate() {
                    y = a.mul_add(cols[k * d + i], y);
                }
                assert_eq!(reference[i].to_bits(), y.to_bits(), "d={d} i={i}");
            }
            for path in Path::available() {
                let mut got = vec![f64::NAN; d];
                assert!(add_columns_on(path, &mut got, &x, &cols, d, &v), "{path:?}");
                assert!(same_bits(&got, &reference), "d={d} {path:?}");
                if d > 0 {
                    let mut huge = cols.clone();
                    huge[d + d / 2] = f64::INFINITY;
                    assert!(
                        !add_columns_on(path, &mut got, &x, &huge, d, &v),
                        "{path:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn dot_follows_the_lane_order_on_every_path() {
        for n in [0, 1, 2, 7, 8, 9, 17, 18, 19, 64] {
            let a: Vec<f64> = (0..n).map(|i| 1.0 / (1.0 + i as f64) - 0.3).collect();
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).cos() * 1e3).collect();
            // The documented order, written out.
            let mut lane = [0.0f64; 8];
            for (l, x) in lane.iter_mut().enumerate() {
                let mut i = l;
                *x = if i < n { a[i] * b[i] } else { 0.0 };
                i += 8;
                while i < n.div_ceil(8) * 8 {
                    let (p, q) = if i < n { (a[i], b[i]) } else { (0.0, 0.0) };
                    *x = p.mul_add(q, *x);
                    i += 8;
                }
            }
            let want = ((lane[0] + lane[1]) + (lane[2] + lane[3]))
                + ((lane[4] + lane[5]) + (lane[6] + lane[7]));
            let exact: f64 = a.iter().zip(&b).map(|(p, q)| p * q).sum();
            assert!((want - exact).abs() <= 1e-9 * (1.0 + exact.abs()), "n={n}");
            for path in Path::available() {
                assert_eq!(
                    dot_on(path, &a, &b).to_bits(),
                    want.to_bits(),
                    "n={n} {path:?}"
                );
            }
        }
    }
}
