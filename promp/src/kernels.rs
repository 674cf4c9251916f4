//! Dense kernels of the conditioning update.
//!
//! Every element has one fixed expression: a chain of fused multiply-adds in a fixed order.
//! IEEE 754 specifies a fused multiply-add exactly, so every [`Path`] gives the same bits on every
//! machine: AVX-512, AVX2 with FMA, and the portable code (where `f64::mul_add` is the hardware
//! instruction, or the correctly rounded software routine on CPUs without FMA — slow, but the
//! same result). The fastest path the CPU supports is chosen at run time.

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

/// `sig − Cᵀ C` for the column-major d×d matrix `sig`, where `ct` holds m columns `ct_k` of
/// length d (`Cᵀ = [ct_0 … ct_{m−1}]`), column-major.
///
/// Lower triangle (i ≥ j): `x ← sig[i,j]`, then `x ← fma(−ct_k[j], ct_k[i], x)` for
/// k = 0, 1, …, m−1. The upper triangle is the mirror of the lower one, so the result is exactly
/// symmetric (the upper triangle of `sig` is not read).
///
/// The result replaces the contents of `out`, reusing its allocation when it is large enough.
/// Returns whether every diagonal entry of the result is finite (a NaN or ∞ anywhere in `ct`
/// reaches the diagonal), so callers need not read the d² result again to check it.
pub(crate) fn minus_gram_into(
    out: &mut Vec<f64>,
    sig: &[f64],
    ct: &[f64],
    d: usize,
    m: usize,
) -> bool {
    minus_gram_on(Path::best(), out, sig, ct, d, m)
}

/// [`minus_gram_into`] on a given path.
pub(crate) fn minus_gram_on(
    path: Path,
    out: &mut Vec<f64>,
    sig: &[f64],
    ct: &[f64],
    d: usize,
    m: usize,
) -> bool {
    out.clear();
    if sig.len() != d * d || ct.len() < d * m {
        out.extend_from_slice(sig);
        return false;
    }
    dispatch!(path, minus_gram(out, sig, ct, d, m))
}

/// `bt[r·d..(r+1)·d] = Σ_i h[i] · cols[:, base + i]` for every `(r, h)` in `rows`, where `cols`
/// is a column-major matrix with columns of length `d` (rows of `H Σ_ω` sharing one basis block,
/// using Σ_ω's symmetry; all `h` of the same length). Per element: `x ← 0`, then
/// `x ← fma(h[i], cols[r, base + i], x)` for i = 0, 1, …. The columns are read once per group of
/// rows.
pub(crate) fn combination_rows(
    bt: &mut [f64],
    cols: &[f64],
    d: usize,
    base: usize,
    rows: &[(usize, &[f64])],
) {
    combination_rows_on(Path::best(), bt, cols, d, base, rows);
}

/// [`combination_rows`] on a given path.
pub(crate) fn combination_rows_on(
    path: Path,
    bt: &mut [f64],
    cols: &[f64],
    d: usize,
    base: usize,
    rows: &[(usize, &[f64])],
) {
    let n = rows.first().map_or(0, |(_, h)| h.len());
    let fits = |(r, h): &(usize, &[f64])| h.len() == n && (r + 1) * d <= bt.len();
    if !rows.iter().all(fits) || cols.len() < (base + n) * d {
        return;
    }
    dispatch!(path, combination_rows(bt, cols, d, base, rows));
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

/// `y = x + Σ_k v[k] · cols_k` where `cols` holds `v.len()` columns of length `y.len()`
/// (column-major). Per element: `y ← x`, then `y ← fma(v[k], cols_k[i], y)` for k = 0, 1, ….
/// True if every result is finite (false, and `y` unspecified, if the sizes do not fit).
pub(crate) fn add_columns(y: &mut [f64], x: &[f64], cols: &[f64], v: &[f64]) -> bool {
    add_columns_on(Path::best(), y, x, cols, v)
}

/// [`add_columns`] on a given path.
pub(crate) fn add_columns_on(
    path: Path,
    y: &mut [f64],
    x: &[f64],
    cols: &[f64],
    v: &[f64],
) -> bool {
    if x.len() != y.len() || cols.len() < y.len() * v.len() {
        return false;
    }
    dispatch!(path, add_columns(y, x, cols, v))
}

/// The innovation terms of conditioning on the m rows `(dimension, h)` of H, given
/// `bt = Σ_ω Hᵀ` (m columns of length d): for r ≥ r2, `s[r2·m + r] += dot(bt_r[b..b + n], h)`
/// where (dimension, h) = `rows[r2]`, b = dimension · n (the lower triangle of the column-major
/// m×m `s` gains H Σ_ω Hᵀ), and `resid[r2] −= dot(h, mu[b..b + n])`, each dot product in the
/// order of [`dot_on`].
pub(crate) fn innovation(
    s: &mut [f64],
    resid: &mut [f64],
    bt: &[f64],
    mu: &[f64],
    n: usize,
    rows: &[(usize, &[f64])],
) {
    let m = rows.len();
    let d = mu.len();
    let fits = rows
        .iter()
        .all(|(dim, h)| h.len() == n && (dim + 1) * n <= d);
    if !fits || s.len() < m * m || resid.len() < m || bt.len() < d * m {
        return;
    }
    dispatch!(Path::best(), innovation(s, resid, bt, mu, n, rows));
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
    /// `out` arrives empty. True if every diagonal entry is finite.
    #[inline(always)]
    pub(super) fn minus_gram(
        out: &mut Vec<f64>,
        sig: &[f64],
        ct: &[f64],
        d: usize,
        m: usize,
    ) -> bool {
        out.extend_from_slice(sig);
        let mut finite = true;
        for j in 0..d {
            let o = &mut out[j * d + j..(j + 1) * d];
            for k in 0..m {
                let c = &ct[k * d + j..(k + 1) * d];
                axpy(o, -c[0], c);
            }
            finite &= o[0].is_finite();
        }
        for j in 0..d {
            for i in 0..j {
                out[j * d + i] = out[i * d + j];
            }
        }
        finite
    }

    #[inline(always)]
    pub(super) fn combination_rows(
        bt: &mut [f64],
        cols: &[f64],
        d: usize,
        base: usize,
        rows: &[(usize, &[f64])],
    ) {
        for &(r, h) in rows {
            let out = &mut bt[r * d..(r + 1) * d];
            out.fill(0.0);
            for (i, &a) in h.iter().enumerate() {
                axpy(out, a, &cols[(base + i) * d..(base + i + 1) * d]);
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
    pub(super) fn add_columns(y: &mut [f64], x: &[f64], cols: &[f64], v: &[f64]) -> bool {
        y.copy_from_slice(x);
        let d = y.len();
        for (k, &a) in v.iter().enumerate() {
            axpy(y, a, &cols[k * d..(k + 1) * d]);
        }
        y.iter().all(|x| x.is_finite())
    }

    #[inline(always)]
    pub(super) fn innovation(
        s: &mut [f64],
        resid: &mut [f64],
        bt: &[f64],
        mu: &[f64],
        n: usize,
        rows: &[(usize, &[f64])],
    ) {
        innovation_with(s, resid, bt, mu, n, rows, dot);
    }

    /// [`super::innovation`]'s loops around the dot product `dot` of a path (inlined into that
    /// path's code: a call per dot product would cost more than the product).
    #[inline(always)]
    pub(super) fn innovation_with(
        s: &mut [f64],
        resid: &mut [f64],
        bt: &[f64],
        mu: &[f64],
        n: usize,
        rows: &[(usize, &[f64])],
        dot: impl Fn(&[f64], &[f64]) -> f64,
    ) {
        let (m, d) = (rows.len(), mu.len());
        for (r2, &(dim, h)) in rows.iter().enumerate() {
            let b = dim * n;
            for r in r2..m {
                s[r2 * m + r] += dot(&bt[r * d + b..r * d + b + n], h);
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
    pub(super) unsafe fn minus_gram(
        out: &mut Vec<f64>,
        sig: &[f64],
        ct: &[f64],
        d: usize,
        m: usize,
    ) -> bool {
        super::portable::minus_gram(out, sig, ct, d, m)
    }

    /// # Safety
    /// The CPU must support AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn combination_rows(
        bt: &mut [f64],
        cols: &[f64],
        d: usize,
        base: usize,
        rows: &[(usize, &[f64])],
    ) {
        super::portable::combination_rows(bt, cols, d, base, rows);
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
    pub(super) unsafe fn add_columns(y: &mut [f64], x: &[f64], cols: &[f64], v: &[f64]) -> bool {
        super::portable::add_columns(y, x, cols, v)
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
        mu: &[f64],
        n: usize,
        rows: &[(usize, &[f64])],
    ) {
        super::portable::innovation(s, resid, bt, mu, n, rows);
    }
}

/// Explicit AVX-512 code of the kernels.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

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

    /// 8×8 tiles of the lower triangle, each kept in registers while all m terms are applied
    /// (two tiles of one column block at a time, so each broadcast coefficient feeds two
    /// multiply-adds), then stored once; off-diagonal tiles are also stored transposed into the
    /// upper triangle (an in-register transpose, so no strided reads). Before each pair, the
    /// lines it will store into are requested (prefetch for writing), so their fetches overlap
    /// the arithmetic: the output is larger than L1. True if every diagonal entry is finite.
    ///
    /// # Safety
    /// The CPU must support AVX-512F; `sig.len() == d²`, `ct.len() ≥ d·m`; `out` arrives empty.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn minus_gram(
        out: &mut Vec<f64>,
        sig: &[f64],
        ct: &[f64],
        d: usize,
        m: usize,
    ) -> bool {
        out.reserve(d * d);
        let o = out.as_mut_ptr();
        let s = sig.as_ptr();
        let blocks = d.div_ceil(L);
        let c = ct.as_ptr();
        let mut finite = true;
        for jb in 0..blocks {
            let j0 = jb * L;
            let cols = (d - j0).min(L);
            let mut ib = jb;
            while ib < blocks {
                let i0 = ib * L;
                if ib + 1 < blocks {
                    // Tiles ib (full) and ib + 1.
                    let mask1 = lanes(d - i0 - L);
                    prefetch_pair(o, d, i0, (d - i0).min(2 * L), j0);
                    let mut a0 = load_tile(s, d, i0, j0, cols, 0xff);
                    let mut a1 = load_tile(s, d, i0 + L, j0, cols, mask1);
                    // Only the last column block can be narrower than 8, and its only tile is
                    // the single diagonal one below: here cols == 8.
                    for k in 0..m {
                        let ck = c.add(k * d);
                        let p0 = _mm512_loadu_pd(ck.add(i0));
                        let p1 = _mm512_maskz_loadu_pd(mask1, ck.add(i0 + L));
                        for jj in 0..L {
                            let a = _mm512_set1_pd(*ck.add(j0 + jj));
                            a0[jj] = _mm512_fnmadd_pd(a, p0, a0[jj]);
                            a1[jj] = _mm512_fnmadd_pd(a, p1, a1[jj]);
                        }
                    }
                    finite &= store_tile(o, d, i0, j0, cols, ib == jb, &a0);
                    store_tile(o, d, i0 + L, j0, cols, false, &a1);
                    ib += 2;
                } else {
                    let mask = lanes(d - i0);
                    let mut a0 = load_tile(s, d, i0, j0, cols, mask);
                    for k in 0..m {
                        let ck = c.add(k * d);
                        let p0 = _mm512_maskz_loadu_pd(mask, ck.add(i0));
                        for (jj, acc) in a0.iter_mut().enumerate().take(cols) {
                            *acc = _mm512_fnmadd_pd(_mm512_set1_pd(*ck.add(j0 + jj)), p0, *acc);
                        }
                    }
                    finite &= store_tile(o, d, i0, j0, cols, ib == jb, &a0);
                    ib += 1;
                }
            }
        }
        // Every element was written: lower tiles in full, upper ones by mirror or transpose.
        out.set_len(d * d);
        finite
    }

    /// Prefetch for writing: the lines of columns j0..j0+8, rows i0..i0+rows (the tiles) and of
    /// columns i0..i0+rows, rows j0..j0+8 (their transposes).
    #[inline(always)]
    unsafe fn prefetch_pair(o: *mut f64, d: usize, i0: usize, rows: usize, j0: usize) {
        for jj in 0..L {
            let p = o.add((j0 + jj) * d + i0) as *const i8;
            _mm_prefetch::<_MM_HINT_ET0>(p);
            _mm_prefetch::<_MM_HINT_ET0>(p.wrapping_add(64));
            _mm_prefetch::<_MM_HINT_ET0>(p.wrapping_add(8 * rows - 1));
        }
        for ii in 0..rows {
            let p = o.add((i0 + ii) * d + j0) as *const i8;
            _mm_prefetch::<_MM_HINT_ET0>(p);
            _mm_prefetch::<_MM_HINT_ET0>(p.wrapping_add(8 * L - 1));
        }
    }

    /// Columns j0..j0+cols, rows i0.. (lanes in `mask`) of the column-major d×d `s`; the other
    /// columns are zero.
    #[inline(always)]
    unsafe fn load_tile(
        s: *const f64,
        d: usize,
        i0: usize,
        j0: usize,
        cols: usize,
        mask: __mmask8,
    ) -> [__m512d; L] {
        let mut t = [_mm512_setzero_pd(); L];
        for (jj, v) in t.iter_mut().enumerate().take(cols) {
            *v = _mm512_maskz_loadu_pd(mask, s.add((j0 + jj) * d + i0));
        }
        t
    }

    /// Stores the lower-triangle tile at rows i0.., columns j0..j0+cols, and its mirror: within
    /// the tile for a diagonal tile, else transposed at rows j0..j0+8, columns i0.. (then
    /// cols == 8, as only the last column block can be narrower and its only tile is diagonal).
    /// For a diagonal tile, true if its diagonal entries are finite (else always true).
    #[inline(always)]
    unsafe fn store_tile(
        o: *mut f64,
        d: usize,
        i0: usize,
        j0: usize,
        cols: usize,
        diagonal: bool,
        acc: &[__m512d; L],
    ) -> bool {
        let rows = (d - i0).min(L);
        let mask = lanes(rows);
        let t = transpose(acc);
        if diagonal {
            // Column jj takes rows < jj from the transpose (the mirror of its lower part), in
            // registers: reading back the masked stores would stall store-to-load forwarding.
            let mut entries = _mm512_setzero_pd();
            for (jj, (a, tr)) in acc.iter().zip(&t).enumerate().take(cols) {
                let column = _mm512_mask_blend_pd(lanes(jj), *a, *tr);
                _mm512_mask_storeu_pd(o.add((j0 + jj) * d + i0), mask, column);
                entries = _mm512_mask_mov_pd(entries, 1 << jj, column);
            }
            all_finite(entries)
        } else {
            for (jj, a) in acc.iter().enumerate() {
                _mm512_mask_storeu_pd(o.add((j0 + jj) * d + i0), mask, *a);
            }
            for (ii, row) in t.iter().enumerate().take(rows) {
                _mm512_storeu_pd(o.add((i0 + ii) * d + j0), *row);
            }
            true
        }
    }

    /// True if every lane is finite: x − x is 0 for finite x, NaN for ±∞ and NaN.
    #[inline(always)]
    unsafe fn all_finite(v: __m512d) -> bool {
        _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(_mm512_sub_pd(v, v), _mm512_setzero_pd()) == 0xff
    }

    /// `t[l][r] = v[r][l]`: the 8×8 transpose in 24 shuffles.
    #[inline(always)]
    unsafe fn transpose(v: &[__m512d; L]) -> [__m512d; L] {
        let a0 = _mm512_unpacklo_pd(v[0], v[1]);
        let a1 = _mm512_unpackhi_pd(v[0], v[1]);
        let a2 = _mm512_unpacklo_pd(v[2], v[3]);
        let a3 = _mm512_unpackhi_pd(v[2], v[3]);
        let a4 = _mm512_unpacklo_pd(v[4], v[5]);
        let a5 = _mm512_unpackhi_pd(v[4], v[5]);
        let a6 = _mm512_unpacklo_pd(v[6], v[7]);
        let a7 = _mm512_unpackhi_pd(v[6], v[7]);
        // 128-bit lanes (0, 2) and (1, 3) of each pair.
        let x0 = _mm512_shuffle_f64x2::<0x88>(a0, a2);
        let y0 = _mm512_shuffle_f64x2::<0xdd>(a0, a2);
        let x1 = _mm512_shuffle_f64x2::<0x88>(a1, a3);
        let y1 = _mm512_shuffle_f64x2::<0xdd>(a1, a3);
        let x4 = _mm512_shuffle_f64x2::<0x88>(a4, a6);
        let y4 = _mm512_shuffle_f64x2::<0xdd>(a4, a6);
        let x5 = _mm512_shuffle_f64x2::<0x88>(a5, a7);
        let y5 = _mm512_shuffle_f64x2::<0xdd>(a5, a7);
        [
            _mm512_shuffle_f64x2::<0x88>(x0, x4),
            _mm512_shuffle_f64x2::<0x88>(x1, x5),
            _mm512_shuffle_f64x2::<0x88>(y0, y4),
            _mm512_shuffle_f64x2::<0x88>(y1, y5),
            _mm512_shuffle_f64x2::<0xdd>(x0, x4),
            _mm512_shuffle_f64x2::<0xdd>(x1, x5),
            _mm512_shuffle_f64x2::<0xdd>(y0, y4),
            _mm512_shuffle_f64x2::<0xdd>(y1, y5),
        ]
    }

    /// Eight rows at a time, through every column, in registers (one pass over `y`).
    ///
    /// # Safety
    /// The CPU must support AVX-512F; `x.len() == y.len()`, `cols.len() ≥ y.len()·v.len()`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn add_columns(y: &mut [f64], x: &[f64], cols: &[f64], v: &[f64]) -> bool {
        let d = y.len();
        let (py, px, pc) = (y.as_mut_ptr(), x.as_ptr(), cols.as_ptr());
        let mut finite = true;
        let mut i = 0;
        while i < d {
            let mask = lanes(d - i);
            let mut acc = _mm512_maskz_loadu_pd(mask, px.add(i));
            for (k, &a) in v.iter().enumerate() {
                let c = _mm512_maskz_loadu_pd(mask, pc.add(k * d + i));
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
        mu: &[f64],
        n: usize,
        rows: &[(usize, &[f64])],
    ) {
        // SAFETY (of the calls): this function requires AVX-512F, as `dot` does.
        super::portable::innovation_with(s, resid, bt, mu, n, rows, |a, b| unsafe { dot(a, b) });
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

    /// Groups of up to four rows: each loaded column chunk feeds every row of the group.
    ///
    /// # Safety
    /// The CPU must support AVX-512F; every row fits in `bt`, every `h` has the same length n,
    /// `cols.len() ≥ (base + n)·d`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn combination_rows(
        bt: &mut [f64],
        cols: &[f64],
        d: usize,
        base: usize,
        rows: &[(usize, &[f64])],
    ) {
        let mut g = 0;
        while g < rows.len() {
            let left = rows.len() - g;
            let group = &rows[g..g + left.min(4)];
            match group.len() {
                1 => rows_group::<1, 8>(bt, cols, d, base, group),
                2 => rows_group::<2, 6>(bt, cols, d, base, group),
                3 => rows_group::<3, 4>(bt, cols, d, base, group),
                _ => rows_group::<4, 4>(bt, cols, d, base, group),
            }
            g += group.len();
        }
    }

    /// G rows, V vectors of each per chunk of rows of the columns.
    #[inline(always)]
    unsafe fn rows_group<const G: usize, const V: usize>(
        bt: &mut [f64],
        cols: &[f64],
        d: usize,
        base: usize,
        rows: &[(usize, &[f64])],
    ) {
        // Columns ahead to prefetch: measured 9 % faster on a 6 × 18 covariance from L2.
        const AHEAD: usize = 4;
        let n = rows[0].1.len();
        let o = bt.as_mut_ptr();
        let c = cols.as_ptr().add(base * d);
        let h: [*const f64; G] = std::array::from_fn(|g| rows[g].1.as_ptr());
        let out: [*mut f64; G] = std::array::from_fn(|g| o.add(rows[g].0 * d));
        let mut r0 = 0;
        while r0 < d {
            let masks: [__mmask8; V] = std::array::from_fn(|v| lanes(d.saturating_sub(r0 + v * L)));
            let mut acc = [[_mm512_setzero_pd(); V]; G];
            for i in 0..n {
                let ci = c.add(i * d + r0);
                for v in 0..V {
                    _mm_prefetch::<_MM_HINT_T0>(ci.wrapping_add(AHEAD * d + v * L) as *const i8);
                }
                let p: [__m512d; V] =
                    std::array::from_fn(|v| _mm512_maskz_loadu_pd(masks[v], ci.add(v * L)));
                for g in 0..G {
                    let a = _mm512_set1_pd(*h[g].add(i));
                    for v in 0..V {
                        acc[g][v] = _mm512_fmadd_pd(a, p[v], acc[g][v]);
                    }
                }
            }
            for g in 0..G {
                for v in 0..V {
                    _mm512_mask_storeu_pd(out[g].add(r0 + v * L), masks[v], acc[g][v]);
                }
            }
            r0 += V * L;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn symmetric(d: usize) -> Vec<f64> {
        let mut a = vec![0.0; d * d];
        for j in 0..d {
            for i in 0..d {
                a[j * d + i] = 1.0 / (1.0 + (i as f64 - j as f64).abs()) + 0.01 * (i * j) as f64;
            }
        }
        a
    }

    fn columns(d: usize, m: usize) -> Vec<f64> {
        (0..d * m)
            .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.1 + (i as f64).sin() * 1e-3)
            .collect()
    }

    fn minus_gram(sig: &[f64], ct: &[f64], d: usize, m: usize) -> Vec<f64> {
        let mut out = Vec::new();
        minus_gram_into(&mut out, sig, ct, d, m);
        out
    }

    fn minus_gram_path(path: Path, sig: &[f64], ct: &[f64], d: usize, m: usize) -> Vec<f64> {
        // A used, too long buffer: its contents must not leak into the result.
        let mut out = vec![f64::NAN; d * d + 3];
        minus_gram_on(path, &mut out, sig, ct, d, m);
        out
    }

    fn same_bits(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    #[test]
    fn gram_update_matches_naive_is_symmetric_and_path_independent() {
        // Sizes around the tile width and the sizes conditioning uses.
        for d in [1, 2, 7, 8, 9, 15, 16, 17, 31, 54, 108] {
            let a = symmetric(d);
            let ct = columns(d, 19);
            for m in [0, 1, 2, 3, 4, 5, 6, 7, 18, 19] {
                let got = minus_gram(&a, &ct, d, m);
                for j in 0..d {
                    for i in 0..d {
                        let mut naive = a[j * d + i];
                        for k in 0..m {
                            naive -= ct[k * d + j] * ct[k * d + i];
                        }
                        let g = got[j * d + i];
                        assert!((g - naive).abs() < 1e-12, "d={d} m={m} ({i},{j})");
                        assert_eq!(g.to_bits(), got[i * d + j].to_bits(), "d={d} m={m}");
                    }
                }
                for path in Path::available() {
                    let other = minus_gram_path(path, &a, &ct, d, m);
                    assert!(same_bits(&got, &other), "d={d} m={m} {path:?}");
                }
            }
        }
    }

    #[test]
    fn gram_update_reports_non_finite_diagonal_entries() {
        // A NaN or ∞ in any column of C reaches the diagonal; huge finite entries overflow it.
        for d in [1, 7, 8, 9, 17, 108] {
            let a = symmetric(d);
            for path in Path::available() {
                let mut out = Vec::new();
                let ok = minus_gram_on(path, &mut out, &a, &columns(d, 3), d, 3);
                assert!(ok, "d={d} {path:?}");
            }
            for (bad, value) in [(0, f64::NAN), (d / 2, f64::INFINITY), (d - 1, 1e200)] {
                let mut ct = columns(d, 3);
                ct[d + bad] = value;
                for path in Path::available() {
                    let mut out = Vec::new();
                    assert!(
                        !minus_gram_on(path, &mut out, &a, &ct, d, 3),
                        "d={d} {path:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn gram_update_ignores_the_upper_triangle() {
        let d = 20;
        let mut a = symmetric(d);
        let ct = columns(d, 6);
        let reference = minus_gram(&a, &ct, d, 6);
        for j in 1..d {
            for i in 0..j {
                a[j * d + i] = f64::NAN;
            }
        }
        for path in Path::available() {
            assert!(
                same_bits(&minus_gram_path(path, &a, &ct, d, 6), &reference),
                "{path:?}"
            );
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
            assert!(add_columns(&mut reference, &x, &cols, &v));
            for i in 0..d {
                let mut y = x[i];
                for (k, &a) in v.iter().enumerate() {
                    y = a.mul_add(cols[k * d + i], y);
                }
                assert_eq!(reference[i].to_bits(), y.to_bits(), "d={d} i={i}");
            }
            for path in Path::available() {
                let mut got = vec![f64::NAN; d];
                assert!(add_columns_on(path, &mut got, &x, &cols, &v), "{path:?}");
                assert!(same_bits(&got, &reference), "d={d} {path:?}");
                if d > 0 {
                    let mut huge = cols.clone();
                    huge[d + d / 2] = f64::INFINITY;
                    assert!(!add_columns_on(path, &mut got, &x, &huge, &v), "{path:?}");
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

    #[test]
    fn grouped_rows_match_single_rows() {
        let d = 54;
        let cols = symmetric(d);
        let hs: Vec<Vec<f64>> = (0..6)
            .map(|g| (0..9).map(|i| (g * 9 + i) as f64 * 0.01 - 0.2).collect())
            .collect();
        for count in 1..=6 {
            let rows: Vec<(usize, &[f64])> = (0..count)
                .map(|g| (count - 1 - g, hs[g].as_slice()))
                .collect();
            let mut reference = vec![0.0; d * count];
            for &(r, h) in &rows {
                combination_rows_on(Path::Portable, &mut reference, &cols, d, 18, &[(r, h)]);
            }
            for path in Path::available() {
                let mut got = vec![9.0; d * count];
                combination_rows_on(path, &mut got, &cols, d, 18, &rows);
                assert!(same_bits(&got, &reference), "{count} rows {path:?}");
            }
        }
    }

    #[test]
    fn combination_matches_naive_and_is_path_independent() {
        for d in [1, 5, 8, 31, 32, 33, 54, 65, 108] {
            let cols = symmetric(d);
            let n = d.min(7);
            let h: Vec<f64> = (0..n).map(|i| 0.5 - 0.3 * i as f64).collect();
            for base in [0, d - n] {
                let mut reference = vec![-3.0; d];
                combination_rows(&mut reference, &cols, d, base, &[(0, &h)]);
                for (r, got) in reference.iter().enumerate() {
                    let e: f64 = (0..n).map(|i| h[i] * cols[(base + i) * d + r]).sum();
                    assert!((got - e).abs() < 1e-12, "d={d} r={r}");
                }
                for path in Path::available() {
                    let mut got = vec![7.0; d + 1];
                    combination_rows_on(path, &mut got, &cols, d, base, &[(0, &h)]);
                    assert_eq!(got[d], 7.0, "wrote past d");
                    assert!(same_bits(&got[..d], &reference), "d={d} {path:?}");
                }
            }
        }
    }
}
