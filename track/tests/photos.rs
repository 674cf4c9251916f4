//! The pipeline on two real photographs of a left hand (OpenCV's handSrc.jpg / handDst.jpg),
//! against the landmarks MediaPipe's own Python package found on them
//! (fixtures/mediapipe_reference.json, made by fixtures/mediapipe_reference.py).

mod common;

use mimic_learn::hand::Handedness;
use mimic_track::image::read_rgb;
use mimic_track::tracker::{HandChoice, Tracker, TrackerConfig};

#[derive(serde::Deserialize)]
struct Reference {
    photos: std::collections::BTreeMap<String, Photo>,
}

#[derive(serde::Deserialize)]
struct Photo {
    pixels: Vec<[f64; 2]>,
    world_landmarks_m: Vec<[f64; 3]>,
}

fn reference() -> Reference {
    serde_json::from_str(include_str!("fixtures/mediapipe_reference.json")).unwrap()
}

#[test]
fn landmarks_agree_with_mediapipe_within_4_px_on_both_photos_and_the_hand_is_left() {
    let reference = reference();
    assert_eq!(reference.photos.len(), 2);
    for (name, want) in &reference.photos {
        let image = read_rgb(&common::photo(name)).unwrap();
        let mut tracker = Tracker::new(TrackerConfig {
            static_mode: true,
            ..TrackerConfig::default()
        });
        let found = tracker
            .update(common::models(), &image)
            .unwrap()
            .unwrap_or_else(|| panic!("{name}: no hand"));
        let errors: Vec<f64> = found
            .pixels
            .iter()
            .zip(&want.pixels)
            .map(|(p, q)| ((p[0] as f64 - q[0]).powi(2) + (p[1] as f64 - q[1]).powi(2)).sqrt())
            .collect();
        let mean = errors.iter().sum::<f64>() / 21.0;
        let max = errors.iter().copied().fold(0.0, f64::max);
        let world = found
            .world
            .iter()
            .zip(&want.world_landmarks_m)
            .map(|(p, q)| {
                (0..3)
                    .map(|k| (p[k] as f64 - q[k]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .sum::<f64>()
            / 21.0;
        println!("{name}: pixels mean {mean:.2} px, max {max:.2} px; world landmarks mean {:.2} mm; presence {:.3}, P(right) {:.3}", world * 1e3, found.presence, found.p_right);
        assert!(mean < 4.0, "{name}: mean pixel error {mean:.2} px");
        assert!(
            world < 0.004,
            "{name}: mean world-landmark error {:.2} mm",
            world * 1e3
        );
        assert!(found.presence > 0.5);
        assert_eq!(
            found.handedness(),
            Handedness::Left,
            "{name}: P(right) {}",
            found.p_right
        );
    }
}

#[test]
fn asking_for_a_right_hand_finds_none_on_a_photo_of_a_left_one() {
    let image = read_rgb(&common::photo("handDst.jpg")).unwrap();
    let mut right = Tracker::new(TrackerConfig {
        hand: HandChoice::Right,
        static_mode: true,
        ..TrackerConfig::default()
    });
    assert!(right.update(common::models(), &image).unwrap().is_none());
    let mut left = Tracker::new(TrackerConfig {
        hand: HandChoice::Left,
        static_mode: true,
        ..TrackerConfig::default()
    });
    assert!(left.update(common::models(), &image).unwrap().is_some());
}

#[test]
fn tracking_reuses_the_last_landmarks_and_skips_the_palm_detector() {
    // The same photo three times: one detection, then the ROI comes from the landmarks.
    let image = read_rgb(&common::photo("handSrc.jpg")).unwrap();
    let mut tracker = Tracker::new(TrackerConfig::default());
    let first = tracker.update(common::models(), &image).unwrap().unwrap();
    let mut last = first.clone();
    for _ in 0..2 {
        last = tracker.update(common::models(), &image).unwrap().unwrap();
    }
    assert_eq!(tracker.times.palm_runs, 1);
    assert_eq!(tracker.times.landmark_runs, 3);
    let drift = first
        .pixels
        .iter()
        .zip(&last.pixels)
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
        .sum::<f32>()
        / 21.0;
    // The ROI from landmarks is not the palm's ROI, so the landmarks shift a little (this hand
    // is cut by the image edge); they must stay on the hand (~400 px wide).
    assert!(
        drift < 10.0,
        "tracked landmarks moved {drift:.2} px on an unchanged image"
    );
}
