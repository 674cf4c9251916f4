//! The real-time ProMP evaluator: configured once, then `update(z)` every control tick.

use nalgebra::SVector;

use crate::basis::eval_into;
use crate::{Basis, ProMp, PrompError, MAX_BASIS, MAX_DIMS};

/// Evaluates one weight vector's trajectory (position and d/dz) at a phase, allocation-free.
///
/// All storage is inline (`[f64; MAX_DIMS * MAX_BASIS]`), so the value is `Copy` and can live in
/// preallocated real-time state. Uses the same arithmetic as [`ProMp::mean_at`], so results are
/// bit-identical for the same weights.
#[derive(Debug, Clone, Copy)]
pub struct Evaluator {
    n: usize,
    dims: usize,
    width: f64,
    weights: [f64; MAX_DIMS * MAX_BASIS],
}

impl Default for Evaluator {
    fn default() -> Self {
        Evaluator::empty()
    }
}

impl Evaluator {
    /// An unconfigured evaluator: `update` returns zeros until [`Evaluator::configure`] succeeds.
    pub const fn empty() -> Self {
        Evaluator {
            n: 0,
            dims: 0,
            width: 1.0,
            weights: [0.0; MAX_DIMS * MAX_BASIS],
        }
    }

    /// Loads a basis and weights (stacked per dimension, length `dims * basis.n`). Not for the
    /// real-time path only because it validates; it does not allocate either. On error the
    /// evaluator is left unchanged.
    pub fn configure(
        &mut self,
        basis: &Basis,
        dims: usize,
        weights: &[f64],
    ) -> Result<(), PrompError> {
        basis.validate()?;
        if dims == 0 || dims > MAX_DIMS {
            return Err(PrompError::DimsCount {
                dims,
                max: MAX_DIMS,
            });
        }
        let len = dims * basis.n;
        if weights.len() != len {
            return Err(PrompError::Shape {
                what: "weights",
                got: weights.len().to_string(),
                expected: format!("dims*n = {len}"),
            });
        }
        if let Some(index) = weights.iter().position(|v| !v.is_finite()) {
            return Err(PrompError::NonFiniteParameter {
                what: "weights",
                index,
            });
        }
        self.n = basis.n;
        self.dims = dims;
        self.width = basis.width;
        self.weights = [0.0; MAX_DIMS * MAX_BASIS];
        self.weights[..len].copy_from_slice(weights);
        Ok(())
    }

    /// Loads a ProMP's mean weights.
    pub fn configure_mean(&mut self, p: &ProMp) -> Result<(), PrompError> {
        self.configure(&p.basis, p.dims, p.mu_w.as_slice())
    }

    /// True once configured.
    pub fn is_configured(&self) -> bool {
        self.n > 0
    }

    /// Number of configured dimensions (0 when empty).
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Position and d/dz velocity at phase `z`. `z` is clamped to [0, 1] and NaN is treated as 0,
    /// so the output is always finite. Unused dimensions are 0. No allocation, no panic, a fixed
    /// amount of work (`n` exponentials).
    #[inline]
    pub fn update(&mut self, z: f64) -> (SVector<f64, MAX_DIMS>, SVector<f64, MAX_DIMS>) {
        let mut y = SVector::<f64, MAX_DIMS>::zeros();
        let mut dy = SVector::<f64, MAX_DIMS>::zeros();
        let n = self.n.min(MAX_BASIS);
        if n == 0 {
            return (y, dy);
        }
        let z = if z.is_nan() { 0.0 } else { z.clamp(0.0, 1.0) };
        let mut phi = [0.0; MAX_BASIS];
        let mut dphi = [0.0; MAX_BASIS];
        eval_into(n, self.width, z, &mut phi, &mut dphi);
        for d in 0..self.dims.min(MAX_DIMS) {
            let wd = &self.weights[d * n..(d + 1) * n];
            let mut a = 0.0;
            let mut b = 0.0;
            for i in 0..n {
                a += phi[i] * wd[i];
                b += dphi[i] * wd[i];
            }
            y[d] = a;
            dy[d] = b;
        }
        (y, dy)
    }
}
