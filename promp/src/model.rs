//! Demonstrations, fitting (eq. 8), the marginal (eq. 7), conditioning (eqs. 10–12), sampling.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn, SymmetricEigen, UnitQuaternion};
use rand::RngCore;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha20Rng;

use crate::basis::eval_into;
use crate::{Basis, PrompError, SymmetricMatrix, MAX_BASIS, MAX_DIMS};

/// One demonstration: time stamps `t` (strictly increasing, seconds or any unit) and samples
/// `y` (T×dims, one row per time stamp).
#[derive(Debug, Clone, PartialEq)]
pub struct Demo {
    /// Time stamps, strictly increasing, at least 2.
    pub t: Vec<f64>,
    /// Samples, T×dims.
    pub y: DMatrix<f64>,
}

impl Demo {
    /// A checked demonstration: at least 2 samples, `t.len() == y.nrows()`, 1..=MAX_DIMS
    /// columns, all values finite, `t` strictly increasing.
    pub fn new(t: Vec<f64>, y: DMatrix<f64>) -> Result<Demo, PrompError> {
        let d = Demo { t, y };
        d.validate(0)?;
        Ok(d)
    }

    /// A demonstration sampled uniformly in time over [0, 1] (rows of `y`).
    pub fn uniform(y: DMatrix<f64>) -> Result<Demo, PrompError> {
        let n = y.nrows();
        let t = (0..n)
            .map(|i| {
                if n > 1 {
                    i as f64 / (n - 1) as f64
                } else {
                    0.0
                }
            })
            .collect();
        Demo::new(t, y)
    }

    /// Number of samples T.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True if the demonstration has no samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Number of dimensions (columns of `y`).
    pub fn dims(&self) -> usize {
        self.y.ncols()
    }

    /// Checks the invariants of [`Demo::new`]; `index` names the demonstration in errors.
    pub fn validate(&self, index: usize) -> Result<(), PrompError> {
        if self.t.len() != self.y.nrows() {
            return Err(PrompError::LengthMismatch {
                demo: index,
                t: self.t.len(),
                rows: self.y.nrows(),
            });
        }
        if self.t.len() < 2 {
            return Err(PrompError::TooFewSamples {
                demo: index,
                got: self.t.len(),
            });
        }
        let dims = self.y.ncols();
        if dims == 0 || dims > MAX_DIMS {
            return Err(PrompError::DimsCount {
                dims,
                max: MAX_DIMS,
            });
        }
        for (row, &v) in self.t.iter().enumerate() {
            if !v.is_finite() {
                return Err(PrompError::NonFinite {
                    demo: index,
                    what: "t",
                    row,
                    col: 0,
                    value: v,
                });
            }
            if row > 0 && v <= self.t[row - 1] {
                return Err(PrompError::NonMonotoneTime {
                    demo: index,
                    row,
                    prev: self.t[row - 1],
                    next: v,
                });
            }
        }
        for row in 0..self.y.nrows() {
            for col in 0..dims {
                let v = self.y[(row, col)];
                if !v.is_finite() {
                    return Err(PrompError::NonFinite {
                        demo: index,
                        what: "y",
                        row,
                        col,
                        value: v,
                    });
                }
            }
        }
        Ok(())
    }

    /// Phases `z_t = (t − t_0) / (t_T − t_0)` ∈ [0, 1] (time normalisation); the last is exactly 1.
    pub fn phases(&self) -> Vec<f64> {
        let n = self.t.len();
        if n == 0 {
            return Vec::new();
        }
        let t0 = self.t[0];
        let span = self.t[n - 1] - t0;
        let mut z: Vec<f64> = self.t.iter().map(|&t| (t - t0) / span).collect();
        z[n - 1] = 1.0;
        z
    }

    /// Duration `t_T − t_0`.
    pub fn duration(&self) -> f64 {
        match (self.t.first(), self.t.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }
}

/// Options of [`ProMp::fit`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitOptions {
    /// Basis functions per dimension (paper: 18 for digits, 12 for pick-and-place).
    pub n_basis: usize,
    /// Basis width h (paper: 0.01).
    pub width: f64,
    /// Ridge factor λ of eq. 8, ≥ 0 (absolute, added to the diagonal of ΦᵀΦ).
    pub ridge_lambda: f64,
    /// Regulariser ≥ 0 added to the diagonals of Σ_ω and Σ_y (units of y²), so that the
    /// covariances stay positive definite with few demonstrations (rank-deficient Σ_ω).
    pub min_variance: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            n_basis: 18,
            width: 0.01,
            ridge_lambda: 1e-6,
            min_variance: 1e-10,
        }
    }
}

impl FitOptions {
    /// Checks every option, naming the first bad one.
    pub fn validate(&self) -> Result<(), PrompError> {
        Basis::new(self.n_basis, self.width)?;
        if !(self.ridge_lambda.is_finite() && self.ridge_lambda >= 0.0) {
            return Err(PrompError::InvalidOption {
                field: "ridge_lambda",
                reason: format!("{} must be finite and >= 0", self.ridge_lambda),
            });
        }
        if !(self.min_variance.is_finite() && self.min_variance >= 0.0) {
            return Err(PrompError::InvalidOption {
                field: "min_variance",
                reason: format!("{} must be finite and >= 0", self.min_variance),
            });
        }
        Ok(())
    }
}

/// A ProMP over `dims` task dimensions: weight distribution N(μ_ω, Σ_ω) and observation noise Σ_y.
///
/// Weights are stacked per dimension: `mu_w[d * n + i]` is weight `i` of dimension `d`
/// (n = `basis.n`), so `y_d(z) = Σ_i φ_i(z) · mu_w[d*n + i]`. Σ_ω is the full
/// `(dims·n)×(dims·n)` covariance, correlations across dimensions included.
#[derive(Debug, Clone, PartialEq)]
pub struct ProMp {
    /// Number of task dimensions, 1..=MAX_DIMS.
    pub dims: usize,
    /// The basis (shared by every dimension).
    pub basis: Basis,
    /// Mean weights, length `dims * basis.n`.
    pub mu_w: DVector<f64>,
    /// Weight covariance, `(dims·n)×(dims·n)`, symmetric positive semi-definite (stored as its
    /// lower triangle of tiles, the layout conditioning streams fastest).
    pub sigma_w: SymmetricMatrix,
    /// Observation noise covariance Σ_y, `dims×dims`.
    pub sigma_y: DMatrix<f64>,
}

/// Whether [`ProMp::from_symmetric`] factorises Σ_ω to check it is positive semi-definite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PsdCheck {
    /// Check it here (a Cholesky factorisation of the dense matrix; eigenvalues as fallback).
    Here,
    /// It was checked where it entered the process, with an equivalent tolerance (the daemon:
    /// `mimic_shm_schema::SkillMessage::validate_with` on every received skill); not repeated.
    AtTrustBoundary,
}

/// Ridge weights (eq. 8) of one demonstration under `basis`, stacked per dimension
/// (length `dims * n`). `ΦᵀΦ + λI` is factorised once and solved for all dimensions together.
pub fn fit_weights(
    basis: &Basis,
    demo: &Demo,
    ridge_lambda: f64,
) -> Result<DVector<f64>, PrompError> {
    basis.validate()?;
    demo.validate(0)?;
    let mut cache = RidgeCache::default();
    cache.weights(basis, demo, 0, ridge_lambda)
}

/// Reuses the factorisation of `ΦᵀΦ + λI` across demonstrations that share their phases.
#[derive(Default)]
pub(crate) struct RidgeCache {
    phases: Vec<f64>,
    phi: Option<DMatrix<f64>>,
    chol: Option<Cholesky<f64, Dyn>>,
}

impl RidgeCache {
    /// The ridge weights of `demo` (eq. 8), stacked per dimension; `index` names it in errors.
    pub(crate) fn weights(
        &mut self,
        basis: &Basis,
        demo: &Demo,
        index: usize,
        lambda: f64,
    ) -> Result<DVector<f64>, PrompError> {
        let z = demo.phases();
        if self.chol.is_none() || self.phases != z {
            let phi = basis.matrix(&z);
            let mut a = phi.tr_mul(&phi);
            for i in 0..basis.n {
                a[(i, i)] += lambda;
            }
            let chol = Cholesky::new(a).ok_or(PrompError::SingularRidge { demo: index })?;
            self.phases = z;
            self.phi = Some(phi);
            self.chol = Some(chol);
        }
        let (Some(phi), Some(chol)) = (&self.phi, &self.chol) else {
            return Err(PrompError::SingularRidge { demo: index });
        };
        // n×dims; column d holds dimension d's weights, and column-major storage stacks them.
        let rhs = phi.tr_mul(&demo.y);
        let w = chol.solve(&rhs);
        Ok(DVector::from_column_slice(w.as_slice()))
    }
}

/// `Σ_i phi[i] · w[i]` over the common length, summed in index order: one dimension of a
/// trajectory from the basis values (or derivatives) at a phase and that dimension's weights.
#[inline]
pub(crate) fn basis_sum(phi: &[f64], w: &[f64]) -> f64 {
    let mut y = 0.0;
    for (p, w) in phi.iter().zip(w) {
        y += p * w;
    }
    y
}

/// Checks that `m` is symmetric (relative tolerance 1e-9) and positive semi-definite
/// (minimum eigenvalue ≥ −1e-9 · max(1, ‖m‖_max)).
pub(crate) fn check_psd(what: &'static str, m: &DMatrix<f64>) -> Result<(), PrompError> {
    // A diagonal matrix (the usual observation noise σ²·I) is PSD iff its diagonal is ≥ 0.
    let rows = m.nrows();
    let diagonal = m.is_square()
        && m.as_slice()
            .chunks(rows.max(1))
            .enumerate()
            .all(|(c, column)| {
                column
                    .iter()
                    .enumerate()
                    .all(|(r, &v)| if r == c { v >= 0.0 } else { v == 0.0 })
            });
    if diagonal {
        return Ok(());
    }
    let scale = m.iter().fold(0.0_f64, |a, v| a.max(v.abs())).max(1e-300);
    for r in 0..m.nrows() {
        for c in (r + 1)..m.ncols() {
            if (m[(r, c)] - m[(c, r)]).abs() > 1e-9 * scale {
                return Err(PrompError::NotPositiveDefinite {
                    what,
                    detail: format!("not symmetric at ({r},{c})"),
                });
            }
        }
    }
    if Cholesky::new(m.clone()).is_some() {
        return Ok(());
    }
    let min = min_eigenvalue(m);
    if min < -1e-9 * scale.max(1.0) {
        return Err(PrompError::NotPositiveDefinite {
            what,
            detail: format!("min eigenvalue {min:e}"),
        });
    }
    Ok(())
}

/// Smallest eigenvalue of the symmetric part of `m`.
pub(crate) fn min_eigenvalue(m: &DMatrix<f64>) -> f64 {
    let sym = (m + m.transpose()) * 0.5;
    SymmetricEigen::new(sym)
        .eigenvalues
        .iter()
        .fold(f64::INFINITY, |a, &v| a.min(v))
}

/// A lower-triangular square root L (Σ = L Lᵀ) of a positive semi-definite matrix: Cholesky when
/// it succeeds, otherwise from the eigen-decomposition with negative eigenvalues clamped to zero.
pub(crate) fn sqrt_factor(m: &DMatrix<f64>) -> DMatrix<f64> {
    if let Some(c) = Cholesky::new(m.clone()) {
        return c.l();
    }
    let sym = (m + m.transpose()) * 0.5;
    let eig = SymmetricEigen::new(sym);
    let mut v = eig.eigenvectors;
    for (j, &l) in eig.eigenvalues.iter().enumerate() {
        let s = if l > 0.0 { l.sqrt() } else { 0.0 };
        v.column_mut(j).scale_mut(s);
    }
    v
}

/// Portable standard normal generator: ChaCha20 stream + Box–Muller with `libm`, so a seed gives
/// the same numbers on every platform.
pub struct NormalStream {
    rng: ChaCha20Rng,
    spare: Option<f64>,
}

impl NormalStream {
    /// A stream seeded with `seed` (`ChaCha20Rng::seed_from_u64`).
    pub fn new(seed: u64) -> Self {
        NormalStream {
            rng: ChaCha20Rng::seed_from_u64(seed),
            spare: None,
        }
    }

    /// Uniform in (0, 1]: 53 random bits, never 0 so the logarithm stays finite.
    fn uniform(&mut self) -> f64 {
        ((self.rng.next_u64() >> 11) as f64 + 1.0) * (1.0 / 9_007_199_254_740_992.0)
    }

    /// The next N(0, 1) number.
    pub fn next_normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = self.uniform();
        let u2 = self.uniform();
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let a = 2.0 * std::f64::consts::PI * u2;
        self.spare = Some(r * libm::sin(a));
        r * libm::cos(a)
    }
}

/// Draws weight samples from N(μ_ω, Σ_ω) through a precomputed square root of Σ_ω.
#[derive(Debug, Clone)]
pub struct Sampler {
    mu: DVector<f64>,
    l: DMatrix<f64>,
}

impl Sampler {
    /// One sample `μ + L ξ` with ξ from [`NormalStream::new(seed)`](NormalStream::new).
    /// The product is an explicit loop so the result does not depend on SIMD dispatch.
    pub fn sample(&self, seed: u64) -> DVector<f64> {
        let n = self.mu.len();
        let mut stream = NormalStream::new(seed);
        let xi: Vec<f64> = (0..n).map(|_| stream.next_normal()).collect();
        let mut out = self.mu.clone();
        for r in 0..n {
            let mut acc = 0.0;
            // Full row: eigen-based factors are not triangular.
            for (c, x) in xi.iter().enumerate() {
                acc += self.l[(r, c)] * x;
            }
            out[r] += acc;
        }
        out
    }
}

/// One desired observation for [`ProMp::condition`]: the value (and optionally the d/dz
/// velocity) of a subset of dimensions at one phase, with its accuracy Σ*.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Phase z ∈ [0, 1] of the observation.
    pub phase: f64,
    /// Observed dimensions (distinct, each < `ProMp::dims`), k of them.
    pub dims: Vec<usize>,
    /// Desired positions of those dimensions, length k.
    pub value: DVector<f64>,
    /// Desired velocities dy/dz of those dimensions, length k, if observed.
    pub velocity: Option<DVector<f64>>,
    /// Σ* of the stacked observation: k×k (positions) or 2k×2k (positions then velocities).
    pub sigma: DMatrix<f64>,
}

impl Observation {
    /// Positions of `dims` at `phase` with isotropic accuracy `sigma`·I (a variance).
    pub fn position(phase: f64, dims: &[usize], value: &[f64], sigma: f64) -> Observation {
        let k = dims.len();
        Observation {
            phase,
            dims: dims.to_vec(),
            value: DVector::from_column_slice(value),
            velocity: None,
            sigma: DMatrix::identity(k, k) * sigma,
        }
    }

    /// Positions of all `value.len()` leading dimensions (0..k) at `phase`, variance `sigma`.
    pub fn all_dims(phase: f64, value: &[f64], sigma: f64) -> Observation {
        let dims: Vec<usize> = (0..value.len()).collect();
        Observation::position(phase, &dims, value, sigma)
    }

    /// Positions and d/dz velocities of `dims`, variances `sigma_pos` and `sigma_vel`.
    pub fn position_velocity(
        phase: f64,
        dims: &[usize],
        value: &[f64],
        velocity: &[f64],
        sigma_pos: f64,
        sigma_vel: f64,
    ) -> Observation {
        let k = dims.len();
        let mut sigma = DMatrix::zeros(2 * k, 2 * k);
        for i in 0..k {
            sigma[(i, i)] = sigma_pos;
            sigma[(k + i, k + i)] = sigma_vel;
        }
        Observation {
            phase,
            dims: dims.to_vec(),
            value: DVector::from_column_slice(value),
            velocity: Some(DVector::from_column_slice(velocity)),
            sigma,
        }
    }

    /// Number of stacked scalar observations (k or 2k).
    pub fn rows(&self) -> usize {
        self.dims.len() * if self.velocity.is_some() { 2 } else { 1 }
    }

    fn validate(&self, index: usize, dims: usize) -> Result<(), PrompError> {
        let bad = |reason: String| PrompError::Observation { index, reason };
        if !(self.phase.is_finite() && (0.0..=1.0).contains(&self.phase)) {
            return Err(bad(format!("phase {} outside [0, 1]", self.phase)));
        }
        if self.dims.is_empty() {
            return Err(bad("no dimensions observed".into()));
        }
        for (j, &d) in self.dims.iter().enumerate() {
            if d >= dims {
                return Err(bad(format!(
                    "dims[{j}] = {d}, but the ProMP has {dims} dimensions"
                )));
            }
            if self.dims[..j].contains(&d) {
                return Err(bad(format!("dims[{j}] = {d} repeated")));
            }
        }
        let k = self.dims.len();
        if self.value.len() != k {
            return Err(bad(format!(
                "value has {} entries, expected {k}",
                self.value.len()
            )));
        }
        if let Some((j, v)) = self
            .value
            .as_slice()
            .iter()
            .enumerate()
            .find(|(_, v)| !v.is_finite())
        {
            return Err(bad(format!("value[{j}] = {v} is not finite")));
        }
        if let Some(vel) = &self.velocity {
            if vel.len() != k {
                return Err(bad(format!(
                    "velocity has {} entries, expected {k}",
                    vel.len()
                )));
            }
            if let Some((j, v)) = vel.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(bad(format!("velocity[{j}] = {v} is not finite")));
            }
        }
        let m = self.rows();
        if self.sigma.nrows() != m || self.sigma.ncols() != m {
            return Err(bad(format!(
                "sigma is {}×{}, expected {m}×{m}",
                self.sigma.nrows(),
                self.sigma.ncols()
            )));
        }
        let sigma = self.sigma.as_slice();
        if let Some((j, v)) = sigma.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(bad(format!("sigma entry {j} = {v} is not finite")));
        }
        check_psd("sigma", &self.sigma).map_err(|e| bad(e.to_string()))?;
        Ok(())
    }
}

impl ProMp {
    /// A ProMP from its parameters, checked: shapes, finiteness, symmetric PSD covariances
    /// (symmetric within 1e-9 relative; the stored matrices are then made exactly symmetric).
    pub fn new(
        basis: Basis,
        dims: usize,
        mu_w: DVector<f64>,
        mut sigma_w: DMatrix<f64>,
        sigma_y: DMatrix<f64>,
    ) -> Result<ProMp, PrompError> {
        // The dense Σ_ω's own checks first: storing it keeps only its lower triangle.
        let d = dims * basis.n;
        if sigma_w.shape() != (d, d) {
            return Err(PrompError::Shape {
                what: "sigma_w",
                got: format!("{}×{}", sigma_w.nrows(), sigma_w.ncols()),
                expected: format!("{d}×{d}"),
            });
        }
        if let Some(index) = sigma_w.iter().position(|v| !v.is_finite()) {
            return Err(PrompError::NonFiniteParameter {
                what: "sigma_w",
                index,
            });
        }
        check_psd("sigma_w", &sigma_w)?;
        // Within the validation tolerance, make the covariances exactly symmetric (conditioning
        // then keeps them so).
        symmetrise(&mut sigma_w);
        let mut p = ProMp {
            dims,
            basis,
            mu_w,
            sigma_w: SymmetricMatrix::from_lower(&sigma_w)?,
            sigma_y,
        };
        // Σ_ω's PSD check ran on the dense input above; storing its lower triangle keeps that.
        p.validate_checking_sigma_w(false)?;
        symmetrise(&mut p.sigma_y);
        Ok(p)
    }

    /// A ProMP from Σ_ω in its stored form (e.g. unpacked from a received message), checked
    /// like [`ProMp::new`]: shapes, finiteness, Σ_y symmetric PSD. Σ_ω's positive
    /// semi-definiteness is checked here or not according to `psd`: a matrix that crossed a trust
    /// boundary is checked once, where it crossed.
    pub fn from_symmetric(
        basis: Basis,
        dims: usize,
        mu_w: DVector<f64>,
        sigma_w: SymmetricMatrix,
        sigma_y: DMatrix<f64>,
        psd: PsdCheck,
    ) -> Result<ProMp, PrompError> {
        let mut p = ProMp {
            dims,
            basis,
            mu_w,
            sigma_w,
            sigma_y,
        };
        p.validate_checking_sigma_w(psd == PsdCheck::Here)?;
        symmetrise(&mut p.sigma_y);
        Ok(p)
    }

    /// Checks every invariant of the parameters (see [`ProMp::new`]).
    pub fn validate(&self) -> Result<(), PrompError> {
        self.validate_checking_sigma_w(true)
    }

    /// [`ProMp::validate`], with Σ_ω's positive semi-definiteness (a Cholesky factorisation of
    /// the dense matrix) checked only if `sigma_w_psd`.
    fn validate_checking_sigma_w(&self, sigma_w_psd: bool) -> Result<(), PrompError> {
        self.basis.validate()?;
        if self.dims == 0 || self.dims > MAX_DIMS {
            return Err(PrompError::DimsCount {
                dims: self.dims,
                max: MAX_DIMS,
            });
        }
        let d = self.dims * self.basis.n;
        if self.mu_w.len() != d {
            return Err(PrompError::Shape {
                what: "mu_w",
                got: self.mu_w.len().to_string(),
                expected: format!("dims*n = {d}"),
            });
        }
        if self.sigma_w.dim() != d {
            return Err(PrompError::Shape {
                what: "sigma_w",
                got: format!("{0}×{0}", self.sigma_w.dim()),
                expected: format!("{d}×{d}"),
            });
        }
        if self.sigma_y.shape() != (self.dims, self.dims) {
            return Err(PrompError::Shape {
                what: "sigma_y",
                got: format!("{}×{}", self.sigma_y.nrows(), self.sigma_y.ncols()),
                expected: format!("{0}×{0}", self.dims),
            });
        }
        for (what, it) in [
            ("mu_w", self.mu_w.as_slice()),
            ("sigma_y", self.sigma_y.as_slice()),
        ] {
            if let Some(index) = it.iter().position(|v| !v.is_finite()) {
                return Err(PrompError::NonFiniteParameter { what, index });
            }
        }
        if let Some((i, j)) = self.sigma_w.first_non_finite() {
            return Err(PrompError::NonFiniteParameter {
                what: "sigma_w",
                index: j * d + i,
            });
        }
        if sigma_w_psd {
            check_psd("sigma_w", &self.sigma_w.to_dense())?;
        }
        check_psd("sigma_y", &self.sigma_y)?;
        Ok(())
    }

    /// Learns a ProMP from demonstrations (eq. 8).
    ///
    /// Each demonstration is time-normalised onto z ∈ [0, 1]; its ridge weights
    /// `ω_i = (ΦᵀΦ + λI)⁻¹ Φᵀ τ_i` are solved by Cholesky, once for all dimensions. Then
    /// - `μ_ω` = mean of the ω_i;
    /// - `Σ_ω` = sample covariance with divisor N − 1 (unbiased), plus `min_variance · I`;
    /// - `Σ_y` = covariance of the fit residuals `y_t − Φ_t ω_i` over all samples of all
    ///   demonstrations (divisor = total number of samples, residual mean not removed),
    ///   plus `min_variance · I`.
    ///
    /// Needs at least 2 demonstrations with the same number of dimensions.
    pub fn fit(demos: &[Demo], opts: &FitOptions) -> Result<ProMp, PrompError> {
        opts.validate()?;
        if demos.is_empty() {
            return Err(PrompError::NoDemos);
        }
        let dims = demos[0].dims();
        for (i, d) in demos.iter().enumerate() {
            d.validate(i)?;
            if d.dims() != dims {
                return Err(PrompError::DimsMismatch {
                    demo: i,
                    got: d.dims(),
                    expected: dims,
                });
            }
        }
        if demos.len() < 2 {
            return Err(PrompError::TooFewDemos { got: demos.len() });
        }
        let basis = Basis::new(opts.n_basis, opts.width)?;
        let n = basis.n;
        let dn = dims * n;
        let mut cache = RidgeCache::default();
        let mut w = DMatrix::zeros(dn, demos.len());
        let mut sigma_y = DMatrix::zeros(dims, dims);
        let mut n_samples = 0usize;
        for (i, demo) in demos.iter().enumerate() {
            let wi = cache.weights(&basis, demo, i, opts.ridge_lambda)?;
            w.column_mut(i).copy_from(&wi);
            if let Some(phi) = &cache.phi {
                let wm = DMatrix::from_column_slice(n, dims, wi.as_slice());
                let resid = &demo.y - phi * wm;
                sigma_y += resid.tr_mul(&resid);
                n_samples += demo.len();
            }
        }
        let nd = demos.len() as f64;
        let mu_w = w.column_mean();
        for mut c in w.column_iter_mut() {
            c -= &mu_w;
        }
        let mut sigma_w = &w * w.transpose() / (nd - 1.0);
        symmetrise(&mut sigma_w);
        for i in 0..dn {
            sigma_w[(i, i)] += opts.min_variance;
        }
        sigma_y /= n_samples.max(1) as f64;
        symmetrise(&mut sigma_y);
        for i in 0..dims {
            sigma_y[(i, i)] += opts.min_variance;
        }
        Ok(ProMp {
            dims,
            basis,
            mu_w,
            sigma_w: SymmetricMatrix::from_lower(&sigma_w)?,
            sigma_y,
        })
    }

    /// Ridge weights of `demo` under this ProMP's basis (eq. 8), stacked per dimension.
    pub fn weights_of(&self, demo: &Demo, ridge_lambda: f64) -> Result<DVector<f64>, PrompError> {
        if demo.dims() != self.dims {
            return Err(PrompError::DimsMismatch {
                demo: 0,
                got: demo.dims(),
                expected: self.dims,
            });
        }
        fit_weights(&self.basis, demo, ridge_lambda)
    }

    /// The trajectory of weights `w` (stacked per dimension) at phase z, written to `out[..dims]`
    /// (positions) and `dout[..dims]` (d/dz). Same arithmetic as [`crate::Evaluator::update`].
    pub(crate) fn eval_weights(
        basis: &Basis,
        dims: usize,
        w: &[f64],
        z: f64,
        out: &mut [f64],
        dout: &mut [f64],
    ) {
        let n = basis.n.min(MAX_BASIS);
        let mut phi = [0.0; MAX_BASIS];
        let mut dphi = [0.0; MAX_BASIS];
        eval_into(n, basis.width, z, &mut phi, &mut dphi);
        for d in 0..dims.min(out.len()).min(dout.len()) {
            let wd = &w[d * n..(d + 1) * n];
            out[d] = basis_sum(&phi[..n], wd);
            dout[d] = basis_sum(&dphi[..n], wd);
        }
    }

    /// Mean position Ψ_zᵀ μ_ω at phase z (length `dims`).
    pub fn mean_at(&self, z: f64) -> DVector<f64> {
        let (y, _) = self.mean_and_velocity_at(z);
        DVector::from_column_slice(&y[..self.dims.min(MAX_DIMS)])
    }

    /// Mean velocity d/dz at phase z (divide by the duration for d/dt).
    pub fn mean_velocity_at(&self, z: f64) -> DVector<f64> {
        let (_, dy) = self.mean_and_velocity_at(z);
        DVector::from_column_slice(&dy[..self.dims.min(MAX_DIMS)])
    }

    /// Mean position and d/dz velocity at phase z, in the first `dims` entries.
    fn mean_and_velocity_at(&self, z: f64) -> ([f64; MAX_DIMS], [f64; MAX_DIMS]) {
        let mut y = [0.0; MAX_DIMS];
        let mut dy = [0.0; MAX_DIMS];
        Self::eval_weights(
            &self.basis,
            self.dims,
            self.mu_w.as_slice(),
            z,
            &mut y,
            &mut dy,
        );
        (y, dy)
    }

    /// Trajectory of arbitrary weights `w` (e.g. a sample) at `phases`, T×dims.
    pub fn trajectory_of(&self, w: &DVector<f64>, phases: &[f64]) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(phases.len(), self.dims);
        let mut y = [0.0; MAX_DIMS];
        let mut dy = [0.0; MAX_DIMS];
        if w.len() != self.mu_w.len() {
            return m;
        }
        for (r, &z) in phases.iter().enumerate() {
            Self::eval_weights(&self.basis, self.dims, w.as_slice(), z, &mut y, &mut dy);
            for d in 0..self.dims {
                m[(r, d)] = y[d];
            }
        }
        m
    }

    /// Mean trajectory at `phases`, T×dims.
    pub fn mean_trajectory(&self, phases: &[f64]) -> DMatrix<f64> {
        self.trajectory_of(&self.mu_w, phases)
    }

    /// Marginal covariance of y at phase z (eq. 7): `Ψ_zᵀ Σ_ω Ψ_z + Σ_y`, dims×dims.
    pub fn cov_at(&self, z: f64) -> DMatrix<f64> {
        let n = self.basis.n;
        let dn = self.dims * n;
        let (phi, _) = self.basis.eval(z);
        let phi = &phi[..n];
        // Σ_ω Ψ_z, one column per dimension (column b = Σ_ω times φ in block b).
        let ld = crate::symmetric::padded(dn);
        let mut sp = vec![0.0; ld * self.dims];
        let rows: Vec<(usize, &[f64])> = (0..self.dims).map(|b| (b, phi)).collect();
        crate::kernels::symmetric_rows(&mut sp, self.sigma_w.as_slice(), dn, n, &rows);
        let mut c = self.sigma_y.clone();
        for a in 0..self.dims {
            for b in 0..self.dims {
                let mut acc = 0.0;
                for i in 0..n {
                    acc += phi[i] * sp[b * ld + a * n + i];
                }
                c[(a, b)] += acc;
            }
        }
        symmetrise(&mut c);
        c
    }

    /// Standard deviation of each dimension at `phases` (sqrt of the diagonal of
    /// [`ProMp::cov_at`]), T×dims.
    pub fn std_trajectory(&self, phases: &[f64]) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(phases.len(), self.dims);
        for (r, &z) in phases.iter().enumerate() {
            let c = self.cov_at(z);
            for d in 0..self.dims {
                m[(r, d)] = c[(d, d)].max(0.0).sqrt();
            }
        }
        m
    }

    /// Conditions the ProMP on observations (eqs. 10–12); `self` is unchanged.
    ///
    /// All observations are stacked into one update, `H` (m×D) holding φ(z)ᵀ or φ̇(z)ᵀ in the
    /// observed dimension's block: `S = Σ* + H Σ_ω Hᵀ`, `K = Σ_ω Hᵀ S⁻¹`,
    /// `μ* = μ + K (y* − H μ)`, `Σ*_ω = Σ_ω − K S Kᵀ`. With independent Σ* per observation this is
    /// exactly the sequential application (up to rounding). `S = L Lᵀ` (Cholesky) and `K S Kᵀ`
    /// is formed as `CᵀC` with `C = L⁻¹ H Σ_ω`, only on the stored lower triangle of tiles (see
    /// [`SymmetricMatrix`]), so the result is exactly symmetric. The dense kernels are chains of fused
    /// multiply-adds in a fixed order (IEEE 754 defines them exactly), so the result has the same
    /// bits on every machine, with or without AVX-512. Cost O((dims·n)² · m) for m stacked scalar
    /// observations.
    pub fn condition(&self, obs: &[Observation]) -> Result<ProMp, PrompError> {
        let mut out = ProMp {
            dims: self.dims,
            basis: self.basis,
            mu_w: DVector::zeros(0),
            sigma_w: SymmetricMatrix::zeros(0),
            sigma_y: self.sigma_y.clone(),
        };
        self.condition_into(obs, &mut out)?;
        Ok(out)
    }

    /// [`ProMp::condition`] into `out`, reusing its allocations (for callers that condition
    /// repeatedly: a 6 × 18 Σ_ω is 93 KB). Same result, bit for bit. `self` is never changed; on
    /// error the contents of `out` are unspecified.
    pub fn condition_into(&self, obs: &[Observation], out: &mut ProMp) -> Result<(), PrompError> {
        out.dims = self.dims;
        out.basis = self.basis;
        out.sigma_y.clone_from(&self.sigma_y);
        if obs.is_empty() {
            out.mu_w.clone_from(&self.mu_w);
            out.sigma_w.clone_from(&self.sigma_w);
            return Ok(());
        }
        let n = self.basis.n;
        let dn = self.dims * n;
        let mut m = 0;
        for (i, o) in obs.iter().enumerate() {
            o.validate(i, self.dims)?;
            m += o.rows();
        }
        // One scratch buffer (one allocation): Bt = Σ_ω Hᵀ (m columns of ld ≥ D, the tiles'
        // padded size, later C = L⁻¹ H Σ_ω; first, on a cache line), per observation φ(z) and
        // dφ/dz, the residual y* − H μ (m) and S (m×m, column-major).
        let ld = crate::symmetric::padded(dn);
        let mut scratch = vec![0.0; 8 + ld * m + 2 * n * obs.len() + m + m * m];
        let align = scratch.as_ptr().align_offset(64).min(8);
        let (bt, rest) = scratch[align..].split_at_mut(ld * m);
        let (basis_values, rest) = rest.split_at_mut(2 * n * obs.len());
        let (resid, s) = rest.split_at_mut(m);
        for (o, values) in obs.iter().zip(basis_values.chunks_exact_mut(2 * n)) {
            let (phi, dphi) = values.split_at_mut(n);
            crate::basis::eval_into(n, self.basis.width, o.phase, phi, dphi);
        }
        // Rows of H, sparse: (observed dimension, its basis row values).
        let mut rows: Vec<(usize, &[f64])> = Vec::with_capacity(m);
        let mut r0 = 0;
        for (o, values) in obs.iter().zip(basis_values.chunks_exact(2 * n)) {
            let (phi, dphi) = values.split_at(n);
            let k = o.dims.len();
            for (j, &d) in o.dims.iter().enumerate() {
                rows.push((d, phi));
                resid[r0 + j] = o.value[j];
            }
            if let Some(v) = &o.velocity {
                for (j, &d) in o.dims.iter().enumerate() {
                    rows.push((d, dphi));
                    resid[r0 + k + j] = v[j];
                }
            }
            let k = o.rows();
            for (c, column) in o.sigma.as_slice().chunks_exact(k).enumerate() {
                let start = (r0 + c) * m + r0;
                s[start..start + k].copy_from_slice(column);
            }
            r0 += k;
        }
        // Bt = Σ_ω Hᵀ (D×m): column r = Σ_ω h̃_r, h̃_r the row's h in its dimension's block.
        crate::kernels::symmetric_rows(bt, self.sigma_w.as_slice(), dn, n, &rows);
        // S += H Σ_ω Hᵀ, lower triangle only (all the factorisation reads); residual y* − H μ.
        crate::kernels::innovation(s, resid, bt, ld, self.mu_w.as_slice(), n, &rows);
        let not_pd = || {
            PrompError::NotPositiveDefinite {
            what: "Σ* + Ψᵀ Σ_ω Ψ",
            detail: "innovation covariance could not be factorised; check sigma_w and the observations' sigma".into(),
        }
        };
        // S is factorised in place; its lower triangle becomes L.
        if !cholesky_in_place(s, m) {
            return Err(not_pd());
        }
        let l: &[f64] = s;
        // Ct = Bt L⁻ᵀ (so that C = L⁻¹ H Σ_ω), by forward substitution on whole columns.
        let ct = bt;
        crate::kernels::solve_lower_rows(ct, ld, l, m);
        // v = L⁻¹ (y* − H μ), in scalar code: for a single vector, the column kernel above
        // (masked stores its next step reloads) measured 0.1 µs slower per conditioning.
        let v = resid;
        for j in 0..m {
            let mut x = v[j];
            for k in 0..j {
                x -= l[k * m + j] * v[k];
            }
            v[j] = x / l[j * m + j];
        }
        // μ* = μ + Cᵀ v.
        if out.mu_w.len() != dn {
            out.mu_w = DVector::zeros(dn);
        }
        let mean_finite =
            crate::kernels::add_columns(out.mu_w.as_mut_slice(), self.mu_w.as_slice(), ct, ld, v);
        // Σ* = Σ − Cᵀ C, tile by tile (exactly symmetric), written over out's old Σ_ω buffer.
        let sig = self.sigma_w.as_slice();
        let diagonal_finite = out.sigma_w.overwrite(dn, |values| {
            crate::kernels::minus_gram_tiles(values, sig, ct, dn, m)
        }) == Some(true);
        // Σ_ω was finite, so a NaN/∞ anywhere in C shows up on the diagonal (Σ_jj − Σ_k C_kj²).
        if !(diagonal_finite && mean_finite) {
            return Err(PrompError::NotPositiveDefinite {
                what: "conditioned sigma_w",
                detail: "update produced non-finite values".into(),
            });
        }
        Ok(())
    }

    /// A sampler holding the square root of Σ_ω (compute once, sample many times).
    pub fn sampler(&self) -> Sampler {
        Sampler {
            mu: self.mu_w.clone(),
            l: sqrt_factor(&self.sigma_w.to_dense()),
        }
    }

    /// One weight sample from N(μ_ω, Σ_ω), portable: same seed → same bits on every machine.
    pub fn sample_weights(&self, seed: u64) -> DVector<f64> {
        self.sampler().sample(seed)
    }

    /// A sampled trajectory at `phases` (T×dims).
    pub fn sample_trajectory(&self, seed: u64, phases: &[f64]) -> DMatrix<f64> {
        self.trajectory_of(&self.sample_weights(seed), phases)
    }

    /// The same ProMP with `offset[d]` added to dimension d's trajectory (pick-and-place shift).
    /// Exact, because the basis sums to one: every weight of dimension d moves by `offset[d]`.
    /// `offset` may be shorter than `dims` (missing entries are 0) but not longer.
    pub fn shifted(&self, offset: &[f64]) -> Result<ProMp, PrompError> {
        if offset.len() > self.dims {
            return Err(PrompError::Shape {
                what: "offset",
                got: offset.len().to_string(),
                expected: format!("at most dims = {}", self.dims),
            });
        }
        if let Some(index) = offset.iter().position(|v| !v.is_finite()) {
            return Err(PrompError::NonFiniteParameter {
                what: "offset",
                index,
            });
        }
        let mut p = self.clone();
        let n = self.basis.n;
        for (d, &o) in offset.iter().enumerate() {
            for i in 0..n {
                p.mu_w[d * n + i] += o;
            }
        }
        Ok(p)
    }

    /// The same ProMP for the orientations `R(z)·d`: every orientation of a 6-D skill
    /// (`[x, y, z, rx, ry, rz]`, [`task_space`](crate::task_space): `R = R_ref·Exp(r)`)
    /// right-multiplied by the constant rotation `d`, i.e. the same motion of a tool frame turned
    /// by `d`. Exact, because `R·d = (R_ref·d)·Exp(d⁻¹ r)`: the rotation-vector dimensions are
    /// rotated by `d⁻¹`, a linear map `T` of the weights applied to μ_ω (`T μ_ω`), Σ_ω
    /// (`T Σ_ω Tᵀ`) and Σ_y alike. The result is relative to the reference orientation
    /// `R_ref·d`, which the caller stores with it (e.g. in the skill file); positions are
    /// untouched.
    pub fn with_tool_rotation(&self, d: &UnitQuaternion<f64>) -> Result<ProMp, PrompError> {
        if self.dims != 6 {
            return Err(PrompError::Shape {
                what: "dims",
                got: self.dims.to_string(),
                expected: "6 (x, y, z, rx, ry, rz)".into(),
            });
        }
        let m = d.inverse().to_rotation_matrix().into_inner();
        let n = self.basis.n;
        let mut t = DMatrix::<f64>::identity(6 * n, 6 * n);
        for a in 0..3 {
            for b in 0..3 {
                for i in 0..n {
                    t[((3 + a) * n + i, (3 + b) * n + i)] = m[(a, b)];
                }
            }
        }
        let mut ty = DMatrix::<f64>::identity(6, 6);
        ty.view_mut((3, 3), (3, 3)).copy_from(&m);
        let sigma_w = &t * self.sigma_w.to_dense() * t.transpose();
        let sigma_y = &ty * &self.sigma_y * ty.transpose();
        Ok(ProMp {
            dims: self.dims,
            basis: self.basis,
            mu_w: &t * &self.mu_w,
            // Symmetric to the last bit (T Σ Tᵀ is not, in floating point).
            sigma_w: SymmetricMatrix::from_lower(&symmetrised(sigma_w))?,
            sigma_y: symmetrised(sigma_y),
        })
    }

    /// The same ProMP with no covariance between the dimensions `0..split` and `split..dims`
    /// (in Σ_ω and Σ_y): conditioning one group (e.g. the position) then leaves the other's
    /// mean and spread as they were. Means are untouched.
    pub fn without_cross_covariance(&self, split: usize) -> Result<ProMp, PrompError> {
        if split > self.dims {
            return Err(PrompError::Shape {
                what: "split",
                got: split.to_string(),
                expected: format!("at most dims = {}", self.dims),
            });
        }
        let n = self.basis.n;
        let mut sigma_w = self.sigma_w.to_dense();
        let k = self.dims * n;
        for r in 0..k {
            for c in 0..k {
                if (r < split * n) != (c < split * n) {
                    sigma_w[(r, c)] = 0.0;
                }
            }
        }
        let mut sigma_y = self.sigma_y.clone();
        for r in 0..self.dims {
            for c in 0..self.dims {
                if (r < split) != (c < split) {
                    sigma_y[(r, c)] = 0.0;
                }
            }
        }
        Ok(ProMp {
            dims: self.dims,
            basis: self.basis,
            mu_w: self.mu_w.clone(),
            sigma_w: SymmetricMatrix::from_lower(&sigma_w)?,
            sigma_y,
        })
    }
}

/// `(m + mᵀ) / 2`: exactly symmetric.
fn symmetrised(m: DMatrix<f64>) -> DMatrix<f64> {
    (&m + m.transpose()) * 0.5
}

/// Cholesky factor of the symmetric m×m column-major `a` (only its lower triangle is read), in
/// place: afterwards its lower triangle holds L with `a = L Lᵀ` (the strict upper triangle is
/// left as it was). False if `a` is not positive definite (a pivot ≤ 0 or NaN). Plain
/// left-looking loops: conditioning's m is small (one row per observed scalar).
fn cholesky_in_place(a: &mut [f64], m: usize) -> bool {
    if a.len() < m * m {
        return false;
    }
    for j in 0..m {
        let mut pivot = a[j * m + j];
        for k in 0..j {
            pivot -= a[k * m + j] * a[k * m + j];
        }
        if pivot.is_nan() || pivot <= 0.0 {
            return false;
        }
        let ljj = pivot.sqrt();
        a[j * m + j] = ljj;
        let inv = 1.0 / ljj;
        for i in (j + 1)..m {
            let mut x = a[j * m + i];
            for k in 0..j {
                x -= a[k * m + i] * a[k * m + j];
            }
            a[j * m + i] = x * inv;
        }
    }
    true
}

/// Replaces `m` with `(m + mᵀ)/2`.
pub(crate) fn symmetrise(m: &mut DMatrix<f64>) {
    let k = m.nrows();
    for r in 0..k {
        for c in (r + 1)..k {
            let v = 0.5 * (m[(r, c)] + m[(c, r)]);
            m[(r, c)] = v;
            m[(c, r)] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demos(dims: usize) -> Vec<Demo> {
        (0..6)
            .map(|k| {
                let t: Vec<f64> = (0..200).map(|i| i as f64 * 0.01).collect();
                let y = DMatrix::from_fn(200, dims, |r, d| {
                    (t[r] * (1.0 + 0.1 * k as f64) + d as f64).sin() * 0.1 + 0.01 * k as f64
                });
                Demo::new(t, y).unwrap()
            })
            .collect()
    }

    #[test]
    fn condition_into_matches_condition_bit_for_bit_whatever_out_held() {
        let p = ProMp::fit(
            &demos(3),
            &FitOptions {
                n_basis: 9,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let obs = [
            Observation::all_dims(0.3, &[0.05, 0.02, -0.01], 1e-6),
            Observation::all_dims(1.0, &[0.1, 0.0, 0.03], 1e-8),
        ];
        let expected = p.condition(&obs).unwrap();
        // A reused output of another shape (different dims and basis), and one of the same shape.
        let mut out = ProMp::fit(
            &demos(2),
            &FitOptions {
                n_basis: 20,
                ..FitOptions::default()
            },
        )
        .unwrap();
        for _ in 0..2 {
            p.condition_into(&obs, &mut out).unwrap();
            assert_eq!(out.dims, expected.dims);
            assert_eq!(out.basis, expected.basis);
            assert_eq!(out.sigma_w.dim(), expected.sigma_w.dim());
            let bits = |m: &[f64]| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(out.mu_w.as_slice()), bits(expected.mu_w.as_slice()));
            assert_eq!(
                bits(out.sigma_w.as_slice()),
                bits(expected.sigma_w.as_slice())
            );
            assert_eq!(bits(out.sigma_y.as_slice()), bits(p.sigma_y.as_slice()));
        }
        // No observations: a copy.
        p.condition_into(&[], &mut out).unwrap();
        assert_eq!(out.sigma_w, p.sigma_w);
        assert_eq!(out.mu_w, p.mu_w);
    }

    #[test]
    fn marginal_covariance_matches_the_dense_formula() {
        let p = ProMp::fit(
            &demos(3),
            &FitOptions {
                n_basis: 11,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let (n, dn) = (p.basis.n, 3 * p.basis.n);
        let sigma_w = p.sigma_w.to_dense();
        for z in [0.0, 0.37, 1.0] {
            let (phi, _) = p.basis.eval(z);
            let psi = DMatrix::from_fn(dn, 3, |r, d| if r / n == d { phi[r % n] } else { 0.0 });
            let dense = psi.transpose() * &sigma_w * &psi + &p.sigma_y;
            let got = p.cov_at(z);
            assert!((&got - &dense).amax() < 1e-12 * dense.amax(), "z={z}");
            assert_eq!(got, got.transpose());
        }
    }

    #[test]
    fn small_cholesky_factors_and_refuses_indefinite() {
        let m = 5;
        let b = DMatrix::from_fn(m, m, |r, c| {
            ((r * 7 + c * 3) % 5) as f64 - 2.0 + (r == c) as u8 as f64
        });
        let a = &b * b.transpose() + DMatrix::identity(m, m) * 0.5;
        let mut l = a.as_slice().to_vec();
        assert!(cholesky_in_place(&mut l, m));
        let lm = DMatrix::from_fn(m, m, |r, c| if r >= c { l[c * m + r] } else { 0.0 });
        assert!((&lm * lm.transpose() - &a).amax() < 1e-12);
        // Only the lower triangle is read (conditioning fills no more than that).
        let mut lower_only = a.as_slice().to_vec();
        for c in 1..m {
            for r in 0..c {
                lower_only[c * m + r] = f64::NAN;
            }
        }
        assert!(cholesky_in_place(&mut lower_only, m));
        for c in 0..m {
            for r in c..m {
                assert_eq!(lower_only[c * m + r].to_bits(), l[c * m + r].to_bits());
            }
        }
        let mut indefinite = DMatrix::<f64>::identity(3, 3);
        indefinite[(2, 2)] = -1.0;
        assert!(!cholesky_in_place(
            &mut indefinite.as_mut_slice().to_vec(),
            3
        ));
        let mut nan = vec![f64::NAN; 4];
        assert!(!cholesky_in_place(&mut nan, 2));
    }
}
