//! The ends of a motion: recordings that move from their first frame to their last (the
//! independent generator of `fixture`: a tilted tool on a helix, an oblique 640×480 camera,
//! a good estimator's noise). The ProMP mean must follow the truth at every frame, the first and
//! the last included, where smoothing and basis functions are most likely to drag it inwards.

mod fixture;

use fixture::{Camera, Noise};
use mimic_learn::conv::{angle_between, quat_from_na, vec_from_na};
use mimic_learn::pipeline::{learn_skill, Input, LearnConfig};

const FRAMES: usize = 75;
const FPS: f64 = 30.0;

#[test]
fn the_mean_follows_a_helix_to_its_last_frame() {
    let root = tempfile::tempdir().unwrap();
    let cam = Camera::oblique();
    let inputs: Vec<Input> = (0..5)
        .map(|i| {
            let dir = root.path().join(format!("helix_{i}"));
            fixture::write_recording(&dir, &fixture::helix, FRAMES, FPS, &cam, Noise::SMALL, i);
            Input::Recording(dir)
        })
        .collect();
    let learned = learn_skill("helix", &inputs, &LearnConfig::default()).unwrap();
    let p = &learned.prepared;
    assert!(
        p.reports.iter().all(|r| r.dropped == 0),
        "the hand moves from the first frame to the last: nothing is idle ({:?})",
        p.reports
    );
    // The helix runs at constant speed and curvature, so phase k/(T−1) is frame k (the phase
    // advances evenly along a path that turns evenly).
    let (mut sum_p, mut max_p, mut sum_r, mut worst) = (0.0, 0.0f64, 0.0, 0);
    for k in 0..FRAMES {
        let (_, truth_p, truth_q) = fixture::truth(&fixture::helix, FRAMES, FPS, k);
        let want = p.applied.map(0, truth_p);
        let y: Vec<f64> = learned
            .promp
            .mean_at(k as f64 / (FRAMES - 1) as f64)
            .iter()
            .copied()
            .collect();
        let (pos, rot) = mimic_promp::task_space::pose_from_task(&y, &p.q_ref);
        let e = (vec_from_na(&pos) - want).length();
        if e > max_p {
            (max_p, worst) = (e, k);
        }
        sum_p += e * e;
        sum_r += angle_between(quat_from_na(&rot), truth_q).powi(2);
    }
    let rms_p = (sum_p / FRAMES as f64).sqrt();
    let rms_r = (sum_r / FRAMES as f64).sqrt().to_degrees();
    eprintln!(
        "position RMS {:.2} mm, max {:.2} mm (frame {worst}), orientation RMS {rms_r:.2}°",
        rms_p * 1e3,
        max_p * 1e3
    );
    assert!(
        max_p <= 1.5e-3,
        "max {:.2} mm at frame {worst}",
        max_p * 1e3
    );
    assert!(rms_p <= 1e-3, "RMS {:.2} mm", rms_p * 1e3);
    assert!(rms_r <= 0.6, "orientation RMS {rms_r:.2}°");
}
