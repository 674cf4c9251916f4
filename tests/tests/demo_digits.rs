//! `mimic demo digits` and `mimic demo lasa` end to end: synthetic recordings through the full
//! pipeline, skills drawn by a real spawned `mimicd` (fast clock), figures on disk.

mod demo_common;

use demo_common::{assert_exit_says, assert_png, json, mimic, num, probe_video, Daemon};
use mimic_client::cmd::demo::common::report::{
    SHAPE_LENGTH_RATIO_OK, SHAPE_RMS_OK_M, TRACKING_OK_M, TRUTH_OK_M,
};

/// `mimic --json --instance … demo digits ARGS --out OUT` on `daemon`.
fn demo_digits(daemon: &Daemon, out: &std::path::Path, args: &[&str]) -> std::process::Output {
    let o = out.to_str().expect("utf-8 path");
    let mut all = vec!["--json", "--instance", &daemon.instance, "demo", "digits"];
    all.extend(args);
    // A small video keeps the test fast; `demo_lasa_…` checks the default size.
    all.extend(["--video-size", "320x180", "--video-fps", "10"]);
    all.extend(["--out", o]);
    mimic(&all)
}

/// The skill of row `d` was drawn: tracked within [`TRACKING_OK_M`], most executed samples on
/// the sheet and close to the mean, no overrun, the pen's turn reported.
fn assert_drew(d: &serde_json::Value) {
    let rms = num(d, "tracking_rms_m");
    assert!(
        rms > 0.0 && rms <= TRACKING_OK_M,
        "tracking RMS {rms} m: {d}"
    );
    assert!(num(d, "tracking_max_m") >= rms);
    assert!(num(d, "drawn_to_mean_rms_m") <= 1e-3, "{d}");
    let dur = num(d, "duration_s");
    assert!(dur > 1.0, "{d}");
    // Most of the received executing samples touch the sheet (on a loaded machine the fast
    // clock can outrun the client, which then misses some samples).
    let received = dur * 1000.0 - num(d, "telemetry_missed");
    assert!(received > 0.5 * dur * 1000.0, "{d}");
    assert!(num(d, "drawn_samples") > 0.8 * received, "{d}");
    assert_eq!(d["overruns"], 0, "{d}");
    assert!(num(d, "pen_turn_rad").abs() <= std::f64::consts::PI, "{d}");
}

/// After 3, the wrist as the drawing left it cannot carry the lifted pen straight to the start
/// of 5 (joint 5 meets its limit on the way); the demo turns the wrist back to tool-down and
/// goes on, instead of ending with the refusal.
#[test]
fn digits_whose_transit_needs_the_wrist_turned_back_are_all_drawn() {
    let daemon = Daemon::spawn("digits", "digits_transit");
    let out = tempfile::tempdir().expect("temp dir");
    let res = demo_digits(
        &daemon,
        out.path(),
        // The default 10 demonstrations: with 4 the learned 3 ends elsewhere and the move passes.
        &["--digits", "2,3,5", "--sweep", "6:6", "--no-video"],
    );
    let v = json(&res);
    let digits = v["digits"].as_array().expect("digits array");
    assert_eq!(digits.len(), 3, "{v}");
    for d in digits {
        assert_drew(d);
    }
}

#[test]
fn demo_digits_draws_every_digit_on_a_spawned_daemon() {
    let daemon = Daemon::spawn("digits", "digits");
    let out = tempfile::tempdir().expect("temp dir");
    let res = demo_digits(
        &daemon,
        out.path(),
        &["--digits", "0,3,7", "--demos", "4", "--sweep", "6:18:6"],
    );
    let v = json(&res);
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
        assert_drew(d);
        assert!(num(d, "mean_to_truth_rms_m") <= TRUTH_OK_M, "{d}");
        // The shape against the ground truth (timing-free) is measured and judged: a digit
        // passes only if it keeps the demonstrated size and shape.
        let ratio = num(d, "path_length_ratio");
        let shape = num(d, "shape_rms_m");
        assert!(
            ratio > 0.5 && ratio < 1.5 && shape > 0.0 && shape < 0.02,
            "{d}"
        );
        let keeps_shape = ratio >= SHAPE_LENGTH_RATIO_OK && shape <= SHAPE_RMS_OK_M;
        assert_eq!(d["ok"], keeps_shape, "everything but the shape passes: {d}");
        let failures = d["failures"].to_string();
        assert_eq!(
            failures.contains("path-length ratio") || failures.contains("shape RMS"),
            !keeps_shape,
            "{d}"
        );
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
    // execution.mp4: every digit's execution back to back, one frame per 0.1 s of each.
    let video = v["video"].as_str().expect("video path");
    assert!(video.ends_with("execution.mp4"), "{v}");
    let (w, h, frames) = probe_video(std::path::Path::new(video));
    assert_eq!((w, h), (320, 180));
    let expected: f64 = digits
        .iter()
        .map(|d| num(d, "duration_s") * 10.0 + 1.0)
        .sum();
    assert!(
        (frames as f64 - expected).abs() <= digits.len() as f64 + 1.0,
        "{frames} frames, expected about {expected:.0}"
    );
    assert_exit_says(&res, &v, digits);
    assert_eq!(daemon.stop(), Some(0));
}

#[test]
fn digit_0_is_drawn_although_its_demonstrated_pen_angle_is_out_of_the_wrists_range() {
    // Learned from the default ten demonstrations, digit 0 starts with the pen turned almost
    // half a turn from the arm's home orientation: held that way, joint 7 would leave its range
    // and the daemon refuses the run (exit 3). The robot turns the pen about its own axis.
    let daemon = Daemon::spawn("digits", "digit0");
    let out = tempfile::tempdir().expect("temp dir");
    let res = demo_digits(&daemon, out.path(), &["--digits", "0", "--sweep", "6:8"]);
    let v = json(&res);
    let digits = v["digits"].as_array().expect("digits array");
    assert_drew(&digits[0]);
    assert_exit_says(&res, &v, digits);
    assert_eq!(daemon.stop(), Some(0));
}

#[test]
fn the_demos_skill_file_is_the_one_mimic_learn_writes_from_the_same_recordings() {
    let out = tempfile::tempdir().expect("temp dir");
    let d = out.path().join("D");
    let x = out.path().join("X");
    let d_str = d.to_str().expect("utf-8 path");
    let res = mimic(&[
        "demo",
        "digits",
        "--no-run",
        "--keep-recordings",
        "--digits",
        "3",
        "--demos",
        "4",
        "--sweep",
        "6:8",
        "--out",
        d_str,
    ]);
    // The shape criterion may fail the digit (exit 1); the files are written either way.
    assert!(
        matches!(res.status.code(), Some(0 | 1)),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    // The recordings as a shell glob gives them: sorted, the demo's own paths.
    let rec = d.join("recordings").join("digit_3");
    let mut demos: Vec<String> = std::fs::read_dir(&rec)
        .expect("the kept recordings")
        .map(|e| e.expect("entry").path().display().to_string())
        .collect();
    demos.sort();
    assert_eq!(demos.len(), 4);
    std::fs::create_dir_all(&x).expect("output folder");
    let learned = x.join("digit_3.json");
    let mut args = vec!["learn", "--format", "recording"];
    args.extend(demos.iter().map(String::as_str));
    args.extend(["-o", learned.to_str().expect("utf-8 path")]);
    let res = mimic(&args);
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let by_demo = std::fs::read(d.join("skills").join("digit_3.json")).expect("demo skill");
    let by_learn = std::fs::read(&learned).expect("learned skill");
    assert!(
        by_demo == by_learn,
        "the demo's skill file differs from mimic learn's ({} vs {} bytes)",
        by_demo.len(),
        by_learn.len()
    );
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
    // The demo's own video, at the default size and rate: 30 frames per executed second.
    let (w, h, frames) = probe_video(&out.path().join("execution.mp4"));
    assert_eq!((w, h), (1280, 720));
    let expected = num(s, "duration_s") * 30.0 + 1.0;
    assert!(
        (frames as f64 - expected).abs() <= 2.0,
        "{frames} vs {expected}"
    );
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
