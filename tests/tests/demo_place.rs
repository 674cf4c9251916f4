//! `mimic demo place` end to end: placing demonstrations → ProMP → a real contact grasp in
//! `scene_place` on a real `mimicd`, the cube's final position measured by the simulator.

mod demo_common;

use demo_common::{assert_png, json, mimic, num, Daemon};

#[test]
fn demo_place_puts_the_cube_on_two_targets() {
    let out = tempfile::tempdir().expect("temp dir");
    let o = out.path().to_str().expect("utf-8 path");
    let inst = demo_common::instance("place-none");
    let res = mimic(&[
        "--json",
        "--instance",
        &inst,
        "demo",
        "place",
        "--targets",
        "0.5,-0.3;0.55,-0.25",
        "--out",
        o,
    ]);
    let v = json(&res);
    assert!(
        res.status.success(),
        "{v}\n{}",
        String::from_utf8_lossy(&res.stderr)
    );
    assert_eq!(v["daemon"], "private");
    assert_eq!(v["daemon_exit_code"], 0);
    let t = v["targets"].as_array().expect("targets");
    assert_eq!(t.len(), 2);
    for r in t {
        assert_eq!(r["ok"], true, "{r}");
        assert!(num(r, "placement_error_m") <= 0.02, "{r}");
        assert!(num(r, "tracking_rms_m") <= 1e-3, "{r}");
        // The cube really travelled: from the table centre to the target area.
        let (start, fin) = (&r["object_start"], &r["object_final"]);
        let moved = ((fin[0].as_f64().unwrap() - start[0].as_f64().unwrap()).powi(2)
            + (fin[1].as_f64().unwrap() - start[1].as_f64().unwrap()).powi(2))
        .sqrt();
        assert!(moved > 0.2, "cube moved only {moved} m: {r}");
        // Held by contact: the fingers stopped at the cube's faces (4 cm), not closed.
        assert!(num(r, "grip_width_m") > 0.03, "{r}");
    }
    assert_png(&out.path().join("fig6_targets.png"));
    assert_png(&out.path().join("executed_target_1.png"));
}

#[test]
fn far_shifted_start_is_refused_before_motion() {
    let daemon = Daemon::spawn("place", "shift");
    let out = tempfile::tempdir().expect("temp dir");
    let o = out.path().to_str().expect("utf-8 path");
    let res = mimic(&[
        "--json",
        "--instance",
        &daemon.instance,
        "demo",
        "place",
        "--demos",
        "4",
        "--start-shift",
        "0.45,0.5",
        "--out",
        o,
    ]);
    assert_eq!(
        res.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let v = json(&res);
    assert_eq!(v["daemon"], "existing");
    let p = &v["start_shift"];
    assert_eq!(p["rejected"], true, "{p}");
    let reason = p["reason"].as_str().unwrap_or("");
    assert!(reason.contains("phase"), "reason names the phase: {reason}");
    assert!(
        reason.contains("reach") || reason.contains("limit"),
        "reason names the limit: {reason}"
    );
    // Refused before motion: the arm never left home (no run executed, nothing placed).
    assert_eq!(v["targets"].as_array().map(Vec::len), Some(0));
    let mut c = mimic_client::ipc::DaemonClient::connect(
        &daemon.instance,
        std::time::Duration::from_secs(2),
    )
    .expect("connect");
    let st = c.status().expect("status");
    assert_eq!(st.state, "idle", "the arm moved: {st:?}");
    drop(c);
    assert_eq!(daemon.stop(), Some(0));
}
