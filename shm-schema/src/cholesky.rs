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
/// Factorises `A + δI` with `δ = rel_tol · max(1e-300, max diag)`: a PSD matrix shifted by δ is
/// positive definite, so rounding cannot make a rank-deficient covariance (few demonstrations)
/// fail; a matrix with an eigenvalue below about `−δ` fails at some pivot. `scratch` must hold
/// `packed_len(k)` values (the lower factor, row-major).
pub fn check_psd_packed(
    k: usize,
    a: &[f64],
    rel_tol: f64,
    scratch: &mut [f64],
) -> Result<(), PsdError> {
    debug_assert!(a.len() >= packed_len(k) && scratch.len() >= packed_len(k));
    let max_diag = (0..k)
        .map(|i| a[packed_index(k, i, i)])
        .fold(0.0_f64, f64::max);
    let delta = rel_tol * max_diag.max(1e-300);
    // lower factor, row-major: row i starts at i(i+1)/2 and holds columns 0..=i
    let row = |i: usize| i * (i + 1) / 2;
    for i in 0..k {
        let ri = row(i);
        for j in 0..=i {
            let rj = row(j);
            let mut s = a[packed_index(k, i, j)];
            if i == j {
                s += delta;
            }
            // dot product of the already computed parts of rows i and j
            let (li, lj) = (&scratch[ri..ri + j], &scratch[rj..rj + j]);
            s -= li.iter().zip(lj).map(|(x, y)| x * y).sum::<f64>();
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return Err(PsdError {
                        index: i,
                        pivot: s - delta,
                        tolerance: delta,
                    });
                }
                scratch[ri + i] = s.sqrt();
            } else {
                scratch[ri + j] = s / scratch[rj + j];
            }
        }
    }
    Ok(())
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
