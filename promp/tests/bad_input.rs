//! Bad input gives a named error, never a panic.

use mimic_promp::{Basis, Demo, FitOptions, Observation, ProMp, PrompError};
use nalgebra::{DMatrix, DVector};

fn demo(rows: usize, dims: usize, k: f64) -> Demo {
    let t: Vec<f64> = (0..rows).map(|i| i as f64).collect();
    Demo::new(
        t,
        DMatrix::from_fn(rows, dims, |r, c| (r as f64 * 0.1 + c as f64 + k).sin()),
    )
    .unwrap()
}

#[test]
fn demos_are_checked() {
    let nan = Demo::new(
        vec![0.0, 1.0, 2.0],
        DMatrix::from_row_slice(3, 1, &[0.0, f64::NAN, 1.0]),
    );
    assert!(
        matches!(
            nan,
            Err(PrompError::NonFinite {
                what: "y",
                row: 1,
                col: 0,
                ..
            })
        ),
        "{nan:?}"
    );
    let nan_t = Demo::new(vec![0.0, f64::NAN], DMatrix::zeros(2, 1));
    assert!(matches!(
        nan_t,
        Err(PrompError::NonFinite {
            what: "t",
            row: 1,
            ..
        })
    ));
    let empty = Demo::new(vec![], DMatrix::zeros(0, 2));
    assert!(matches!(
        empty,
        Err(PrompError::TooFewSamples { got: 0, .. })
    ));
    let one = Demo::new(vec![0.0], DMatrix::zeros(1, 2));
    assert!(matches!(one, Err(PrompError::TooFewSamples { got: 1, .. })));
    let mism = Demo::new(vec![0.0, 1.0, 2.0], DMatrix::zeros(2, 2));
    assert!(matches!(
        mism,
        Err(PrompError::LengthMismatch { t: 3, rows: 2, .. })
    ));
    let back = Demo::new(vec![0.0, 1.0, 1.0], DMatrix::zeros(3, 2));
    assert!(matches!(
        back,
        Err(PrompError::NonMonotoneTime { row: 2, .. })
    ));
    let wide = Demo::new(vec![0.0, 1.0], DMatrix::zeros(2, 8));
    assert!(matches!(wide, Err(PrompError::DimsCount { dims: 8, .. })));
    let none = Demo::new(vec![0.0, 1.0], DMatrix::zeros(2, 0));
    assert!(matches!(none, Err(PrompError::DimsCount { dims: 0, .. })));
}

#[test]
fn fit_inputs_are_checked() {
    let o = FitOptions::default();
    assert!(matches!(ProMp::fit(&[], &o), Err(PrompError::NoDemos)));
    assert!(matches!(
        ProMp::fit(&[demo(50, 2, 0.0)], &o),
        Err(PrompError::TooFewDemos { got: 1 })
    ));
    let r = ProMp::fit(&[demo(50, 2, 0.0), demo(50, 3, 0.0)], &o);
    assert!(matches!(
        r,
        Err(PrompError::DimsMismatch {
            demo: 1,
            got: 3,
            expected: 2
        })
    ));
    for n in [0, 65, 1000] {
        let r = ProMp::fit(
            &[demo(50, 2, 0.0), demo(50, 2, 1.0)],
            &FitOptions { n_basis: n, ..o },
        );
        assert!(matches!(r, Err(PrompError::BasisCount { .. })), "n={n}");
        assert!(r.unwrap_err().to_string().contains("basis.n"));
    }
    for n in [1, 64] {
        assert!(ProMp::fit(
            &[demo(50, 2, 0.0), demo(50, 2, 1.0)],
            &FitOptions { n_basis: n, ..o }
        )
        .is_ok());
    }
    let r = ProMp::fit(
        &[demo(50, 2, 0.0), demo(50, 2, 1.0)],
        &FitOptions {
            ridge_lambda: -1.0,
            ..o
        },
    );
    assert!(matches!(
        r,
        Err(PrompError::InvalidOption {
            field: "ridge_lambda",
            ..
        })
    ));
    let r = ProMp::fit(
        &[demo(50, 2, 0.0), demo(50, 2, 1.0)],
        &FitOptions {
            min_variance: f64::NAN,
            ..o
        },
    );
    assert!(matches!(
        r,
        Err(PrompError::InvalidOption {
            field: "min_variance",
            ..
        })
    ));
    let r = ProMp::fit(
        &[demo(50, 2, 0.0), demo(50, 2, 1.0)],
        &FitOptions { width: -0.01, ..o },
    );
    assert!(matches!(r, Err(PrompError::BasisWidth { .. })));
    // Demo built by struct literal, bypassing Demo::new, is still checked.
    let raw = Demo {
        t: vec![0.0, 1.0],
        y: DMatrix::from_element(2, 2, f64::INFINITY),
    };
    let r = ProMp::fit(&[demo(2, 2, 0.0), raw], &o);
    assert!(
        matches!(r, Err(PrompError::NonFinite { demo: 1, .. })),
        "{r:?}"
    );
}

#[test]
fn model_parameters_are_checked() {
    let b = Basis::new(3, 0.01).unwrap();
    let ok = ProMp::new(
        b,
        2,
        DVector::zeros(6),
        DMatrix::identity(6, 6),
        DMatrix::identity(2, 2),
    );
    assert!(ok.is_ok());
    let r = ProMp::new(
        b,
        2,
        DVector::zeros(5),
        DMatrix::identity(6, 6),
        DMatrix::identity(2, 2),
    );
    assert!(matches!(r, Err(PrompError::Shape { what: "mu_w", .. })));
    let mut neg = DMatrix::identity(6, 6);
    neg[(2, 2)] = -1.0;
    let r = ProMp::new(b, 2, DVector::zeros(6), neg, DMatrix::identity(2, 2));
    assert!(
        matches!(
            r,
            Err(PrompError::NotPositiveDefinite {
                what: "sigma_w",
                ..
            })
        ),
        "{r:?}"
    );
    let mut asym = DMatrix::identity(6, 6);
    asym[(0, 1)] = 0.5;
    let r = ProMp::new(b, 2, DVector::zeros(6), asym, DMatrix::identity(2, 2));
    assert!(r
        .unwrap_err()
        .to_string()
        .contains("not symmetric at (0,1)"));
    let r = ProMp::new(
        b,
        2,
        DVector::from_element(6, f64::NAN),
        DMatrix::identity(6, 6),
        DMatrix::identity(2, 2),
    );
    assert!(matches!(
        r,
        Err(PrompError::NonFiniteParameter {
            what: "mu_w",
            index: 0
        })
    ));
}

#[test]
fn the_stored_form_is_checked_like_the_dense_one() {
    use mimic_promp::{PsdCheck, SymmetricMatrix};
    let b = Basis::new(3, 0.01).unwrap();
    let build = |mu: DVector<f64>, sigma_w: SymmetricMatrix, psd| {
        ProMp::from_symmetric(b, 2, mu, sigma_w, DMatrix::identity(2, 2), psd)
    };
    let eye = SymmetricMatrix::from_lower_fn(6, |i, j| if i == j { 1.0 } else { 0.0 });
    let dense = ProMp::new(
        b,
        2,
        DVector::zeros(6),
        DMatrix::identity(6, 6),
        DMatrix::identity(2, 2),
    )
    .unwrap();
    assert_eq!(
        build(DVector::zeros(6), eye.clone(), PsdCheck::Here).unwrap(),
        dense
    );
    let r = build(DVector::zeros(5), eye.clone(), PsdCheck::AtTrustBoundary);
    assert!(
        matches!(r, Err(PrompError::Shape { what: "mu_w", .. })),
        "{r:?}"
    );
    let mut nan = eye.clone();
    nan.set(4, 1, f64::NAN);
    let r = build(DVector::zeros(6), nan, PsdCheck::AtTrustBoundary);
    assert!(
        matches!(
            r,
            Err(PrompError::NonFiniteParameter {
                what: "sigma_w",
                ..
            })
        ),
        "{r:?}"
    );
    // An indefinite Σ_ω: refused when checked here; accepted when the caller vouches for it
    // (it checked at its trust boundary), which is what the argument is for.
    let mut neg = eye;
    neg.set(2, 2, -1.0);
    let r = build(DVector::zeros(6), neg.clone(), PsdCheck::Here);
    assert!(
        matches!(
            r,
            Err(PrompError::NotPositiveDefinite {
                what: "sigma_w",
                ..
            })
        ),
        "{r:?}"
    );
    assert!(build(DVector::zeros(6), neg, PsdCheck::AtTrustBoundary).is_ok());
}

#[test]
fn observations_are_checked() {
    let p = ProMp::fit(
        &[demo(50, 2, 0.0), demo(50, 2, 1.0), demo(50, 2, 2.0)],
        &FitOptions::default(),
    )
    .unwrap();
    let cases: Vec<(Observation, &str)> = vec![
        (Observation::position(1.5, &[0], &[0.0], 1e-6), "phase"),
        (Observation::position(f64::NAN, &[0], &[0.0], 1e-6), "phase"),
        (
            Observation::position(0.5, &[2], &[0.0], 1e-6),
            "dims[0] = 2",
        ),
        (
            Observation::position(0.5, &[0, 0], &[0.0, 0.0], 1e-6),
            "repeated",
        ),
        (Observation::position(0.5, &[], &[], 1e-6), "no dimensions"),
        (
            Observation::position(0.5, &[0, 1], &[0.0], 1e-6),
            "value has 1",
        ),
        (
            Observation::position(0.5, &[0], &[f64::INFINITY], 1e-6),
            "value[0]",
        ),
        (
            Observation::position(0.5, &[0], &[0.0], -1.0),
            "not positive definite",
        ),
        (
            Observation::position(0.5, &[0], &[0.0], f64::NAN),
            "not finite",
        ),
        (
            Observation::position_velocity(0.5, &[0], &[0.0], &[1.0, 2.0], 1e-6, 1e-6),
            "velocity has 2",
        ),
    ];
    for (k, (o, needle)) in cases.into_iter().enumerate() {
        let err = p
            .condition(&[Observation::all_dims(0.1, &[0.0, 0.0], 1e-6), o])
            .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.starts_with("observation 1:") && msg.contains(needle),
            "case {k}: {msg}"
        );
    }
    let mut o = Observation::position(0.5, &[0], &[0.0], 1e-6);
    o.sigma = DMatrix::identity(2, 2);
    assert!(p
        .condition(&[o])
        .unwrap_err()
        .to_string()
        .contains("sigma is 2×2"));
    // Σ* = 0 exactly is allowed (the regularised Σ_ω keeps the update well posed).
    assert!(p
        .condition(&[Observation::position(0.5, &[0], &[0.3], 0.0)])
        .is_ok());
}
