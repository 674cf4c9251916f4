//! The acceptance test of `mimic track`: a skin-coloured hand built from capsules, with known
//! joints, rendered as RGB-D by MuJoCo while it draws an S, written as a frame folder
//! ([`mimic_synth::rendered_hand`]), tracked, and learned by `mimic learn`'s reader; the TCP path
//! is compared with the hand's own.

mod common;

use mimic_learn::hand::Handedness;
use mimic_sim::render::{Renderer, View};
use mimic_synth::rendered_hand::{camera_view, write_clip, ClipSpec, HandScene};
use mimic_track::image::RgbImage;
use mimic_track::input::FrameFolder;
use mimic_track::recording::{write_recording, RecordingConfig, TableSource};
use mimic_track::tracker::{Tracker, TrackerConfig};

fn rgb(r: &Renderer) -> RgbImage {
    RgbImage {
        width: r.width() as usize,
        height: r.height() as usize,
        data: r.rgb().to_vec(),
    }
}

#[test]
fn a_rendered_hand_drawing_an_s_is_tracked_and_learned_within_the_accuracy_goal() {
    let dir = tempfile::tempdir().unwrap();
    let spec = ClipSpec::default();
    let frames = spec.frames;
    let truth = write_clip(dir.path(), &spec).unwrap();
    let folder = FrameFolder::open(&truth.folder).unwrap();
    let models = common::models();
    let tracker = TrackerConfig::default();
    let runs = [
        (
            "estimator only",
            RecordingConfig {
                tracker,
                fusion: None,
                filter: None,
            },
        ),
        (
            "fused, unfiltered",
            RecordingConfig {
                filter: None,
                ..RecordingConfig::fused(tracker)
            },
        ),
        ("fused + One-Euro", RecordingConfig::fused(tracker)),
    ];
    let mut results = Vec::new();
    for (name, config) in runs {
        let out = dir.path().join(name.replace([' ', ',', '+'], "_"));
        let summary = write_recording(
            &folder,
            models,
            config,
            &TableSource::File(truth.table.clone()),
            &out,
            &mut |_, _| {},
        )
        .unwrap();
        let acc = truth.recording_accuracy(&out).unwrap();
        println!(
            "{name}: {}/{} frames with a hand, {} fused, hand scale {:.3}; {acc:?}",
            summary.frames_with_hand, summary.frames, summary.frames_fused, summary.hand_scale
        );
        results.push((name, summary, acc));
    }
    let (_, summary, acc) = &results[2];
    assert_eq!(summary.frames_with_hand, frames);
    assert_eq!(summary.frames_fused, frames);
    // The goal: the TCP path's centroid within 2 cm, its shape within 4 mm RMS, its length
    // within 10 % (jitter lengthens a path).
    assert!(acc.centroid_mm <= 20.0, "{acc:?}");
    assert!(acc.shape_rms_mm <= 4.0, "{acc:?}");
    assert!((0.9..=1.1).contains(&acc.path_ratio), "{acc:?}");
    assert!(acc.orientation_deg < 20.0, "{acc:?}");
    // The estimator's landmarks alone, placed by one depth offset, jitter far more.
    let (_, _, alone) = &results[0];
    assert!(alone.path_ratio > 1.3, "{alone:?}");
}

/// How often the palm detector and landmark model find the capsule hand, by camera direction.
#[test]
fn capsule_hand_detection_by_view() {
    let dir = tempfile::tempdir().unwrap();
    let mut scene = HandScene::new(dir.path()).unwrap();
    scene.place(ClipSpec::default().s_path(0.0));
    let models = common::models();
    let (mut found, mut total) = (0, 0);
    let mut chosen = None;
    for az in [-30.0, -15.0, 0.0, 15.0, 30.0] {
        for el in [-30.0, -15.0, 0.0, 15.0, 30.0] {
            let view = View {
                azimuth_deg: az,
                elevation_deg: el,
                ..camera_view()
            };
            let frame = rgb(scene.render(view).unwrap());
            let mut t = Tracker::new(TrackerConfig {
                static_mode: true,
                ..TrackerConfig::default()
            });
            let hand = t.update(models, &frame).unwrap();
            total += 1;
            if let Some(h) = &hand {
                found += 1;
                println!(
                    "az {az} el {el}: presence {:.2} p_right {:.2}",
                    h.presence, h.p_right
                );
            } else {
                println!("az {az} el {el}: none");
            }
            if view == camera_view() {
                chosen = hand;
            }
        }
    }
    println!("detected in {found} of {total} views");
    let chosen = chosen.expect("the clip's view finds the hand");
    assert_eq!(chosen.handedness(), Handedness::Right);
    assert!(found * 4 >= total * 3, "{found} of {total}");
}
