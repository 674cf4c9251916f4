//! Benchmarks of the demonstration pipeline. Besides criterion's absolute times, a summary at the
//! end prints each figure as a ratio against a baseline measured in the same run:
//! - keypoints → pose: the §2 heuristic, and the whole per-frame chain (depth median at five
//!   keypoints, offset, heuristic, table frame), against touching the 21 keypoints once;
//! - DTW of two 1000-sample 6-D trajectories, band 10 %, against the full (unbanded) DTW;
//! - a 10-demo recording set → skill file, excluding depth decoding (camera-frame landmarks),
//!   and including it; depth PNG decoding in parallel against sequential.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use criterion::Criterion;
use glam::{DVec2, DVec3};
use mimic_learn::align::{dtw_align, DtwOptions};
use mimic_learn::camera::{hand_offset, DepthImage, DepthOptions};
use mimic_learn::frame::TableFrame;
use mimic_learn::hand::{tcp_pose, Handedness, N_KEYPOINTS};
use mimic_learn::pipeline::{learn_skill, Input, LearnConfig};
use mimic_synth::{self as synth, SetKind, SynthOptions, Task};
use nalgebra::DMatrix;
use rayon::prelude::*;

struct Frames {
    landmarks: Vec<[DVec3; N_KEYPOINTS]>,
    image: Vec<[DVec2; N_KEYPOINTS]>,
    depth: DepthImage,
    cam: mimic_learn::camera::Intrinsics,
    table: TableFrame,
}

fn frames() -> Frames {
    let demo = synth::generate(Task::Digit(8), 0, &SynthOptions::default());
    let (cam, w2c) = synth::camera_for(Task::Digit(8));
    let table = TableFrame::from_points(
        w2c.transform_point3(DVec3::ZERO),
        w2c.transform_point3(DVec3::new(0.5, 0.0, 0.0)),
        w2c.transform_point3(DVec3::new(0.5, 0.3, 0.0)),
    )
    .expect("table");
    let mut landmarks = Vec::new();
    let mut image = Vec::new();
    for f in &demo.frames {
        let c: Vec<DVec3> = f.world.iter().map(|p| w2c.transform_point3(*p)).collect();
        let mut l = [DVec3::ZERO; N_KEYPOINTS];
        let mut im = [DVec2::ZERO; N_KEYPOINTS];
        for k in 0..N_KEYPOINTS {
            l[k] = c[k] - c[0];
            im[k] = cam.project(c[k]).unwrap_or(DVec2::ZERO);
        }
        landmarks.push(l);
        image.push(im);
    }
    Frames {
        landmarks,
        image,
        depth: synth::render_table(&cam, &w2c),
        cam,
        table,
    }
}

fn per_frame_full(f: &Frames, i: usize, opts: &DepthOptions) -> DVec3 {
    let off =
        hand_offset(&f.landmarks[i], &f.image[i], &f.depth, &f.cam, opts).unwrap_or(DVec3::ZERO);
    let j = f.landmarks[i].map(|p| p + off);
    tcp_pose(&j, Handedness::Right)
        .map(|p| f.table.point(p.position))
        .unwrap_or(DVec3::ZERO)
}

fn baseline_touch(f: &Frames, i: usize) -> DVec3 {
    f.landmarks[i].iter().copied().sum::<DVec3>()
}

fn trajectories() -> (DMatrix<f64>, DMatrix<f64>) {
    let n = 1000;
    let curve = |t: f64, k: usize| ((k + 1) as f64 * 2.0 * t).sin() + 0.1 * k as f64 * t;
    let a = DMatrix::from_fn(n, 6, |i, k| curve(i as f64 / (n - 1) as f64, k));
    let b = DMatrix::from_fn(n, 6, |i, k| {
        let t = i as f64 / (n - 1) as f64;
        curve(t + 0.1 * (std::f64::consts::PI * t).sin() * (1.0 - t), k)
    });
    (a, b)
}

struct Sets {
    _root: tempfile::TempDir,
    camera_landmarks: Vec<PathBuf>,
    depth: Vec<PathBuf>,
}

fn sets() -> Sets {
    let root = tempfile::tempdir().expect("tempdir");
    let cl = SynthOptions {
        seed: 1,
        camera_landmarks: true,
        ..SynthOptions::default()
    };
    let camera_landmarks = synth::write_set(
        SetKind::Digit(3),
        10,
        &cl,
        &root.path().join("cl"),
        |_, _| {},
    )
    .expect("synth");
    let depth = synth::write_set(
        SetKind::Digit(3),
        10,
        &SynthOptions {
            seed: 1,
            ..SynthOptions::default()
        },
        &root.path().join("d"),
        |_, _| {},
    )
    .expect("synth");
    Sets {
        _root: root,
        camera_landmarks,
        depth,
    }
}

fn learn_set(dirs: &[PathBuf], out: &std::path::Path) {
    let inputs: Vec<Input> = dirs.iter().cloned().map(Input::Recording).collect();
    let l = learn_skill("bench", &inputs, &LearnConfig::default()).expect("learn");
    l.skill.save(out).expect("save");
}

fn png_paths(dirs: &[PathBuf]) -> Vec<PathBuf> {
    let mut v = Vec::new();
    for d in dirs {
        if let Ok(rd) = std::fs::read_dir(d.join("depth")) {
            v.extend(rd.flatten().map(|e| e.path()));
        }
    }
    v.sort();
    v
}

fn decode_all(paths: &[PathBuf], parallel: bool) -> usize {
    if parallel {
        paths
            .par_iter()
            .map(|p| DepthImage::read_png(p).map(|i| i.data.len()).unwrap_or(0))
            .sum()
    } else {
        paths
            .iter()
            .map(|p| DepthImage::read_png(p).map(|i| i.data.len()).unwrap_or(0))
            .sum()
    }
}

/// Median wall time of `reps` runs of `f`.
fn time(reps: usize, mut f: impl FnMut()) -> Duration {
    let mut v: Vec<Duration> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    v.sort();
    v[v.len() / 2]
}

fn main() {
    let f = frames();
    let opts = DepthOptions::default();
    let n = f.landmarks.len();
    let (a, b) = trajectories();
    let s = sets();
    let out = s._root.path().join("skill.json");
    let pngs = png_paths(&s.depth);

    let mut c = Criterion::default().configure_from_args().sample_size(10);
    c.bench_function("keypoints_to_pose/heuristic", |bch| {
        bch.iter(|| {
            (0..n)
                .map(|i| {
                    tcp_pose(&f.landmarks[i], Handedness::Right)
                        .map(|p| p.position.x)
                        .unwrap_or(0.0)
                })
                .sum::<f64>()
        })
    });
    c.bench_function("keypoints_to_pose/full_chain", |bch| {
        bch.iter(|| (0..n).map(|i| per_frame_full(&f, i, &opts)).sum::<DVec3>())
    });
    c.bench_function("dtw/1000x6_band10", |bch| {
        bch.iter(|| dtw_align(&a, &b, &DtwOptions::new(6)))
    });
    c.bench_function("recordings_to_skill/10_demos_no_depth_decoding", |bch| {
        bch.iter(|| learn_set(&s.camera_landmarks, &out))
    });
    c.bench_function("recordings_to_skill/10_demos_with_depth", |bch| {
        bch.iter(|| learn_set(&s.depth, &out))
    });
    c.final_summary();

    // Ratios against baselines measured now, on this machine.
    let reps = 20;
    // Each pose sample runs the frame set INNER times, far above the timer's resolution.
    const INNER: usize = 2000;
    let base = time(reps, || {
        for _ in 0..INNER {
            black_box(
                (0..n)
                    .map(|i| baseline_touch(black_box(&f), i))
                    .sum::<DVec3>(),
            );
        }
    });
    let heur = time(reps, || {
        for _ in 0..INNER {
            black_box(
                (0..n)
                    .filter(|&i| tcp_pose(&black_box(&f).landmarks[i], Handedness::Right).is_ok())
                    .count(),
            );
        }
    });
    let full = time(reps, || {
        for _ in 0..INNER {
            black_box(
                (0..n)
                    .map(|i| per_frame_full(black_box(&f), i, &opts))
                    .sum::<DVec3>(),
            );
        }
    });
    let dtw = time(5, || {
        black_box(dtw_align(&a, &b, &DtwOptions::new(6)).ok());
    });
    let dtw_full = time(3, || {
        black_box(
            dtw_align(
                &a,
                &b,
                &DtwOptions {
                    band_fraction: 1.0,
                    weights: vec![1.0; 6],
                },
            )
            .ok(),
        );
    });
    let skill = time(5, || learn_set(&s.camera_landmarks, &out));
    let skill_depth = time(3, || learn_set(&s.depth, &out));
    let seq = time(3, || {
        black_box(decode_all(&pngs, false));
    });
    let par = time(3, || {
        black_box(decode_all(&pngs, true));
    });
    let fps = |d: Duration| (n * INNER) as f64 / d.as_secs_f64();
    println!(
        "\n== mimic-learn summary ({} frames per pose run, {} threads) ==",
        n,
        rayon::current_num_threads()
    );
    println!(
        "keypoints→pose heuristic : {:>12.0} frames/s  ({:.1}× the keypoint-touch baseline time)",
        fps(heur),
        heur.as_secs_f64() / base.as_secs_f64()
    );
    println!(
        "keypoints→pose full chain: {:>12.0} frames/s  ({:.1}× the baseline time)",
        fps(full),
        full.as_secs_f64() / base.as_secs_f64()
    );
    println!(
        "DTW 1000×6, band 10 %    : {:>9.2} ms  ({:.3}× the time of unbanded DTW, {:.1} ms)",
        dtw.as_secs_f64() * 1e3,
        dtw.as_secs_f64() / dtw_full.as_secs_f64(),
        dtw_full.as_secs_f64() * 1e3
    );
    println!("10 demos → skill file    : {:>9.1} ms without depth decoding (target < 1000 ms: {:.3}× the target)", skill.as_secs_f64() * 1e3, skill.as_secs_f64());
    println!(
        "10 demos → skill file    : {:>9.1} ms with {} depth PNGs ({:.2}× the run without)",
        skill_depth.as_secs_f64() * 1e3,
        pngs.len(),
        skill_depth.as_secs_f64() / skill.as_secs_f64()
    );
    println!("PNG decoding, parallel   : {:>9.1} ms for {} files ({:.2}× faster than sequential, {:.1} ms)", par.as_secs_f64() * 1e3, pngs.len(), seq.as_secs_f64() / par.as_secs_f64(), seq.as_secs_f64() * 1e3);
}
