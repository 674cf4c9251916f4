//! Synthetic recordings through the reader, depth step and table frame, against ground truth.

use mimic_learn::camera::DepthOptions;
use mimic_learn::conv::angle_between;
use mimic_learn::io::read_recording;
use mimic_learn::pipeline::{self, Input, PrepareOptions};
use mimic_synth::{self as synth, Noise, SynthOptions, Task};

struct Errors {
    pos_rms: f64,
    pos_max: f64,
    rot_rms_deg: f64,
    rot_max: f64,
    n: usize,
}

/// Per-frame recovered poses (no smoothing, no trimming) vs ground truth.
fn per_frame_errors(dir: &std::path::Path) -> Errors {
    let rec = read_recording(dir).unwrap();
    let raw = rec.to_raw_demo(None, &DepthOptions::default()).unwrap();
    let gt = synth::read_ground_truth(&dir.join("ground_truth.csv")).unwrap();
    assert_eq!(gt.len(), raw.poses.len());
    let (mut sp, mut sr, mut mp, mut mr, mut n) = (0.0, 0.0, 0.0f64, 0.0f64, 0);
    for (p, g) in raw.poses.iter().zip(&gt) {
        assert_eq!(p.is_some(), g.visible, "frame {}", g.frame);
        if let Some(p) = p {
            let e = (p.position - g.tcp.position).length();
            let a = angle_between(p.rotation, g.tcp.rotation);
            sp += e * e;
            sr += a * a;
            mp = mp.max(e);
            mr = mr.max(a);
            n += 1;
        }
    }
    Errors {
        pos_rms: (sp / n as f64).sqrt(),
        pos_max: mp,
        rot_rms_deg: (sr / n as f64).sqrt().to_degrees(),
        rot_max: mr,
        n,
    }
}

fn write(task: Task, index: usize, opts: SynthOptions) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    synth::write_recording(&synth::generate(task, index, &opts), dir.path()).unwrap();
    dir
}

#[test]
fn noise_free_camera_landmarks_recover_ground_truth_exactly() {
    for task in [Task::Digit(3), Task::Place] {
        let opts = SynthOptions {
            seed: 7,
            noise: Noise::NONE,
            camera_landmarks: true,
            ..Default::default()
        };
        let dir = write(task, 0, opts);
        let e = per_frame_errors(dir.path());
        eprintln!(
            "{task:?} exact: pos max {:.3e} m, rot max {:.3e} rad over {} frames",
            e.pos_max, e.rot_max, e.n
        );
        assert!(e.n > 60);
        assert!(e.pos_max <= 1e-9, "position error {}", e.pos_max);
        assert!(e.rot_max <= 1e-9, "rotation error {}", e.rot_max);
    }
}

#[test]
fn noise_free_depth_path_is_limited_by_quantisation() {
    for task in [Task::Digit(8), Task::Place] {
        let opts = SynthOptions {
            seed: 11,
            noise: Noise::NONE,
            ..Default::default()
        };
        let dir = write(task, 1, opts);
        let e = per_frame_errors(dir.path());
        eprintln!(
            "{task:?} noise-free depth: pos rms {:.2} mm max {:.2} mm; rot max {:.2e} rad",
            e.pos_rms * 1e3,
            e.pos_max * 1e3,
            e.rot_max
        );
        // Depth is stored in whole millimetres, the 3×3 median sees the sphere's curvature and a
        // palm keypoint can be partly hidden; the offset is the median over five palm keypoints.
        assert!(e.pos_rms <= 1.5e-3, "position RMS {}", e.pos_rms);
        assert!(e.pos_max <= 3e-3, "position error {}", e.pos_max);
        // Orientation does not depend on depth at all (translation-only offset).
        assert!(e.rot_max <= 1e-9);
    }
}

#[test]
fn default_noise_stays_within_3mm_and_3deg() {
    let mut worst = (0.0f64, 0.0f64);
    for (task, i) in [(Task::Digit(2), 0), (Task::Digit(5), 1), (Task::Place, 2)] {
        let dir = write(
            task,
            i,
            SynthOptions {
                seed: 3,
                ..Default::default()
            },
        );
        // Through the pipeline's cleaning (gap filling and the default smoothing), per frame.
        let raw = pipeline::read_input(
            &Input::Recording(dir.path().to_path_buf()),
            &PrepareOptions::default(),
        )
        .unwrap();
        let raw = raw.into_iter().next().unwrap();
        let gt = synth::read_ground_truth(&dir.path().join("ground_truth.csv")).unwrap();
        let c = pipeline::clean(
            raw,
            pipeline::DEFAULT_SMOOTH_FRAMES,
            0.0,
            &PrepareOptions::default(),
        )
        .unwrap();
        assert!(
            c.report.interpolated >= 3,
            "dropped frames and the occlusion are interpolated"
        );
        let first = gt.iter().position(|g| g.visible).unwrap();
        let (mut sp, mut sr) = (0.0, 0.0);
        for (k, p) in c.poses.iter().enumerate() {
            let g = &gt[first + k];
            sp += (p.position - g.tcp.position).length_squared();
            sr += angle_between(p.rotation, g.tcp.rotation).powi(2);
        }
        let n = c.poses.len() as f64;
        let (pr, rr) = ((sp / n).sqrt(), (sr / n).sqrt().to_degrees());
        let raw_e = per_frame_errors(dir.path());
        eprintln!(
            "{task:?}: smoothed pos rms {:.2} mm, rot rms {:.2}°; raw per-frame {:.2} mm, {:.2}°",
            pr * 1e3,
            rr,
            raw_e.pos_rms * 1e3,
            raw_e.rot_rms_deg
        );
        worst = (worst.0.max(pr), worst.1.max(rr));
    }
    assert!(worst.0 <= 3e-3, "position RMS {} m", worst.0);
    assert!(worst.1 <= 3.0, "orientation RMS {}°", worst.1);
}
