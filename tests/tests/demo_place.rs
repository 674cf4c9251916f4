//! `mimic demo place` end to end: placing demonstrations → ProMP → a real contact grasp in
//! `scene_place` on a real `mimicd`; the cube has its weight, and where it rests is measured
//! from the simulator's state in the telemetry.

mod demo_common;

use demo_common::{assert_exit_says, assert_png, json, mimic, num, probe_video, Daemon};
use mimic_client::cmd::demo::place::{
    CUBE_REST_Z, MISSED_BELOW_M, PLACE_OK_M, REST_SPEED_M_S, REST_Z_TOL_M,
};

#[test]
fn demo_place_carries_the_cube_by_friction_and_it_rests_on_the_default_targets() {
    let out = tempfile::tempdir().expect("temp dir");
    let o = out.path().to_str().expect("utf-8 path");
    let inst = demo_common::instance("place-none");
    let res = mimic(&[
        "--json",
        "--instance",
        &inst,
        "demo",
        "place",
        "--out",
        o,
        "--video-size",
        "320x180",
        "--video-fps",
        "10",
    ]);
    let v = json(&res);
    assert_eq!(v["daemon"], "private");
    assert_eq!(v["daemon_exit_code"], 0);
    let t = v["targets"].as_array().expect("targets");
    assert_eq!(t.len(), 5, "the five default targets");
    assert_exit_says(&res, &v, t);
    let mut placed = 0;
    for r in t {
        // Placed within 2 cm, and resting on the table half a second after the release: its
        // centre within 1 mm of the resting height and still — a cube without weight would
        // have stayed 3 mm up where the gripper let go.
        let rest = &r["rest"];
        let resting = rest["resting"] == true
            && num(rest, "height_above_rest_m").abs() <= REST_Z_TOL_M
            && num(rest, "speed_m_s") < REST_SPEED_M_S;
        if r["ok"] == true && num(r, "placement_error_m") <= PLACE_OK_M && resting {
            placed += 1;
        }
        assert_eq!(
            r["ok"],
            resting && num(r, "placement_error_m") <= PLACE_OK_M,
            "{r}"
        );
        assert!(num(r, "tracking_rms_m") <= 1e-3, "{r}");
        // Where it ended (after the retreat) is reported and on the table too.
        let fin = &r["object_final"];
        let z = fin[2].as_f64().expect("object_final z");
        assert!((z - CUBE_REST_Z).abs() <= REST_Z_TOL_M, "{r}");
        // The cube really travelled: from the table centre to the target area.
        let start = &r["object_start"];
        let moved = ((fin[0].as_f64().unwrap() - start[0].as_f64().unwrap()).powi(2)
            + (fin[1].as_f64().unwrap() - start[1].as_f64().unwrap()).powi(2))
        .sqrt();
        assert!(moved > 0.2, "cube moved only {moved} m: {r}");
        // Held by contact: the fingers stopped at the cube's faces, not at their command.
        assert!(num(r, "grip_width_m") > MISSED_BELOW_M, "{r}");
        // Carried by friction: it slid less than a millimetre down the pads.
        assert!(num(r, "slip_m").abs() < 1e-3, "{r}");
    }
    assert!(placed >= 4, "{placed} of 5 placed and resting: {v}");
    assert_png(&out.path().join("fig6_targets.png"));
    assert_png(&out.path().join("executed_target_1.png"));
    // execution.mp4: the five placements, one frame per 0.1 s of each.
    let (w, h, frames) = probe_video(&out.path().join("execution.mp4"));
    assert_eq!((w, h), (320, 180));
    let expected: f64 = t.iter().map(|r| num(r, "duration_s") * 10.0 + 1.0).sum();
    assert!(
        (frames as f64 - expected).abs() <= 6.0,
        "{frames} frames, expected about {expected:.0}"
    );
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

#[test]
fn demo_place_with_a_moving_target_lands_the_cube_where_the_target_stopped() {
    use mimic_client::cmd::demo::place::{moving_target_at, RETARGET_PHASES};
    let out = tempfile::tempdir().expect("temp dir");
    let o = out.path().to_str().expect("utf-8 path");
    let inst = demo_common::instance("place-moving");
    let target = [0.5, -0.3];
    let res = mimic(&[
        "--json",
        "--instance",
        &inst,
        "demo",
        "place",
        "--moving-target",
        "--targets",
        "0.5,-0.3",
        "--out",
        o,
    ]);
    let v = json(&res);
    assert_eq!(v["clock"], "realtime");
    let t = v["targets"].as_array().expect("targets");
    assert_exit_says(&res, &v, t);
    let r = &t[0];
    // Retargeted while carrying, once per observation of the target.
    let retargets = r["retargets"].as_array().expect("retargets");
    assert_eq!(retargets.len(), RETARGET_PHASES.len(), "{r}");
    // Where the run started to go is far from where the target stopped: without the retargets
    // the cube would land more than 2 cm off.
    let first = moving_target_at(target, 0.0);
    let off = ((first[0] - target[0]).powi(2) + (first[1] - target[1]).powi(2)).sqrt();
    assert!(off > PLACE_OK_M, "{off}");
    // Where the cube rests, from the simulator's state, is within 2 cm of where the target is
    // at the release (it stopped at phase 0.6), and it rests on the table.
    let fin = &r["object_final"];
    let err = ((fin[0].as_f64().unwrap() - target[0]).powi(2)
        + (fin[1].as_f64().unwrap() - target[1]).powi(2))
    .sqrt();
    assert!(
        err <= PLACE_OK_M,
        "cube {:.1} mm from the target: {r}",
        err * 1e3
    );
    assert!((num(r, "placement_error_m") - err).abs() < 1e-12, "{r}");
    assert_eq!(r["rest"]["resting"], true, "{r}");
    assert_eq!(r["ok"], true, "{r}");
}
