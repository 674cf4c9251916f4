//! `mimic demo video` end to end: rendered RGB-D clips of a hand with known joints → `mimic
//! track` → one skill → drawn by a private `mimicd` (fast clock); the report's tracking accuracy,
//! the drawing and the landmarks figure checked.

mod demo_common;

use std::path::Path;

use demo_common::{assert_png, json, mimic, num, probe_video};
use mimic_client::figures::LANDMARK_RGB;
use mimic_synth::rendered_hand::{CENTROID_GOAL_MM, PATH_RATIO_GOAL, SHAPE_RMS_GOAL_MM};

/// Width, height and RGB8 pixels of the PNG at `path`.
fn read_rgb(path: &Path) -> (usize, usize, Vec<u8>) {
    let f = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(std::io::BufReader::new(f))
        .read_info()
        .expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("PNG data");
    let channels = info.color_type.samples();
    let rgb = buf[..info.buffer_size()]
        .chunks_exact(channels)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width as usize, info.height as usize, rgb)
}

#[test]
fn demo_video_tracks_rendered_clips_learns_and_draws_on_a_private_daemon() {
    let out = tempfile::tempdir().expect("temp dir");
    let o = out.path().to_str().expect("utf-8 path");
    let inst = demo_common::instance("video-none");
    let res = mimic(&[
        "--json",
        "--instance",
        &inst,
        "demo",
        "video",
        "--demos",
        "2",
        "--video-size",
        "320x180",
        "--video-fps",
        "10",
        "-o",
        o,
    ]);
    let v = json(&res);
    assert!(
        res.status.success(),
        "{v}\n{}",
        String::from_utf8_lossy(&res.stderr)
    );
    assert_eq!(v["ok"], true, "{v}");
    assert_eq!(v["daemon"], "private", "{v}");
    assert_eq!(v["daemon_exit_code"], 0, "{v}");
    assert!(
        !mimic_client::ipc::daemon_alive(v["instance"].as_str().unwrap_or("")),
        "private daemon left running"
    );

    // Every clip tracked in every frame, within the accuracy goal against the hand's joints.
    let demos = v["demos"].as_array().expect("demos");
    assert_eq!(demos.len(), 2, "{v}");
    for d in demos {
        let frames = d["spec"]["frames"].as_u64().expect("frames");
        assert_eq!(d["frames_with_hand"].as_u64(), Some(frames), "{d}");
        assert_eq!(d["frames_fused"].as_u64(), Some(frames), "{d}");
        let a = &d["accuracy"];
        assert!(num(a, "centroid_mm") <= CENTROID_GOAL_MM, "{d}");
        assert!(num(a, "shape_rms_mm") <= SHAPE_RMS_GOAL_MM, "{d}");
        assert!(PATH_RATIO_GOAL.contains(&num(a, "path_ratio")), "{d}");
        assert_eq!(a["frames"].as_u64(), Some(frames), "{d}");
        assert_eq!(d["ok"], true, "{d}");
    }
    // The two clips differ (size, place, speed).
    assert_ne!(demos[0]["spec"], demos[1]["spec"], "{v}");

    // The skill ran to the end and drew its mean on the sheet.
    let s = &v["shapes"][0];
    assert_eq!(s["ok"], true, "{s}");
    assert!(num(s, "tracking_rms_m") <= 1e-3, "{s}");
    assert!(num(s, "drawn_to_mean_rms_m") <= 1e-3, "{s}");
    let dur = num(s, "duration_s");
    assert!(dur > 1.0, "{s}");
    let received = dur * 1000.0 - num(s, "telemetry_missed");
    assert!(num(s, "drawn_samples") > 0.8 * received, "{s}");
    assert_eq!(s["overruns"], 0, "{s}");
    let (w, h, frames) = probe_video(&out.path().join("execution.mp4"));
    assert_eq!((w, h), (320, 180));
    assert!(
        (frames as f64 - (dur * 10.0 + 1.0)).abs() <= 2.0,
        "{frames}"
    );
    assert_png(&out.path().join(format!(
        "executed_{}.png",
        s["skill"].as_str().unwrap_or("")
    )));

    // The landmarks figure: a dot of the landmark colour at every tracked landmark, and those
    // landmarks on the hand in the clip's own colour frame (skin is red over blue, the wall
    // blue over red).
    let fig = &v["landmarks_figure"];
    assert_eq!(
        fig["landmark_rgb"],
        serde_json::json!(LANDMARK_RGB),
        "{fig}"
    );
    let path = Path::new(fig["path"].as_str().expect("figure path"));
    assert_png(path);
    let (fw, _, pixels) = read_rgb(path);
    let tiles = fig["tiles"].as_array().expect("tiles");
    assert_eq!(tiles.len(), 4, "{fig}");
    let clip = Path::new(demos[0]["clip"].as_str().expect("clip"));
    let (mut on_skin, mut total) = (0, 0);
    for t in tiles {
        let frame = t["frame"].as_u64().expect("frame");
        let origin = [0, 1].map(|i| t["origin"][i].as_f64().expect("origin"));
        let (cw, _, colour) = read_rgb(&clip.join(format!("colour/{frame:06}.png")));
        let landmarks = t["landmarks"].as_array().expect("landmarks");
        assert_eq!(landmarks.len(), 21, "{t}");
        for p in landmarks {
            let [x, y] = [0, 1].map(|i| p[i].as_f64().expect("pixel").round());
            let k = 3 * (y as usize * fw + x as usize);
            assert_eq!(
                pixels[k..k + 3],
                LANDMARK_RGB,
                "figure pixel ({x}, {y}) of {t}"
            );
            let (u, v) = ((x - origin[0]) as usize, (y - origin[1]) as usize);
            let c = &colour[3 * (v * cw + u)..3 * (v * cw + u) + 3];
            total += 1;
            if i32::from(c[0]) > i32::from(c[2]) + 30 {
                on_skin += 1;
            }
        }
    }
    assert!(
        on_skin * 10 >= total * 9,
        "{on_skin} of {total} landmarks on the hand"
    );
}
