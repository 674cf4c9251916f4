//! `mimic view` under Xvfb: the window of a live daemon's scene, captured from the X server by
//! ffmpeg's x11grab, shows the arm where the simulator's forward kinematics puts it (projected
//! through a pinhole camera built here) and matches an offscreen render of the daemon's pose.

mod demo_common;

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use demo_common::{bin, free_camera_pixel, Daemon};
use mimic_sim::render::{RenderSettings, Renderer, View};
use mimic_sim::{panda, scene_path, Data, Model};

const W: usize = 640;
const H: usize = 360;

/// An Xvfb server on its own display; killed (by its pid) on drop.
struct Xvfb {
    child: Child,
    display: String,
}

impl Xvfb {
    fn start() -> Xvfb {
        let n = 50 + std::process::id() % 400;
        let child = Command::new("Xvfb")
            .arg(format!(":{n}"))
            .args(["-screen", "0", "800x600x24", "-nolisten", "tcp"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("starting Xvfb (Debian package xvfb; `./x setup` installs it)");
        let socket = PathBuf::from(format!("/tmp/.X11-unix/X{n}"));
        let deadline = Instant::now() + Duration::from_secs(10);
        while !socket.exists() {
            assert!(Instant::now() < deadline, "Xvfb :{n} did not come up");
            std::thread::sleep(Duration::from_millis(50));
        }
        Xvfb {
            child,
            display: format!(":{n}"),
        }
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The window's pixels as the X server holds them (the window is mapped at 0,0: no window
/// manager runs).
fn screenshot(display: &str, png: &std::path::Path) -> Vec<u8> {
    let grab = |extra: &[&str]| {
        Command::new("ffmpeg")
            .args(["-v", "error", "-y", "-f", "x11grab", "-draw_mouse", "0"])
            .args([
                "-video_size",
                &format!("{W}x{H}"),
                "-i",
                &format!("{display}+0,0"),
            ])
            .args(["-frames:v", "1"])
            .args(extra)
            .output()
            .expect("running ffmpeg")
    };
    let out = grab(&[png.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = grab(&["-f", "rawvideo", "-pix_fmt", "rgb24", "-"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.stdout.len(), 3 * W * H);
    out.stdout
}

#[test]
fn the_view_window_shows_the_daemons_arm() {
    let daemon = Daemon::spawn("digits", "view");
    let x = Xvfb::start();
    let view = Command::new(bin("mimic"))
        .args(["--json", "--instance", &daemon.instance, "view"])
        .args(["--size", &format!("{W}x{H}"), "--seconds", "6"])
        .env("DISPLAY", &x.display)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting mimic view");
    std::thread::sleep(Duration::from_secs(4));
    let png = std::env::temp_dir().join(format!("mimic-view-{}.png", std::process::id()));
    let shot = screenshot(&x.display, &png);
    let out = view.wait_with_output().expect("mimic view");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("one JSON object on stdout");
    assert!(report["frames"].as_u64().unwrap() >= 10, "{report}");

    // Not black: the lit table and arm.
    let mean = shot.iter().map(|&b| f64::from(b)).sum::<f64>() / shot.len() as f64;
    assert!(mean > 40.0, "mean brightness {mean:.1}: {}", png.display());

    // The daemon holds `home`: the elbow (link4's origin) shows the white arm.
    let m = Model::from_xml(scene_path("digits").unwrap()).unwrap();
    let mut d = Data::new(&m).unwrap();
    d.reset_keyframe(&m, panda::HOME_KEY).unwrap();
    mimic_sim::forward(&m, &mut d).unwrap();
    let elbow = d.body_pos(m.body("link4").unwrap());
    let (c, r) = free_camera_pixel(
        &View::scene_default(),
        45.0,
        W,
        H,
        [elbow.x, elbow.y, elbow.z],
    );
    let white = (r.saturating_sub(4)..r + 5)
        .flat_map(|rr| (c.saturating_sub(4)..c + 5).map(move |cc| 3 * (W * rr + cc)))
        .filter(|&i| shot[i..i + 3].iter().all(|&v| v > 170))
        .count();
    assert!(
        white >= 20,
        "{white} of 81 white pixels at the elbow ({c},{r}): {}",
        png.display()
    );

    // And it is the offscreen render of that pose (the caption row excepted): colours and row
    // order survive the trip through the X server.
    let mut rnd = Renderer::new(
        &m,
        RenderSettings {
            width: W as u32,
            height: H as u32,
            depth: false,
            ..RenderSettings::default()
        },
    )
    .unwrap();
    rnd.render(&m, &mut d, &[], None).unwrap();
    let skip = 3 * W * 40;
    let diff = shot[skip..]
        .iter()
        .zip(&rnd.rgb()[skip..])
        .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
        .sum::<f64>()
        / (shot.len() - skip) as f64;
    assert!(
        diff < 8.0,
        "window differs from the render by {diff:.1} on average: {}",
        png.display()
    );
    assert_eq!(daemon.stop(), Some(0));
}
