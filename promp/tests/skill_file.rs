//! Skill files: round trip and named validation errors.

use mimic_promp::skill::{
    Placement, PlacementMode, Provenance, SkillError, SkillFile, SKILL_FORMAT_VERSION,
};
use mimic_promp::{Demo, FitOptions, ProMp};
use nalgebra::{DMatrix, UnitQuaternion};

fn skill() -> (ProMp, SkillFile) {
    let demos: Vec<Demo> = (0..4)
        .map(|k| {
            let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
            let y = DMatrix::from_fn(100, 6, |r, c| {
                ((r as f64) * 0.05 * (c + 1) as f64 + k as f64 * 0.3).sin() * 0.1
            });
            Demo::new(t, y).unwrap()
        })
        .collect();
    let opts = FitOptions {
        n_basis: 5,
        ..FitOptions::default()
    };
    let p = ProMp::fit(&demos, &opts).unwrap();
    let q = UnitQuaternion::from_euler_angles(3.1, 0.1, 0.4);
    let placement = Placement {
        mode: PlacementMode::Draw,
        workspace: Some([0.3, 0.6, -0.2, 0.2, 0.0, 0.3]),
        scale: 0.8,
        translation: [0.1, 0.0, 0.02],
        start_subtracted: false,
        start_point: None,
    };
    let prov = Provenance {
        inputs: vec!["synthetic".into()],
        options: serde_json::to_value(opts).unwrap(),
        n_demos: 4,
        ..Provenance::default()
    };
    let s = SkillFile::from_promp("wave-1", &p, 4.0, &q, placement, prov);
    (p, s)
}

#[test]
fn round_trip_is_exact() {
    let (p, s) = skill();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wave.json");
    s.save(&path).unwrap();
    let back = SkillFile::load(&path).unwrap();
    assert_eq!(back, s);
    assert_eq!(back.format_version, SKILL_FORMAT_VERSION);
    assert_eq!(back.dims, vec!["x", "y", "z", "rx", "ry", "rz"]);
    let q = back.to_promp().unwrap();
    assert_eq!(
        q, p,
        "weights and covariances must survive JSON bit for bit"
    );
    let r = back.reference_orientation();
    assert!((r.angle_to(&UnitQuaternion::from_euler_angles(3.1, 0.1, 0.4))).abs() < 1e-12);
}

fn expect_invalid(s: &SkillFile, field: &str, reason: &str) {
    match s.validate() {
        Err(SkillError::Invalid {
            field: f,
            reason: r,
        }) => {
            assert_eq!(f, field, "reason: {r}");
            assert!(r.contains(reason), "{f}: {r} (expected {reason:?})");
        }
        other => panic!("expected {field} invalid, got {other:?}"),
    }
}

#[test]
fn each_malformed_field_is_named() {
    let (_, good) = skill();
    good.validate().unwrap();
    let d = good.mu_w.len();
    let mut s = good.clone();
    s.sigma_w[3][5] = f64::NAN;
    expect_invalid(&s, "sigma_w[3][5]", "not finite");
    let mut s = good.clone();
    s.sigma_w[2][7] += 1.0;
    expect_invalid(&s, "sigma_w", "not symmetric at (2,7)");
    let mut s = good.clone();
    s.sigma_w[4][4] = -3e-2;
    expect_invalid(
        &s,
        "sigma_w",
        "not positive semi-definite (min eigenvalue -",
    );
    let mut s = good.clone();
    s.sigma_w[1].pop();
    expect_invalid(&s, "sigma_w[1]", &format!("length {}, expected {d}", d - 1));
    let mut s = good.clone();
    s.sigma_y.pop();
    expect_invalid(&s, "sigma_y", "5 rows, expected 6");
    let mut s = good.clone();
    s.basis.n = 0;
    expect_invalid(&s, "basis.n", "0 outside 1..=64");
    s.basis.n = 65;
    expect_invalid(&s, "basis.n", "65 outside 1..=64");
    let mut s = good.clone();
    s.basis.width = 0.0;
    expect_invalid(&s, "basis.width", "positive");
    let mut s = good.clone();
    s.mu_w.push(0.0);
    expect_invalid(
        &s,
        "mu_w",
        &format!("length {}, expected dims*n = {d}", d + 1),
    );
    let mut s = good.clone();
    s.mu_w[7] = f64::INFINITY;
    expect_invalid(&s, "mu_w[7]", "not finite");
    let mut s = good.clone();
    s.dims.clear();
    expect_invalid(&s, "dims", "outside 1..=7");
    let mut s = good.clone();
    s.dims[2] = "x".into();
    expect_invalid(&s, "dims[2]", "repeated");
    let mut s = good.clone();
    s.name = "bad name".into();
    expect_invalid(&s, "name", "not allowed");
    let mut s = good.clone();
    s.duration_s = 0.0;
    expect_invalid(&s, "duration_s", "outside the executable");
    // The daemon's motion limits are the file's: 0.01 s or 2 h would be refused at push.
    for bad in [0.01, 7200.0, f64::NAN] {
        let mut s = good.clone();
        s.duration_s = bad;
        expect_invalid(&s, "duration_s", "0.05–3600 s");
    }
    let mut s = good.clone();
    s.reference_orientation_wxyz = [1.0, 1.0, 0.0, 0.0];
    expect_invalid(&s, "reference_orientation_wxyz", "unit quaternion");
    // An unknown placement mode is refused when the file is read, naming the value.
    let text = good.to_json_string().unwrap();
    assert!(text.contains("\"mode\": \"draw\""), "{text}");
    let bad = text.replace("\"mode\": \"draw\"", "\"mode\": \"fly\"");
    let e = SkillFile::from_json_str_named(&bad, "fly.json")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("fly.json") && e.contains("unknown variant `fly`"),
        "{e}"
    );
    // Each mode's wire code decodes to the same mode; unknown codes are refused.
    for m in PlacementMode::ALL {
        assert_eq!(PlacementMode::from_code(m.code()), Some(m));
        assert_eq!(m.as_str().parse::<PlacementMode>(), Ok(m));
    }
    assert_eq!(PlacementMode::from_code(3), None);
    let mut s = good.clone();
    s.placement.workspace = Some([0.3, 0.6, 0.2, -0.2, 0.0, 0.3]);
    expect_invalid(&s, "placement.workspace", "y range");
    let mut s = good.clone();
    s.placement.scale = -1.0;
    expect_invalid(&s, "placement.scale", "> 0");
    let mut s = good.clone();
    s.provenance.log_likelihood = f64::NEG_INFINITY;
    expect_invalid(&s, "provenance.log_likelihood", "not finite");
    let mut s = good.clone();
    // Version 2 files (basis centres at the interval midpoints) and version 1 files are
    // refused, as is any newer version.
    for version in [1, 2, SKILL_FORMAT_VERSION + 1] {
        s.format_version = version;
        assert!(matches!(
            s.validate(),
            Err(SkillError::Version { found, expected: SKILL_FORMAT_VERSION }) if found == version
        ));
    }
}

#[test]
fn json_errors_name_file_line_and_field() {
    let (_, good) = skill();
    let text = good.to_json_string().unwrap();
    let broken = text.replacen("\"duration_s\": 4.0", "\"duration_s\": \"four\"", 1);
    assert_ne!(broken, text);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.json");
    std::fs::write(&path, &broken).unwrap();
    let msg = SkillFile::load(&path).unwrap_err().to_string();
    assert!(
        msg.contains("broken.json: line") && msg.contains("invalid type"),
        "{msg}"
    );
    let missing = text.replacen("\"duration_s\": 4.0,", "", 1);
    let msg = SkillFile::from_json_str(&missing).unwrap_err().to_string();
    assert!(msg.contains("duration_s"), "{msg}");
    let msg = SkillFile::load(dir.path().join("nope.json"))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("nope.json"), "{msg}");
    // Validation runs on load, and its errors name the file too.
    let bad = text.replacen("\"n\": 5", "\"n\": 0", 1);
    let msg = SkillFile::from_json_str(&bad).unwrap_err().to_string();
    assert!(
        msg.starts_with("<string>: basis.n: 0 outside 1..=64"),
        "{msg}"
    );
    std::fs::write(&path, &bad).unwrap();
    let msg = SkillFile::load(&path).unwrap_err().to_string();
    assert!(msg.contains("broken.json: basis.n: 0 outside"), "{msg}");
}

#[test]
fn a_write_error_names_the_file_and_its_cause_once() {
    let (_, s) = skill();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("missing/wave.json");
    let err = s.save(&path).unwrap_err();
    assert!(matches!(err, SkillError::Io { .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("missing/wave.json") && text.contains("os error"),
        "{text}"
    );
    // The cause is part of the message; handing it out again as `source()` would print it twice
    // in an error chain.
    assert!(std::error::Error::source(&err).is_none(), "{text}");
}

#[test]
fn names_follow_one_rule() {
    use mimic_promp::skill::check_name;
    assert!(check_name("digit_3.v2-a").is_ok());
    for bad in ["", "with space", "slash/name", &"x".repeat(64)] {
        assert!(check_name(bad).is_err(), "{bad:?}");
    }
    let (_, mut s) = skill();
    s.name = "é".into();
    assert!(matches!(s.validate(), Err(SkillError::Invalid { field, .. }) if field == "name"));
}

#[test]
fn the_rules_for_fields_that_travel_to_the_daemon_name_their_field() {
    use mimic_promp::skill::check_format_version;
    check_format_version(SKILL_FORMAT_VERSION).unwrap();
    let e = check_format_version(99).unwrap_err();
    assert!(
        e.to_string()
            .starts_with("format_version: 99, this program reads version 3"),
        "{e}"
    );
    // The file's own check is the same rule.
    let (_, mut s) = skill();
    s.format_version = 99;
    assert_eq!(s.validate().unwrap_err().to_string(), e.to_string());

    for mode in PlacementMode::ALL {
        assert_eq!(PlacementMode::decode(mode.code()).unwrap(), mode);
    }
    let e = PlacementMode::decode(99).unwrap_err();
    assert_eq!(
        e.to_string(),
        "placement.mode: code 99 is unknown (0 none, 1 draw, 2 place)"
    );
}
