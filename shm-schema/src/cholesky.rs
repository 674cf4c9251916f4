//! A small Cholesky factorisation on packed storage, to check that a covariance received over
//! the wire is positive semi-definite. No external linear algebra: the schema crate stays a leaf.

/// Number of entries of the packed upper triangle of a `k × k` matrix.
pub const fn packed_len(k: usize) -> usize {
    k * (k + 1) / 2
}

/// Index of element `(i, j)` (any order) in the row-major packed upper triangle of a `k × k`
/// matrix: row `r` holds columns `r..k`.
#[inline]
pub const fn packed_index(k: usize, i: usize, j: usize) -> usize {
    let (r, c) = if i <= j { (i, j) } else { (j, i) };
    // rows 0..r hold k + (k-1) + ... + (k-r+1) = r*k - r(r-1)/2 entries
    r * k - r * r.saturating_sub(1) / 2 + (c - r)
}

/// Why a matrix is not positive semi-definite.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("Cholesky pivot {index} is {pivot:e} (tolerance {tolerance:e}); the matrix has a negative eigenvalue — refit the skill or regularise sigma_w")]
pub struct PsdError {
    /// Row/column where the factorisation failed.
    pub index: usize,
    /// The pivot value found there.
    pub pivot: f64,
    /// The tolerance that was applied.
    pub tolerance: f64,
}

/// Checks that the packed symmetric `k × k` matrix `a` is positive semi-definite.
///
/// Factorises `A + δI = UᵀU` with `δ = rel_tol · max(1e-300, max diag)`: a PSD matrix shifted by δ
/// is positive definite, so rounding cannot make a rank-deficient covariance (few
/// demonstrations) fail; a matrix with an eigenvalue below about `−δ` fails at some pivot.
///
/// `scratch` must hold `packed_len(k)` values; it receives the factor `U` in the same packed
/// layout as `a` (row `r` holds columns `r..k`), so no allocation happens here.
///
/// Every entry is computed exactly as the textbook (Cholesky–Banachiewicz) recurrence does:
/// `u_ji = (a_ji − Σ_{m<j} u_mi·u_mj) / u_jj`, the sum accumulated in increasing `m`, without
/// fused multiply-adds. Only the loop order differs: rows are done in panels of four whose sums
/// over the finished rows are accumulated together in register tiles (4 rows × 8 or 16 columns,
/// streaming contiguous row segments of `U`, in chunks that stay in L1), so pivots, errors and
/// accept/reject decisions are bit-identical to the scalar recurrence (a test checks the
/// factor bit for bit against it). No allocation; AVX2 / AVX-512 are used when the CPU has them.
pub fn check_psd_packed(
    k: usize,
    a: &[f64],
    rel_tol: f64,
    scratch: &mut [f64],
) -> Result<(), PsdError> {
    let n = packed_len(k);
    assert!(
        a.len() >= n && scratch.len() >= n,
        "check_psd_packed: {k}x{k} needs {n} values"
    );
    let (a, u) = (&a[..n], &mut scratch[..n]);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the feature (checked just above).
            return unsafe { factor_avx512(k, a, rel_tol, u) };
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports the feature (checked just above).
            return unsafe { factor_avx2(k, a, rel_tol, u) };
        }
    }
    factor::<8>(k, a, rel_tol, u)
}

/// [`factor`] compiled for AVX2. Wider vectors only: no fused multiply-add is ever generated
/// (Rust does not contract `a * b + c`), so the results are the same bits as on any CPU.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn factor_avx2(k: usize, a: &[f64], rel_tol: f64, u: &mut [f64]) -> Result<(), PsdError> {
    factor::<8>(k, a, rel_tol, u)
}

/// [`factor`] compiled for AVX-512 (twice the columns per register tile), same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn factor_avx512(k: usize, a: &[f64], rel_tol: f64, u: &mut [f64]) -> Result<(), PsdError> {
    factor::<16>(k, a, rel_tol, u)
}

/// The factorisation proper; `a` and `u` hold exactly `packed_len(k)` values. `BLOCK` columns of
/// a panel are accumulated together in registers.
#[inline(always)]
fn factor<const BLOCK: usize>(
    k: usize,
    a: &[f64],
    rel_tol: f64,
    u: &mut [f64],
) -> Result<(), PsdError> {
    let max_diag = (0..k).map(|i| a[row_start(k, i)]).fold(0.0_f64, f64::max);
    let delta = rel_tol * max_diag.max(1e-300);
    // The value an empty `Iterator::sum` starts from, so every accumulation below begins exactly
    // like the textbook dot product.
    let zero: f64 = core::iter::empty::<f64>().sum();
    let mut j0 = 0;
    while j0 < k {
        // A panel of rows j0..j0+p. First the partial sums over the finished rows m < j0, for
        // the panel's own columns (`tri`) and for the columns past it (kept in the panel's rows
        // of `u`): one pass over those rows serves the whole panel.
        let p = PANEL.min(k - j0);
        let rest = j0 + p;
        let mut tri = [[zero; PANEL]; PANEL];
        if p == PANEL {
            for r in 0..PANEL {
                let o = row_start(k, j0 + r) + rest - (j0 + r);
                u[o..o + k - rest].fill(zero);
            }
            let mut m0 = 0;
            while m0 < j0 {
                let m1 = (m0 + CHUNK).min(j0);
                tri = tile::<PANEL, PANEL>(u, k, j0, j0, m0..m1, tri);
                let mut i0 = rest;
                while i0 + BLOCK <= k {
                    block::<BLOCK>(u, k, j0, i0, m0..m1);
                    i0 += BLOCK;
                }
                while i0 + 4 <= k {
                    block::<4>(u, k, j0, i0, m0..m1);
                    i0 += 4;
                }
                while i0 < k {
                    block::<1>(u, k, j0, i0, m0..m1);
                    i0 += 1;
                }
                m0 = m1;
            }
        } else {
            // The last, short panel: plain sums over m < j0.
            for (r, t) in tri.iter_mut().enumerate().take(p) {
                for (c, x) in t.iter_mut().enumerate().take(p).skip(r) {
                    *x = tile::<1, 1>(u, k, j0 + r, j0 + c, 0..j0, [[zero]])[0][0];
                }
            }
        }
        // Then row by row: continue every sum with the panel's rows above, in order, and divide.
        for j in j0..rest {
            let r = j - j0;
            let oj = row_start(k, j);
            let (done, row) = u.split_at_mut(oj);
            for i in j..rest {
                let mut s = tri[r][i - j0];
                for m in j0..j {
                    let om = row_start(k, m);
                    s += done[om + i - m] * done[om + j - m];
                }
                row[i - j] = s;
            }
            for m in j0..j {
                let om = row_start(k, m);
                let umj = done[om + j - m];
                let src = &done[om + rest - m..om + k - m];
                for (d, &x) in row[rest - j..k - j].iter_mut().zip(src) {
                    *d += x * umj;
                }
            }
            let len = k - j;
            let (ar, ur) = (&a[oj..oj + len], &mut row[..len]);
            let mut s = ar[0];
            s += delta;
            s -= ur[0];
            if s.is_nan() || s <= 0.0 {
                return Err(PsdError {
                    index: j,
                    pivot: s - delta,
                    tolerance: delta,
                });
            }
            let pivot = s.sqrt();
            ur[0] = pivot;
            for (x, &aji) in ur[1..].iter_mut().zip(&ar[1..]) {
                *x = (aji - *x) / pivot;
            }
        }
        j0 = rest;
    }
    Ok(())
}

/// Rows of the factor computed together.
const PANEL: usize = 4;
/// Finished rows streamed per pass over the columns (small enough to stay in L1).
const CHUNK: usize = 16;

/// Start of row `r` in the packed upper triangle of a `k × k` matrix (column `c` is at
/// `row_start(k, r) + c − r`).
#[inline(always)]
fn row_start(k: usize, r: usize) -> usize {
    r * (2 * k + 1 - r) / 2
}

/// Continues `acc[r][l] += u_{m,i0+l} · u_{m,j0+r}` over the rows `m` in `ms`, in order.
#[inline(always)]
fn tile<const R: usize, const W: usize>(
    u: &[f64],
    k: usize,
    j0: usize,
    i0: usize,
    ms: core::ops::Range<usize>,
    mut acc: [[f64; W]; R],
) -> [[f64; W]; R] {
    for m in ms {
        let om = row_start(k, m) - m;
        let b: &[f64; R] = u[om + j0..om + j0 + R].try_into().expect("R rows");
        let row: &[f64; W] = u[om + i0..om + i0 + W].try_into().expect("W columns");
        for (acc_r, &umj) in acc.iter_mut().zip(b) {
            for (s, &x) in acc_r.iter_mut().zip(row) {
                *s += x * umj;
            }
        }
    }
    acc
}

/// [`tile`] for the panel's rows `j0..j0+PANEL` and the columns `i0..i0+W` past the panel, with
/// the running sums kept in those rows of `u`.
#[inline(always)]
fn block<const W: usize>(
    u: &mut [f64],
    k: usize,
    j0: usize,
    i0: usize,
    ms: core::ops::Range<usize>,
) {
    let at = |r: usize| row_start(k, j0 + r) + i0 - (j0 + r);
    let mut acc = [[0.0; W]; PANEL];
    for (r, a) in acc.iter_mut().enumerate() {
        a.copy_from_slice(&u[at(r)..at(r) + W]);
    }
    let acc = tile::<PANEL, W>(u, k, j0, i0, ms, acc);
    for (r, a) in acc.iter().enumerate() {
        u[at(r)..at(r) + W].copy_from_slice(a);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pack(m: &[Vec<f64>]) -> Vec<f64> {
        let k = m.len();
        let mut out = vec![0.0; packed_len(k)];
        for i in 0..k {
            for j in i..k {
                out[packed_index(k, i, j)] = m[i][j];
            }
        }
        out
    }

    #[test]
    fn packed_index_is_dense_and_symmetric() {
        let k = 5;
        let mut seen = vec![false; packed_len(k)];
        for i in 0..k {
            for j in i..k {
                let idx = packed_index(k, i, j);
                assert!(!seen[idx]);
                seen[idx] = true;
                assert_eq!(idx, packed_index(k, j, i));
            }
        }
        assert!(seen.iter().all(|&s| s));
    }

    /// The scalar recurrence the blocked version must reproduce bit for bit: row-major lower
    /// factor, one dot product per entry.
    fn reference(k: usize, a: &[f64], rel_tol: f64, l: &mut [f64]) -> Result<(), PsdError> {
        let max_diag = (0..k)
            .map(|i| a[packed_index(k, i, i)])
            .fold(0.0_f64, f64::max);
        let delta = rel_tol * max_diag.max(1e-300);
        let row = |i: usize| i * (i + 1) / 2;
        for i in 0..k {
            let ri = row(i);
            for j in 0..=i {
                let rj = row(j);
                let mut s = a[packed_index(k, i, j)];
                if i == j {
                    s += delta;
                }
                let (li, lj) = (&l[ri..ri + j], &l[rj..rj + j]);
                s -= li.iter().zip(lj).map(|(x, y)| x * y).sum::<f64>();
                if i == j {
                    if s.is_nan() || s <= 0.0 {
                        return Err(PsdError {
                            index: i,
                            pivot: s - delta,
                            tolerance: delta,
                        });
                    }
                    l[ri + i] = s.sqrt();
                } else {
                    l[ri + j] = s / l[rj + j];
                }
            }
        }
        Ok(())
    }

    /// A deterministic pseudo-random stream in [-1, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// `B Bᵀ` packed, with `B` a `k × r` random matrix (rank `min(k, r)`), plus `shift · I`.
    fn gram(k: usize, r: usize, shift: f64, rng: &mut Lcg) -> Vec<f64> {
        let b: Vec<f64> = (0..k * r).map(|_| rng.next()).collect();
        let mut out = vec![0.0; packed_len(k)];
        for i in 0..k {
            for j in i..k {
                let mut s = 0.0;
                for c in 0..r {
                    s += b[i * r + c] * b[j * r + c];
                }
                if i == j {
                    s += shift;
                }
                out[packed_index(k, i, j)] = s;
            }
        }
        out
    }

    #[test]
    fn blocked_factor_is_bit_identical_to_the_scalar_recurrence() {
        let mut rng = Lcg(7);
        let (mut cases, mut accepted) = (0, 0);
        for &k in &[1, 2, 3, 4, 5, 15, 16, 17, 31, 54, 64, 108, 129] {
            for &(rank, shift) in &[
                (k + 3, 0.0),   // full rank
                (k / 2, 0.0),   // rank deficient: passes thanks to δ
                (k / 3, -1e-3), // slightly indefinite
                (k, -0.5),      // clearly indefinite
                (k / 2, -1e-12),
            ] {
                let a = gram(k, rank.max(1), shift, &mut rng);
                let n = packed_len(k);
                let (mut u, mut l) = (vec![0.0; n], vec![0.0; n]);
                let want = reference(k, &a, 1e-9, &mut l);
                // every code path the dispatch may take on this machine
                let mut paths: Vec<Result<(), PsdError>> = vec![factor::<8>(k, &a, 1e-9, &mut u)];
                #[cfg(target_arch = "x86_64")]
                {
                    if std::is_x86_feature_detected!("avx2") {
                        let mut v = vec![0.0; n];
                        // SAFETY: the CPU supports the feature.
                        paths.push(unsafe { factor_avx2(k, &a, 1e-9, &mut v) });
                        assert!(paths[0] != Ok(()) || v == u, "k {k}: avx2 factor differs");
                    }
                    if std::is_x86_feature_detected!("avx512f") {
                        let mut v = vec![0.0; n];
                        // SAFETY: the CPU supports the feature.
                        paths.push(unsafe { factor_avx512(k, &a, 1e-9, &mut v) });
                        assert!(paths[0] != Ok(()) || v == u, "k {k}: avx512 factor differs");
                    }
                }
                let mut v = vec![0.0; n];
                paths.push(check_psd_packed(k, &a, 1e-9, &mut v));
                for p in &paths[1..] {
                    assert_eq!(format!("{p:?}"), format!("{:?}", paths[0]), "k {k}");
                }
                let got = paths[0];
                match (got, want) {
                    (Ok(()), Ok(())) => {
                        accepted += 1;
                        for i in 0..k {
                            for j in 0..=i {
                                let (x, y) = (u[packed_index(k, j, i)], l[i * (i + 1) / 2 + j]);
                                assert_eq!(x.to_bits(), y.to_bits(), "k {k} ({i},{j})");
                            }
                        }
                    }
                    (Err(g), Err(w)) => {
                        assert_eq!(g.index, w.index, "k {k}");
                        assert_eq!(g.pivot.to_bits(), w.pivot.to_bits(), "k {k}");
                        assert_eq!(g.tolerance.to_bits(), w.tolerance.to_bits(), "k {k}");
                    }
                    (g, w) => panic!("k {k} rank {rank} shift {shift}: {g:?} vs {w:?}"),
                }
                cases += 1;
            }
        }
        assert_eq!(cases, 65);
        assert!(
            (20..=45).contains(&accepted),
            "{accepted} of {cases} accepted"
        );
    }

    #[test]
    fn psd_checks() {
        let mut scratch = vec![0.0; 64];
        let pd = pack(&[
            vec![4.0, 2.0, 0.0],
            vec![2.0, 3.0, 0.5],
            vec![0.0, 0.5, 1.0],
        ]);
        assert!(check_psd_packed(3, &pd, 1e-9, &mut scratch).is_ok());
        // rank one (semi-definite): v vᵀ
        let v = [1.0, 2.0, 3.0];
        let r1: Vec<Vec<f64>> = (0..3)
            .map(|i| (0..3).map(|j| v[i] * v[j]).collect())
            .collect();
        assert!(check_psd_packed(3, &pack(&r1), 1e-9, &mut scratch).is_ok());
        // indefinite: eigenvalues 3 and -1
        let ind = pack(&[vec![1.0, 2.0], vec![2.0, 1.0]]);
        let err = check_psd_packed(2, &ind, 1e-9, &mut scratch).unwrap_err();
        assert_eq!(err.index, 1);
        assert!(err.pivot < 0.0);
        // zero matrix is PSD
        assert!(check_psd_packed(2, &[0.0; 3], 1e-9, &mut scratch).is_ok());
    }
}
