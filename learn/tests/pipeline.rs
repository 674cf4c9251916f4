//! Whole pipeline: synthetic recordings and LASA → Demos → ProMP → skill file.

use mimic_learn::pipeline::{
    learn_skill, prepare, Alignment, Input, LearnConfig, Learned, PrepareOptions,
};
use mimic_learn::workspace::Workspace;
use mimic_promp::skill::SkillFile;
use mimic_promp::FitOptions;
use mimic_synth::{self as synth, SetKind, SynthOptions};

/// Learns `inputs` with `prepare` options and `n` basis functions.
fn learn(inputs: &[Input], prepare: &PrepareOptions, n: usize) -> Learned {
    let config = LearnConfig {
        prepare: prepare.clone(),
        fit: FitOptions {
            n_basis: n,
            ..FitOptions::default()
        },
        duration_s: None,
    };
    learn_skill("test", inputs, &config).unwrap()
}

#[test]
fn synthetic_digit_set_learns_a_skill_inside_the_workspace() {
    let root = tempfile::tempdir().unwrap();
    let dirs = synth::write_set(
        SetKind::Digit(3),
        4,
        &SynthOptions {
            seed: 9,
            ..Default::default()
        },
        root.path(),
        |_, _| {},
    )
    .unwrap();
    let inputs: Vec<Input> = dirs.into_iter().map(Input::Recording).collect();
    for align in Alignment::ALL {
        let opts = PrepareOptions {
            align: Some(align),
            ..Default::default()
        };
        let p = prepare(&inputs, &opts).unwrap();
        assert_eq!(p.demos.len(), 4);
        assert!(
            p.reports
                .iter()
                .all(|r| r.interpolated >= 3 && r.dropped > 0),
            "{:?}",
            p.reports
        );
        assert!(
            (1.5..3.0).contains(&p.duration_s),
            "idle ends trimmed: {}",
            p.duration_s
        );
        assert_eq!(p.placement.mode, mimic_promp::skill::PlacementMode::Draw);
        let l = learn(&inputs, &opts, 18);
        eprintln!("{align:?}: {:?}", l.metrics);
        // Demos differ in size (6–8 cm), slant and position (±2 cm): the mean is ~1–2 cm off each.
        assert!(l.metrics.reproduction_error_m < 0.03, "{:?}", l.metrics);
        assert!(
            l.metrics.fit_error_m < 0.002,
            "18 basis functions follow each demo closely"
        );
        // Every demo point is in the box; the lowest drawing point sits 0.7 mm above the sheet base.
        let lowest = p
            .demos
            .iter()
            .map(|d| d.y.column(2).min())
            .fold(f64::INFINITY, f64::min);
        // (Resampling onto the phase grid can only miss the lowest frame, never go below it; the
        // lowest frame is a dip of the ~1 mm height noise that a grid can step over.)
        assert!(
            (0.0007 - 1e-12..0.0007 + 1.5e-3).contains(&lowest),
            "{align}: lowest {lowest}"
        );
        for d in &p.demos {
            for r in 0..d.y.nrows() {
                let q = glam::DVec3::new(d.y[(r, 0)], d.y[(r, 1)], d.y[(r, 2)]);
                assert!(Workspace::DRAW.contains(q, 1e-9), "{q}");
            }
        }
        let path = root.path().join("skill.json");
        l.skill.save(&path).unwrap();
        let back = SkillFile::load(&path).unwrap();
        assert_eq!(back.provenance.n_demos, 4);
        assert_eq!(back.basis.n, 18);
        assert_eq!(back.provenance.inputs.len(), 4);
    }
}

#[test]
fn place_set_subtracts_starts() {
    let root = tempfile::tempdir().unwrap();
    let dirs = synth::write_set(
        SetKind::Place,
        3,
        &SynthOptions {
            seed: 4,
            ..Default::default()
        },
        root.path(),
        |_, _| {},
    )
    .unwrap();
    let inputs: Vec<Input> = dirs.into_iter().map(Input::Recording).collect();
    let mut opts = PrepareOptions::default();
    opts.place.mode = mimic_promp::skill::PlacementMode::Place;
    opts.place.workspace = Workspace::from_array([0.2, 0.8, -0.6, 0.3, 0.0, 0.5]).unwrap();
    let p = prepare(&inputs, &opts).unwrap();
    assert!(p.placement.start_subtracted);
    let start = p.placement.start_point.unwrap();
    assert!(
        (start[0] - 0.5).abs() < 0.05 && start[1].abs() < 0.05,
        "{start:?}"
    );
    for d in &p.demos {
        assert!(
            d.y.row(0).columns(0, 3).norm() < 0.01,
            "starts near zero after trimming"
        );
        // Placing ends on the right (−y), ~0.3 m from the start.
        let end = d.y.row(d.y.nrows() - 1);
        assert!(end[1] < -0.2, "end {end}");
    }
    let l = learn(&inputs, &opts, 12);
    assert!(l.metrics.reproduction_error_m < 0.05);
}

#[test]
fn lasa_angle_learns() {
    let path = std::path::PathBuf::from(concat!(env!("MIMIC_DATA_DIR"), "/lasa/Angle.csv"));
    let inputs = [Input::Lasa(path)];
    let p = prepare(&inputs, &PrepareOptions::default()).unwrap();
    assert_eq!(p.demos.len(), 7);
    assert_eq!(p.demos[0].y.nrows(), 1000);
    assert_eq!(p.placement.scale, 1.0);
    // Tool straight down: the reference orientation is a half turn about x, rotation vectors zero.
    assert!((p.q_ref.i.abs() - 1.0).abs() < 1e-12);
    assert!(p.demos.iter().all(|d| d.y.columns(3, 3).amax() < 1e-12));
    let l = learn(&inputs, &PrepareOptions::default(), 18);
    assert_eq!(l.prepared.demos.len(), p.demos.len());
    assert!(l.metrics.reproduction_error_m < 0.01, "{:?}", l.metrics);
}

#[test]
fn placement_maps_ground_truth_like_the_demos() {
    use mimic_learn::conv::{quat_from_na, vec_from_na};
    use mimic_synth::{Noise, Task};
    let root = tempfile::tempdir().unwrap();
    let so = SynthOptions {
        seed: 21,
        noise: Noise::NONE,
        camera_landmarks: true,
        ..Default::default()
    };
    let mut inputs = Vec::new();
    let mut truth = Vec::new();
    for i in 0..3 {
        let d = root.path().join(format!("demo_{i}"));
        synth::write_recording(&synth::generate(Task::Digit(6), i, &so), &d).unwrap();
        truth.push(synth::read_ground_truth(&d.join("ground_truth.csv")).unwrap());
        inputs.push(Input::Recording(d));
    }
    // No smoothing or trimming: the first and last grid samples are the first and last frames.
    let opts = PrepareOptions {
        smooth_frames: Some(0.0),
        trim_speed: Some(0.0),
        ..Default::default()
    };
    let p = prepare(&inputs, &opts).unwrap();
    for (i, (d, gt)) in p.demos.iter().zip(&truth).enumerate() {
        for (row, g) in [(0, &gt[0]), (d.y.nrows() - 1, &gt[gt.len() - 1])] {
            let y: Vec<f64> = d.y.row(row).iter().copied().collect();
            let (pos, rot) = mimic_promp::task_space::pose_from_task(&y, &p.q_ref);
            let want = p.applied.map(i, g.tcp.position);
            assert!(
                (vec_from_na(&pos) - want).length() < 1e-9,
                "demo {i} row {row}"
            );
            let a = mimic_learn::conv::angle_between(quat_from_na(&rot), g.tcp.rotation);
            assert!(a < 1e-9, "demo {i} row {row}: {a}");
        }
    }
}

/// The generator's longest run without a hand (its occlusion; dropped frames never touch it)
/// stays within the default `max_gap_s`, for every task over many seeds.
#[test]
fn synthetic_gaps_fit_the_default_max_gap() {
    let max_gap = PrepareOptions::default().max_gap_s;
    let tasks = (0..10).map(synth::Task::Digit).chain([synth::Task::Place]);
    for task in tasks {
        for seed in 0..20 {
            let opts = SynthOptions {
                seed,
                ..SynthOptions::default()
            };
            for index in 0..10 {
                let demo = synth::generate(task, index, &opts);
                let mut last_seen: Option<f64> = None;
                let mut longest: f64 = 0.0;
                for f in demo.frames.iter().filter(|f| f.visible) {
                    if let Some(t0) = last_seen {
                        longest = longest.max(f.t - t0);
                    }
                    last_seen = Some(f.t);
                }
                assert!(
                    longest <= 0.2 + 1e-9 && longest < max_gap,
                    "{task:?} seed {seed} demo {index}: gap {longest:.3} s"
                );
            }
        }
    }
}

/// Each grid sample's time stamp says where the demonstration was at that phase, for every
/// alignment: the ground truth at those times, placed like the demonstrations, is the sample.
#[test]
fn sample_times_line_up_with_ground_truth() {
    use mimic_synth::{Noise, Task};
    let root = tempfile::tempdir().unwrap();
    let so = SynthOptions {
        seed: 8,
        noise: Noise::NONE,
        camera_landmarks: true,
        ..Default::default()
    };
    let mut inputs = Vec::new();
    let mut truth = Vec::new();
    for i in 0..4 {
        let d = root.path().join(format!("demo_{i}"));
        synth::write_recording(&synth::generate(Task::Digit(5), i, &so), &d).unwrap();
        truth.push(synth::read_ground_truth(&d.join("ground_truth.csv")).unwrap());
        inputs.push(Input::Recording(d));
    }
    for align in Alignment::ALL {
        let opts = PrepareOptions {
            align: Some(align),
            ..Default::default()
        };
        let p = prepare(&inputs, &opts).unwrap();
        let mut worst: f64 = 0.0;
        for (i, (d, times)) in p.demos.iter().zip(&p.sample_times).enumerate() {
            assert_eq!(times.len(), d.len());
            for (r, &t) in times.iter().enumerate() {
                // Ground truth between its frames, linearly.
                let gt = &truth[i];
                let k = gt.partition_point(|g| g.t <= t).clamp(1, gt.len() - 1) - 1;
                let s = ((t - gt[k].t) / (gt[k + 1].t - gt[k].t)).clamp(0.0, 1.0);
                let want = gt[k].tcp.position.lerp(gt[k + 1].tcp.position, s);
                let want = p.applied.map(i, want);
                let got = glam::DVec3::new(d.y[(r, 0)], d.y[(r, 1)], d.y[(r, 2)]);
                worst = worst.max((got - want).length());
            }
        }
        assert!(worst < 1e-3, "{align}: {worst} m");
    }
}
