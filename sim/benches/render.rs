//! `cargo bench -p mimic-sim --bench render`: milliseconds per offscreen frame of the digits
//! scene (render and read back), per size and quality, with and without depth and decor, and
//! the one-off cost of making the renderer. The decor is a 10 s replay's: ink, band and mean
//! path, about 2000 segments. Software Mesa uses every core it is given, so on a
//! loaded machine the figures vary with the load; the frame counts are small on purpose.
//!
//! Environment: `MIMIC_BENCH_FRAMES` (default 60).

use std::time::Instant;

use mimic_sim::render::{Decor, Quality, RenderSettings, Renderer};
use mimic_sim::{forward, panda, scene_path, Data, Model};

fn main() {
    let frames: usize = std::env::var("MIMIC_BENCH_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&v| v > 0)
        .unwrap_or(60);
    let m = Model::from_xml(scene_path("digits").expect("scene")).expect("model");
    let mut d = Data::new(&m).expect("data");
    d.reset_keyframe(&m, panda::HOME_KEY).expect("home");
    forward(&m, &mut d).expect("forward");
    let arm = panda::Arm::new(&m).expect("arm");
    // What a 10 s replay of a drawing shows: the ink, the two edges of the ±2σ band and the
    // mean path, each 10 001 points (1 kHz) along 1 m of curve on the sheet (about 500 drawn
    // segments each, 2000 in all).
    let curve = |offset: f64, lift: f64| -> Vec<[f64; 3]> {
        (0..=10_000)
            .map(|k| {
                let a = k as f64 / 10_000.0 * 2.0 * std::f64::consts::TAU;
                let r = 0.08 + offset;
                [
                    0.5 + r * a.cos(),
                    r * a.sin() * (0.5 * a).cos(),
                    0.0002 + lift,
                ]
            })
            .collect()
    };
    let paths = [
        (curve(0.0, 0.0), 4.0, [0.05, 0.05, 0.1, 1.0]),
        (curve(0.006, 0.001), 2.0, [0.55, 0.75, 1.0, 1.0]),
        (curve(-0.006, 0.001), 2.0, [0.55, 0.75, 1.0, 1.0]),
        (curve(0.0, 0.001), 3.0, [0.1, 0.35, 0.95, 1.0]),
    ];
    let decor: Vec<Decor> = paths
        .iter()
        .map(|(points, width_px, rgba)| Decor::Path {
            points,
            width_px: *width_px,
            rgba: *rgba,
        })
        .collect();
    println!("frames per case: {frames}");
    for (w, h) in [(640, 480), (1280, 720)] {
        for quality in [Quality::Fast, Quality::Shadows] {
            for depth in [false, true] {
                for with_decor in [false, true] {
                    let t0 = Instant::now();
                    let mut r = Renderer::new(
                        &m,
                        RenderSettings {
                            width: w,
                            height: h,
                            quality,
                            depth,
                        },
                    )
                    .expect("renderer");
                    let setup_ms = t0.elapsed().as_secs_f64() * 1e3;
                    let dec: &[Decor] = if with_decor { &decor } else { &[] };
                    r.render(&m, &mut d, dec, Some("warm-up")).expect("frame");
                    let q0 = arm.q(&d);
                    let t1 = Instant::now();
                    for k in 0..frames {
                        let mut q = q0;
                        q[0] += 0.3 * (k as f64 / frames as f64);
                        arm.set_q(&mut d, &q);
                        r.render(&m, &mut d, dec, Some("t = 0.00 s"))
                            .expect("frame");
                    }
                    let ms = t1.elapsed().as_secs_f64() * 1e3 / frames as f64;
                    println!(
                        "{w}x{h} {quality:?} depth={depth} decor={with_decor}: {ms:.1} ms/frame ({:.0} frames/s), renderer made in {setup_ms:.0} ms",
                        1e3 / ms
                    );
                }
            }
        }
    }
}
