//! Normalised Gaussian radial basis functions over the phase z ∈ [0, 1] (METHOD.md §4).

use nalgebra::DMatrix;

use crate::{PrompError, MAX_BASIS};

/// `n` Gaussian RBFs `exp(−(z − c_i)² / (2h))` with centres evenly spaced on [0, 1] from end to
/// end, `c_i = i/(n−1)` (`n = 1` → centre 0.5), normalised so they sum to one at every phase: the
/// standard formulation (Paraschos et al.; the Python `movement_primitives` package), with a basis
/// function on the start and one on the goal.
///
/// Centres at the midpoints of n equal intervals, `(i + ½)/n`, were tried: the fit error then
/// falls at every step of the basis count on the LASA shapes (with end-to-end centres it rises
/// once, JShape_2 from 8 to 9 functions, +5 %), but with 18 functions it is 2–8 % higher on every
/// bundled LASA shape (mean 0.115 vs 0.110 mm) and the ends, where skills start and are
/// conditioned on goals, have no basis function of their own.
///
/// Because the basis is normalised, adding a constant `c` to every weight of a dimension adds
/// exactly `c` to that dimension's trajectory (used by [`crate::ProMp::shifted`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Basis {
    /// Number of basis functions, `1..=MAX_BASIS`.
    pub n: usize,
    /// Width h (a variance in phase units; the paper uses 0.01).
    pub width: f64,
}

/// Centre of basis function `i` of `n`: `i/(n−1)` (0.5 for a single function).
#[inline]
pub(crate) fn centre(i: usize, n: usize) -> f64 {
    if n == 1 {
        0.5
    } else {
        i as f64 * spacing(n)
    }
}

/// Distance between neighbouring centres (a multiplication per centre instead of a division).
#[inline]
fn spacing(n: usize) -> f64 {
    1.0 / (n.max(2) - 1) as f64
}

/// Evaluates the normalised basis and its derivative d/dz at `z` into `phi[..n]`, `dphi[..n]`.
///
/// The single implementation shared by [`Basis`], [`crate::ProMp`] and [`crate::Evaluator`], so
/// that all of them produce bit-identical numbers. No allocation, no panic (callers guarantee
/// `1 <= n <= phi.len()`, `n <= dphi.len()`).
///
/// Why it needs only three exponentials: with evenly spaced centres, the ratio of neighbouring
/// Gaussians is itself a Gaussian-ratio that changes by the constant factor `q = exp(−Δ²/h)` per
/// step. Starting at the nearest centre (value 1, since the normalisation makes the common
/// factor irrelevant) every other value is a product of factors ≤ 1, so nothing overflows and
/// the sum never underflows, whatever the width. The relative error against direct
/// exponentials grows by a few ulp per step (absolute error ≤ 1e-15 on values that sum to 1).
#[inline]
pub(crate) fn eval_into(n: usize, width: f64, z: f64, phi: &mut [f64], dphi: &mut [f64]) {
    let inv_h = 1.0 / width;
    if n == 0 {
        return;
    }
    if n == 1 {
        phi[0] = 1.0;
        dphi[0] = 0.0;
        return;
    }
    let step = spacing(n);
    // Nearest centre; `as usize` saturates (negative and NaN → 0).
    let k = ((z * (n - 1) as f64).round().max(0.0) as usize).min(n - 1);
    let dk = z - centre(k, n);
    let half_inv_h = 0.5 * inv_h;
    let q = libm::exp(-step * step * inv_h);
    phi[k] = 1.0;
    // Upwards: g_{i+1} = g_i · r_i, r_i = exp(−(Δ² − 2Δ d_i)/(2h)), r_{i+1} = r_i · q.
    let mut r = libm::exp(-(step * step - 2.0 * step * dk) * half_inv_h);
    for i in (k + 1)..n {
        phi[i] = phi[i - 1] * r;
        r *= q;
    }
    // Downwards: g_{i−1} = g_i · s_i, s_i = exp(−(Δ² + 2Δ d_i)/(2h)), s_{i−1} = s_i · q.
    let mut s_down = libm::exp(-(step * step + 2.0 * step * dk) * half_inv_h);
    for i in (0..k).rev() {
        phi[i] = phi[i + 1] * s_down;
        s_down *= q;
    }
    let mut s = 0.0;
    let mut ds = 0.0;
    for i in 0..n {
        let d = z - centre(i, n);
        let dg = -d * inv_h * phi[i];
        dphi[i] = dg;
        s += phi[i];
        ds += dg;
    }
    // s >= 1 because the nearest centre contributes 1.
    let inv_s = 1.0 / s;
    let ds_over_s = ds * inv_s;
    for i in 0..n {
        let p = phi[i] * inv_s;
        // d/dz (g/s) = g'/s − (g/s)(s'/s)
        dphi[i] = dphi[i] * inv_s - p * ds_over_s;
        phi[i] = p;
    }
}

impl Basis {
    /// A basis of `n` functions of width `width`. Errors if `n` is outside `1..=MAX_BASIS` or the
    /// width is not positive and finite.
    pub fn new(n: usize, width: f64) -> Result<Basis, PrompError> {
        let b = Basis { n, width };
        b.validate()?;
        Ok(b)
    }

    /// Checks the invariants [`Basis::new`] enforces (for a basis built by struct literal).
    pub fn validate(&self) -> Result<(), PrompError> {
        if self.n == 0 || self.n > MAX_BASIS {
            return Err(PrompError::BasisCount {
                n: self.n,
                max: MAX_BASIS,
            });
        }
        if !(self.width.is_finite() && self.width > 0.0) {
            return Err(PrompError::BasisWidth { width: self.width });
        }
        Ok(())
    }

    /// Centres of the basis functions, `i/(n−1)`: the first at 0, the last at 1.
    pub fn centres(&self) -> Vec<f64> {
        (0..self.n).map(|i| centre(i, self.n)).collect()
    }

    /// Normalised basis values φ(z) into `out[..n]` (no allocation). `out` shorter than `n`
    /// receives only its first `out.len()` values.
    pub fn values(&self, z: f64, out: &mut [f64]) {
        let (phi, _) = self.eval(z);
        let m = self.n.min(MAX_BASIS).min(out.len());
        out[..m].copy_from_slice(&phi[..m]);
    }

    /// Derivatives dφ/dz of the normalised basis into `out[..n]` (no allocation).
    pub fn derivatives(&self, z: f64, out: &mut [f64]) {
        let (_, dphi) = self.eval(z);
        let m = self.n.min(MAX_BASIS).min(out.len());
        out[..m].copy_from_slice(&dphi[..m]);
    }

    /// Values and derivatives at once into fixed arrays (no allocation).
    pub fn eval(&self, z: f64) -> ([f64; MAX_BASIS], [f64; MAX_BASIS]) {
        let mut phi = [0.0; MAX_BASIS];
        let mut dphi = [0.0; MAX_BASIS];
        eval_into(self.n.min(MAX_BASIS), self.width, z, &mut phi, &mut dphi);
        (phi, dphi)
    }

    /// The T×n design matrix Φ with row t = φ(`phases[t]`)ᵀ.
    pub fn matrix(&self, phases: &[f64]) -> DMatrix<f64> {
        self.matrix_of(phases, false)
    }

    /// The T×n matrix of derivatives dφ/dz at `phases`.
    pub fn derivative_matrix(&self, phases: &[f64]) -> DMatrix<f64> {
        self.matrix_of(phases, true)
    }

    /// T×n matrix of the values (or, with `derivative`, the derivatives) at `phases`.
    fn matrix_of(&self, phases: &[f64], derivative: bool) -> DMatrix<f64> {
        let n = self.n.min(MAX_BASIS);
        let mut m = DMatrix::zeros(phases.len(), n);
        for (r, &z) in phases.iter().enumerate() {
            let (phi, dphi) = self.eval(z);
            let row = if derivative { &dphi } else { &phi };
            for i in 0..n {
                m[(r, i)] = row[i];
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalised_and_derivative_matches_finite_difference() {
        let b = Basis::new(18, 0.01).unwrap();
        for k in 0..=50 {
            let z = k as f64 / 50.0;
            let (phi, dphi) = b.eval(z);
            let s: f64 = phi[..18].iter().sum();
            assert!((s - 1.0).abs() < 1e-14, "sum {s}");
            let ds: f64 = dphi[..18].iter().sum();
            assert!(ds.abs() < 1e-10, "derivative sum {ds}");
            let e = 1e-6;
            let (p1, _) = b.eval(z + e);
            let (p0, _) = b.eval(z - e);
            for i in 0..18 {
                let fd = (p1[i] - p0[i]) / (2.0 * e);
                assert!(
                    (fd - dphi[i]).abs() < 1e-5 * (1.0 + fd.abs()),
                    "i={i} z={z}"
                );
            }
        }
    }

    #[test]
    fn matches_direct_exponentials() {
        for (n, h) in [(2, 0.01), (18, 0.01), (12, 0.01), (64, 0.001), (5, 0.3)] {
            let b = Basis::new(n, h).unwrap();
            for k in -20..=120 {
                let z = k as f64 / 100.0;
                let g: Vec<f64> = (0..n)
                    .map(|i| (-(z - b.centres()[i]).powi(2) / (2.0 * h)).exp())
                    .collect();
                let s: f64 = g.iter().sum();
                let (phi, _) = b.eval(z);
                for i in 0..n {
                    let want = g[i] / s;
                    assert!(
                        (phi[i] - want).abs() <= 1e-15 + 1e-12 * want,
                        "n={n} z={z} i={i} {} {want}",
                        phi[i]
                    );
                }
            }
        }
    }

    #[test]
    fn centres_span_start_to_goal_and_values_are_known() {
        let b = Basis::new(5, 0.01).unwrap();
        assert_eq!(b.centres(), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        // Three centres 0, ½, 1 and h = 0.1, written out: at z = ¼ the first two functions are
        // equally far (¼) from z, the third ¾.
        let b = Basis::new(3, 0.1).unwrap();
        let near = (-0.0625f64 / 0.2).exp();
        let far = (-0.5625f64 / 0.2).exp();
        let s = 2.0 * near + far;
        let (phi, _) = b.eval(0.25);
        for (got, want) in phi[..3].iter().zip([near / s, near / s, far / s]) {
            assert!((got - want).abs() < 1e-15, "{got} {want}");
        }
        // On the goal the last function is the largest.
        let (phi, _) = b.eval(1.0);
        assert!(phi[2] > phi[1] && phi[1] > phi[0]);
    }

    #[test]
    fn single_basis_is_constant_one() {
        let b = Basis::new(1, 0.01).unwrap();
        let (phi, dphi) = b.eval(0.1);
        assert_eq!(phi[0], 1.0);
        assert_eq!(dphi[0], 0.0);
        assert_eq!(b.centres(), vec![0.5]);
    }

    #[test]
    fn tiny_width_does_not_underflow() {
        let b = Basis::new(4, 1e-9).unwrap();
        let (phi, _) = b.eval(0.5);
        let s: f64 = phi[..4].iter().sum();
        assert!((s - 1.0).abs() < 1e-12 && phi[..4].iter().all(|v| v.is_finite()));
    }

    #[test]
    fn rejects_bad_counts_and_widths() {
        assert!(matches!(
            Basis::new(0, 0.01),
            Err(PrompError::BasisCount { .. })
        ));
        assert!(matches!(
            Basis::new(65, 0.01),
            Err(PrompError::BasisCount { .. })
        ));
        assert!(matches!(
            Basis::new(5, 0.0),
            Err(PrompError::BasisWidth { .. })
        ));
        assert!(matches!(
            Basis::new(5, f64::NAN),
            Err(PrompError::BasisWidth { .. })
        ));
    }
}
