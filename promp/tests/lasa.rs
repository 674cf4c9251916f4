//! LASA handwriting: the engine against a plain dense least-squares computation of the same
//! formulation, written here from scratch, on every bundled shape in `data/lasa/`.

use std::path::PathBuf;

use mimic_promp::metrics;
use mimic_promp::{Basis, Demo, FitOptions, ProMp};
use nalgebra::{DMatrix, DVector};

fn lasa_dir() -> PathBuf {
    PathBuf::from(concat!(env!("MIMIC_DATA_DIR"), "/lasa"))
}

/// Parses `demo,t,x_mm,y_mm` into one 2-D demo (mm) per demo index.
fn load_shape(path: &PathBuf) -> Vec<Demo> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut rows: Vec<(usize, f64, f64, f64)> = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(
            f.len(),
            4,
            "{}:{}: expected 4 fields",
            path.display(),
            i + 1
        );
        let num = |k: usize| -> f64 {
            f[k].trim()
                .parse()
                .unwrap_or_else(|e| panic!("{}:{}: field {k}: {e}", path.display(), i + 1))
        };
        rows.push((num(0) as usize, num(1), num(2), num(3)));
    }
    let n_demos = rows.iter().map(|r| r.0).max().unwrap_or(0) + 1;
    (0..n_demos)
        .map(|d| {
            let r: Vec<_> = rows.iter().filter(|r| r.0 == d).collect();
            let t = r.iter().map(|r| r.1).collect();
            let y = DMatrix::from_fn(r.len(), 2, |i, c| if c == 0 { r[i].2 } else { r[i].3 });
            Demo::new(t, y).unwrap()
        })
        .collect()
}

fn shapes() -> Vec<(String, Vec<Demo>)> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(lasa_dir())
        .expect("data/lasa (bundled with the repository)")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .collect();
    paths.sort();
    assert!(
        paths.len() >= 16,
        "expected 16 LASA shapes, found {}",
        paths.len()
    );
    paths
        .iter()
        .map(|p| {
            (
                p.file_stem().unwrap().to_string_lossy().into_owned(),
                load_shape(p),
            )
        })
        .collect()
}

/// Dense reference: the full block-diagonal Ψ (T·dims × n·dims) with every Gaussian written out,
/// ridge normal equations solved by LU; mean weights; errors as the mean Euclidean norm.
fn dense_reference(demos: &[Demo], n: usize, h: f64, lambda: f64) -> (f64, f64) {
    let dims = demos[0].y.ncols();
    let psi_of = |demo: &Demo| -> DMatrix<f64> {
        let t0 = demo.t[0];
        let span = demo.t[demo.t.len() - 1] - t0;
        let rows = demo.t.len();
        let mut psi = DMatrix::zeros(rows * dims, n * dims);
        for (r, &t) in demo.t.iter().enumerate() {
            let z = (t - t0) / span;
            let g: Vec<f64> = (0..n)
                .map(|i| {
                    // Centres evenly spaced from the start to the goal (METHOD.md §4).
                    let c = if n == 1 {
                        0.5
                    } else {
                        i as f64 / (n - 1) as f64
                    };
                    (-(z - c).powi(2) / (2.0 * h)).exp()
                })
                .collect();
            let s: f64 = g.iter().sum();
            for d in 0..dims {
                for i in 0..n {
                    psi[(d * rows + r, d * n + i)] = g[i] / s;
                }
            }
        }
        psi
    };
    let mut weights = Vec::new();
    let mut fit_sum = 0.0;
    let mut count = 0.0;
    let mut psis = Vec::new();
    for demo in demos {
        let psi = psi_of(demo);
        let tau = DVector::from_column_slice(demo.y.as_slice()); // column-major: dim-stacked
        let a = psi.transpose() * &psi + DMatrix::identity(n * dims, n * dims) * lambda;
        let w = a
            .lu()
            .solve(&(psi.transpose() * &tau))
            .expect("dense system solvable");
        let fit = &psi * &w;
        let rows = demo.t.len();
        for r in 0..rows {
            let e: f64 = (0..dims)
                .map(|d| (fit[d * rows + r] - tau[d * rows + r]).powi(2))
                .sum();
            fit_sum += e.sqrt();
            count += 1.0;
        }
        weights.push(w);
        psis.push((psi, tau));
    }
    let mean = weights.iter().fold(DVector::zeros(n * dims), |a, w| a + w) / weights.len() as f64;
    let mut rep_sum = 0.0;
    for (psi, tau) in &psis {
        let m = psi * &mean;
        let rows = tau.len() / dims;
        for r in 0..rows {
            let e: f64 = (0..dims)
                .map(|d| (m[d * rows + r] - tau[d * rows + r]).powi(2))
                .sum();
            rep_sum += e.sqrt();
        }
    }
    (fit_sum / count, rep_sum / count)
}

#[test]
fn every_shape_matches_dense_least_squares_and_fit_error_falls_with_basis_count() {
    let mut per_shape: Vec<Vec<f64>> = Vec::new();
    for (name, demos) in shapes() {
        assert_eq!(demos.len(), 7, "{name}");
        let opts = FitOptions {
            n_basis: 18,
            ..FitOptions::default()
        };
        let p = ProMp::fit(&demos, &opts).unwrap();
        let m = metrics::evaluate(&p, &demos, &opts).unwrap();
        let (fit_ref, rep_ref) = dense_reference(&demos, 18, opts.width, opts.ridge_lambda);
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
        assert!(
            rel(m.fit_error_m, fit_ref) < 0.05,
            "{name}: fit {} vs {}",
            m.fit_error_m,
            fit_ref
        );
        assert!(
            rel(m.reproduction_error_m, rep_ref) < 0.05,
            "{name}: reproduction {} vs {}",
            m.reproduction_error_m,
            rep_ref
        );
        // In fact the two agree to rounding.
        assert!(rel(m.fit_error_m, fit_ref) < 1e-6, "{name}");
        assert!(m.log_likelihood.is_finite(), "{name}");
        // The fit error must fall as basis functions are added. Spans of normalised RBFs with
        // a fixed width are not nested (the centres move when n changes), so a single step may
        // rise slightly on one shape (JShape_2 from 8 to 9, +5 %); it never rises above 1.06
        // times the best so far, and the mean over all shapes falls at every step.
        let mut errs = Vec::new();
        for n in 4..=18 {
            let o = FitOptions { n_basis: n, ..opts };
            let p = ProMp::fit(&demos, &o).unwrap();
            errs.push(metrics::fit_error(&p, &demos, o.ridge_lambda, &[0, 1]).unwrap());
        }
        let mut best = f64::INFINITY;
        for (k, &e) in errs.iter().enumerate() {
            assert!(
                e <= 1.06 * best,
                "{name}: fit error with {} basis {e} above best {best}",
                k + 4
            );
            best = best.min(e);
        }
        assert!(errs[14] < 0.1 * errs[0], "{name}: {errs:?}");
        per_shape.push(errs);
    }
    let shapes = per_shape.len() as f64;
    let mean: Vec<f64> = (0..15)
        .map(|k| per_shape.iter().map(|e| e[k]).sum::<f64>() / shapes)
        .collect();
    for k in 1..15 {
        assert!(
            mean[k] < mean[k - 1],
            "mean fit error with {} basis {} not below {}",
            k + 4,
            mean[k],
            mean[k - 1]
        );
    }
}

#[test]
fn lasa_as_six_d_poses_with_constant_orientation() {
    // Position in metres at a fixed height, zero rotation vector: three constant dimensions make
    // Σ_ω rank-deficient; the regulariser keeps sampling, conditioning and likelihood finite.
    let demos = load_shape(&lasa_dir().join("Sine.csv"));
    let six: Vec<Demo> = demos
        .iter()
        .map(|d| {
            let y = DMatrix::from_fn(d.len(), 6, |r, c| match c {
                0 => 0.4 + d.y[(r, 0)] * 1e-3,
                1 => d.y[(r, 1)] * 1e-3,
                2 => 0.1,
                _ => 0.0,
            });
            Demo::new(d.t.clone(), y).unwrap()
        })
        .collect();
    let opts = FitOptions::default();
    let p = ProMp::fit(&six, &opts).unwrap();
    assert_eq!(p.dims, 6);
    let m = metrics::evaluate(&p, &six, &opts).unwrap();
    assert!(
        m.fit_error_m < 2e-3 && m.reproduction_error_m < 2e-2,
        "{m:?}"
    );
    assert!(m.log_likelihood.is_finite());
    let mid = p.mean_at(0.5);
    // The ridge term shrinks constants by a relative ~1e-9.
    assert!((mid[2] - 0.1).abs() < 1e-6 && mid[3].abs() < 1e-12, "{mid}");
    let w = p.sample_weights(11);
    assert!(w.iter().all(|v| v.is_finite()));
    // A via point where the demonstrations vary (they all end at the origin, so the end itself
    // has almost no variance to move).
    let target = [mid[0] + 2e-3, mid[1] - 1e-3];
    let c = p
        .condition(&[mimic_promp::Observation::position(
            0.5,
            &[0, 1],
            &target,
            1e-12,
        )])
        .unwrap();
    let e = c.mean_at(0.5);
    assert!(
        (e[0] - target[0]).abs() < 1e-9 && (e[1] - target[1]).abs() < 1e-9,
        "{e}"
    );
    let _ = Basis::new(18, 0.01).unwrap();
}

/// The three figures of `metrics::evaluate` from their definitions, sample by sample: the full
/// block-diagonal Ψ_t (dims × n·dims) of directly evaluated, normalised Gaussians at each sample,
/// each demonstration's ridge weights from the dense normal equations (LU), and the marginal
/// `Ψ_t Σ_ω Ψ_tᵀ + Σ_y` inverted and its determinant taken by LU at every sample.
fn dense_metrics(p: &ProMp, demos: &[Demo], lambda: f64, err_dims: &[usize]) -> (f64, f64, f64) {
    let (dims, n, h) = (p.dims, p.basis.n, p.basis.width);
    let dn = dims * n;
    let psi_at = |z: f64| -> DMatrix<f64> {
        let g: Vec<f64> = (0..n)
            .map(|i| {
                let c = if n == 1 {
                    0.5
                } else {
                    i as f64 / (n - 1) as f64
                };
                (-(z - c).powi(2) / (2.0 * h)).exp()
            })
            .collect();
        let s: f64 = g.iter().sum();
        DMatrix::from_fn(dims, dn, |d, k| if k / n == d { g[k % n] / s } else { 0.0 })
    };
    let sigma_w = p.sigma_w.to_dense();
    let ln2pi = (2.0 * std::f64::consts::PI).ln();
    let (mut fit, mut rep, mut ll, mut count) = (0.0, 0.0, 0.0, 0.0);
    for demo in demos {
        let (t0, t1) = (demo.t[0], demo.t[demo.t.len() - 1]);
        let psis: Vec<DMatrix<f64>> = demo
            .t
            .iter()
            .map(|&t| psi_at((t - t0) / (t1 - t0)))
            .collect();
        let mut a = DMatrix::identity(dn, dn) * lambda;
        let mut b = DVector::zeros(dn);
        for (r, psi) in psis.iter().enumerate() {
            a += psi.transpose() * psi;
            b += psi.transpose() * demo.y.row(r).transpose();
        }
        let w = a.lu().solve(&b).expect("ridge system solvable");
        let norm = |x: &DVector<f64>, r: usize| {
            err_dims
                .iter()
                .map(|&d| (x[d] - demo.y[(r, d)]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        for (r, psi) in psis.iter().enumerate() {
            fit += norm(&(psi * &w), r);
            let mean = psi * &p.mu_w;
            rep += norm(&mean, r);
            let cov = psi * &sigma_w * psi.transpose() + &p.sigma_y;
            let e = demo.y.row(r).transpose() - &mean;
            let lu = cov.lu();
            let maha = e.dot(&lu.solve(&e).expect("marginal invertible"));
            ll += -0.5 * (maha + lu.determinant().ln() + dims as f64 * ln2pi);
            count += 1.0;
        }
    }
    (fit / count, rep / count, ll)
}

#[test]
fn metrics_equal_their_sample_by_sample_definitions() {
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    let check = |what: &str, demos: &[Demo], n_basis: usize| {
        let opts = FitOptions {
            n_basis,
            ..FitOptions::default()
        };
        let p = ProMp::fit(demos, &opts).unwrap();
        let m = metrics::evaluate(&p, demos, &opts).unwrap();
        let err_dims = metrics::position_dims(p.dims);
        let (fit, rep, ll) = dense_metrics(&p, demos, opts.ridge_lambda, &err_dims);
        let n = demos.iter().map(Demo::len).sum::<usize>();
        assert_eq!(m.n_samples, n, "{what}, {n_basis} basis");
        for (name, got, want) in [
            ("fit error", m.fit_error_m, fit),
            ("reproduction error", m.reproduction_error_m, rep),
            ("log-likelihood", m.log_likelihood, ll),
        ] {
            assert!(
                rel(got, want) < 1e-9,
                "{what}, {n_basis} basis: {name} {got} vs {want} (relative {:e})",
                rel(got, want)
            );
        }
        assert!(rel(m.log_likelihood_per_sample, ll / n as f64) < 1e-9);
    };
    // Handwriting in mm (2-D), several shapes and basis counts.
    for shape in ["Angle", "CShape", "Leaf_1", "heee"] {
        let demos = load_shape(&lasa_dir().join(format!("{shape}.csv")));
        for n_basis in [3, 8, 18, 30] {
            check(shape, &demos, n_basis);
        }
    }
    // As `mimic learn` sees a shape: 6-D poses in metres, three constant dimensions.
    for shape in ["Sine", "JShape"] {
        let six: Vec<Demo> = load_shape(&lasa_dir().join(format!("{shape}.csv")))
            .iter()
            .map(|d| {
                let y = DMatrix::from_fn(d.len(), 6, |r, c| match c {
                    0 => 0.5 + d.y[(r, 0)] * 1e-3,
                    1 => d.y[(r, 1)] * 1e-3,
                    2 => 0.0005,
                    _ => 0.0,
                });
                Demo::new(d.t.clone(), y).unwrap()
            })
            .collect();
        for n_basis in [12, 18] {
            check(&format!("{shape} 6-D"), &six, n_basis);
        }
    }
    // Demonstrations on different phase grids (every other sample of some, other time stamps).
    let mut mixed = load_shape(&lasa_dir().join("Spoon.csv"));
    for d in mixed.iter_mut().skip(2).step_by(2) {
        let keep: Vec<usize> = (0..d.len()).step_by(2).collect();
        let t = keep.iter().map(|&r| d.t[r] * 1.5).collect();
        let y = DMatrix::from_fn(keep.len(), 2, |i, c| d.y[(keep[i], c)]);
        *d = Demo::new(t, y).unwrap();
    }
    check("Spoon, mixed grids", &mixed, 10);
}
