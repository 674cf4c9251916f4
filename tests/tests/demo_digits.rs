//! `mimic demo digits` and `mimic demo lasa` end to end: synthetic recordings through the full
//! pipeline, skills drawn by a real spawned `mimicd` (fast clock), figures on disk.

mod demo_common;

use demo_common::{assert_png, json, mimic, num, Daemon};

#[test]
fn demo_digits_draws_every_digit_on_a_spawned_daemon() {
    let daemon = Daemon::spawn("digits", "digits");
    let out = tempfile::tempdir().expect("temp dir");
    let o = out.path().to_str().expect("utf-8 path");
    let res = mimic(&[
        "--json",
        "--instance",
        &daemon.instance,
        "demo",
        "digits",
        "--digits",
        "0,3,7",
        "--demos",
        "4",
        "--sweep",
        "6:18:6",
        "--out",
        o,
    ]);
    let v = json(&res);
    assert!(
        res.status.success(),
        "exit {:?}: {v}\n{}",
        res.status.code(),
        String::from_utf8_lossy(&res.stderr)
    );
    assert_eq!(v["daemon"], "existing", "{v}");
    let digits = v["digits"].as_array().expect("digits array");
    assert_eq!(
        digits
            .iter()
            .map(|d| d["digit"].as_u64().unwrap_or(99))
            .collect::<Vec<_>>(),
        vec![0, 3, 7]
    );
    for d in digits {
        assert_eq!(d["ok"], true, "{d}");
        let rms = num(d, "tracking_rms_m");
        assert!(rms > 0.0 && rms <= 1e-3, "tracking RMS {rms} m: {d}");
        assert!(num(d, "tracking_max_m") >= rms);
        assert!(num(d, "mean_to_truth_rms_m") <= 3e-3, "{d}");
        assert!(num(d, "drawn_to_mean_rms_m") <= 1e-3, "{d}");
        // Something was drawn: most of the executed samples touch the sheet.
        let dur = num(d, "duration_s");
        assert!(dur > 1.0, "{d}");
        assert!(
            d["drawn_samples"].as_f64().unwrap_or(0.0) > 0.8 * dur * 1000.0,
            "{d}"
        );
        assert_eq!(d["overruns"], 0, "{d}");
    }
    // Distinct grid cells: the digits are side by side, not on top of each other.
    let cells: Vec<[f64; 2]> = digits
        .iter()
        .map(|d| {
            [
                d["offset_m"][0].as_f64().unwrap(),
                d["offset_m"][1].as_f64().unwrap(),
            ]
        })
        .collect();
    assert!(cells[0] != cells[1] && cells[1] != cells[2]);
    let figures: Vec<&str> = v["figures"]
        .as_array()
        .expect("figures")
        .iter()
        .filter_map(|f| f.as_str())
        .collect();
    for stem in [
        "fig4_demos_and_mean.png",
        "fig5_basis_sweep.png",
        "fig7_pose_axes_digit_0.png",
        "executed_digit_7.png",
    ] {
        let f = figures
            .iter()
            .find(|f| f.ends_with(stem))
            .unwrap_or_else(|| panic!("{stem} not in {figures:?}"));
        assert_png(std::path::Path::new(f));
    }
    let sweep = v["sweep"].as_array().expect("sweep");
    assert_eq!(sweep.len(), 3);
    // More basis functions never fit the demonstrations worse (nested bases on a fine grid).
    assert!(num(&sweep[2], "fit_error_m") <= num(&sweep[0], "fit_error_m") + 1e-9);
    assert!(out.path().join("report.json").is_file());
    assert!(out.path().join("skills/digit_3.json").is_file());
    assert_eq!(daemon.stop(), Some(0));
}

#[test]
fn demo_lasa_starts_a_private_daemon_and_stops_it() {
    let out = tempfile::tempdir().expect("temp dir");
    let o = out.path().to_str().expect("utf-8 path");
    let inst = demo_common::instance("lasa-none");
    let res = mimic(&[
        "--json",
        "--instance",
        &inst,
        "demo",
        "lasa",
        "--shape",
        "Angle",
        "--sweep",
        "8:16:8",
        "--out",
        o,
    ]);
    let v = json(&res);
    assert!(
        res.status.success(),
        "{v}\n{}",
        String::from_utf8_lossy(&res.stderr)
    );
    assert_eq!(v["daemon"], "private", "{v}");
    assert_eq!(v["daemon_exit_code"], 0, "{v}");
    let s = &v["shapes"][0];
    assert_eq!(s["ok"], true, "{s}");
    assert!(num(s, "tracking_rms_m") <= 1e-3);
    assert!(
        !mimic_client::ipc::daemon_alive(v["instance"].as_str().unwrap_or("")),
        "private daemon left running"
    );
    assert_png(&out.path().join("fig4_demos_and_mean.png"));
}

#[test]
fn demo_digits_rejects_bad_arguments_with_usage_code() {
    let res = mimic(&["demo", "digits", "--digits", "4,12", "--no-run"]);
    assert_eq!(res.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&res.stderr).contains("12 is not a digit"));
    let res = mimic(&["demo", "lasa", "--shape", "NoSuchShape", "--no-run"]);
    assert_eq!(res.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&res.stderr).contains("Angle"),
        "lists the known shapes"
    );
}
