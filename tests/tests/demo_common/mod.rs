//! Helpers of the demo tests: the real `mimic` and `mimicd` binaries, a spawned daemon, PNG checks.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// `target/<profile>/NAME`, built by `cargo build` (the `./x test` setup builds every binary).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let p = exe
        .parent()
        .and_then(Path::parent)
        .expect("target dir")
        .join(name);
    assert!(
        p.exists(),
        "{} not found; build the binaries first (`cargo build --release --bins`)",
        p.display()
    );
    p
}

/// A unique instance name for this test process.
pub fn instance(tag: &str) -> String {
    format!("demo-t{}-{tag}", std::process::id())
}

/// A `mimicd --clock fast` child; SIGTERM and wait on drop.
pub struct Daemon {
    /// Instance served.
    pub instance: String,
    child: Child,
}

impl Daemon {
    /// Starts `mimicd --headless --clock fast --scene SCENE` and waits until it serves.
    pub fn spawn(scene: &str, tag: &str) -> Daemon {
        let instance = instance(tag);
        let log = std::env::temp_dir().join(format!("mimicd-{instance}.log"));
        let file = std::fs::File::create(&log).expect("log file");
        let child = Command::new(bin("mimicd"))
            .args([
                "--headless",
                "--clock",
                "fast",
                "--scene",
                scene,
                "--instance",
                &instance,
            ])
            .stdin(Stdio::null())
            .stdout(file.try_clone().expect("log handle"))
            .stderr(file)
            .spawn()
            .expect("starting mimicd");
        let d = Daemon {
            instance: instance.clone(),
            child,
        };
        if let Err(e) = mimic_client::ipc::DaemonClient::connect(&instance, Duration::from_secs(30))
        {
            panic!(
                "mimicd {instance} did not come up: {e}\n{}",
                std::fs::read_to_string(&log).unwrap_or_default()
            );
        }
        d
    }

    /// Stops it with SIGTERM and returns its exit code.
    pub fn stop(mut self) -> Option<i32> {
        self.terminate()
    }

    fn terminate(&mut self) -> Option<i32> {
        // SAFETY: signal to our own child.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        None
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.terminate();
        }
    }
}

/// Runs `mimic ARGS` and returns its output.
pub fn mimic(args: &[&str]) -> Output {
    Command::new(bin("mimic"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("running mimic")
}

/// Parses the single JSON object `mimic --json` prints.
pub fn json(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| {
            panic!(
                "no JSON on stdout\nstdout: {text}\nstderr: {}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
    assert_eq!(
        text.lines().filter(|l| l.starts_with('{')).count(),
        1,
        "exactly one JSON object: {text}"
    );
    serde_json::from_str(line).unwrap_or_else(|e| panic!("bad JSON ({e}): {line}"))
}

/// Checks the PNG signature and decodes the whole image with the `png` crate; it must not be blank.
pub fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .expect("PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut buf).expect("PNG data");
    assert!(
        frame.width > 100 && frame.height > 100,
        "{}: {}x{}",
        path.display(),
        frame.width,
        frame.height
    );
    assert!(
        buf[..frame.buffer_size()].iter().any(|&b| b < 128),
        "{} is blank",
        path.display()
    );
}

/// Number field `key` of `v`.
pub fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing or not a number in {v}"))
}

/// The report's `ok` and the exit code say whether every row passed its acceptance check:
/// exit 0 when all did, 1 (a failed check) otherwise.
pub fn assert_exit_says(out: &Output, report: &serde_json::Value, rows: &[serde_json::Value]) {
    let all_ok = rows.iter().all(|r| r["ok"] == true);
    assert_eq!(report["ok"], all_ok, "{report}");
    assert_eq!(
        out.status.code(),
        Some(if all_ok { 0 } else { 1 }),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Width, height and decoded frame count of the video stream of `mp4`, by ffprobe.
pub fn probe_video(mp4: &Path) -> (u64, u64, u64) {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args(["-show_entries", "stream=width,height,nb_read_frames"])
        .args(["-of", "json"])
        .arg(mp4)
        .output()
        .expect("running ffprobe (Debian package ffmpeg)");
    assert!(
        out.status.success(),
        "ffprobe {}: {}",
        mp4.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("ffprobe JSON");
    let s = &v["streams"][0];
    let frames = s["nb_read_frames"]
        .as_str()
        .and_then(|f| f.parse().ok())
        .expect("nb_read_frames");
    (
        s["width"].as_u64().expect("width"),
        s["height"].as_u64().expect("height"),
        frames,
    )
}

/// Pixel (column, row) of world point `p` in a `w`×`h` image seen from MuJoCo's free camera `v`
/// with vertical field of view `fovy_deg`: the renderer's own projection
/// ([`mimic_sim::render::Camera`], the one the decor paths are drawn through), which the video
/// tests check against where GL draws the arm.
pub fn free_camera_pixel(
    v: &mimic_sim::render::View,
    fovy_deg: f64,
    w: usize,
    h: usize,
    p: [f64; 3],
) -> (usize, usize) {
    let [c, r, _] = mimic_sim::render::Camera::new(v, fovy_deg, w as u32, h as u32)
        .project(p)
        .expect("the point is in front of the camera");
    (c as usize, r as usize)
}
