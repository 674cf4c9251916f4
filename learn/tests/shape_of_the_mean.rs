//! The learned mean keeps the demonstrated shape: the digits' synthetic recordings as the digits
//! demo makes them (10 per digit, seed 1, 18 basis functions), learned with the default
//! configuration, against the recordings' own ground truth. The ground truth is mapped into the
//! robot frame only by the workspace placement, never through the pipeline's windows or time
//! normalisation, and compared by a metric that does not depend on timing (`shape`).

use glam::DQuat;
use mimic_learn::conv::{angle_between, quat_from_na};
use mimic_learn::pipeline::{learn_skill, Input, LearnConfig, Learned};
use mimic_learn::shape::{compare_shapes, resample_by_arc_length, ShapeMetrics};
use mimic_synth::{self as synth, GroundTruth, SetKind, SynthOptions};

/// Demonstrations per digit and seed, as in `mimic demo digits`.
const DEMOS: usize = 10;
const SEED: u64 = 1;

struct Checked {
    shape: ShapeMetrics,
    /// Largest TCP speed (m/s) and acceleration (m/s²) of the mean at the skill's duration.
    peak_speed: f64,
    peak_acceleration: f64,
    /// RMS angle (rad) between the mean's tool orientation and the demonstrations' mean
    /// orientation at the same fraction of the path.
    orientation_rms: f64,
}

/// Ground-truth TCP rows of every demonstration.
fn ground_truth(dirs: &[std::path::PathBuf]) -> Vec<Vec<GroundTruth>> {
    dirs.iter()
        .map(|d| synth::read_ground_truth(&d.join("ground_truth.csv")).unwrap())
        .collect()
}

fn check(learned: &Learned, truth: &[Vec<GroundTruth>]) -> Checked {
    let placed: Vec<Vec<[f64; 2]>> = truth
        .iter()
        .enumerate()
        .map(|(i, gt)| {
            gt.iter()
                .map(|g| {
                    let p = learned.prepared.applied.map(i, g.tcp.position);
                    [p.x, p.y]
                })
                .collect()
        })
        .collect();
    let samples = 2000;
    let phases: Vec<f64> = (0..samples)
        .map(|k| k as f64 / (samples - 1) as f64)
        .collect();
    let mean = learned.promp.mean_trajectory(&phases);
    let mean_xy: Vec<[f64; 2]> = (0..samples).map(|r| [mean[(r, 0)], mean[(r, 1)]]).collect();
    let shape = compare_shapes(&placed, &mean_xy).unwrap();

    let dt = learned.skill.duration_s / (samples - 1) as f64;
    let pos = |r: usize| glam::DVec3::new(mean[(r, 0)], mean[(r, 1)], mean[(r, 2)]);
    let peak_speed = (1..samples)
        .map(|r| (pos(r) - pos(r - 1)).length() / dt)
        .fold(0.0, f64::max);
    let peak_acceleration = (1..samples - 1)
        .map(|r| (pos(r + 1) - 2.0 * pos(r) + pos(r - 1)).length() / (dt * dt))
        .fold(0.0, f64::max);

    // Orientation along the path: the demonstrations' true tool orientation at each fraction of
    // their path, averaged, against the mean's at the same fraction of its path.
    let points = 100;
    let at_fractions = |xy: &[[f64; 2]], rot: &dyn Fn(usize) -> DQuat| -> Vec<DQuat> {
        let mut cum = vec![0.0];
        for w in xy.windows(2) {
            cum.push(cum[cum.len() - 1] + (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]));
        }
        let total = cum[cum.len() - 1];
        (0..points)
            .map(|k| {
                let s = total * k as f64 / (points - 1) as f64;
                rot(cum.partition_point(|&c| c < s).min(xy.len() - 1))
            })
            .collect()
    };
    let demo_rot: Vec<Vec<DQuat>> = truth
        .iter()
        .zip(&placed)
        .map(|(gt, xy)| at_fractions(xy, &|k| gt[k].tcp.rotation))
        .collect();
    let mean_rot = at_fractions(&mean_xy, &|k| {
        let y: Vec<f64> = mean.row(k).iter().copied().collect();
        let (_, q) = mimic_promp::task_space::pose_from_task(&y, &learned.prepared.q_ref);
        quat_from_na(&q)
    });
    let mut sum_sq = 0.0;
    for (k, q) in mean_rot.iter().enumerate() {
        let q0 = demo_rot[0][k];
        let avg = demo_rot
            .iter()
            .map(|d| if d[k].dot(q0) < 0.0 { -d[k] } else { d[k] })
            .fold(DQuat::from_xyzw(0.0, 0.0, 0.0, 0.0), |a, b| a + b)
            .normalize();
        sum_sq += angle_between(*q, avg).powi(2);
    }
    // The resampling helper and this walk agree on what a path fraction is.
    assert_eq!(resample_by_arc_length(&mean_xy, points).len(), points);
    Checked {
        shape,
        peak_speed,
        peak_acceleration,
        orientation_rms: (sum_sq / points as f64).sqrt(),
    }
}

#[test]
fn every_digit_keeps_its_size_and_shape() {
    let mut failures = Vec::new();
    for digit in 0..10u8 {
        let root = tempfile::tempdir().unwrap();
        let opts = SynthOptions {
            seed: SEED,
            ..SynthOptions::default()
        };
        let dirs =
            synth::write_set(SetKind::Digit(digit), DEMOS, &opts, root.path(), |_, _| {}).unwrap();
        let inputs: Vec<Input> = dirs.iter().cloned().map(Input::Recording).collect();
        let config = LearnConfig::default();
        assert_eq!(config.fit.n_basis, 18, "the paper's basis count");
        let learned = learn_skill(&format!("digit_{digit}"), &inputs, &config).unwrap();
        let c = check(&learned, &ground_truth(&dirs));
        eprintln!(
            "digit {digit}: path-length ratio {:.3}, shape RMS {:.2} mm, peak speed {:.3} m/s, \
             peak acceleration {:.2} m/s², orientation RMS {:.2}°, duration {:.2} s",
            c.shape.path_length_ratio,
            c.shape.shape_rms_m * 1e3,
            c.peak_speed,
            c.peak_acceleration,
            c.orientation_rms.to_degrees(),
            learned.skill.duration_s
        );
        if c.shape.path_length_ratio < 0.95 || c.shape.shape_rms_m > 1.5e-3 {
            failures.push(format!(
                "digit {digit}: ratio {:.3} (≥ 0.95), shape RMS {:.2} mm (≤ 1.5)",
                c.shape.path_length_ratio,
                c.shape.shape_rms_m * 1e3
            ));
        }
        // An executable motion: a 6–8 cm digit in about 2 s, no spikes in speed or acceleration.
        let d = learned.skill.duration_s;
        let demo_mean = learned.prepared.duration_s;
        assert!(
            (d - demo_mean).abs() < 1e-12 && (1.2..3.0).contains(&d),
            "digit {digit}: duration {d} s (demonstrations {demo_mean} s)"
        );
        assert!(
            c.peak_speed < 0.3 && c.peak_acceleration < 3.0,
            "digit {digit}: peak speed {} m/s, acceleration {} m/s²",
            c.peak_speed,
            c.peak_acceleration
        );
        assert!(
            c.orientation_rms < 3f64.to_radians(),
            "digit {digit}: orientation {}° RMS off the demonstrations'",
            c.orientation_rms.to_degrees()
        );
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
