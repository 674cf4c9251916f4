//! Table frame, workspace fitting and DTW with known answers.

use glam::{DAffine3, DQuat, DVec3};
use mimic_learn::align::{dtw_align, normalise_time, DtwOptions};
use mimic_learn::frame::{FrameError, TableFrame};
use mimic_learn::workspace::{fit, PlaceOptions, PlacementMode, Workspace};
use nalgebra::DMatrix;

#[test]
fn known_camera_pose_is_recovered_from_three_table_points() {
    // Camera 1.1 m from the origin, looking down at the table obliquely.
    let cam_in_table = DAffine3::from_rotation_translation(
        DQuat::from_euler(glam::EulerRot::ZYX, 0.7, -0.3, 2.4),
        DVec3::new(1.2, -0.4, 0.8),
    );
    let table_to_cam = cam_in_table.inverse();
    let (o, c, p) = (
        DVec3::ZERO,
        DVec3::new(0.5, 0.0, 0.0),
        DVec3::new(0.2, 0.35, 0.0),
    );
    let f = TableFrame::from_points(
        table_to_cam.transform_point3(o),
        table_to_cam.transform_point3(c),
        table_to_cam.transform_point3(p),
    )
    .unwrap();
    let rec = f.camera_pose();
    assert!((rec.translation - cam_in_table.translation).length() < 1e-12);
    assert!((rec.matrix3 - cam_in_table.matrix3)
        .abs()
        .to_cols_array()
        .iter()
        .all(|v| *v < 1e-12));
    // Round trips: table → camera → table, and orientations.
    for q in [DVec3::new(0.3, -0.2, 0.05), DVec3::new(-1.0, 2.0, 3.0)] {
        let back = f.point(table_to_cam.transform_point3(q));
        assert!((back - q).length() < 1e-12);
    }
    let r = DQuat::from_rotation_y(0.4);
    let r_cam = DQuat::from_mat3(&table_to_cam.matrix3) * r;
    assert!(f.rotation(r_cam).angle_between(r) < 1e-7);
}

#[test]
fn collinear_or_coincident_table_points_are_errors() {
    let o = DVec3::new(0.1, 0.2, 1.0);
    let c = DVec3::new(0.4, 0.2, 1.1);
    assert!(matches!(
        TableFrame::from_points(o, c, o + (c - o) * 2.0),
        Err(FrameError::Collinear(_))
    ));
    assert!(matches!(
        TableFrame::from_points(o, o, c),
        Err(FrameError::Coincident(_))
    ));
    assert!(matches!(
        TableFrame::from_points(o, c, DVec3::NAN),
        Err(FrameError::NotFinite("p"))
    ));
}

fn square(centre: DVec3, side: f64, n: usize) -> Vec<DVec3> {
    (0..n)
        .map(|i| {
            let a = i as f64 / n as f64 * std::f64::consts::TAU;
            centre
                + DVec3::new(
                    side * 0.5 * a.cos(),
                    side * 0.5 * a.sin(),
                    0.01 * a.sin().abs(),
                )
        })
        .collect()
}

#[test]
fn scaling_keeps_starts_and_fits_the_box() {
    let ws = Workspace::DRAW;
    // Two large demos (0.5 m wide): must shrink.
    let mut demos = vec![
        square(DVec3::new(0.3, 0.1, 0.2), 0.5, 50),
        square(DVec3::new(0.35, 0.05, 0.25), 0.45, 40),
    ];
    let orig = demos.clone();
    let opts = PlaceOptions {
        mode: PlacementMode::Draw,
        workspace: ws,
        z_clearance: 0.0007,
    };
    let a = fit(&mut demos, &opts).unwrap();
    assert!(a.scale < 1.0);
    let expected_s = (0.24f64 / 0.5).min(0.2 / 0.5);
    assert!(
        (a.scale - expected_s).abs() < 0.02,
        "eq. 3 scale {}",
        a.scale
    );
    let lowest = demos
        .iter()
        .flatten()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    assert!((lowest - 0.0007).abs() < 1e-12, "lowest point {lowest}");
    for (d, o) in demos.iter().zip(&orig) {
        for (p, q) in d.iter().zip(o) {
            assert!(ws.contains(*p, 1e-12), "{p} outside");
            assert!(
                (a.map(if std::ptr::eq(d, &demos[0]) { 0 } else { 1 }, *q) - *p).length() < 1e-12
            );
        }
    }
    // Eq. 4 keeps each start fixed before the common translation.
    let moved0 = demos[0][0] - a.translation;
    assert!(a.spread_scale < 1.0 || (moved0 - orig[0][0]).length() < 1e-12);
}

#[test]
fn scale_is_one_when_demos_fit() {
    let mut demos = vec![
        square(DVec3::new(0.1, 0.2, 0.3), 0.05, 30),
        square(DVec3::new(0.12, 0.21, 0.3), 0.06, 30),
    ];
    let orig = demos.clone();
    let a = fit(&mut demos, &PlaceOptions::default()).unwrap();
    assert_eq!(a.scale, 1.0);
    assert_eq!(a.spread_scale, 1.0);
    let d = demos[0][0] - orig[0][0];
    assert!((d - a.translation).length() < 1e-15, "pure translation");
    assert!(demos
        .iter()
        .flatten()
        .all(|p| Workspace::DRAW.contains(*p, 1e-12)));
    // Place mode subtracts each start.
    let mut demos = orig.clone();
    let a = fit(
        &mut demos,
        &PlaceOptions {
            mode: PlacementMode::Place,
            ..PlaceOptions::default()
        },
    )
    .unwrap();
    assert!(a.start_subtracted);
    assert!(demos.iter().all(|d| d[0].length() < 1e-15));
    assert!((a.mean_start() - (orig[0][0] + orig[1][0]) * 0.5).length() < 1e-15);
}

fn curve(t: f64) -> [f64; 3] {
    [(std::f64::consts::TAU * t).sin(), (3.0 * t).cos(), t * t]
}

#[test]
fn dtw_aligns_a_time_warped_copy_back() {
    let n = 1000;
    let original = DMatrix::from_fn(n, 3, |i, k| curve(i as f64 / (n - 1) as f64)[k]);
    // A smooth monotone warp w(0)=0, w(1)=1 (up to ±8 % of the duration).
    let warp = |t: f64| t + 0.08 * (std::f64::consts::PI * t).sin() * (1.0 - t) * 2.0;
    let warped = DMatrix::from_fn(n, 3, |i, k| curve(warp(i as f64 / (n - 1) as f64))[k]);
    let aligned = dtw_align(&original, &warped, &DtwOptions::new(3)).unwrap();
    let err = (&aligned - &original).abs().max();
    let before = (&warped - &original).abs().max();
    assert!(before > 0.1, "the warp is substantial ({before})");
    assert!(err <= 1e-6, "aligned error {err}");
}

#[test]
fn time_normalisation_resamples_linearly() {
    let t = vec![0.0, 1.0, 3.0];
    let y = DMatrix::from_row_slice(3, 1, &[0.0, 1.0, 3.0]);
    let r = normalise_time(&t, &y, 7);
    for i in 0..7 {
        assert!((r[(i, 0)] - 0.5 * i as f64).abs() < 1e-12);
    }
    assert!(dtw_align(&y, &DMatrix::zeros(2, 1), &DtwOptions::new(1)).is_err());
}

#[test]
fn table_points_given_as_pixels_are_back_projected_through_depth() {
    use mimic_learn::camera::DepthOptions;
    use mimic_learn::io::{read_recording, TablePoint, TableSpec};
    use mimic_synth::{self as synth, Noise, SynthOptions, Task};
    let dir = tempfile::tempdir().unwrap();
    let opts = SynthOptions {
        noise: Noise::NONE,
        ..Default::default()
    };
    synth::write_recording(&synth::generate(Task::Digit(0), 0, &opts), dir.path()).unwrap();
    let rec = read_recording(dir.path()).unwrap();
    let (cam, w2c) = synth::camera_for(Task::Digit(0));
    // Three visible table points (away from the hand's path).
    let world = [
        DVec3::new(0.25, 0.2, 0.0),
        DVec3::new(0.75, 0.2, 0.0),
        DVec3::new(0.75, 0.45, 0.0),
    ];
    let pix: Vec<TablePoint> = world
        .iter()
        .map(|p| {
            let px = cam.project(w2c.transform_point3(*p)).unwrap();
            assert!(
                px.x > 2.0 && px.y > 2.0 && px.x < 317.0 && px.y < 237.0,
                "{px} outside the image"
            );
            TablePoint::Pixel {
                pixel: px.to_array(),
            }
        })
        .collect();
    let spec = TableSpec {
        format_version: 1,
        o: pix[0],
        c: pix[1],
        p: pix[2],
        depth_frame: 0,
    };
    let from_pixels = rec
        .table_frame(Some(&spec), &DepthOptions::default())
        .unwrap();
    let exact = TableFrame::from_points(
        w2c.transform_point3(world[0]),
        w2c.transform_point3(world[1]),
        w2c.transform_point3(world[2]),
    )
    .unwrap();
    // Depth is whole millimetres: the frames agree to a few millimetres / a fraction of a degree.
    let probe = w2c.transform_point3(DVec3::new(0.5, 0.0, 0.05));
    let d = (from_pixels.point(probe) - exact.point(probe)).length();
    assert!(d < 5e-3, "{d}");
    let angle = DQuat::from_mat3(&from_pixels.camera_to_table.matrix3)
        .angle_between(DQuat::from_mat3(&exact.camera_to_table.matrix3));
    assert!(angle < 0.5f64.to_radians(), "{angle}");
}
