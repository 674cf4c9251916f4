//! Quality figures of a learned ProMP against its demonstrations (the paper's Figure 5).
//!
//! Errors are Euclidean norms over the *error dimensions*: by default the first
//! `min(3, dims)` dimensions (x, y, z of a task-space pose, so errors are in metres for poses;
//! both dimensions for 2-D handwriting). The log-likelihood uses all dimensions.

use std::borrow::Borrow;

use nalgebra::{Cholesky, DVector, Dyn};

use crate::basis::eval_into;
use crate::model::{basis_sum, RidgeCache};
use crate::{Basis, Demo, FitOptions, ProMp, PrompError, MAX_BASIS, MAX_DIMS};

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

/// The normalised basis at every phase of one grid, row-major (T×n), evaluated once and shared
/// by every demonstration sampled on that grid (the pipeline puts all of them on one).
struct BasisRows {
    phases: Vec<f64>,
    n: usize,
    values: Vec<f64>,
}

impl BasisRows {
    fn new(basis: &Basis, phases: Vec<f64>) -> BasisRows {
        let n = basis.n.min(MAX_BASIS);
        let mut values = vec![0.0; phases.len() * n];
        let mut dphi = [0.0; MAX_BASIS];
        for (row, &z) in values.chunks_exact_mut(n).zip(&phases) {
            eval_into(n, basis.width, z, row, &mut dphi);
        }
        BasisRows { phases, n, values }
    }

    /// These rows for `phases`: kept if they are the grid's, evaluated anew otherwise.
    fn update<'a>(
        this: &'a mut Option<BasisRows>,
        basis: &Basis,
        phases: Vec<f64>,
    ) -> &'a BasisRows {
        if this.as_ref().is_some_and(|rows| rows.phases != phases) {
            *this = None;
        }
        this.get_or_insert_with(|| BasisRows::new(basis, phases))
    }

    /// The trajectory of weights `w` (stacked per dimension) at grid row `row`, in `out[..dims]`:
    /// the arithmetic of [`ProMp::eval_weights`], the basis values read instead of evaluated.
    fn point(&self, row: usize, dims: usize, w: &[f64], out: &mut [f64]) {
        let (n, phi) = (self.n, &self.values[row * self.n..(row + 1) * self.n]);
        for (d, o) in out.iter_mut().enumerate().take(dims) {
            *o = basis_sum(phi, &w[d * n..(d + 1) * n]);
        }
    }
}

/// Mean fit error over `err_dims` (see [`Metrics::fit_error_m`]), with each demo's ridge weights.
pub fn fit_error(
    p: &ProMp,
    demos: &[Demo],
    ridge_lambda: f64,
    err_dims: &[usize],
) -> Result<f64, PrompError> {
    p.basis.validate()?;
    let mut ridge = RidgeCache::default();
    let mut index = 0;
    mean_error(p, demos, err_dims, |demo| {
        index += 1;
        ridge.weights(&p.basis, demo, index - 1, ridge_lambda)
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
    let mut rows = None;
    for demo in demos {
        let w = weights(demo)?;
        let w = w.borrow().as_slice();
        let rows = BasisRows::update(&mut rows, &p.basis, demo.phases());
        for r in 0..demo.len() {
            rows.point(r, p.dims, w, &mut y);
            sum += dist(&y, demo, r, err_dims);
            count += 1;
        }
    }
    Ok(sum / count as f64)
}

/// The marginal (eq. 7) at every phase of one grid, factorised once for every demonstration
/// sampled on it: the mean, the Cholesky factor of the covariance and its log-determinant.
struct Marginals {
    phases: Vec<f64>,
    /// Row-major T×dims.
    mean: Vec<f64>,
    chol: Vec<Cholesky<f64, Dyn>>,
    logdet: Vec<f64>,
}

impl Marginals {
    fn new(p: &ProMp, phases: Vec<f64>) -> Result<Marginals, PrompError> {
        let rows = BasisRows::new(&p.basis, phases);
        let dims = p.dims;
        let mut mean = vec![0.0; rows.phases.len() * dims];
        let mut chol = Vec::with_capacity(rows.phases.len());
        let mut logdet = Vec::with_capacity(rows.phases.len());
        for (r, &z) in rows.phases.iter().enumerate() {
            rows.point(r, dims, p.mu_w.as_slice(), &mut mean[r * dims..]);
            let c = Cholesky::new(p.cov_at(z)).ok_or(PrompError::NotPositiveDefinite {
                what: "marginal covariance",
                detail: format!("at phase {z}"),
            })?;
            logdet.push(2.0 * c.l().diagonal().iter().map(|v| v.ln()).sum::<f64>());
            chol.push(c);
        }
        Ok(Marginals {
            phases: rows.phases,
            mean,
            chol,
            logdet,
        })
    }
}

/// Total log-likelihood of the demos under the marginal (eq. 7) over all dimensions, and the
/// number of samples summed.
///
/// The marginal depends on the phase only, so it is factorised once per phase of a grid that
/// demonstrations share, not once per sample; each sample then costs a triangular solve.
pub fn log_likelihood(p: &ProMp, demos: &[Demo]) -> Result<(f64, usize), PrompError> {
    check(p, demos, &[])?;
    let ln2pi = (2.0 * std::f64::consts::PI).ln();
    let dims = p.dims;
    let (mut sum, mut count) = (0.0, 0usize);
    let mut marginals: Option<Marginals> = None;
    let mut e = DVector::zeros(dims);
    let mut sol = DVector::zeros(dims);
    for demo in demos {
        let z = demo.phases();
        let m = match marginals {
            Some(ref m) if m.phases == z => m,
            _ => marginals.insert(Marginals::new(p, z)?),
        };
        for r in 0..demo.len() {
            for d in 0..dims {
                e[d] = demo.y[(r, d)] - m.mean[r * dims + d];
            }
            sol.copy_from(&e);
            m.chol[r].solve_mut(&mut sol);
            let maha = e.dot(&sol);
            sum += -0.5 * (maha + m.logdet[r] + dims as f64 * ln2pi);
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
