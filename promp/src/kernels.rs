//! Small dense kernels of the conditioning update, written so the compiler vectorises them.
//!
//! Each kernel has one generic body; on x86-64 CPUs with AVX2 the same body is compiled a second
//! time with AVX2 enabled and picked at run time. Only IEEE multiplications and additions are
//! used, in the same order in both versions (no fused multiply-add), so results are bit-identical
//! on every machine.

/// `sig − Cᵀ C` for the column-major d×d matrix `sig`, where `ct` holds m columns `ct_k` of
/// length d (`Cᵀ = [ct_0 … ct_{m−1}]`), written into a new vector in one pass per column (no
/// separate copy of `sig`).
///
/// Only the lower triangle (i ≥ j) is computed; the upper triangle is copied from it, so the
/// result is exactly symmetric (the upper triangle of `sig` is not read).
pub(crate) fn minus_gram(sig: &[f64], ct: &[f64], d: usize, m: usize) -> Vec<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the running CPU supports AVX2, checked just above.
            return unsafe { minus_gram_avx2(sig, ct, d, m) };
        }
    }
    minus_gram_body(sig, ct, d, m)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn minus_gram_avx2(sig: &[f64], ct: &[f64], d: usize, m: usize) -> Vec<f64> {
    minus_gram_body(sig, ct, d, m)
}

#[inline(always)]
fn minus_gram_body(sig: &[f64], ct: &[f64], d: usize, m: usize) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::with_capacity(d * d);
    if sig.len() < d * d || ct.len() < d * m {
        out.extend_from_slice(sig);
        return out;
    }
    let col = |k: usize| &ct[k * d..(k + 1) * d];
    let zero = vec![0.0; d];
    for j in 0..d {
        // Upper part (rows < j): already computed as row j of the earlier columns.
        for i in 0..j {
            let v = out[i * d + j];
            out.push(v);
        }
        // Lower part (rows ≥ j): copy the column and subtract up to four rank-one terms.
        let s = &sig[j * d + j..(j + 1) * d];
        let k0 = m.min(4);
        let c: [&[f64]; 4] = [
            if k0 > 0 { &col(0)[j..] } else { &zero[j..] },
            if k0 > 1 { &col(1)[j..] } else { &zero[j..] },
            if k0 > 2 { &col(2)[j..] } else { &zero[j..] },
            if k0 > 3 { &col(3)[j..] } else { &zero[j..] },
        ];
        let a = [c[0][0], c[1][0], c[2][0], c[3][0]];
        out.extend(s.iter().zip(c[0]).zip(c[1]).zip(c[2]).zip(c[3]).map(
            |((((x, p0), p1), p2), p3)| x - ((a[0] * p0 + a[1] * p1) + (a[2] * p2 + a[3] * p3)),
        ));
        let o = &mut out[j * d + j..(j + 1) * d];
        let mut k = k0;
        while k + 4 <= m {
            let (c0, c1, c2, c3) = (
                &col(k)[j..],
                &col(k + 1)[j..],
                &col(k + 2)[j..],
                &col(k + 3)[j..],
            );
            let (a0, a1, a2, a3) = (c0[0], c1[0], c2[0], c3[0]);
            for ((((x, p0), p1), p2), p3) in o.iter_mut().zip(c0).zip(c1).zip(c2).zip(c3) {
                *x -= (a0 * p0 + a1 * p1) + (a2 * p2 + a3 * p3);
            }
            k += 4;
        }
        if k + 2 <= m {
            let (c0, c1) = (&col(k)[j..], &col(k + 1)[j..]);
            let (a0, a1) = (c0[0], c1[0]);
            for ((x, p0), p1) in o.iter_mut().zip(c0).zip(c1) {
                *x -= a0 * p0 + a1 * p1;
            }
            k += 2;
        }
        if k < m {
            let c0 = &col(k)[j..];
            let a0 = c0[0];
            for (x, p0) in o.iter_mut().zip(c0) {
                *x -= a0 * p0;
            }
        }
    }
    out
}

/// `out += Σ_i h[i] · cols[:, base + i]` for i in 0..h.len(), where `cols` is a column-major
/// matrix with columns of length `d` (one row of `H Σ_ω`, using Σ_ω's symmetry).
pub(crate) fn add_combination(out: &mut [f64], cols: &[f64], d: usize, base: usize, h: &[f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the running CPU supports AVX2, checked just above.
            unsafe { add_combination_avx2(out, cols, d, base, h) };
            return;
        }
    }
    add_combination_body(out, cols, d, base, h);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn add_combination_avx2(out: &mut [f64], cols: &[f64], d: usize, base: usize, h: &[f64]) {
    add_combination_body(out, cols, d, base, h);
}

#[inline(always)]
fn add_combination_body(out: &mut [f64], cols: &[f64], d: usize, base: usize, h: &[f64]) {
    let n = h.len();
    if out.len() < d || cols.len() < (base + n) * d {
        return;
    }
    let out = &mut out[..d];
    let col = |i: usize| &cols[(base + i) * d..(base + i + 1) * d];
    let mut i = 0;
    while i + 4 <= n {
        let (c0, c1, c2, c3) = (col(i), col(i + 1), col(i + 2), col(i + 3));
        let (a0, a1, a2, a3) = (h[i], h[i + 1], h[i + 2], h[i + 3]);
        for ((((x, p0), p1), p2), p3) in out.iter_mut().zip(c0).zip(c1).zip(c2).zip(c3) {
            *x += (a0 * p0 + a1 * p1) + (a2 * p2 + a3 * p3);
        }
        i += 4;
    }
    while i < n {
        let (c0, a0) = (col(i), h[i]);
        for (x, p0) in out.iter_mut().zip(c0) {
            *x += a0 * p0;
        }
        i += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_match_naive_and_keep_symmetry() {
        let d = 13;
        let m = 7;
        let ct: Vec<f64> = (0..d * m)
            .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.1)
            .collect();
        let mut a = vec![0.0; d * d];
        for j in 0..d {
            for i in 0..d {
                a[j * d + i] = 1.0 / (1.0 + (i as f64 - j as f64).abs());
            }
        }
        let naive = minus_gram(&a, &ct, d, m);
        // Every remainder path (m mod 4, m < 4, m = 0).
        for mm in [0, 1, 2, 3, 4, 5, 6, 7] {
            let mut naive_m = a.clone();
            for j in 0..d {
                for i in 0..d {
                    for k in 0..mm {
                        naive_m[j * d + i] -= ct[k * d + j] * ct[k * d + i];
                    }
                }
            }
            let got = minus_gram(&a, &ct, d, mm);
            for j in 0..d {
                for i in 0..d {
                    assert!(
                        (got[j * d + i] - naive_m[j * d + i]).abs() < 1e-12,
                        "m={mm}"
                    );
                    assert_eq!(got[j * d + i].to_bits(), got[i * d + j].to_bits(), "m={mm}");
                }
            }
        }
        let h = [0.5, -1.0, 2.0, 0.25, 3.0];
        let mut out = vec![1.0; d];
        add_combination(&mut out, &naive, d, 2, &h);
        for r in 0..d {
            let e: f64 = 1.0 + (0..5).map(|i| h[i] * naive[(2 + i) * d + r]).sum::<f64>();
            assert!((out[r] - e).abs() < 1e-12);
        }
    }
}
