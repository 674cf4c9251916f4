//! Quality figures of a learned ProMP against its demonstrations (the paper's Figure 5).
//!
//! Errors are Euclidean norms over the *error dimensions*: by default the first
//! `min(3, dims)` dimensions (x, y, z of a task-space pose, so errors are in metres for poses;
//! both dimensions for 2-D handwriting). The log-likelihood uses all dimensions.

use std::borrow::Borrow;

use nalgebra::{Cholesky, DVector};

use crate::{fit_weights, Demo, FitOptions, ProMp, PrompError, MAX_DIMS};

/// Default error dimensions: `0..min(3, dims)`.
pub fn position_dims(dims: usize) -> Vec<usize> {
    (0..dims.min(3)).collect()
}

/// The three figures of [`evaluate`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metrics {
    /// Mean over demos and samples of ‖Φ_t ω_i − τ_i(t)‖ (each demo's own ridge weights).
    pub fit_error_m: f64,
    /// Mean over demos and samples of ‖mean(z_t) − τ_i(t)‖ (the ProMP mean).
    pub reproduction_error_m: f64,
    /// Sum over demos i and samples t of log N(y_it | Ψ_tᵀ μ_ω, Ψ_tᵀ Σ_ω Ψ_t + Σ_y), all dims.
    pub log_likelihood: f64,
    /// `log_likelihood` divided by the total number of samples.
    pub log_likelihood_per_sample: f64,
    /// Total number of samples summed over.
    pub n_samples: usize,
}

fn check(p: &ProMp, demos: &[Demo], err_dims: &[usize]) -> Result<(), PrompError> {
    if demos.is_empty() {
        return Err(PrompError::NoDemos);
    }
    for (i, d) in demos.iter().enumerate() {
        d.validate(i)?;
        if d.dims() != p.dims {
            return Err(PrompError::DimsMismatch {
                demo: i,
                got: d.dims(),
                expected: p.dims,
            });
        }
    }
    if let Some(&d) = err_dims.iter().find(|&&d| d >= p.dims) {
        return Err(PrompError::InvalidOption {
            field: "error dims",
            reason: format!("dimension {d} does not exist (the ProMP has {})", p.dims),
        });
    }
    Ok(())
}

fn dist(a: &[f64], demo: &Demo, row: usize, err_dims: &[usize]) -> f64 {
    err_dims
        .iter()
        .map(|&d| {
            let e = a[d] - demo.y[(row, d)];
            e * e
        })
        .sum::<f64>()
        .sqrt()
}

/// Mean fit error over `err_dims` (see [`Metrics::fit_error_m`]), with each demo's ridge weights.
pub fn fit_error(
    p: &ProMp,
    demos: &[Demo],
    ridge_lambda: f64,
    err_dims: &[usize],
) -> Result<f64, PrompError> {
    mean_error(p, demos, err_dims, |demo| {
        fit_weights(&p.basis, demo, ridge_lambda)
    })
}

/// Mean reproduction error of the ProMP mean over `err_dims` (see
/// [`Metrics::reproduction_error_m`]).
pub fn reproduction_error(
    p: &ProMp,
    demos: &[Demo],
    err_dims: &[usize],
) -> Result<f64, PrompError> {
    mean_error(p, demos, err_dims, |_| Ok(&p.mu_w))
}

/// Mean distance over `err_dims`, across every sample of every demo, between the demo and the
/// trajectory of the weights `weights` gives for it.
fn mean_error<W: Borrow<DVector<f64>>>(
    p: &ProMp,
    demos: &[Demo],
    err_dims: &[usize],
    mut weights: impl FnMut(&Demo) -> Result<W, PrompError>,
) -> Result<f64, PrompError> {
    check(p, demos, err_dims)?;
    let (mut sum, mut count) = (0.0, 0usize);
    let mut y = [0.0; MAX_DIMS];
    let mut dy = [0.0; MAX_DIMS];
    for demo in demos {
        let w = weights(demo)?;
        for (r, &z) in demo.phases().iter().enumerate() {
            ProMp::eval_weights(&p.basis, p.dims, w.borrow().as_slice(), z, &mut y, &mut dy);
            sum += dist(&y, demo, r, err_dims);
            count += 1;
        }
    }
    Ok(sum / count as f64)
}

/// Total log-likelihood of the demos under the marginal (eq. 7) over all dimensions, and the
/// number of samples summed.
pub fn log_likelihood(p: &ProMp, demos: &[Demo]) -> Result<(f64, usize), PrompError> {
    check(p, demos, &[])?;
    let ln2pi = (2.0 * std::f64::consts::PI).ln();
    let (mut sum, mut count) = (0.0, 0usize);
    for demo in demos {
        for (r, &z) in demo.phases().iter().enumerate() {
            let mean = p.mean_at(z);
            let cov = p.cov_at(z);
            let chol = Cholesky::new(cov).ok_or(PrompError::NotPositiveDefinite {
                what: "marginal covariance",
                detail: format!("at phase {z}"),
            })?;
            let e = DVector::from_fn(p.dims, |d, _| demo.y[(r, d)] - mean[d]);
            let sol = chol.solve(&e);
            let maha = e.dot(&sol);
            let logdet: f64 = 2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
            sum += -0.5 * (maha + logdet + p.dims as f64 * ln2pi);
            count += 1;
        }
    }
    Ok((sum, count))
}

/// All figures with the default error dimensions ([`position_dims`]).
pub fn evaluate(p: &ProMp, demos: &[Demo], opts: &FitOptions) -> Result<Metrics, PrompError> {
    evaluate_dims(p, demos, opts, &position_dims(p.dims))
}

/// All figures with explicit error dimensions.
pub fn evaluate_dims(
    p: &ProMp,
    demos: &[Demo],
    opts: &FitOptions,
    err_dims: &[usize],
) -> Result<Metrics, PrompError> {
    let fit_error_m = fit_error(p, demos, opts.ridge_lambda, err_dims)?;
    let reproduction_error_m = reproduction_error(p, demos, err_dims)?;
    let (ll, n) = log_likelihood(p, demos)?;
    Ok(Metrics {
        fit_error_m,
        reproduction_error_m,
        log_likelihood: ll,
        log_likelihood_per_sample: ll / n as f64,
        n_samples: n,
    })
}
