//! Frames per second of `mimic track`'s pipeline with per-stage figures, on a 640×480 clip made
//! from the two bundled photographs (30 frames of each, a depth plane at 0.5 m): decoding on its
//! own thread, palm detection on the first frame and when the hand changes, landmarks on every
//! frame, registration and writing.
//!
//! The baseline, measured in the same run: the landmark model alone, back to back on one thread
//! (tracking is sequential, so one landmark inference per frame bounds the frame rate). The
//! ratio says how close the whole pipeline comes to that bound.
//!
//! `cargo bench -p mimic-track --bench frames` (models from `./x models`).

use std::path::PathBuf;

use mimic_learn::camera::DepthImage;
use mimic_track::input::FrameFolder;
use mimic_track::landmark::LANDMARK_INPUT;
use mimic_track::models::{default_dir, HandModels};
use mimic_track::recording::{write_recording, TableSource};
use mimic_track::tracker::TrackerConfig;

const FRAMES_PER_PHOTO: usize = 30;

fn main() {
    let models = HandModels::load(&default_dir()).unwrap_or_else(|e| panic!("{e}"));
    let tmp = tempfile::tempdir().expect("temporary folder");
    let input = tmp.path().join("clip");
    std::fs::create_dir_all(input.join("colour")).expect("colour/");
    std::fs::create_dir_all(input.join("depth")).expect("depth/");
    std::fs::write(
        input.join("rgbd.json"),
        r#"{"fps": 30,
 "colour": {"fx": 600, "fy": 600, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480},
 "depth": {"fx": 600, "fy": 600, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480, "depth_scale": 0.001},
 "colour_to_depth": {"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [-0.015, 0, 0]}}"#,
    )
    .expect("rgbd.json");
    let mut depth = DepthImage::zeros(640, 480);
    depth.data.iter_mut().for_each(|d| *d = 500);
    let depth_png = depth.encode_png();
    let data = PathBuf::from(concat!(env!("MIMIC_DATA_DIR"), "/hands"));
    for (k, photo) in ["handSrc.jpg", "handDst.jpg"].iter().enumerate() {
        for j in 0..FRAMES_PER_PHOTO {
            let i = k * FRAMES_PER_PHOTO + j;
            std::fs::copy(data.join(photo), input.join(format!("colour/{i:06}.jpg")))
                .expect("copy");
            std::fs::write(input.join(format!("depth/{i:06}.png")), &depth_png).expect("depth");
        }
    }
    let folder = FrameFolder::open(&input).unwrap_or_else(|e| panic!("{e}"));
    let frames = 2 * FRAMES_PER_PHOTO;
    let crop = vec![0.5f32; LANDMARK_INPUT * LANDMARK_INPUT * 3];
    for round in 0..2 {
        let t0 = std::time::Instant::now();
        for _ in 0..frames {
            models.landmark.run(&crop).unwrap_or_else(|e| panic!("{e}"));
        }
        let landmark_only_ms = t0.elapsed().as_secs_f64() * 1e3 / frames as f64;
        let out = tmp.path().join(format!("rec_{round}"));
        let s = write_recording(
            &folder,
            &models,
            TrackerConfig::default(),
            &TableSource::None,
            &out,
            &mut |_, _| {},
        )
        .unwrap_or_else(|e| panic!("{e}"));
        println!(
            "track/frames round {round}: {} frames, {:.1} frames/s; ms per frame: decode+depth {:.2} (own thread), palm {:.2} ({} runs), landmarks {:.2} ({} runs), register+fuse+write {:.2}",
            s.frames, s.frames_per_second, s.ms_per_frame.decode, s.ms_per_frame.palm, s.palm_runs,
            s.ms_per_frame.landmark, s.landmark_runs, s.ms_per_frame.register_write
        );
        let pipeline_ms = 1e3 / s.frames_per_second;
        println!(
            "track/frames round {round}: baseline landmark model alone {landmark_only_ms:.2} ms/frame ({:.1} frames/s); pipeline/baseline frame time {:.2}",
            1e3 / landmark_only_ms,
            pipeline_ms / landmark_only_ms
        );
    }
}
